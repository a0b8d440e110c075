"""Shared by ``xcell-fleet`` and ``xcell-groundstation``: build the loop for a mission, run it,
write the report. (The process-starting part is in :mod:`groundstation.cli.fleet`.)"""

from __future__ import annotations

import math
import os
import sys
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, TextIO

import numpy as np

from groundstation.links import FleetTransport
from groundstation.process import FleetRecord, GroundStation, GroundStationConfig
from groundstation.report import build_summary, truth_track_fleet, write_report
from sitl.common.geodesy import LocalFrame
from sitl.world.airframe import DEFAULT_HOME

HIL_STEP_US = 2500  # the SITL's physics step: a fleet tick must be a whole number of them
DEFAULT_TAKEOFF_ALT_M = 15.0


def fleet_origin(mission: Any, override: tuple[float, float, float] | None = None) -> tuple[float, float, float]:
    """The fleet frame origin (lat_deg, lon_deg, alt_m MSL): the override, else the mission's
    ``[mission] origin``, else the SITL's default home."""
    if override is not None:
        return tuple(float(v) for v in override)
    if getattr(mission, "origin", None) is not None:
        return tuple(float(v) for v in mission.origin)
    return (float(DEFAULT_HOME[0]), float(DEFAULT_HOME[1]), float(DEFAULT_HOME[2]))


def check_rate(rate_hz: float) -> str | None:
    """None if a fleet tick of 1/rate_hz s is a whole number of HIL steps (2.5 ms), else why not."""
    if not (math.isfinite(rate_hz) and rate_hz > 0):
        return f"rate_hz {rate_hz!r} must be a positive number"
    period_us = 1e6 / rate_hz
    if abs(period_us - round(period_us)) > 1e-6 or round(period_us) % HIL_STEP_US:
        return (f"rate_hz {rate_hz:g}: the fleet tick 1/rate_hz = {period_us:g} us must be a whole number "
                f"of {HIL_STEP_US} us HIL steps (e.g. 10, 20, 40, 50 Hz)")
    return None


def takeoff_alt_m(mission: Any) -> float:
    """Take-off height above home: the UP coordinate of the first step with a leader waypoint
    (homes are at the fleet origin's altitude), else 15 m."""
    for step in mission.steps:
        if step.leader_ned_m is not None:
            up = -float(np.asarray(step.leader_ned_m)[2])
            if up > 2.0:
                return up
    return DEFAULT_TAKEOFF_ALT_M


def home_positions_ned_m(n: int, r_sav_m: float) -> list[np.ndarray]:
    """Start points of n vehicles around the fleet origin (fleet NED, m): a circle whose
    neighbouring points are 1.3 r_sav apart (so no two homes are closer than r_sav); a single
    vehicle at the origin itself. Vehicle k (0-based, ascending system id) at bearing
    360 (k + 1) / n deg: radially outside its slot of the un-rotated circle formation (6.14),
    and in the order of the line formation's slots for n = 2, so the first formation does
    not make vehicles cross each other's paths."""
    if n <= 1:
        return [np.zeros(3)]
    radius = 1.3 * r_sav_m / (2.0 * math.sin(math.pi / n))
    out = []
    for k in range(n):
        a = 2.0 * math.pi * (k + 1) / n
        out.append(np.array([radius * math.cos(a), radius * math.sin(a), 0.0]))
    return out


@dataclass
class RunResult:
    record: FleetRecord
    summary: dict
    report_paths: list[str]
    wall_s: float


def make_ground_station(transport: FleetTransport, sysids: list[int], mission: Any, frame: LocalFrame,
                        cfg: GroundStationConfig, out: TextIO | None = None,
                        should_stop: Callable[[], bool] | None = None,
                        process_alive: Callable[[int], bool | None] | None = None) -> GroundStation:
    """The loop for ``mission`` (the planner is built when the mission phase starts)."""
    from groundstation.planner import Planner, VehicleState

    def planner_factory(states: Mapping[int, Any]) -> Any:
        return Planner(mission, sysids=list(sysids), origin_ned_m=None)

    gs = GroundStation(transport, sysids, frame, planner_factory, VehicleState, cfg, out=out,
                       should_stop=should_stop)
    gs.process_alive = process_alive
    return gs


def finish_report(gs: GroundStation, mission: Any, truth_paths: Mapping[int, str | None], report_dir: str | None,
                  origin: tuple[float, float, float], transport: str, speedup: float | None, wall_s: float,
                  out: TextIO | None = None) -> tuple[dict, list[str]]:
    """Summary (+ plots when ``report_dir``) from the record and the truth logs."""
    out = out if out is not None else sys.stdout
    frame = LocalFrame(*origin)
    tracks = {}
    for sid, path in truth_paths.items():
        if not path:
            continue
        try:
            tracks[sid] = truth_track_fleet(path, frame)
        except (OSError, ValueError, KeyError) as exc:
            print(f"[fleet] truth log of vehicle {sid} unreadable: {exc}", file=out)
    fp = mission.field
    formations = [s.formation for s in mission.steps]
    summary = build_summary(gs.record, formations=formations, tracks=tracks,
                            obstacle_points_ned_m=mission.obstacle_points_ned_m, origin=origin, transport=transport,
                            speedup=speedup, wall_s=wall_s, r_sav_m=fp.r_sav_m, f_min_m=fp.f_min_m,
                            planner_summary=gs.planner.summary() if gs.planner is not None else None)
    summary["truth_logs"] = {str(k): v for k, v in truth_paths.items()}
    summary["autopilot_restarts"] = autopilot_restarts(truth_paths)
    for sid, n in summary["autopilot_restarts"].items():
        if n:
            print(f"[fleet] vehicle {sid}: autopilot crashed and was restarted {n} time(s) "
                  f"(autopilot-{int(sid) - 1}-restarts.log)", file=out)
    paths: list[str] = []
    if report_dir:
        title = f"{getattr(mission, 'name', '') or os.path.basename(getattr(mission, 'path', ''))}: " \
                f"{len(gs.sysids)} vehicles over {transport}"
        paths = write_report(report_dir, gs.record, summary, tracks, mission.obstacle_points_ned_m, fp.f_max_m, title)
    return summary, paths


def autopilot_restarts(truth_paths: Mapping[int, str | None]) -> dict[str, int]:
    """Autopilot restarts per vehicle (system id -> count): the ``autopilot restarted`` lines
    of xcell-vehicle's ``autopilot-N-restarts.log`` (N = system id - 1) next to each truth log."""
    from autopilot.harness.launch import restart_events

    out = {}
    for sid, path in truth_paths.items():
        events = restart_events(os.path.dirname(path), int(sid) - 1) if path else []
        out[str(sid)] = sum("autopilot restarted" in e for e in events)
    return out


def wall_clock() -> float:
    return time.monotonic()
