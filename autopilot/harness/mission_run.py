"""``xcell-mission run FILE``: fly a ``.plan`` / ``QGC WPL 110`` mission in the SITL and judge it.

    xcell-mission run FILE [--instance N] [--speedup S] [--seed K] [--scenario FILE]
                           [--connect URL] [--report DIR] [--timeout-sim S]

1. reads and checks FILE (a bad file: exit 2, nothing started);
2. starts a vehicle (``xcell-vehicle``, lockstep by default, at the mission's home unless a
   scenario is given; a free instance unless ``--instance``) -- or uses the vehicle at
   ``--connect URL`` (then there is no truth log: the track comes from the vehicle's own
   LOCAL_POSITION_NED and the summary says so);
3. uploads every list of the file, arms, switches to AUTO at once (the rotor runs up, the
   mission's NAV_TAKEOFF lifts off when it is at speed), prints progress while it flies;
4. ends when the vehicle has landed and disarmed (or at ``--timeout-sim`` seconds of sim
   time, or when the vehicle leaves AUTO on a failsafe and lands); a mission that ends
   airborne (no LAND / RTL item) is landed with LAND after its last item;
5. writes ``DIR/summary.json`` (``completed``, ``reason``, ``items_reached`` [seq, sim s],
   ``max_cross_track_m`` and per leg, ``failsafes``, ``sim_s``, ``wall_s``, log paths),
   ``DIR/track.png`` and ``DIR/height_speed.png``; the vehicle's logs in ``DIR/vehicle``.

Exit status: 0 the mission completed (every navigation item reached, landed and disarmed, no
failsafe), 1 it did not (the summary's ``reason`` says why), 2 bad input.
"""

from __future__ import annotations

import json
import math
import os
import re
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from autopilot.mavlink.mission import MISSION_TYPE_NAMES, NAV_LAND, NAV_RETURN_TO_LAUNCH, MissionItem
from autopilot.mavlink.missionfiles import MissionPlan

EXIT_COMPLETED, EXIT_NOT_COMPLETED, EXIT_BAD_INPUT = 0, 1, 2
STALL_WALL_S = 60.0  # no sim time for this long (wall): the vehicle is gone
FAILSAFE_TEXT = re.compile(r"failsafe|fence breach|low fuel|critical fuel|crash", re.IGNORECASE)
_NAV_MIN, _NAV_MAX = 16, 99  # MAV_CMD_NAV_* ids: the items that move the vehicle


class BadInputError(Exception):
    """A bad argument or mission file (exit 2)."""


@dataclass
class RunOptions:
    file: str
    instance: int | None = None
    speedup: float = 0.0
    seed: int = 0
    scenario: str | None = None
    connect: str | None = None
    report: str = "mission-report"
    timeout_sim_s: float = 900.0


@dataclass
class FlightRecord:
    """What was seen while flying (sim times in s)."""

    reached: list[tuple[int, float]] = field(default_factory=list)
    current: list[tuple[int, float]] = field(default_factory=list)  # MISSION_CURRENT changes
    failsafes: list[dict] = field(default_factory=list)
    texts: list[tuple[float, str]] = field(default_factory=list)
    modes: list[tuple[float, str]] = field(default_factory=list)
    track: list[tuple[float, float, float, float]] = field(default_factory=list)  # t, n, e, d (vehicle)
    t_armed_s: float | None = None
    t_airborne_s: float | None = None
    t_disarmed_s: float | None = None
    mission_complete_s: float | None = None
    landed_by_runner: bool = False


def load_mission_file(path: str) -> tuple[MissionPlan, tuple[int, ...]]:
    """The plan and the lists to upload; BadInputError with a clear message for a bad file."""
    from autopilot.cli.mission import UsageError, read_plan_file

    try:
        plan, types = read_plan_file(path, None)
    except UsageError as exc:
        raise BadInputError(str(exc)) from None
    nav = [it for it in plan.mission[1:] if _NAV_MIN <= it.command <= _NAV_MAX]
    if not nav:
        raise BadInputError(f"{path}: the mission has no navigation item to fly")
    return plan, types


def nav_items(plan: MissionPlan) -> list[MissionItem]:
    return [it for it in plan.mission[1:] if _NAV_MIN <= it.command <= _NAV_MAX]


def _check_options(o: RunOptions) -> None:
    if o.instance is not None and not 0 <= o.instance <= 200:
        raise BadInputError("--instance must be 0..200")
    if not (math.isfinite(o.speedup) and o.speedup >= 0):
        raise BadInputError("--speedup must be >= 0")
    if not (math.isfinite(o.timeout_sim_s) and o.timeout_sim_s > 0):
        raise BadInputError("--timeout-sim must be > 0")
    if o.scenario is not None and not os.path.isfile(o.scenario):
        raise BadInputError(f"--scenario {o.scenario}: file not found")
    if o.connect is not None:
        from autopilot.cli.mission import UsageError, check_url

        try:
            check_url(o.connect)
        except UsageError as exc:
            raise BadInputError(str(exc)) from None


