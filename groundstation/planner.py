"""The ground station's formation planner: one pure ``update`` per fleet tick (FLEET_PROTOCOL §E).

    p = Planner(mission, sysids=[1, 2, 3], origin_ned_m=None)
    tick = p.update(t_s, {sysid: VehicleState(pos_ned_m, vel_ned_m_s, t_s)}, lost={...})
    tick.setpoints[sysid] -> Setpoint(pos_ned_m, vel_ned_m_s, yaw_rad)

Frames: every position is in the fleet NED frame (m); the mission's north/east/UP
coordinates are converted by the loader and shifted by ``origin_ned_m`` (the fleet-frame NED
position of the mission's origin; default zero: the mission origin is the fleet origin).

Per tick, from one snapshot of states: loss bookkeeping, the virtual leader (moves, checks
the step condition, may start the next step), slots (formation offsets rotated to the
heading, by ascending system id), the field of every active vehicle (``field.py``), the
local-minimum detector/escape (``minima.py``), and the setpoints.

Setpoints (decisions):

* position: p_i,r = p_i + F_i (6.12), F_i the clamped field (including an escape term);
* velocity feed-forward: v_ff = v_vl + sat(F_i / tau_ff, v_ff_max), the whole bounded to v_max.
  Derivation: in formation the slot moves with the VL, so a vehicle on its slot must move at the
  VL velocity v_vl (F_i = 0 there); off the slot, F_i is the displacement the field asks for,
  and F_i / tau_ff is the velocity that covers it in tau_ff seconds; bounding it (and the sum)
  keeps the demand within what the vehicle flies, and it shrinks and turns with F_i, so the
  repulsion and the clamp act on the feed-forward exactly as on the position reference;
* ``leader_wait`` > 0: a moving VL (``leader_speed``) pauses while any active vehicle is
  farther than that from its slot, so the formation is not torn apart when one lags (vehicles
  in a detected local minimum excepted: for them the VL goes on, so their slots leave the
  obstacle behind; f_vl_max bounds the pull). Default 0: the source's VL never waits. Not
  used by the shipped missions;
* yaw: ``formation`` (default): the formation heading for every vehicle (no yaw motion during
  formation changes); ``travel``: the direction of the horizontal feed-forward when faster
  than ``travel_yaw_min``, else the vehicle keeps its last commanded yaw.

Vehicle loss (decisions): the caller says which vehicles are lost (``lost``); a lost vehicle's
last known position becomes an obstacle point (its own obstacle group for the escape logic),
it gets no setpoint, it does not count for the step condition, and its slot stays reserved
(the formation keeps N slots, the geometry does not change). When it is no longer in
``lost``, its obstacle point is removed (``vehicle_rejoined``) and, from its first fresh state
on, it flies back to its slot. A vehicle with no state yet is not flown and not counted; a vehicle
whose state is missing in one tick is flown from its last state. The first tick with states
puts the VL at the centroid of the active vehicles (6.1).
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field, replace

import numpy as np

from groundstation import formation as fm
from groundstation.field import FieldResult, clamp, compute_field
from groundstation.leader import Step, StepRecord, VirtualLeader
from groundstation.minima import MinimaMonitor, MinimaStats
from groundstation.mission import FleetMission, MissionError

__all__ = ["FieldTerms", "MissionError", "PlanTick", "Planner", "Setpoint", "VehicleState"]


@dataclass(frozen=True)
class VehicleState:
    """A vehicle's state in the fleet NED frame: position (m), velocity (m/s), its sim time (s)."""

    pos_ned_m: np.ndarray
    vel_ned_m_s: np.ndarray
    t_s: float


@dataclass(frozen=True)
class Setpoint:
    """What one vehicle is told to fly: position (fleet NED m), velocity feed-forward (m/s), yaw (rad)."""

    pos_ned_m: np.ndarray
    vel_ned_m_s: np.ndarray
    yaw_rad: float


