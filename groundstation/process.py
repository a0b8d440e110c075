"""The ground-station loop: fleet-clock master, phases, planner, setpoints (the imperative shell).

One fleet tick j at sim time t_j = j * T (T = 1 / rate_hz, whole milliseconds;
FLEET_PROTOCOL §D):

1. wait until every vehicle believed alive has stamped tick j (its LOCAL_POSITION_NED with
   time_boot_ms = t_j); handle every message as it arrives (:class:`VehicleSession`);
   a vehicle that has not delivered within ``loss_timeout_s`` wall seconds - or whose Zenoh
   liveliness token is gone - is declared LOST (event, its last position becomes an obstacle
   point through the planner, the rest go on);
2. phase logic on that one snapshot (the same at any speed-up, since every vehicle is held at
   t_j): ``connect`` (EKF origins) -> ``takeoff`` (GUIDED, arm, NAV_TAKEOFF, all) ->
   ``mission`` (:class:`groundstation.planner.Planner`, setpoints) -> ``land`` (NAV_LAND, all
   disarmed) -> ``done``;
3. send each vehicle its commands and setpoint, then its release FLEET_TICK = j.

Rejoin (a lost vehicle that comes back; the rule, also in docs/fleet-clock.md): a vehicle lost
for silence whose tick-stamped state arrives again is *returning*. Until it is taken back it
gets no setpoint and no command that acts on the flight: only the GCS heartbeat,
GET_HOME_POSITION (until it answers with GPS_GLOBAL_ORIGIN: a restarted autopilot may have a
new EKF origin) and, after the live vehicles' releases of tick j, a release - for j while it
is behind the fleet (it runs on in lockstep as fast as it can, flying the last setpoint it had,
and waits at j + 1); when it is past every release sent to it (its clock ran free after
``--fleet-timeout``), for its own newest tick plus twice what it advanced since the previous
release, plus one (an older release would be ignored), after which it waits for the fleet.
It is taken back at the first tick j for which its state stamped exactly t_j is in hand when
the live vehicles' states for j are (one snapshot with the others), with a fresh origin: it
leaves the lost set, its obstacle point goes, it gets its slot back (the planner kept it
reserved), its commands resume (take off again if disarmed, GUIDED again if not), and
``vehicle_rejoined`` is reported. The fleet never waits for a returning vehicle, except: one
tick behind and released to that tick, the gather waits up to ``rejoin_grace_wall_s`` for it
(else it could trail by one tick for ever); and when, at the rate it gained on the fleet over
``CATCHUP_OBSERVE_S`` (1 s of sim time), it would need more than ``rejoin_catchup_s`` of the
fleet's sim time to catch up alone (paced runs, ``--speedup`` S > 0: its SITL re-anchors its
pacing after the stall and runs at the fleet's pace; small fleets: it gains only the ground
station's turn per tick), or when no vehicle is live, each tick waits for it as long as it
delivers a new tick within ``loss_timeout_wall_s`` (else ``rejoin_abandoned``: still lost).
Meanwhile the fleet is held in lockstep: no sim time passes for anyone. Determinism: the
catch-up is a function of the vehicle's own sim time (no setpoint or flight command reaches
it), and from the admission tick on every vehicle is in one snapshot again; which tick that
is depends on when it came back, as its loss depended on the wall clock. A run that loses
nobody is unchanged.

The stamp is read from MAVLink (on both transports): on Zenoh it travels on the vehicle's
``mavlink/tx`` key, after every other message the vehicle sent before t_j, so a tick's
decisions see exactly the messages sent before it, whatever the wall-clock speed.

Progress goes to ``out`` (a text stream): a line every ``progress_every_s`` of sim time and
at every step change - step, per-vehicle slot error, minimum separation (telemetry).
The :class:`FleetRecord` keeps what the report plots.
"""

from __future__ import annotations

import itertools
import math
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, TextIO

import numpy as np

from groundstation.links import FleetTransport
from groundstation.vehicle_link import VehicleSession
from sitl.common.geodesy import LocalFrame