def _mode_name(link: Any, custom_mode: int) -> str:
    for name, num in link.mavlink.mode_mapping().items():
        if num == custom_mode:
            return name
    return str(custom_mode)


def fly(link: Any, plan: MissionPlan, types: tuple[int, ...], timeout_sim_s: float,
        say: Callable[[str], None]) -> tuple[FlightRecord, bool, str]:
    """Upload, arm, AUTO, watch until landed and disarmed. Returns (record, completed, reason)."""
    from autopilot.harness.link import MAV, LinkError

    rec = FlightRecord()
    for t in types:
        link.upload_mission(plan.items(t), t)
        say(f"uploaded {MISSION_TYPE_NAMES[t]}: {len(plan.items(t))} items")
    link.request_rates({"LOCAL_POSITION_NED": 10.0, "GLOBAL_POSITION_INT": 5.0})
    link.wait_ready_to_arm(60.0)
    t_start = link.sim_s
    link.arm(sim_timeout_s=60.0)
    rec.t_armed_s = link.sim_s
    link.set_mode("AUTO")  # during the rotor run-up: the NAV_TAKEOFF item lifts off when it is at speed
    say(f"t={link.sim_s:7.1f} s  armed, AUTO (rotor running up)")
    nav = nav_items(plan)
    last_nav_seq = nav[-1].seq
    ends_on_ground = nav[-1].command in (NAV_LAND, NAV_RETURN_TO_LAUNCH)
    seen_texts = 0
    last_print = -1e9
    deadline_sim = t_start + timeout_sim_s
    last_advance = (link.sim_s, time.monotonic())
    while True:
        try:
            link.pump(0.1)
        except LinkError as exc:
            return rec, False, f"vehicle lost: {exc}"
        now = link.sim_s
        if now > last_advance[0]:
            last_advance = (now, time.monotonic())
        elif time.monotonic() - last_advance[1] > STALL_WALL_S:
            return rec, False, f"vehicle lost: sim time stuck at {now:.2f} s for {STALL_WALL_S:g} s of wall time"
        link.check_alive("the mission")
        for m in link.messages("MISSION_ITEM_REACHED")[len(rec.reached):]:
            rec.reached.append((int(m.seq), float(m._sim_s)))
            say(f"t={m._sim_s:7.1f} s  reached item #{m.seq}")
        cur = link.last("MISSION_CURRENT")
        if cur is not None and (not rec.current or rec.current[-1][0] != cur.seq):
            rec.current.append((int(cur.seq), now))
        texts = link.messages("STATUSTEXT")
        for m in texts[seen_texts:]:
            text = str(m.text)
            rec.texts.append((float(m._sim_s), text))
            if text == "Mission complete" and rec.mission_complete_s is None:
                rec.mission_complete_s = float(m._sim_s)
            if FAILSAFE_TEXT.search(text):
                rec.failsafes.append({"t_s": float(m._sim_s), "text": text})
                say(f"t={m._sim_s:7.1f} s  FAILSAFE: {text}")
        seen_texts = len(texts)
        hb = link.last("HEARTBEAT")
        if hb is not None:
            mode = _mode_name(link, hb.custom_mode)
            if not rec.modes or rec.modes[-1][1] != mode:
                rec.modes.append((now, mode))
                if len(rec.modes) > 1:
                    say(f"t={now:7.1f} s  mode {mode}")
        lp = link.last("LOCAL_POSITION_NED")
        if lp is not None and (not rec.track or rec.track[-1][0] < now):
            rec.track.append((now, float(lp.x), float(lp.y), float(lp.z)))
        if not link.armed() and rec.t_armed_s is not None and now > rec.t_armed_s + 1.0:
            rec.t_disarmed_s = now
            say(f"t={now:7.1f} s  landed and disarmed")
            break
        # a mission that ends in the air: land after its last item
        if (not ends_on_ground and rec.mission_complete_s is not None and not rec.landed_by_runner):
            rec.landed_by_runner = True
            say(f"t={now:7.1f} s  mission ended airborne: LAND")
            link.set_mode("LAND")
        if now >= deadline_sim:
            missing = [it.seq for it in nav if it.seq not in {s for s, _ in rec.reached}]
            reason = (f"timeout: {timeout_sim_s:g} s of sim time passed; item(s) {missing} not reached"
                      if missing else f"timeout: {timeout_sim_s:g} s of sim time passed before landing and disarm")
            say(f"t={now:7.1f} s  {reason}")
            return rec, False, reason
        if now - last_print >= 5.0:
            last_print = now
            gp = link.last("GLOBAL_POSITION_INT")
            cur = link.last("MISSION_CURRENT")
            h = gp.relative_alt * 1e-3 if gp is not None else float("nan")
            v = math.hypot(gp.vx, gp.vy) * 0.01 if gp is not None else float("nan")
            say(f"t={now:7.1f} s  item {cur.seq if cur else '?'}/{last_nav_seq}  height {h:6.1f} m  "
                f"speed {v:5.1f} m/s  mode {rec.modes[-1][1] if rec.modes else '?'}")
        if rec.t_airborne_s is None and link.landed_state() == MAV.MAV_LANDED_STATE_IN_AIR:
            rec.t_airborne_s = now
    reached = {s for s, _ in rec.reached}
    missing = [it.seq for it in nav if it.seq not in reached]
    if rec.failsafes:
        return rec, False, f"failsafe: {rec.failsafes[0]['text']}"
    if missing:
        return rec, False, f"landed and disarmed with item(s) {missing} not reached"
    if last_nav_seq not in reached and rec.mission_complete_s is None:
        return rec, False, "landed before the mission completed"
    return rec, True, "completed: every navigation item reached, landed and disarmed"