@dataclass(frozen=True)
class FieldTerms:
    """The field of one vehicle (NED m): the terms, the escape term, the raw sum, the clamped total."""

    f_vl: np.ndarray
    f_ij: np.ndarray
    f_ca: np.ndarray
    f_oa: np.ndarray
    f_escape: np.ndarray
    f_raw: np.ndarray
    f: np.ndarray
    clamped: bool
    cap_m: float
    r_sav_m: float
    escaping: bool = False

    @property
    def magnitude_m(self) -> float:
        """|F| of the clamped total (m)."""
        return float(np.linalg.norm(self.f))

    def as_dict(self) -> dict:
        """JSON-ready form."""
        out = {k: getattr(self, k).tolist() for k in ("f_vl", "f_ij", "f_ca", "f_oa", "f_escape", "f_raw", "f")}
        out.update(clamped=self.clamped, cap_m=self.cap_m, r_sav_m=self.r_sav_m, escaping=self.escaping,
                   magnitude_m=self.magnitude_m)
        return out


@dataclass
class PlanTick:
    """The result of one ``Planner.update``.

    ``step_index`` is 0-based (-1 until the first tick with a vehicle state starts the mission);
    ``step_changed`` is true on the tick a step starts; ``done`` once the last step is reached.
    """

    t_s: float
    setpoints: dict[int, Setpoint]
    step_index: int
    step_changed: bool
    done: bool
    formation: str
    heading_rad: float
    leader_ned_m: np.ndarray
    leader_vel_ned_m_s: np.ndarray
    slots_ned_m: dict[int, np.ndarray]  # every vehicle's slot (lost ones included)
    field: dict[int, FieldTerms]  # active vehicles
    slot_error_m: dict[int, float]  # active vehicles
    events: list[dict] = field(default_factory=list)
    active: tuple[int, ...] = ()
    lost: frozenset[int] = frozenset()
    n_steps: int = 0

    def plan_dict(self) -> dict:
        """The plan (step, formation, leader, slots) as published on ``xcell/fleet/plan``."""
        return {"t_s": self.t_s, "step": self.step_index, "steps": self.n_steps, "formation": self.formation,
                "heading_deg": math.degrees(self.heading_rad), "leader_ned_m": self.leader_ned_m.tolist(),
                "leader_vel_ned_m_s": self.leader_vel_ned_m_s.tolist(),
                "slots": {str(k): v.tolist() for k, v in sorted(self.slots_ned_m.items())},
                "lost": sorted(self.lost), "done": self.done, "frame": "fleet NED m"}

    def plan_json(self) -> str:
        """``plan_dict`` as compact JSON text."""
        return json.dumps(self.plan_dict(), separators=(",", ":"))


