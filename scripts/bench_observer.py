#!/usr/bin/env python3
"""Benchmark of the rotor-state observer and the live identification's control-loop side.

Measures in one run (printed, with the machine from ``benchlib``):

* the observer's cost per 400 Hz step (``RotorStateObserver.update``, p50/p99 in us over
  ``--steps`` steps of synthetic hover data) and the share of the 2.5 ms step budget;
* the cost per step of feeding the live identification (``LiveIdentification.push`` with the
  worker process; the batch send every 40 steps included) and the worker's own time per batch;
* with ``--lateness-seconds S`` (> 0): the autopilot's 400 Hz pacing lateness at --speedup 1
  with the identification on vs off: two vehicles, one after the other, each armed, taken off
  to 8 m, then a SYSTEMID lon chirp of S s flown in hover; the SITL's pacing summary (lateness
  of each step's sensor frame against its real-time schedule, p50/p99/max, re-anchors) is
  printed per run. Needs a quiet machine: run it once.

Usage: ``.venv/bin/python scripts/bench_observer.py [--steps N] [--lateness-seconds S]``
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
for p in (str(ROOT), str(HERE)):
    if p not in sys.path:
        sys.path.insert(0, p)

import benchlib  # noqa: E402

from autopilot.observer import RotorStateObserver, design_schedule  # noqa: E402


def _pct(v, q):
    return float(np.percentile(np.asarray(v) * 1e6, q))


def bench_observer(steps: int) -> dict:
    sched = design_schedule("physical")
    obs = RotorStateObserver(sched)
    m = sched.points[0].model
    rng = np.random.default_rng(0)
    noise = rng.standard_normal((steps, 11)) * 1e-3
    d = m.delta_trim
    y0 = m.y_trim
    times = np.empty(steps)
    pc = time.perf_counter
    for k in range(steps):
        n = noise[k]
        g = (n[0], n[1], n[2])
        a = (y0[3] + n[3], y0[4] + n[4], y0[5] + n[5])
        e = (y0[6] + n[6], y0[7] + n[7])
        v = (n[8], n[9], n[10])
        dl = (d[0], d[1], d[2], d[3])
        t0 = pc()
        obs.update(g, a, dl, 0.0, 0.0025, e, v)
        times[k] = pc() - t0
    return {"observer_update_us_p50": _pct(times, 50), "observer_update_us_p99": _pct(times, 99),
            "share_of_2_5ms_step_p50": _pct(times, 50) / 2500.0}


def bench_push(seconds: float) -> dict:
    """push + poll per step, paced at 400 Hz real time (as at --speedup 1), with the default
    live configuration (RLS, L = 150, worker process, 0.5 s delay)."""
    from autopilot.identification_live import LiveIdentification

    live = LiveIdentification(delay_s=0.5)
    time.sleep(3.0)  # the worker's start-up (at the autopilot's start in flight)
    rng = np.random.default_rng(1)
    n = int(seconds * 400)
    rows = rng.standard_normal((n, 15)) * 1e-3
    times = np.empty(n)
    pc = time.perf_counter
    start = pc()
    try:
        for k in range(n):
            due = start + k * 0.0025
            wait_s = due - pc()
            if wait_s > 0.0:
                time.sleep(wait_s)
            t0 = pc()
            live.push(k * 0.0025, rows[k])
            live.poll(k * 0.0025)
            times[k] = pc() - t0
        waits = live.waits
    finally:
        live.close()
    return {"push_poll_us_p50": _pct(times, 50), "push_poll_us_p99": _pct(times, 99),
            "push_poll_us_max": float(times.max() * 1e6), "loop_waited_for_worker": int(waits)}


def bench_lateness(seconds: float, id_enable: int, instance: int, root: str) -> dict:
    import bench_vehicle as bv

    registry: list = []
    v = bv.VehicleProcs(instance, 1.0, 0, root, registry)
    try:
        bv.launch([v], pause_autopilots=True)
        link = bv.Link(instance, time.monotonic() + 300.0 + 5.0 * seconds, speedup=1.0)
        link.set_rates()
        mav = link.MAV
        for name, val in (("XC_ID_ENABLE", id_enable), ("SID_WAVEFORM", 2), ("SID_T_REC", seconds),
                          ("SID_MAGNITUDE", 0.006), ("SID_F_START_HZ", 0.3), ("SID_F_STOP_HZ", 4.0)):
            link.m.mav.param_set_send(link.system, 1, name.encode(), float(val), mav.MAV_PARAM_TYPE_REAL32)
        link.set_mode("GUIDED")
        link.arm()
        z0 = link.wait_local().z
        link.take_off(8.0)
        link.wait_height(z0, 8.0)
        link.wait_sim(link.sim_s + 3.0)
        link.set_mode("SYSTEMID")
        link.wait_sim(link.sim_s + seconds + 3.0, "SYSTEMID run")
        link.close()
        s = v.stop_sitl()
        return {"id_enable": id_enable, "pacing": s.get("pacing", s)}
    finally:
        v.close()
        for c in registry:
            c.kill()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=20000)
    ap.add_argument("--push-seconds", type=float, default=20.0)
    ap.add_argument("--lateness-seconds", type=float, default=0.0)
    ap.add_argument("--base-instance", type=int, default=95)
    a = ap.parse_args(argv)
    out = {"machine": benchlib.machine_info()}
    out["observer"] = bench_observer(a.steps)
    print(json.dumps(out["observer"]), flush=True)
    out["identification_feed"] = bench_push(a.push_seconds)
    print(json.dumps(out["identification_feed"]), flush=True)
    if a.lateness_seconds > 0:
        with tempfile.TemporaryDirectory() as root:
            for k, en in enumerate((1, 0)):
                r = bench_lateness(a.lateness_seconds, en, a.base_instance + k, os.path.join(root, str(en)))
                out[f"lateness_id{en}"] = r
                print(json.dumps(r), flush=True)
    out["machine"]["loadavg_end"] = benchlib.loadavg()
    print(json.dumps(out, default=lambda x: None if isinstance(x, float) and math.isnan(x) else str(x)))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