def run(o: RunOptions, say: Callable[[str], None] = print) -> int:
    """Fly ``o.file`` (module docstring); returns the exit status."""
    wall0 = time.monotonic()
    _check_options(o)
    plan, types = load_mission_file(o.file)
    os.makedirs(o.report, exist_ok=True)
    vehicle = None
    link = None
    header = truth = None
    summary: dict[str, Any] = {"file": os.path.abspath(o.file), "completed": False}
    try:
        if o.connect:
            from autopilot.harness.link import VehicleLink

            say(f"connecting to {o.connect}")
            link = VehicleLink.connect(o.connect, wall_timeout_s=30.0)
        else:
            from autopilot.harness.vehicle import SimVehicle

            home = None
            if o.scenario is None and plan.home is not None and plan.home[:2] != (0.0, 0.0):
                lat, lon, alt = plan.home
                home = f"{lat:.7f},{lon:.7f},{alt:.2f},0"
            vehicle = SimVehicle.start(os.path.join(o.report, "vehicle"), instance=o.instance,
                                       speedup=o.speedup, seed=o.seed, scenario=o.scenario, home=home)
            link = vehicle.link
            say(f"vehicle instance {vehicle.instance} started (speed-up {o.speedup:g}, seed {o.seed}"
                + (f", home {home}" if home else "") + ")")
        rec, completed, reason = fly(link, plan, types, o.timeout_sim_s, say)
        sim_s = link.sim_s
    except Exception as exc:  # noqa: BLE001 - a vehicle that failed: a report that says so, exit 1
        rec, completed, reason = FlightRecord(), False, f"error: {exc}"
        sim_s = link.sim_s if link is not None else 0.0
        say(reason.splitlines()[0])
    finally:
        if vehicle is not None:
            header, truth = vehicle.stop()
        elif link is not None:
            link.close()
    summary.update(_summary(plan, rec, completed, reason, sim_s, time.monotonic() - wall0,
                            header, truth, vehicle, o))
    try:
        summary["plots"] = _plots(o.report, plan, rec, header, truth, summary)
    except Exception as exc:  # noqa: BLE001 - a report without plots is still a report
        summary["plots"] = []
        summary["plot_error"] = str(exc)
    path = os.path.join(o.report, "summary.json")
    with open(path, "w", encoding="utf-8") as f:
        json.dump(summary, f, indent=2)
    say(f"{'COMPLETED' if completed else 'NOT COMPLETED'}: {reason}")
    say(f"report: {path}")
    return EXIT_COMPLETED if completed else EXIT_NOT_COMPLETED


def _frame_of(header: dict | None, link_home: tuple | None):
    from sitl.common.geodesy import LocalFrame

    if header is not None:
        home = header.get("metadata", {}).get("home")
        if home:
            return LocalFrame(home[0], home[1], home[2])
    return LocalFrame(*link_home) if link_home else None


