"""Hover error against HIL link loss (issue 13 item 4): a real ``xcell-vehicle`` (lockstep,
``--speedup 0``) with the scenario section ``[hil_link] loss = L`` takes off to 10 m, hovers
``--hold`` seconds of sim time, and the hover error is measured from the SITL truth log.

    .venv/bin/python scripts/bench_hil_loss.py                         # 0, 1, 5, 10 % loss
    .venv/bin/python scripts/bench_hil_loss.py --loss 0.05 --hold 10 --json

Hover error: the truth position of the helicopter's c.g. relative to its hover point (the truth
position where the take-off started, 10 m up), over the hold: horizontal and vertical RMS and
maximum, m. Also: sim/wall ratio of the hold, lockstep resends, datagrams lost per direction.
Every level runs with the same seed; the GPS noise is the same, only the link differs.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import numpy as np  # noqa: E402
from benchlib import machine_info  # noqa: E402

from autopilot.harness.link import LinkError  # noqa: E402
from autopilot.harness.vehicle import SimVehicle  # noqa: E402

HOVER_ALT_M = 10.0


def hover_error(t_s: np.ndarray, pos_ned_m: np.ndarray, ref_ned_m: np.ndarray, t0_s: float,
                t1_s: float) -> dict:
    """RMS and max horizontal / vertical distance (m) of ``pos_ned_m`` (N x 3, truth) from
    ``ref_ned_m`` over ``t0_s <= t <= t1_s``."""
    sel = (t_s >= t0_s) & (t_s <= t1_s)
    if not np.any(sel):
        raise ValueError(f"no truth records in [{t0_s}, {t1_s}] s")
    d = pos_ned_m[sel] - ref_ned_m
    h = np.hypot(d[:, 0], d[:, 1])
    v = np.abs(d[:, 2])
    return {"horiz_rms_m": float(np.sqrt(np.mean(h ** 2))), "horiz_max_m": float(h.max()),
            "vert_rms_m": float(np.sqrt(np.mean(v ** 2))), "vert_max_m": float(v.max()),
            "n_records": int(sel.sum())}


def scenario_text(loss: float, duplicate: float, delay_ms: float, reorder: bool) -> str:
    if loss == 0 and duplicate == 0 and delay_ms == 0:
        return "[scenario]\nname = \"perfect link\"\n"
    return (f"[hil_link]\nloss = {loss!r}\nduplicate = {duplicate!r}\ndelay_ms = {delay_ms!r}\n"
            f"reorder = {'true' if reorder else 'false'}\n")


def hover_run(run_dir: str, loss: float, hold_s: float, seed: int = 3, duplicate: float = 0.0,
              delay_ms: float = 0.0, reorder: bool = False) -> dict:
    """One take-off, hover and stop; returns the figures (see the module docstring)."""
    for attempt in range(3):  # another program may grab a port between the check and the bind
        try:
            v = SimVehicle.start(os.path.join(run_dir, f"try{attempt}"), seed=seed,
                                 scenario_text=scenario_text(loss, duplicate, delay_ms, reorder),
                                 wall_timeout_s=180.0)
            break
        except LinkError as exc:
            if "Address already in use" not in str(exc) or attempt == 2:
                raise
    try:
        v.set_mode("GUIDED")
        v.arm()
        _h, tr0 = v.truth()  # parked: where the take-off starts
        while not len(tr0):
            v.wait_sim(0.2)
            _h, tr0 = v.truth()
        start = np.array([tr0["x_n"][-1], tr0["y_e"][-1], tr0["z_d"][-1]])
        v.takeoff(HOVER_ALT_M)
        slow = 60.0 + 60.0 * hold_s  # wall-clock safety net: a loaded box may run far below real time
        v.wait_sim_until(v.sim_s + 3.0, wall_timeout_s=slow)  # settle after the climb
        t0, w0 = v.sim_s, time.monotonic()
        v.wait_sim_until(t0 + hold_s, wall_timeout_s=slow)
        t1, w1 = v.sim_s, time.monotonic()
        status = v.sitl_status()
    finally:
        _header, truth = v.stop()
    pos = np.column_stack([truth["x_n"], truth["y_e"], truth["z_d"]])
    ref = start - np.array([0.0, 0.0, HOVER_ALT_M])
    out = {"loss": loss, "duplicate": duplicate, "delay_ms": delay_ms, "reorder": reorder, "seed": seed,
           "hold_sim_s": round(t1 - t0, 3), "hold_wall_s": round(w1 - w0, 3),
           "sim_per_wall": round((t1 - t0) / (w1 - w0), 3) if w1 > w0 else math.inf,
           **{k: round(x, 4) if isinstance(x, float) else x
              for k, x in hover_error(truth["t_s"], pos, ref, t0, t1).items()},
           "sitl_link": status.get("link", {})}
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--loss", type=float, action="append",
                    help="loss probability (repeatable; default 0, 0.01, 0.05, 0.10)")
    ap.add_argument("--hold", type=float, default=30.0, help="hover time measured, s of sim time")
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--duplicate", type=float, default=0.0)
    ap.add_argument("--delay-ms", type=float, default=0.0)
    ap.add_argument("--reorder", action="store_true")
    ap.add_argument("--run-dir", help="where the runs' logs go (default: a temporary directory)")
    ap.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    args = ap.parse_args(argv)
    losses = args.loss or [0.0, 0.01, 0.05, 0.10]
    if any(not 0.0 <= x <= 0.5 for x in losses):
        ap.error("--loss must be in 0..0.5")
    base = args.run_dir or tempfile.mkdtemp(prefix="bench_hil_loss_")
    machine = machine_info()
    if not args.json:
        m = machine
        print(f"HIL link loss vs hover error: 10 m hover, {args.hold:g} s of sim time each, seed {args.seed}, "
              f"lockstep --speedup 0; duplicate {args.duplicate:g}, delay {args.delay_ms:g} ms"
              f"{', reorder' if args.reorder else ''}")
        print(f"machine: {m['cpu_model']}, {m['cores_usable']} cores usable, load {m.get('loadavg_start')}, "
              f"{m['date_utc']}")
        print(f"{'loss':>6} {'horiz rms':>10} {'horiz max':>10} {'vert rms':>9} {'vert max':>9} "
              f"{'sim/wall':>9} {'stale answers':>13}", flush=True)
    rows = []
    for loss in losses:
        r = hover_run(os.path.join(base, f"loss{loss:g}"), loss, args.hold, args.seed, args.duplicate,
                      args.delay_ms, args.reorder)
        rows.append(r)
        if not args.json:
            print(f"{r['loss'] * 100:5.1f}% {r['horiz_rms_m']:9.3f}m {r['horiz_max_m']:9.3f}m "
                  f"{r['vert_rms_m']:8.3f}m {r['vert_max_m']:8.3f}m {r['sim_per_wall']:9.2f} "
                  f"{r['sitl_link'].get('stale', 0):13d}", flush=True)
    result = {"machine": machine, "hold_s": args.hold, "runs": rows,
              "command": " ".join([os.path.basename(sys.executable), *sys.argv])}
    if args.json:
        print(json.dumps(result))
        return 0
    ref = rows[0]
    for r in rows[1:]:
        print(f"  {r['loss'] * 100:.0f}% / {ref['loss'] * 100:.0f}%: horizontal RMS x"
              f"{r['horiz_rms_m'] / max(ref['horiz_rms_m'], 1e-9):.2f}, sim/wall x"
              f"{r['sim_per_wall'] / max(ref['sim_per_wall'], 1e-9):.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
