"""The virtual leader and its steps (spec §4.2, §7.1 item 3; AMBIG-25)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from groundstation.leader import Step, VirtualLeader, resolve_heading
from groundstation.mission import loads_mission
from groundstation.planner import Planner, VehicleState


def _states(pos: dict[int, np.ndarray], t: float = 0.0) -> dict[int, VehicleState]:
    return {s: VehicleState(np.asarray(p, float), np.zeros(3), t) for s, p in pos.items()}


def test_leader_starts_at_the_centroid_and_jumps():
    vl = VirtualLeader([Step("circle"), Step("line", leader_ned_m=np.array([15.0, 0.0, -15.0]))])
    ev = vl.start(0.0, np.array([1.0, 2.0, -10.0]))
    assert ev[0]["type"] == "step_started" and ev[0]["step"] == 0
    assert vl.position_ned_m == pytest.approx([1.0, 2.0, -10.0])
    assert vl.at_target()
    assert vl.update(0.1, all_in_slot=False) == []  # not every vehicle within F_min: no advance
    ev = vl.update(0.2, all_in_slot=True, max_slot_error_m=1.5)
    assert [e["type"] for e in ev] == ["step_reached", "step_started"]
    assert vl.index == 1 and vl.position_ned_m == pytest.approx([15.0, 0.0, -15.0])  # the source's jump
    ev = vl.update(0.3, all_in_slot=True)
    assert [e["type"] for e in ev] == ["step_reached", "mission_done"] and vl.done
    assert vl.records[0].reached and vl.records[0].t_reached_s == 0.2
    assert vl.records[0].max_slot_error_at_reach_m == 1.5


def test_leader_moves_at_its_speed_and_the_step_waits_for_it():
    vl = VirtualLeader([Step("line", leader_ned_m=np.array([30.0, 40.0, -15.0]), leader_speed_m_s=5.0)])
    vl.start(0.0, np.array([0.0, 0.0, -15.0]))
    for k in range(1, 6):
        vl.move(1.0)
        assert vl.update(float(k), all_in_slot=True) == []  # the VL is not there yet
    assert vl.position_ned_m == pytest.approx([15.0, 20.0, -15.0])
    assert vl.velocity_ned_m_s == pytest.approx([3.0, 4.0, 0.0])
    for _ in range(5):
        vl.move(1.0)
    assert vl.at_target() and vl.velocity_ned_m_s == pytest.approx([0.0, 0.0, 0.0])
    assert [e["type"] for e in vl.update(10.0, all_in_slot=True)] == ["step_reached", "mission_done"]


def test_hold_delays_the_next_step():
    vl = VirtualLeader([Step("circle", hold_s=2.0), Step("line")])
    vl.start(0.0, np.zeros(3))
    assert [e["type"] for e in vl.update(1.0, True)] == ["step_reached"]
    assert vl.update(2.5, False) == []  # reached stays reached during the hold
    assert [e["type"] for e in vl.update(3.0, False)] == ["step_started"]


def test_heading_defaults_to_the_direction_of_travel():
    step = Step("triangle", leader_ned_m=np.array([0.0, 50.0, -15.0]))
    assert resolve_heading(step, np.zeros(3), step.leader_ned_m, 0.3) == pytest.approx(math.pi / 2)
    assert resolve_heading(Step("line"), np.zeros(3), np.zeros(3), 0.3) == 0.3  # no travel: keep
    assert resolve_heading(Step("line", heading_rad=1.0), np.zeros(3), step.leader_ned_m, 0.3) == 1.0


MISSION = """
[[step]]
formation = "line"
heading_deg = 0.0
[[step]]
formation = "circle"
leader = [20.0, 0.0, 15.0]
heading_deg = 0.0
"""


def test_planner_steps_when_every_non_lost_vehicle_is_within_f_min():
    m = loads_mission(MISSION)
    p = Planner(m, [1, 2, 3])
    start = {1: [-11.0, 0.0, -15.0], 2: [0.0, 0.0, -15.0], 3: [11.0, 0.0, -15.0]}  # already the line
    tick = p.update(0.0, _states(start))
    # the line at the centroid is already flown: step 0 is reached at once and step 1 starts
    assert [(e["type"], e["step"]) for e in tick.events] == [("step_started", 0), ("step_reached", 0),
                                                             ("step_started", 1)]
    assert tick.step_index == 1 and tick.step_changed
    assert p.step_records[0].t_reached_s == 0.0
    slots = tick.slots_ned_m
    # vehicles 1 and 2 at their circle slots, vehicle 3 far: the step is not reached
    pos = {1: slots[1], 2: slots[2] + [1.5, 0.0, 0.0], 3: [11.0, 0.0, -15.0]}
    tick = p.update(0.2, _states(pos, 0.2))
    assert tick.step_index == 1 and not tick.done
    # vehicle 3 lost: it no longer counts
    tick = p.update(0.3, _states(pos, 0.3), lost={3})
    assert tick.done
    assert [e["type"] for e in tick.events] == ["vehicle_lost", "step_reached", "mission_done"]


def test_leader_starts_at_the_centroid_of_the_vehicles():
    m = loads_mission("[[step]]\nformation = 'circle'\n")
    p = Planner(m, [4, 9])
    tick = p.update(5.0, _states({4: [0.0, 0.0, -10.0], 9: [10.0, 20.0, -20.0]}, 5.0))
    assert tick.leader_ned_m == pytest.approx([5.0, 10.0, -15.0])