def _summary(plan: MissionPlan, rec: FlightRecord, completed: bool, reason: str, sim_s: float, wall_s: float,
             header: dict | None, truth: Any, vehicle: Any, o: RunOptions) -> dict:
    from autopilot.harness.mission_report import leg_errors

    out: dict[str, Any] = {
        "completed": completed,
        "reason": reason,
        "items_reached": [{"seq": s, "t_s": round(t, 3)} for s, t in rec.reached],
        "items_total": [it.seq for it in nav_items(plan)],
        "failsafes": rec.failsafes,
        "modes": [{"t_s": round(t, 3), "mode": m} for t, m in rec.modes],
        "t_armed_s": rec.t_armed_s,
        "t_airborne_s": rec.t_airborne_s,
        "t_disarmed_s": rec.t_disarmed_s,
        "mission_complete_s": rec.mission_complete_s,
        "landed_by_runner": rec.landed_by_runner,
        "sim_s": round(sim_s, 3),
        "wall_s": round(wall_s, 3),
        "speedup": o.speedup,
        "seed": o.seed,
        "statustexts": [{"t_s": round(t, 3), "text": x} for t, x in rec.texts],
    }
    frame = _frame_of(header, plan.home)
    if truth is not None and frame is not None and len(truth):
        legs = leg_errors(truth, plan.mission, rec.reached, frame, _leg_starts(rec))
        out["cross_track_source"] = "SITL truth log"
        out["max_cross_track_m"] = round(max((lg.max_cross_track_m for lg in legs), default=0.0), 3)
        out["legs"] = [{k: (round(v, 3) if isinstance(v, float) else v) for k, v in vars(lg).items()}
                       for lg in legs]
        out["max_height_m"] = round(float(-truth["z_d"].min()), 3)
    else:
        out["cross_track_source"] = "none (no truth log: --connect)"
        out["max_cross_track_m"] = None
    if vehicle is not None:
        out["instance"] = vehicle.instance
        out["truth_log"] = vehicle.truth_path
        out["tlogs"] = vehicle.tlog_paths()
    return out


def _leg_starts(rec: FlightRecord) -> dict[int, float]:
    """seq -> when it last became the current item before each of its reaches (DO_JUMP loops
    reach an item more than once; the latest start before the first reach is kept)."""
    first_reach = {}
    for seq, t in rec.reached:
        first_reach.setdefault(seq, t)
    out: dict[int, float] = {}
    for seq, t in rec.current:
        if seq in first_reach and t <= first_reach[seq]:
            out[seq] = t
    return out


def _plots(out_dir: str, plan: MissionPlan, rec: FlightRecord, header: dict | None, truth: Any,
           summary: dict) -> list[str]:
    import numpy as np

    from autopilot.harness.mission_report import plot_report

    frame = _frame_of(header, plan.home)
    if frame is None:
        return []
    if truth is None and rec.track:  # --connect: the vehicle's own estimate, its EKF origin ~ home
        a = np.array(rec.track)
        truth = np.zeros(len(a), dtype=[(n, "<f8") for n in ("t_s", "x_n", "y_e", "z_d")])
        truth["t_s"], truth["x_n"], truth["y_e"], truth["z_d"] = a.T
    title = (f"{os.path.basename(summary['file'])}: "
             f"{'completed' if summary['completed'] else 'NOT completed'}, max cross-track "
             f"{summary['max_cross_track_m']} m")
    return plot_report(out_dir, truth, plan.mission, frame, rec.reached, title)


def add_parser(sub: Any, parents: list) -> None:
    """The ``run`` subcommand of ``xcell-mission``."""
    p = sub.add_parser("run", help="fly FILE in AUTO in the SITL and write a report",
                       description=__doc__.split("\n\n")[0])
    p.add_argument("file", metavar="FILE")
    p.add_argument("--instance", "-I", type=int, metavar="N", help="vehicle instance (default: a free one)")
    p.add_argument("--speedup", type=float, default=0.0, metavar="S", help="sim/wall pacing (0 = lockstep, fastest)")
    p.add_argument("--seed", type=int, default=0, metavar="K")
    p.add_argument("--scenario", metavar="FILE", help="scenario TOML for the SITL (its home wins)")
    p.add_argument("--connect", metavar="URL", help="fly the vehicle at URL instead of starting one")
    p.add_argument("--report", default="mission-report", metavar="DIR", help="report directory")
    p.add_argument("--timeout-sim", type=float, default=900.0, metavar="S",
                   help="give up after S seconds of sim time (default 900)")
    p.add_argument("--quiet", "-q", action="store_true", help="no progress lines")


def main_run(args: Any) -> int:
    """Entry from ``xcell-mission run``."""
    o = RunOptions(file=args.file, instance=args.instance, speedup=args.speedup, seed=args.seed,
                   scenario=args.scenario, connect=args.connect, report=args.report,
                   timeout_sim_s=args.timeout_sim)

    def say(text: str) -> None:
        if not args.quiet:
            print(text, flush=True)

    try:
        return run(o, say)
    except BadInputError as exc:
        print(f"xcell-mission: {exc}", file=sys.stderr, flush=True)
        return EXIT_BAD_INPUT

