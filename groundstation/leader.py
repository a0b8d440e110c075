"""The virtual leader (VL) and its mission of ordered steps (spec §4.2, §7.1 item 3).

A step is {formation, optional leader waypoint, optional formation heading, optional leader
speed, optional hold}. The VL starts at the centroid of the vehicles (6.1). At the start of a
step the formation and its heading change at once; the VL jumps to the step's waypoint (the
source) or, with ``leader_speed``, moves toward it in a straight line at that speed (so a
formation change happens "while moving", the source's step 4). A step is *reached* when the
VL is at its waypoint and every vehicle that is not lost is within F_min of its slot
(AMBIG-25); after ``hold_s`` more seconds the next step starts. After the last step the
mission is done and the VL holds the last formation.

A step with ``timeout_s`` that is not reached within that many seconds of its start is
abandoned: it is reported not reached (``StepRecord.timed_out``, event ``step_timeout`` with
the largest slot error at that tick) and the next step starts at once (after the last step the
mission is done, as when it is reached). Without ``timeout_s`` a step waits for ever (the
ground station's mission timeout ends the run).

Decisions:

* ``leader`` omitted: the VL stays where it is (step 1 of the source: "adopt the circle at
  the initial position", i.e. at the centroid).
* ``heading_deg`` omitted: the formation faces the direction the VL travels in this step
  when it moves at least 1 m horizontally, else it keeps the previous step's heading (0 =
  north for the first step).
* Once reached, a step stays reached during its hold even if a vehicle drifts out of F_min.
* Time comes only from the caller (sim time of the tick); step indices are 0-based.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

#: horizontal VL displacement (m) below which a step without heading keeps the previous heading
HEADING_FROM_TRAVEL_MIN_M = 1.0
#: the VL is at its waypoint when closer than this (m)
AT_TARGET_M = 1e-6


@dataclass(frozen=True)
class Step:
    """One mission step; coordinates in the fleet NED frame (m), angles in rad."""

    formation: str
    leader_ned_m: np.ndarray | None = None  # waypoint of the VL; None: stay
    heading_rad: float | None = None  # formation heading (front direction); None: travel direction
    leader_speed_m_s: float | None = None  # None: the VL jumps
    hold_s: float = 0.0  # time to hold the reached step before the next one (s)
    timeout_s: float | None = None  # abandon the step when not reached this long after its start (s)
    line: int = 0  # line of the [[step]] header in the mission file (0: unknown)


def resolve_heading(step: Step, start_ned_m: np.ndarray | None, target_ned_m: np.ndarray | None,
                    previous_heading_rad: float) -> float:
    """The formation heading (rad) of ``step`` travelling from start to target (see decisions)."""
    if step.heading_rad is not None:
        return float(step.heading_rad)
    if start_ned_m is not None and target_ned_m is not None:
        dn, de = float(target_ned_m[0] - start_ned_m[0]), float(target_ned_m[1] - start_ned_m[1])
        if math.hypot(dn, de) >= HEADING_FROM_TRAVEL_MIN_M:
            return math.atan2(de, dn)
    return previous_heading_rad


@dataclass
class StepRecord:
    """What happened to one step (for reports)."""

    index: int
    formation: str
    heading_rad: float
    t_started_s: float
    reached: bool = False
    t_reached_s: float | None = None
    max_slot_error_at_reach_m: float | None = None
    timed_out: bool = False  # abandoned after its timeout_s, not reached

    def as_dict(self) -> dict:
        """JSON-ready form."""
        return {"index": self.index, "formation": self.formation, "heading_deg": math.degrees(self.heading_rad),
                "t_started_s": self.t_started_s, "reached": self.reached, "t_reached_s": self.t_reached_s,
                "max_slot_error_at_reach_m": self.max_slot_error_at_reach_m, "timed_out": self.timed_out}


class VirtualLeader:
    """The VL state machine over a mission's steps (pure: time is passed in)."""

    def __init__(self, steps: Sequence[Step]) -> None:
        if not steps:
            raise ValueError("a mission needs at least one step")
        self.steps: tuple[Step, ...] = tuple(steps)
        self.index = -1
        self.position_ned_m = np.zeros(3)
        self.velocity_ned_m_s = np.zeros(3)
        self.target_ned_m = np.zeros(3)
        self.heading_rad = 0.0
        self.done = False
        self.records: list[StepRecord] = []
        self._t_reached: float | None = None

    @property
    def started(self) -> bool:
        """True once ``start`` has run."""
        return self.index >= 0

    @property
    def step(self) -> Step:
        """The current step."""
        return self.steps[max(self.index, 0)]

    @property
    def formation(self) -> str:
        """The current formation name."""
        return self.step.formation

    def start(self, t_s: float, centroid_ned_m: np.ndarray) -> list[dict]:
        """Put the VL at the fleet centroid (6.1) and begin step 0; returns the events."""
        self.position_ned_m = np.asarray(centroid_ned_m, dtype=float).copy()
        return self._begin(0, t_s)

    def at_target(self) -> bool:
        """The VL has arrived at the current step's waypoint."""
        return float(np.linalg.norm(self.target_ned_m - self.position_ned_m)) <= AT_TARGET_M

    def hold(self) -> None:
        """Stay in place this tick (velocity zero)."""
        self.velocity_ned_m_s = np.zeros(3)

    def move(self, dt_s: float) -> None:
        """Advance the VL by dt_s seconds toward the waypoint (at leader_speed) and set its velocity."""
        speed = self.step.leader_speed_m_s
        delta = self.target_ned_m - self.position_ned_m
        dist = float(np.linalg.norm(delta))
        if dist <= AT_TARGET_M or speed is None or dt_s <= 0.0:
            if dist <= AT_TARGET_M or speed is None:
                self.position_ned_m = self.target_ned_m.copy()
                self.velocity_ned_m_s = np.zeros(3)
            return
        stride = speed * dt_s
        if stride >= dist:
            self.position_ned_m = self.target_ned_m.copy()
            self.velocity_ned_m_s = np.zeros(3)
        else:
            unit = delta / dist
            self.position_ned_m = self.position_ned_m + stride * unit
            self.velocity_ned_m_s = speed * unit

    def update(self, t_s: float, all_in_slot: bool, max_slot_error_m: float | None = None) -> list[dict]:
        """Check the step's end condition at sim time t_s; start the next step when due. Events out."""
        if self.done or not self.started:
            return []
        events: list[dict] = []
        if self._t_reached is None and all_in_slot and self.at_target():
            self._t_reached = t_s
            rec = self.records[-1]
            rec.reached, rec.t_reached_s, rec.max_slot_error_at_reach_m = True, t_s, max_slot_error_m
            events.append({"type": "step_reached", "t_s": t_s, "step": self.index, "formation": self.formation,
                           "max_slot_error_m": max_slot_error_m})
        timeout = self.step.timeout_s
        rec = self.records[-1]
        if self._t_reached is None and timeout is not None and t_s - rec.t_started_s >= timeout - 1e-9:
            rec.timed_out = True
            events.append({"type": "step_timeout", "t_s": t_s, "step": self.index, "formation": self.formation,
                           "timeout_s": timeout, "max_slot_error_m": max_slot_error_m})
            events += self._next(t_s)
        elif self._t_reached is not None and t_s - self._t_reached >= self.step.hold_s - 1e-9:
            events += self._next(t_s)
        return events

    def _next(self, t_s: float) -> list[dict]:
        if self.index + 1 < len(self.steps):
            return self._begin(self.index + 1, t_s)
        self.done = True
        return [{"type": "mission_done", "t_s": t_s, "step": self.index}]

    def _begin(self, index: int, t_s: float) -> list[dict]:
        self.index = index
        self._t_reached = None
        step = self.steps[index]
        start = self.position_ned_m.copy()
        self.target_ned_m = start if step.leader_ned_m is None else np.asarray(step.leader_ned_m, float).copy()
        self.heading_rad = resolve_heading(step, start, self.target_ned_m, self.heading_rad)
        if step.leader_speed_m_s is None:
            self.position_ned_m = self.target_ned_m.copy()
        self.velocity_ned_m_s = np.zeros(3)
        self.records.append(StepRecord(index=index, formation=step.formation, heading_rad=self.heading_rad,
                                       t_started_s=t_s))
        return [{"type": "step_started", "t_s": t_s, "step": index, "formation": step.formation,
                 "heading_deg": math.degrees(self.heading_rad), "leader_ned_m": self.target_ned_m.tolist()}]