PHASES = ("connect", "takeoff", "mission", "land", "done")
#: sim s over which a returning vehicle's catch-up rate is observed before it is judged
CATCHUP_OBSERVE_S = 1.0


@dataclass
class GroundStationConfig:
    """Loop settings. Times in sim seconds unless named ``_wall``."""

    rate_hz: float = 10.0
    loss_timeout_wall_s: float = 10.0  # a vehicle silent this long (wall) is LOST
    startup_timeout_wall_s: float = 120.0  # for the first tick (processes still starting)
    connect_timeout_s: float = 60.0
    takeoff_timeout_s: float = 120.0
    mission_timeout_s: float = 600.0
    land_timeout_s: float = 120.0
    hold_after_mission_s: float = 2.0
    takeoff_alt_m: float = 15.0  # height above each vehicle's home
    progress_every_s: float = 5.0
    rejoin_grace_wall_s: float = 1.0  # wait for a returning vehicle one tick behind (module doc)
    rejoin_catchup_s: float = 10.0  # sim s a returning vehicle may take to catch up alone (module doc)


@dataclass
class FleetRecord:
    """What happened, per tick (fleet frame NED, m; sim s). Written by the loop, read by
    :mod:`groundstation.report`."""

    sysids: list[int]
    t_s: list[float] = field(default_factory=list)
    wall_t_s: list[float] = field(default_factory=list)  # wall seconds since the loop started
    phase: list[str] = field(default_factory=list)
    pos_ned_m: list[dict[int, list[float]]] = field(default_factory=list)
    mission_t_s: list[float] = field(default_factory=list)
    step_index: list[int] = field(default_factory=list)
    leader_ned_m: list[list[float]] = field(default_factory=list)
    slots_ned_m: list[dict[int, list[float]]] = field(default_factory=list)
    slot_error_m: list[dict[int, float]] = field(default_factory=list)
    field_m: list[dict[int, float]] = field(default_factory=list)
    clamped: list[dict[int, bool]] = field(default_factory=list)
    events: list[dict] = field(default_factory=list)
    lost: dict[int, float] = field(default_factory=dict)  # sysid -> sim time declared lost (lost now)
    rejoined: dict[int, float] = field(default_factory=dict)  # sysid -> sim time it last rejoined
    result: str = "running"
    mission_complete: bool = False
    phase_t_s: dict[str, float] = field(default_factory=dict)

    def to_json(self) -> dict:
        def keyed(rows):
            return [{str(k): v for k, v in r.items()} for r in rows]

        return {"sysids": self.sysids, "t_s": self.t_s, "wall_t_s": self.wall_t_s, "phase": self.phase,
                "pos_ned_m": keyed(self.pos_ned_m),
                "mission_t_s": self.mission_t_s, "step_index": self.step_index, "leader_ned_m": self.leader_ned_m,
                "slots_ned_m": keyed(self.slots_ned_m), "slot_error_m": keyed(self.slot_error_m),
                "field_m": keyed(self.field_m), "clamped": keyed(self.clamped), "events": self.events,
                "lost": {str(k): v for k, v in self.lost.items()},
                "rejoined": {str(k): v for k, v in self.rejoined.items()}, "result": self.result,
                "mission_complete": self.mission_complete,
                "phase_t_s": self.phase_t_s}


    @classmethod
    def from_json(cls, d: dict) -> FleetRecord:
        """Inverse of :meth:`to_json` (re-plotting a saved ``fleet_log.json``)."""
        def keyed(rows):
            return [{int(k): v for k, v in r.items()} for r in rows]

        return cls(sysids=[int(s) for s in d["sysids"]], t_s=d["t_s"], wall_t_s=d.get("wall_t_s", []),
                   phase=d["phase"], pos_ned_m=keyed(d["pos_ned_m"]),
                   mission_t_s=d["mission_t_s"], step_index=d["step_index"], leader_ned_m=d["leader_ned_m"],
                   slots_ned_m=keyed(d["slots_ned_m"]), slot_error_m=keyed(d["slot_error_m"]),
                   field_m=keyed(d["field_m"]), clamped=keyed(d["clamped"]), events=d["events"],
                   lost={int(k): v for k, v in d["lost"].items()},
                   rejoined={int(k): v for k, v in d.get("rejoined", {}).items()}, result=d["result"],
                   mission_complete=d.get("mission_complete", False), phase_t_s=d.get("phase_t_s", {}))


