#!/usr/bin/env python3
"""Does an XC_RFC_MODE 1 redesign (LQR + closed-loop checks in the worker thread) delay the
400 Hz control loop? A real-time paced loop (2.5 ms deadlines, the autopilot's
``Controller.update`` at every step) runs for ``--seconds`` twice: idle, and with redesign jobs
back to back in :class:`autopilot.reconfig.redesign.RedesignWorker` (the GIL is shared; numpy's
LAPACK releases it). Prints the lateness of the step starts (median, p99, max, steps later than
one period) for both, their ratio, and the machine.

Usage: ``.venv/bin/python scripts/bench_rfc_redesign.py [--seconds 10] [--worker process|thread]``
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from benchlib import machine_info  # noqa: E402

from autopilot.control.controller import Controller, ControlLimits  # noqa: E402
from autopilot.control.design import DEFAULT_SPEEDS, NominalDesignModel, design  # noqa: E402
from autopilot.process import DEFAULT_WEIGHTS  # noqa: E402
from autopilot.reconfig.redesign import RedesignWorker, redesign_job  # noqa: E402

PERIOD_S = 0.0025


def paced_loop(ctl: Controller, seconds: float) -> np.ndarray:
    """Lateness (s) of each step's start against its deadline."""
    n = int(seconds / PERIOD_S)
    late = np.zeros(n)
    t0 = time.perf_counter()
    for i in range(n):
        due = t0 + i * PERIOD_S
        while True:
            now = time.perf_counter()
            if now >= due:
                break
            if due - now > 0.0005:
                time.sleep(due - now - 0.0004)
        late[i] = now - due
        ctl.update(PERIOD_S, (0.1, 0.0, 0.0), (0.0, 0.0, 0.1), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.1)
    return late


def stats(late: np.ndarray) -> dict:
    return {"median_ms": round(1e3 * float(np.median(late)), 3),
            "p99_ms": round(1e3 * float(np.percentile(late, 99)), 3),
            "max_ms": round(1e3 * float(late.max()), 3), "late_steps": int(np.sum(late > PERIOD_S)),
            "steps": len(late)}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--worker", choices=("process", "thread"), default="process")
    args = ap.parse_args()
    model = NominalDesignModel()
    sched = design(model, weights=DEFAULT_WEIGHTS)
    ctl = Controller(sched, ControlLimits())
    idle = stats(paced_loop(ctl, args.seconds))
    worker = RedesignWorker(args.worker)
    jobs = max(2, int(args.seconds / 0.5))
    for k in range(jobs):
        worker.submit(k, redesign_job, model, DEFAULT_WEIGHTS, DEFAULT_SPEEDS, sched)
    if args.worker == "process":  # the pool's worker starts (imports) before the measurement
        worker.result(0, 120.0)
    t = time.perf_counter()
    busy = stats(paced_loop(ctl, args.seconds))
    done = sum(worker.ready(k) for k in range(1, jobs))
    worker.close()
    out = {"machine": machine_info(), "worker": args.worker, "idle": idle, "with_redesigns": busy,
           "redesigns_finished_during_loop": done, "loop_wall_s": round(time.perf_counter() - t, 2),
           "p99_ratio": round(busy["p99_ms"] / max(idle["p99_ms"], 1e-6), 2)}
    print(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
