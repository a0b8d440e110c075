#!/usr/bin/env python3
"""Benchmark of the online identification against its 50 Hz budget (issue 10).

Measures in one run, on this machine: the CPU time (``time.thread_time``) of each
``OnlineIdentifier.add_sample`` + ``update`` with **all 8 outputs active**, on recorded 50 Hz
runs of the offline experiment (a 3211 on the longitudinal cyclic in light turbulence with
5 % sensor noise at hover and 20 m/s, the worst case for network sizes: every input is
excited, every network retrains often), for each method (DM, MDM, RLS) at the window
``--window`` (default 150, the largest). Prints p50 / p99 / max per update (ms) and the mean
share of one core at 50 Hz (mean CPU per update x 50 /s), with the requirement "< 25 % of one
core" as a PASS/FAIL line (informational: exit code 0 unless ``--strict``).

Usage: ``.venv/bin/python scripts/bench_identify.py [--window 150] [--steps 501] [--json]
[--strict]``. ``--steps`` shortens the runs (smoke tests).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from benchlib import loadavg, machine_info  # noqa: E402

from autopilot.identification import IdentifierConfig, OnlineIdentifier  # noqa: E402
from autopilot.identification.offline import simulate_run  # noqa: E402

BUDGET_SHARE = 0.25
RATE_HZ = 50.0


def time_updates(run, cfg: IdentifierConfig, steps: int) -> np.ndarray:
    """CPU seconds of each add_sample + update over the first ``steps`` samples."""
    ident = OnlineIdentifier(cfg)
    out = np.empty(min(steps, run.t_s.size))
    for k in range(out.size):
        t0 = time.thread_time()
        ident.add_sample(run.t_s[k], run.U[k], run.Y[k])
        ident.update()
        out[k] = time.thread_time() - t0
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--window", type=int, default=150)
    ap.add_argument("--steps", type=int, default=501)
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--strict", action="store_true")
    args = ap.parse_args(argv)
    info = machine_info()
    runs = {c: simulate_run(c, "turbulence", "delta_lon", seed=0) for c in ("hover", "fwd20")}
    rows = {}
    for method in ("dm", "mdm", "rls"):
        cpu = np.concatenate([time_updates(r, IdentifierConfig(method=method, window=args.window), args.steps)
                              for r in runs.values()])
        rows[method] = {"updates": int(cpu.size), "p50_ms": 1e3 * float(np.percentile(cpu, 50)),
                        "p99_ms": 1e3 * float(np.percentile(cpu, 99)), "max_ms": 1e3 * float(cpu.max()),
                        "mean_ms": 1e3 * float(cpu.mean()), "core_share": float(cpu.mean() * RATE_HZ)}
    worst = max(v["core_share"] for v in rows.values())
    ok = worst < BUDGET_SHARE
    report = {"machine": info, "loadavg_end": loadavg(), "window": args.window, "outputs": 8,
              "case": "delta_lon 3211, light turbulence + 5 % noise, hover and fwd20", "methods": rows,
              "requirement": f"mean share of one core < {BUDGET_SHARE:.0%}", "pass": ok}
    if args.json:
        print(json.dumps(report))
    else:
        m = info
        print(f"machine: {m['cpu_model']}, {m['cores_usable']} usable cores, {m['python']}, load {m['loadavg_start']}")
        print(f"window L={args.window}, all 8 outputs active, {report['case']}")
        print(f"{'method':6} {'p50 ms':>8} {'p99 ms':>8} {'max ms':>8} {'mean ms':>8} {'core share':>11}")
        for k, v in rows.items():
            print(f"{k:6} {v['p50_ms']:8.2f} {v['p99_ms']:8.2f} {v['max_ms']:8.2f} {v['mean_ms']:8.2f} "
                  f"{100 * v['core_share']:10.1f}%")
        print(f"{'PASS' if ok else 'FAIL'}: worst mean share {100 * worst:.1f}% of one core "
              f"(requirement < {100 * BUDGET_SHARE:.0f}%)")
    return 0 if (ok or not args.strict) else 1


if __name__ == "__main__":
    sys.exit(main())
