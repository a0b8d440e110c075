#!/usr/bin/env python3
"""Benchmark of the ground station's field computation per fleet tick, for N = 3, 10, 30 vehicles.

Measures in one run, on this machine:

* the machine (CPU model, cores, Python, platform, date, load average before and after);
* microseconds per call of ``groundstation.field.compute_field`` (the whole fleet's field from
  one snapshot: VL attraction, inter-vehicle term, collision repulsion, obstacle repulsion,
  clamp) for each N, without obstacles and with the wall of ``wall_trap.toml`` (a filled
  polygon sampled at r_sav/2), the vehicles scattered around their triangle slots so that many
  pairs are inside r_sav;
* microseconds per ``Planner.update`` (one whole tick: loss bookkeeping, leader, slots, field,
  local-minimum detector, setpoints) on the wall mission for each N;
* each figure as a fraction of the tick budget 1/rate_hz (100 ms at the default 10 Hz).

Each figure is timed ``--repeats`` times (interleaved over the cases so that a burst of load
hits all alike) over ``--calls`` calls; the estimator is the minimum over the repeats (the least
disturbed run), the median is printed beside it.

Usage: ``.venv/bin/python scripts/bench_field.py [--repeats 7] [--calls 300] [--sizes 3,10,30] [--json]``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np
from benchlib import loadavg as _loadavg
from benchlib import machine_info

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from groundstation import formation as fm  # noqa: E402
from groundstation.field import compute_field  # noqa: E402
from groundstation.mission import load_mission  # noqa: E402
from groundstation.planner import Planner, VehicleState  # noqa: E402

WALL = ROOT / "groundstation" / "missions" / "wall_trap.toml"


def _scene(n: int, r_sav_m: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(positions, slots, velocities) of n vehicles near their triangle slots in front of the wall."""
    slots = np.array([30.0, 0.0, -15.0]) + fm.slot_offsets("triangle", n, r_sav_m, 0.0)
    pos = slots + rng.normal(0.0, 0.3 * r_sav_m, slots.shape)
    vel = rng.normal(0.0, 2.0, slots.shape)
    return pos, slots, vel


def _time_calls(fn, calls: int) -> float:
    """Microseconds per call of fn over ``calls`` calls."""
    t0 = time.perf_counter()
    for _ in range(calls):
        fn()
    return (time.perf_counter() - t0) / calls * 1e6


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--calls", type=int, default=300)
    ap.add_argument("--sizes", default="3,10,30", help="comma-separated fleet sizes")
    ap.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    args = ap.parse_args(argv)
    sizes = [int(s) for s in args.sizes.split(",") if s.strip()]
    machine = machine_info()  # load average at the start
    mission = load_mission(WALL)
    fp = mission.field
    obstacles = mission.obstacle_points_ned_m
    rng = np.random.default_rng(0)
    budget_us = 1e6 / fp.rate_hz

    cases = {}
    for n in sizes:
        pos, slots, vel = _scene(n, fp.r_sav_m, rng)
        planner = Planner(mission, list(range(1, n + 1)))
        states = {s: VehicleState(pos[k], vel[k], 0.0) for k, s in enumerate(range(1, n + 1))}
        clock = {"t": 0.0}

        def tick(planner=planner, states=states, clock=clock):
            clock["t"] += 1.0 / fp.rate_hz
            planner.update(clock["t"], states)

        cases[f"field N={n} no obstacle"] = (n, 0, lambda pos=pos, slots=slots, vel=vel:
                                             compute_field(pos, slots, fp, None, vel))
        cases[f"field N={n} wall"] = (n, len(obstacles), lambda pos=pos, slots=slots, vel=vel:
                                      compute_field(pos, slots, fp, obstacles, vel))
        cases[f"planner.update N={n} wall"] = (n, len(obstacles), tick)

    samples: dict[str, list[float]] = {k: [] for k in cases}
    for fn_case in cases.values():  # warm-up
        fn_case[2]()
    for _ in range(max(1, args.repeats)):
        for name, (_n, _m, fn) in cases.items():
            samples[name].append(_time_calls(fn, max(1, args.calls)))

    rows = []
    for name, (n, m, _fn) in cases.items():
        best, med = min(samples[name]), statistics.median(samples[name])
        rows.append({"case": name, "vehicles": n, "obstacle_points": m, "us_min": round(best, 1),
                     "us_median": round(med, 1), "fraction_of_tick": round(best / budget_us, 5)})
    machine["numpy"] = np.__version__
    machine["loadavg_end"] = _loadavg()
    rep = {"machine": machine, "rate_hz": fp.rate_hz, "tick_budget_us": budget_us, "repeats": args.repeats,
           "calls": args.calls, "results": rows}
    if args.json:
        print(json.dumps(rep))
        return 0
    print(f"machine   {machine['cpu_model']}; {machine['cores_usable']}/{machine['cores_logical']} cores; "
          f"{machine['python']}; numpy {machine['numpy']}")
    print(f"platform  {machine['platform']}")
    print(f"date      {machine['date_utc']}; load average start {machine['loadavg_start']} "
          f"end {machine['loadavg_end']}")
    print(f"tick budget {budget_us / 1000:.0f} ms (rate_hz {fp.rate_hz:g}); min (median) of {args.repeats} repeats "
          f"x {args.calls} calls")
    print(f"{'case':34s} {'M pts':>6s} {'us/call min':>12s} {'(median)':>10s} {'of tick':>9s}")
    for r in rows:
        print(f"{r['case']:34s} {r['obstacle_points']:6d} {r['us_min']:12.1f} {r['us_median']:10.1f} "
              f"{100 * r['fraction_of_tick']:8.3f}%")
    return 0


if __name__ == "__main__":
    sys.exit(main())
