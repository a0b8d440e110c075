#!/usr/bin/env python3
"""Fly a formation mission with point masses (``groundstation.kinematic``): a tuning aid.

No SITL, no autopilot: the ground station's planner drives kinematic followers on one
simulated clock, so a mission's field parameters can be tried in a second. Prints the steps,
local-minimum events, losses, the smallest separation and obstacle distance; with ``--png``
also writes a top view (trajectories, slots of each step, obstacles), the pairwise separation
over time (r_sav and r_sav/2 lines) and the altitude over time.

Start points: as ``xcell-fleet`` places homes (a circle whose neighbours are 1.3 r_sav apart)
at ``--up`` metres (the take-off height), vehicle k at bearing 360 (k + shift) / N.

Usage: ``.venv/bin/python scripts/fly_kinematic.py MISSION.toml [--count 3] [--law velocity|force]
[--noise 0.0] [--seed 0] [--a-max 3] [--shift 0] [--up 15] [--t-end 300] [--kill SYSID@T]
[--revive SYSID@T] [--escape tangent|none] [--png out.png]``.
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import replace
from itertools import combinations
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from groundstation.kinematic import KinematicParams, SimResult, simulate  # noqa: E402
from groundstation.mission import MissionError, load_mission  # noqa: E402


def homes(n: int, r_sav_m: float, up_m: float, shift: int) -> dict[int, np.ndarray]:
    """Start points (fleet NED m) of vehicles 1..n."""
    if n == 1:
        return {1: np.array([0.0, 0.0, -up_m])}
    radius = 1.3 * r_sav_m / (2.0 * math.sin(math.pi / n))
    return {k + 1: np.array([radius * math.cos(2 * math.pi * (k + shift) / n),
                             radius * math.sin(2 * math.pi * (k + shift) / n), -up_m]) for k in range(n)}


def _at(spec: list[str]) -> dict[int, float]:
    out = {}
    for item in spec:
        sid, t = item.split("@")
        out[int(sid)] = float(t)
    return out


def plot(res: SimResult, mission, path: str) -> None:
    """Top view, pairwise separation and altitude of a run, as one PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax0, ax1, ax2) = plt.subplots(1, 3, figsize=(17, 5.5))
    obs = mission.obstacle_points_ned_m
    if len(obs):
        ax0.plot(obs[:, 1], obs[:, 0], "k.", ms=3, label="obstacle points")
    for k, s in enumerate(res.sysids):
        ax0.plot(res.pos_ned_m[:, k, 1], res.pos_ned_m[:, k, 0], lw=1.2, label=f"vehicle {s}")
    leader = np.array([tk.leader_ned_m for tk in res.ticks])
    ax0.plot(leader[:, 1], leader[:, 0], "k--", lw=0.8, label="virtual leader")
    last_of_step: dict[int, object] = {}
    for tk in res.ticks:
        last_of_step[tk.step_index] = tk
    for tk in last_of_step.values():
        sl = np.array(list(tk.slots_ned_m.values()))
        ax0.plot(sl[:, 1], sl[:, 0], "x", ms=7, color="0.3")
    ax0.set_xlabel("east (m)")
    ax0.set_ylabel("north (m)")
    ax0.set_aspect("equal", adjustable="datalim")
    ax0.legend(fontsize=7)
    ax0.set_title("top view (x: slots at the end of each step)")
    r_sav = mission.field.r_sav_m
    for a, b in combinations(range(len(res.sysids)), 2):
        d = np.linalg.norm(res.pos_ned_m[:, a] - res.pos_ned_m[:, b], axis=1)
        ax1.plot(res.t_s, d, lw=1, label=f"{res.sysids[a]}-{res.sysids[b]}")
    ax1.axhline(r_sav, color="g", ls="--", lw=1, label="r_sav")
    ax1.axhline(0.5 * r_sav, color="r", ls="--", lw=1, label="r_sav/2")
    ax1.set_ylim(0, 4 * r_sav)
    ax1.set_xlabel("sim time (s)")
    ax1.set_ylabel("separation (m)")
    ax1.legend(fontsize=7)
    for k, s in enumerate(res.sysids):
        ax2.plot(res.t_s, -res.pos_ned_m[:, k, 2], lw=1, label=f"vehicle {s}")
    for e in res.events_of("minimum_detected"):
        ax2.axvline(e["t_s"], color="r", lw=0.6, ls=":")
    ax2.set_xlabel("sim time (s) (red: local minimum detected)")
    ax2.set_ylabel("altitude (m)")
    ax2.legend(fontsize=7)
    fig.suptitle(f"{mission.name or mission.path}: point masses")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("mission")
    ap.add_argument("--count", type=int, default=3)
    ap.add_argument("--law", choices=("velocity", "force", "lag"), default="velocity")
    ap.add_argument("--noise", type=float, default=0.0, help="velocity noise std per substep (m/s)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--a-max", type=float, default=3.0)
    ap.add_argument("--shift", type=int, default=0)
    ap.add_argument("--up", type=float, default=15.0)
    ap.add_argument("--t-end", type=float, default=300.0)
    ap.add_argument("--kill", action="append", default=[], help="SYSID@T: the vehicle dies at sim time T")
    ap.add_argument("--revive", action="append", default=[], help="SYSID@T: the vehicle comes back at T")
    ap.add_argument("--escape", choices=("tangent", "none"), help="override the mission's [minima] escape")
    ap.add_argument("--png", help="write the plots here")
    args = ap.parse_args(argv)
    try:
        mission = load_mission(args.mission, n_vehicles=args.count)
    except MissionError as exc:
        print(f"bad mission: {exc}", file=sys.stderr)
        return 2
    if args.escape:
        mission = replace(mission, minima=replace(mission.minima, escape=args.escape))
    kp = KinematicParams(law=args.law, noise_m_s=args.noise, seed=args.seed, a_max_m_s2=args.a_max)
    res = simulate(mission, homes(args.count, mission.field.r_sav_m, args.up, args.shift), args.t_end, kp,
                   kill_at_s=_at(args.kill), revive_at_s=_at(args.revive))
    for rec in res.planner.step_records:
        t = "-" if rec.t_reached_s is None else f"{rec.t_reached_s:7.1f} s"
        print(f"step {rec.index + 1}: {rec.formation:8s} heading {math.degrees(rec.heading_rad):6.1f} deg  "
              f"started {rec.t_started_s:7.1f} s  reached {t}")
    for e in res.events:
        if e["type"] in ("minimum_detected", "minimum_escaped", "escape_timeout", "vehicle_lost", "vehicle_rejoined"):
            extra = e.get("escape") or e.get("reason") or ""
            print(f"  t={e['t_s']:7.1f} s  {e['type']:17s} vehicle {e['sysid']}  {extra}")
    print(f"done: {res.done} at {res.t_done_s}  min separation {res.min_separation_m:.2f} m "
          f"(r_sav/2 = {0.5 * mission.field.r_sav_m:g})  min obstacle distance {res.min_obstacle_distance_m:.2f} m")
    if args.png:
        plot(res, mission, args.png)
        print(f"plots: {args.png}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