def _vec(x: Any) -> list[float]:
    return [float(v) for v in np.asarray(x, float).ravel()]


@dataclass
class Returning:
    """A lost vehicle heard again, catching up with the fleet clock (module doc, "Rejoin")."""

    heard_t_s: float  # fleet sim time when it was heard again
    heard_wall_s: float
    released_to: int = -1  # the highest release sent to it since
    last_tick: int | None = None  # its newest tick at the previous release
    gap0: int | None = None  # fleet tick - its tick, at the first tick after it was heard
    gap0_t_s: float = 0.0  # fleet sim time of that
    hold: bool = False  # the fleet waits for it (it does not gain on its own)
    origins_seen: int = 0  # the session's GPS_GLOBAL_ORIGIN count when heard: admitted after a newer one


def field_magnitude(terms: Any) -> tuple[float, bool]:
    """(|F_total| in m, clamp flag) of one vehicle's field terms (planner FieldTerms)."""
    total = getattr(terms, "f", None)
    mag = float(np.linalg.norm(np.asarray(total, float))) if total is not None else math.nan
    return mag, bool(getattr(terms, "clamped", False))


class GroundStation:
    """The fleet loop (module docstring). ``planner_factory(states)`` builds the planner when
    the mission starts (states: sysid -> VehicleState of the vehicles alive then)."""

    def __init__(self, transport: FleetTransport, sysids: list[int], fleet_frame: LocalFrame,
                 planner_factory: Callable[[dict], Any], state_type: Any, cfg: GroundStationConfig,
                 out: TextIO | None = None, should_stop: Callable[[], bool] | None = None) -> None:
        self.transport = transport
        self.sysids = [int(s) for s in sysids]
        self.fleet_frame = fleet_frame
        self.cfg = cfg
        period_ms = 1000.0 / cfg.rate_hz
        if abs(period_ms - round(period_ms)) > 1e-9 or round(period_ms) <= 0:
            raise ValueError(f"rate_hz {cfg.rate_hz}: the fleet tick must be a whole number of ms")
        self.tick_ms = int(round(period_ms))
        self.sessions = {s: VehicleSession(s, fleet_frame, self.tick_ms) for s in self.sysids}
        self.planner_factory = planner_factory
        self.state_type = state_type
        self.planner: Any = None
        self.out = out if out is not None else sys.stdout
        self.should_stop = should_stop or (lambda: False)
        self.lost: set[int] = set()
        self.record = FleetRecord(self.sysids)
        self.phase = "connect"
        self.phase_start_s = 0.0
        self.tick = 0
        self.mission_done_s: float | None = None
        self._last_progress_s = -math.inf
        self._seen_alive: set[int] = set()
        self.returning: dict[int, Returning] = {}
        self._stamps_at_loss: dict[int, int] = {}
        self._no_rejoin: set[int] = set()
        #: optional ``process_alive(sysid) -> bool | None``: False once the vehicle's process
        #: (started by this program) has exited - it is then lost at once
        self.process_alive: Callable[[int], bool | None] | None = None
        self.wall_start = time.monotonic()

    # -- helpers ------------------------------------------------------------------------------
    @property
    def live(self) -> list[int]:
        return [s for s in self.sysids if s not in self.lost]

    def say(self, text: str) -> None:
        print(text, file=self.out, flush=True)

    def _event(self, t_s: float, kind: str, **kw: Any) -> None:
        ev = {"t_s": round(t_s, 3), "type": kind, **kw}
        self.record.events.append(ev)
        self.transport.publish_event(ev)

    def _declare_lost(self, sid: int, t_s: float, why: str, stale: bool = True) -> None:
        """``stale`` False: lost for what it does (no EKF origin, no take-off), not for silence;
        such a vehicle is not taken back when its state comes."""
        self.lost.add(sid)
        if not stale:
            self._no_rejoin.add(sid)
        self.record.lost[sid] = t_s
        self._stamps_at_loss[sid] = self.sessions[sid].stamps_seen
        self.returning.pop(sid, None)
        self._event(t_s, "vehicle_lost", sysid=sid, reason=why)
        self.say(f"[fleet] t={t_s:7.1f} s  vehicle {sid} LOST ({why}); {len(self.live)} flying on")

    def _set_phase(self, name: str, t_s: float) -> None:
        self.phase = name
        self.phase_start_s = t_s
        self.record.phase_t_s[name] = t_s
        self._event(t_s, "phase", phase=name)
        self.say(f"[fleet] t={t_s:7.1f} s  phase {name}")

    # -- gather ---------------------------------------------------------------------------------
    def _gather(self, tick: int) -> bool:
        """Wait until every live vehicle stamped ``tick``; declare the silent ones lost.
        False when asked to stop or nobody is left."""
        t_s = tick * self.tick_ms * 1e-3
        wait_start = time.monotonic()
        timeout = self.cfg.startup_timeout_wall_s if tick == 0 else self.cfg.loss_timeout_wall_s
        while True:
            self._poll(t_s)
            missing = [s for s in self.live if not self.sessions[s].has_tick(tick)]
            for s in self.live:
                alive = self.transport.alive(s)
                if alive:
                    self._seen_alive.add(s)
                elif alive is False and s in self._seen_alive and s in missing:
                    self._declare_lost(s, t_s, "liveliness token gone")
                    continue
                if s in missing and self.process_alive is not None and self.process_alive(s) is False:
                    self._declare_lost(s, t_s, "vehicle process exited")
            missing = [s for s in missing if s not in self.lost]
            if not missing:
                self._rejoin(tick, t_s)
                return bool(self.live) or bool(self.returning)
            if self.should_stop():
                return False
            if time.monotonic() - wait_start > timeout:
                for s in missing:
                    self._declare_lost(s, t_s, f"no state for tick {tick} within {timeout:g} s wall")
                self._rejoin(tick, t_s)
                return bool(self.live) or bool(self.returning)

    def _poll(self, t_s: float, timeout_s: float = 0.02) -> None:
        """Handle what arrived (every vehicle, lost ones too); note the lost vehicles heard again."""
        for sid, msg in self.transport.poll(timeout_s, t_s):
            self.sessions[sid].handle(msg)
        for s in sorted(self.lost - set(self.returning) - self._no_rejoin):
            if self.sessions[s].stamps_seen > self._stamps_at_loss.get(s, 0) and self.sessions[s].stamp is not None \
                    and not (self.process_alive is not None and self.process_alive(s) is False):
                self.returning[s] = Returning(heard_t_s=t_s, heard_wall_s=time.monotonic(),
                                              origins_seen=self.sessions[s].origins_seen)
                self._event(t_s, "vehicle_heard", sysid=s, tick=self.sessions[s].stamp.tick)
                self.say(f"[fleet] t={t_s:7.1f} s  vehicle {s} heard again (its state is stamped "
                         f"t={self.sessions[s].stamp.t_s:.1f} s): catching up with the fleet clock")

    # -- rejoin -------------------------------------------------------------------------------------
    def _rejoin(self, tick: int, t_s: float) -> None:
        """The live vehicles delivered ``tick``: admit every returning vehicle stamped ``tick``
        (waiting for it only as the module doc says)."""
        for s in sorted(self.returning):
            r, ses = self.returning[s], self.sessions[s]
            if self.process_alive is not None and self.process_alive(s) is False:
                del self.returning[s]  # it died again: stays lost
                self.say(f"[fleet] t={t_s:7.1f} s  vehicle {s} exited while catching up: stays lost")
                continue
            behind = ses.stamp.tick < tick and r.released_to >= tick - 1
            if behind and (r.hold or not self.live):
                if not self._wait_for(s, tick, None):
                    continue
            elif behind and ses.stamp.tick == tick - 1:
                self._wait_for(s, tick, self.cfg.rejoin_grace_wall_s)
            if ses.stamp.tick == tick and ses.origins_seen > r.origins_seen:
                self._readmit(s, t_s)
                continue
            gap = tick - ses.stamp.tick
            if r.gap0 is None:
                r.gap0, r.gap0_t_s = gap, t_s
            elapsed, closed = t_s - r.gap0_t_s, r.gap0 - gap
            # the time it would need at the rate it has gained so far (sim s of the fleet)
            if not r.hold and gap > 0 and elapsed >= min(CATCHUP_OBSERVE_S, self.cfg.rejoin_catchup_s) and (
                    closed <= 0 or elapsed + gap * elapsed / closed > self.cfg.rejoin_catchup_s):
                r.hold = True
                self._event(t_s, "rejoin_hold", sysid=s, gap_ticks=gap)
                self.say(f"[fleet] t={t_s:7.1f} s  vehicle {s} does not catch up on its own ({gap} ticks "
                         f"behind): the fleet waits for it")

    def _wait_for(self, s: int, tick: int, limit_wall_s: float | None) -> bool:
        """Poll until vehicle ``s`` stamps ``tick``: at most ``limit_wall_s``, or (None) as long as
        it delivers a new tick every ``loss_timeout_wall_s`` - else it is no longer returning (it
        stays lost; heard again, it returns again). False when it was given up."""
        ses, t_s = self.sessions[s], tick * self.tick_ms * 1e-3
        start = last = time.monotonic()
        seen = ses.stamp.tick
        while ses.stamp.tick < tick and not self.should_stop():
            self._poll(t_s)
            now = time.monotonic()
            if ses.stamp.tick > seen:
                seen, last = ses.stamp.tick, now
            if limit_wall_s is not None and now - start > limit_wall_s:
                return True
            if limit_wall_s is None and (now - last > self.cfg.loss_timeout_wall_s or (
                    self.process_alive is not None and self.process_alive(s) is False)):
                del self.returning[s]
                self._stamps_at_loss[s] = ses.stamps_seen
                self._event(t_s, "rejoin_abandoned", sysid=s, tick=ses.stamp.tick)
                self.say(f"[fleet] t={t_s:7.1f} s  vehicle {s} stopped catching up: still lost, the fleet goes on")
                return False
        return True

    def _readmit(self, s: int, t_s: float) -> None:
        r = self.returning.pop(s)
        lost_t = self.record.lost.pop(s, None)
        self.lost.discard(s)
        self._seen_alive.discard(s)  # the liveliness rule applies again once its token is seen
        self.record.rejoined[s] = t_s
        goal = {"connect": "connect", "takeoff": "airborne", "mission": "airborne"}.get(self.phase, "landed")
        ses = self.sessions[s]
        ses.rejoin(goal)
        ses.takeoff_alt_m = self.cfg.takeoff_alt_m
        self._event(t_s, "vehicle_rejoined", sysid=s, lost_t_s=lost_t, heard_t_s=round(r.heard_t_s, 3),
                    catch_up_wall_s=round(time.monotonic() - r.heard_wall_s, 2))
        self.say(f"[fleet] t={t_s:7.1f} s  vehicle {s} REJOINED the fleet clock (lost at "
                 f"{lost_t if lost_t is None else round(lost_t, 1)} s, caught up in "
                 f"{time.monotonic() - r.heard_wall_s:.1f} s wall); {len(self.live)} flying, back to its slot")

    # -- the loop ---------------------------------------------------------------------------------
    def run(self) -> FleetRecord:
        """Fly the whole thing; returns the record (``result``: "completed", "stopped",
        "all vehicles lost", "timeout in PHASE")."""
        self.wall_start = time.monotonic()
        self._set_phase("connect", 0.0)
        for tick in itertools.count():
            self.tick = tick
            t_s = tick * self.tick_ms * 1e-3
            if not self._gather(tick):
                self.record.result = "stopped" if self.should_stop() else "all vehicles lost"
                break
            if not self.live:
                self._release_returning(tick, t_s)  # nobody flying: the next gather waits for them
                continue
            outbox: dict[int, list[Any]] = {s: [] for s in self.live}
            self._phase_logic(t_s, outbox)
            self._record_positions(t_s)
            for s in self.live:
                ses = self.sessions[s]
                for msg in ses.tick(t_s) + outbox[s]:
                    self.transport.send(s, msg, t_s)
            if self.phase == "done":
                break
            for s in self.live:
                self.transport.send(s, self.sessions[s].release(tick), t_s)
            self._release_returning(tick, t_s)
            self.transport.flush(t_s)
        self._release_final()
        return self.record

    def _release_returning(self, tick: int, t_s: float) -> None:
        """Each returning vehicle's heartbeat, origin request (until a fresh one came) and release
        (module doc: the fleet's tick while it is behind, ahead of its own tick once its clock ran
        past every release)."""
        for s, r in sorted(self.returning.items()):
            ses = self.sessions[s]
            fresh = ses.origins_seen > r.origins_seen  # else ask again: a restarted autopilot may have a new one
            for msg in ses.heartbeat(t_s) + ([] if fresh else ses.request_origin(t_s)):
                self.transport.send(s, msg, t_s)
            own = ses.stamp.tick
            if own > r.released_to + 1:  # past every release: its clock runs free - aim ahead of it
                to = max(tick, own + 2 * max(1, own - (r.last_tick if r.last_tick is not None else own)) + 1)
            else:  # behind (runs to the fleet's tick), or waiting at released_to + 1 for the fleet
                to = max(tick, r.released_to)
            r.last_tick = own
            self.transport.send(s, ses.release(to), t_s)
            r.released_to = max(r.released_to, to)

    def _release_final(self) -> None:
        """Release the last tick so the vehicles are not left waiting for it."""
        t_s = self.tick * self.tick_ms * 1e-3
        for s in self.live:
            self.transport.send(s, self.sessions[s].release(self.tick), t_s)
        self.transport.flush(math.inf)

    def _phase_logic(self, t_s: float, outbox: dict[int, list[Any]]) -> None:
        cfg = self.cfg
        elapsed = t_s - self.phase_start_s
        live = [self.sessions[s] for s in self.live]
        if self.phase == "connect":
            if all(v.origin is not None for v in live):
                for v in live:
                    v.goal = "airborne"
                    v.takeoff_alt_m = cfg.takeoff_alt_m
                self._set_phase("takeoff", t_s)
            elif elapsed > cfg.connect_timeout_s:
                for v in live:
                    if v.origin is None:
                        self._declare_lost(v.sysid, t_s, "EKF origin never reported", stale=False)
        elif self.phase == "takeoff":
            if all(v.airborne for v in live):
                self._start_mission(t_s)
            elif elapsed > cfg.takeoff_timeout_s:
                for v in live:
                    if not v.airborne:
                        self._declare_lost(v.sysid, t_s, "did not take off", stale=False)
        elif self.phase == "mission":
            self._mission_tick(t_s, outbox)
            if self.mission_done_s is None and elapsed > cfg.mission_timeout_s:
                self.record.result = "timeout in mission"
                self.say(f"[fleet] t={t_s:7.1f} s  mission not finished within {cfg.mission_timeout_s:g} s: landing")
                self.mission_done_s = t_s - cfg.hold_after_mission_s
            if self.mission_done_s is not None and t_s - self.mission_done_s >= cfg.hold_after_mission_s:
                for v in live:
                    v.goal = "landed"
                self._set_phase("land", t_s)
        elif self.phase == "land":
            if all(v.landed for v in live):
                if self.record.result == "running":
                    self.record.result = "completed"
                self._set_phase("done", t_s)
            elif elapsed > cfg.land_timeout_s:
                self.record.result = "timeout in land"
                self._set_phase("done", t_s)

    def _states(self) -> dict[int, Any]:
        out = {}
        for s in self.live:
            st = self.sessions[s].fleet_state()
            if st is not None:
                out[s] = self.state_type(pos_ned_m=st[0], vel_ned_m_s=st[1], t_s=self.sessions[s].stamp.t_s)
        return out

    def _start_mission(self, t_s: float) -> None:
        self.planner = self.planner_factory(self._states())
        self._set_phase("mission", t_s)

    def _mission_tick(self, t_s: float, outbox: dict[int, list[Any]]) -> None:
        states = self._states()
        plan = self.planner.update(t_s, states, set(self.lost))
        rec = self.record
        for ev in plan.events:
            if ev.get("type") in ("vehicle_lost", "vehicle_rejoined"):
                continue  # recorded (with the reason) by _declare_lost / _readmit
            ev = dict(ev)
            ev.setdefault("t_s", round(t_s, 3))
            rec.events.append(ev)
            self.transport.publish_event(ev)
            self.say(f"[fleet] t={t_s:7.1f} s  {_describe(ev)}")
        if plan.step_changed or not rec.mission_t_s:
            try:
                self.transport.publish_plan(plan.plan_dict() if hasattr(plan, "plan_dict") else plan.plan_json())
            except Exception as exc:  # a plan that does not serialise must not stop the fleet
                self.say(f"[fleet] plan not published: {exc!r}")
        rec.mission_t_s.append(t_s)
        rec.step_index.append(int(plan.step_index))
        rec.leader_ned_m.append(_vec(plan.leader_ned_m))
        rec.slots_ned_m.append({s: _vec(p) for s, p in plan.slots_ned_m.items()})
        rec.slot_error_m.append({s: float(e) for s, e in plan.slot_error_m.items()})
        mags, clamps = {}, {}
        for s, terms in plan.field.items():
            mags[s], clamps[s] = field_magnitude(terms)
        rec.field_m.append(mags)
        rec.clamped.append(clamps)
        for s, sp in plan.setpoints.items():
            if s in outbox and self.sessions[s].origin is not None and self.sessions[s].airborne:
                outbox[s].append(self.sessions[s].setpoint(t_s, np.asarray(sp.pos_ned_m, float),
                                                           np.asarray(sp.vel_ned_m_s, float), float(sp.yaw_rad)))
        if plan.done and self.mission_done_s is None:
            self.mission_done_s = t_s
            rec.mission_complete = True
            self.say(f"[fleet] t={t_s:7.1f} s  mission complete")
        if plan.step_changed or t_s - self._last_progress_s >= self.cfg.progress_every_s:
            self._last_progress_s = t_s
            errs = "  ".join(f"{s}:{e:5.1f}" for s, e in sorted(plan.slot_error_m.items()))
            sep = min_separation({s: st.pos_ned_m for s, st in states.items()})
            self.say(f"[fleet] t={t_s:7.1f} s  step {int(plan.step_index) + 1}  slot error m  {errs}"
                     f"   min separation {sep:5.1f} m")

    def _record_positions(self, t_s: float) -> None:
        rec = self.record
        rec.t_s.append(t_s)
        rec.wall_t_s.append(round(time.monotonic() - self.wall_start, 4))
        rec.phase.append(self.phase)
        row = {}
        for s in self.live:
            st = self.sessions[s].fleet_state()
            if st is not None:
                row[s] = _vec(st[0])
        rec.pos_ned_m.append(row)


def min_separation(pos: dict[int, Any]) -> float:
    """Smallest distance between any two of the given positions (m); inf for fewer than two."""
    pts = [np.asarray(p, float) for p in pos.values()]
    best = math.inf
    for i in range(len(pts)):
        for j in range(i + 1, len(pts)):
            best = min(best, float(np.linalg.norm(pts[i] - pts[j])))
    return best


def _describe(ev: dict) -> str:
    kind = ev.get("type", ev.get("kind", "event"))
    rest = ", ".join(f"{k}={v}" for k, v in ev.items() if k not in ("type", "kind", "t_s"))
    return f"{kind} {rest}".strip()