class Planner:
    """Formation planner over a checked mission for a fixed set of vehicles (system ids)."""

    def __init__(self, mission: FleetMission, sysids: Iterable[int], origin_ned_m: np.ndarray | None = None) -> None:
        self.mission = mission
        self.sysids: tuple[int, ...] = tuple(sorted(set(int(s) for s in sysids)))
        if not self.sysids:
            raise ValueError("a planner needs at least one vehicle")
        self.slot_of = fm.assign_slots(self.sysids)
        offset = np.zeros(3) if origin_ned_m is None else np.asarray(origin_ned_m, dtype=float).reshape(3)
        if not np.all(np.isfinite(offset)):
            raise ValueError(f"origin_ned_m must be finite, got {origin_ned_m!r}")
        mission.check_slots(len(self.sysids))  # MissionError on an overlap
        steps = [s if s.leader_ned_m is None else _shift_step(s, offset) for s in mission.steps]
        self.leader = VirtualLeader(steps)
        self.fp, self.pp = mission.field, mission.planner
        self._mission_points = mission.obstacle_points_ned_m + offset
        self._mission_groups = mission.obstacle_groups
        self.minima = MinimaMonitor(mission.minima, mission.field)
        self.last_state: dict[int, VehicleState] = {}
        self.lost: set[int] = set()
        self.ever_lost: set[int] = set()
        self.lost_points: dict[int, np.ndarray] = {}
        self._yaw: dict[int, float] = {}
        self._t_last: float | None = None
        self._offsets_key: tuple | None = None
        self._offsets = np.zeros((len(self.sysids), 3))

    # -- read-only views -----------------------------------------------------------------------
    @property
    def step_records(self) -> list[StepRecord]:
        """One record per started step."""
        return self.leader.records

    @property
    def minima_stats(self) -> MinimaStats:
        """Local-minimum detections, escapes and timeouts."""
        return self.minima.stats

    def obstacle_points(self) -> tuple[np.ndarray, np.ndarray]:
        """(points (M, 3) NED m, group index (M,)): the mission's obstacles and the lost vehicles."""
        if not self.lost_points:
            return self._mission_points, self._mission_groups
        base = len(self.mission.obstacles)
        lost_ids = sorted(self.lost_points)
        pts = np.vstack([self._mission_points] + [self.lost_points[s][None, :] for s in lost_ids])
        groups = np.concatenate([self._mission_groups, base + np.arange(len(lost_ids))])
        return pts, groups

    def summary(self) -> dict:
        """Steps, local minima and losses so far (JSON-ready)."""
        return {"steps": [r.as_dict() for r in self.step_records], "local_minima": self.minima_stats.as_dict(),
                "vehicles_lost": sorted(self.ever_lost), "done": self.leader.done}

    # -- the tick ------------------------------------------------------------------------------
    def update(self, t_s: float, states: Mapping[int, VehicleState], lost: Iterable[int] = frozenset()) -> PlanTick:
        """Plan one tick at sim time t_s (s) from the vehicles' states (fleet NED); see the module doc."""
        t_s = float(t_s)
        if not math.isfinite(t_s):
            raise ValueError(f"t_s must be finite, got {t_s!r}")
        dt = 0.0 if self._t_last is None else max(0.0, t_s - self._t_last)
        self._t_last = t_s
        events: list[dict] = []
        for s, st in states.items():
            if s in self.slot_of and _state_ok(st):
                self.last_state[s] = st
        events += self._update_loss(t_s, set(int(s) for s in lost) & set(self.sysids))
        active = [s for s in self.sysids if s not in self.lost and s in self.last_state]
        pos = np.array([self.last_state[s].pos_ned_m for s in active], dtype=float).reshape(-1, 3)
        vel = np.array([self.last_state[s].vel_ned_m_s for s in active], dtype=float).reshape(-1, 3)

        step_before = self.leader.index
        if not self.leader.started:
            if not active:
                return self._empty_tick(t_s, events)
            events += self.leader.start(t_s, pos.mean(axis=0))
        elif self._leader_must_wait(active, pos):
            self.leader.hold()
        else:
            self.leader.move(dt)
        slots = self._slots(active)
        err = np.linalg.norm(slots - pos, axis=1)
        if active:
            all_in = bool(np.all(err <= self.fp.f_min_m))
            leader_events = self.leader.update(t_s, all_in, float(err.max()))
            events += leader_events
            if any(e["type"] == "step_started" for e in leader_events):
                for s in active:
                    self.minima.forget(s)
                slots = self._slots(active)
                err = np.linalg.norm(slots - pos, axis=1)

        obs, groups = self.obstacle_points()
        extra = self.minima.escape_terms(active, pos, slots) if active else None
        res = compute_field(pos, slots, self.fp, obs, vel, extra)
        if active:
            f_plain = res.f if extra is None else clamp(res.f_raw - res.f_extra, res.cap_m)[0]
            events += self.minima.update(t_s, active, pos, slots, f_plain, res.f_ca + res.f_oa, obs, groups)

        setpoints = self._setpoints(active, pos, res)
        return PlanTick(
            t_s=t_s, setpoints=setpoints, step_index=self.leader.index, step_changed=self.leader.index != step_before,
            done=self.leader.done, formation=self.leader.formation, heading_rad=self.leader.heading_rad,
            leader_ned_m=self.leader.position_ned_m.copy(), leader_vel_ned_m_s=self.leader.velocity_ned_m_s.copy(),
            slots_ned_m=self._all_slots(), field=_field_terms(active, res, self.minima),
            slot_error_m={s: float(err[k]) for k, s in enumerate(active)}, events=events, active=tuple(active),
            lost=frozenset(self.lost), n_steps=len(self.leader.steps))

    # -- helpers -------------------------------------------------------------------------------
    def _update_loss(self, t_s: float, lost_now: set[int]) -> list[dict]:
        events = []
        for s in sorted(lost_now - self.lost):
            last = self.last_state.pop(s, None)  # a rejoining vehicle flies again from a fresh state only
            if last is not None:
                self.lost_points[s] = np.asarray(last.pos_ned_m, dtype=float).copy()
            self.minima.forget(s)
            self.ever_lost.add(s)
            events.append({"type": "vehicle_lost", "t_s": t_s, "sysid": s,
                           "last_pos_ned_m": None if last is None else self.lost_points[s].tolist()})
        for s in sorted(self.lost - lost_now):
            self.lost_points.pop(s, None)
            events.append({"type": "vehicle_rejoined", "t_s": t_s, "sysid": s})
        self.lost = set(lost_now)
        return events

    def _leader_must_wait(self, active: list[int], pos: np.ndarray) -> bool:
        """A moving VL pauses while a vehicle is farther than leader_wait from its slot (0: never)."""
        if self.pp.leader_wait_m <= 0.0 or not active or self.leader.step.leader_speed_m_s is None:
            return False
        err = np.linalg.norm(self._slots(active) - pos, axis=1)
        waiting_for = [e for s, e in zip(active, err) if not self.minima.in_minimum(s)]
        return bool(waiting_for) and max(waiting_for) > self.pp.leader_wait_m

    def _current_offsets(self) -> np.ndarray:
        key = (self.leader.index, self.leader.formation, self.leader.heading_rad)
        if key != self._offsets_key:
            self._offsets = fm.slot_offsets(self.leader.formation, len(self.sysids), self.fp.r_sav_m,
                                            self.leader.heading_rad)
            self._offsets_key = key
        return self._offsets

    def _slots(self, active: list[int]) -> np.ndarray:
        off = self._current_offsets()
        idx = [self.slot_of[s] for s in active]
        return self.leader.position_ned_m[None, :] + off[idx] if idx else np.zeros((0, 3))

    def _all_slots(self) -> dict[int, np.ndarray]:
        off = self._current_offsets()
        return {s: self.leader.position_ned_m + off[self.slot_of[s]] for s in self.sysids}

    def _setpoints(self, active: list[int], pos: np.ndarray, res: FieldResult) -> dict[int, Setpoint]:
        pp = self.pp
        if not active:
            return {}
        v_field, _ = clamp(res.f / pp.tau_ff_s, pp.v_ff_max_m_s)
        v_all, _ = clamp(self.leader.velocity_ned_m_s[None, :] + v_field, pp.v_max_m_s)  # v_max = 0: no ff
        p_ref = pos + res.f
        out = {}
        for k, s in enumerate(active):
            v = v_all[k]
            yaw = self.leader.heading_rad
            if pp.yaw == "travel":
                yaw = self._yaw.get(s, yaw)
                if math.hypot(v[0], v[1]) > pp.travel_yaw_min_m_s:
                    yaw = math.atan2(v[1], v[0])
            yaw = math.atan2(math.sin(yaw), math.cos(yaw))
            self._yaw[s] = yaw
            out[s] = Setpoint(pos_ned_m=p_ref[k], vel_ned_m_s=v, yaw_rad=yaw)
        return out

    def _empty_tick(self, t_s: float, events: list[dict]) -> PlanTick:
        return PlanTick(t_s=t_s, setpoints={}, step_index=self.leader.index, step_changed=False, done=False,
                        formation=self.leader.formation, heading_rad=self.leader.heading_rad,
                        leader_ned_m=self.leader.position_ned_m.copy(), leader_vel_ned_m_s=np.zeros(3),
                        slots_ned_m={}, field={}, slot_error_m={}, events=events, active=(),
                        lost=frozenset(self.lost), n_steps=len(self.leader.steps))


def _state_ok(st: VehicleState) -> bool:
    try:
        p = np.asarray(st.pos_ned_m, dtype=float)
        v = np.asarray(st.vel_ned_m_s, dtype=float)
    except (TypeError, ValueError):
        return False
    return p.shape == (3,) and v.shape == (3,) and math.isfinite(float(p.sum() + v.sum()))


def _shift_step(step: Step, offset: np.ndarray) -> Step:
    return replace(step, leader_ned_m=np.asarray(step.leader_ned_m, dtype=float) + offset)


def _field_terms(active: list[int], res: FieldResult, minima: MinimaMonitor) -> dict[int, FieldTerms]:
    return {s: FieldTerms(f_vl=res.f_vl[k], f_ij=res.f_ij[k], f_ca=res.f_ca[k], f_oa=res.f_oa[k],
                          f_escape=res.f_extra[k], f_raw=res.f_raw[k], f=res.f[k], clamped=bool(res.clamped[k]),
                          cap_m=float(res.cap_m[k]), r_sav_m=float(res.r_sav_m[k]), escaping=minima.escaping(s))
            for k, s in enumerate(active)}
