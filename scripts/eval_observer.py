#!/usr/bin/env python3
"""Rotor-state observer against SITL truth (spec §5.8) on the nonlinear model with its sensor
models, offline (``autopilot.observer.offline``): J_rms, d1(a1), d1(b1), d1_bar for 3211s on
all four axes at hover, 10 and 20 m/s in calm air and light / moderate Dryden turbulence, and
the error response (magnitude, equivalent delay) over on-axis lon/lat chirps in calm air.

Usage: ``.venv/bin/python scripts/eval_observer.py [--seed K] [--json]``
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from autopilot.observer import offline  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--json", action="store_true", help="one JSON object per line")
    ap.add_argument("--speeds", default="0,10,20")
    a = ap.parse_args(argv)
    rows = []
    for v in (float(s) for s in a.speeds.split(",")):
        for turb in ("none", "light", "moderate"):
            rows.append(offline.score(offline.simulate(v, turb, seed=a.seed)))
            if a.json:
                print(json.dumps(rows[-1]), flush=True)
        run = offline.simulate(v, "none", seed=a.seed, program=offline.default_program("chirp"), duration_s=58.0)
        d = offline.sweep_delay(run)
        if a.json:
            print(json.dumps({"speed_m_s": v, "sweep": d}), flush=True)
        else:
            for name, s in d.items():
                print(f"sweep {v:4.0f} m/s {name}: |eps| {s['mag_db_min']:+.2f}..{s['mag_db_max']:+.2f} dB, "
                      f"delay median {1e3 * s['delay_median_s']:+.1f} ms, max {1e3 * s['delay_max_s']:+.1f} ms "
                      f"({s['n']} freqs, gamma^2 >= 0.6, 1-20 rad/s)", flush=True)
    if not a.json:
        print(f"{'speed':>6} {'turbulence':>10} {'J_rms deg':>9} {'d1(a1)':>7} {'d1(b1)':>7} {'d1_bar':>7}")
        for r in rows:
            print(f"{r['speed_m_s']:6.0f} {r['turbulence']:>10} {r['jrms_deg']:9.4f} {r['d1_a1']:7.3f} "
                  f"{r['d1_b1']:7.3f} {r['d1_bar']:7.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
