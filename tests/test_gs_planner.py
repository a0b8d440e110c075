"""The planner (FLEET_PROTOCOL §E): setpoints, plan, loss/rejoin, local minima, and the §5
scenarios flown by point masses (groundstation.kinematic) that follow its setpoints."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from groundstation.field import compute_field
from groundstation.kinematic import KinematicParams, simulate
from groundstation.mission import MissionError, load_mission, loads_mission
from groundstation.params import SOURCE_FIELD_PARAMS
from groundstation.planner import Planner, VehicleState

MISSIONS = Path(__file__).resolve().parents[1] / "groundstation" / "missions"
R_SAV = 11.0


def _homes(n: int = 3, shift: int = 0, up_m: float = 15.0) -> dict[int, np.ndarray]:
    """Start points as xcell-fleet places homes (a circle, neighbours 1.3 r_sav apart), at up_m."""
    radius = 1.3 * R_SAV / (2.0 * math.sin(math.pi / n))
    return {k + 1: np.array([radius * math.cos(2 * math.pi * (k + shift) / n),
                             radius * math.sin(2 * math.pi * (k + shift) / n), -up_m]) for k in range(n)}


def _states(pos, vel=None, t=0.0):
    return {s: VehicleState(np.asarray(p, float), np.zeros(3) if vel is None else np.asarray(vel[s], float), t)
            for s, p in pos.items()}


def _mission(name: str):
    return load_mission(MISSIONS / name)


# -- setpoints and plan ------------------------------------------------------------------------

def test_setpoint_is_position_plus_field_with_a_bounded_feed_forward():
    m = loads_mission("[[step]]\nformation = 'line'\nleader = [0.0, 0.0, 15.0]\nheading_deg = 90\n")
    p = Planner(m, [1, 2, 3])
    pos = {1: [0.0, -11.0, -15.0], 2: [0.0, 0.0, -15.0], 3: [40.0, 11.0, -15.0]}
    tick = p.update(0.0, _states(pos))
    res = compute_field(np.array(list(pos.values())), np.array([tick.slots_ned_m[s] for s in (1, 2, 3)]), m.field)
    for k, s in enumerate((1, 2, 3)):
        sp = tick.setpoints[s]
        assert sp.pos_ned_m == pytest.approx(np.asarray(pos[s]) + res.f[k])  # (6.12)
        v_field = res.f[k] / m.planner.tau_ff_s
        if np.linalg.norm(v_field) > m.planner.v_ff_max_m_s:
            v_field *= m.planner.v_ff_max_m_s / np.linalg.norm(v_field)
        assert sp.vel_ned_m_s == pytest.approx(v_field)  # the leader stands still
        assert sp.yaw_rad == pytest.approx(math.pi / 2)  # the formation heading
        assert tick.field[s].f == pytest.approx(res.f[k])
    assert tick.field[3].clamped and np.linalg.norm(tick.setpoints[3].vel_ned_m_s) == pytest.approx(3.0)
    assert tick.slot_error_m[3] == pytest.approx(40.0)


def test_feed_forward_carries_the_leader_velocity():
    m = loads_mission("[[step]]\nformation = 'line'\nleader = [0.0, 0.0, 15.0]\nheading_deg = 90\n"
                      "[[step]]\nformation = 'line'\nleader = [100.0, 0.0, 15.0]\nheading_deg = 90\n"
                      "leader_speed = 4.0\n")
    p = Planner(m, [1, 2, 3])
    slots = {1: [0.0, -11.0, -15.0], 2: [0.0, 0.0, -15.0], 3: [0.0, 11.0, -15.0]}
    p.update(0.0, _states(slots))  # step 0 reached at once, step 1 starts
    tick = p.update(0.1, _states(slots, t=0.1))
    assert tick.leader_vel_ned_m_s == pytest.approx([4.0, 0.0, 0.0])
    # on its slot (the slot moved 0.4 m): v_ff = v_vl + F / tau_ff
    f = tick.field[2].f
    assert tick.setpoints[2].vel_ned_m_s == pytest.approx(np.array([4.0, 0.0, 0.0]) + f / 3.0)


def test_travel_yaw_faces_the_velocity():
    m = loads_mission("[planner]\nyaw = 'travel'\n[[step]]\nformation = 'circle'\nleader = [0.0, 0.0, 15.0]\n")
    p = Planner(m, [1])
    tick = p.update(0.0, _states({1: [0.0, -30.0, -15.0]}))
    assert tick.setpoints[1].yaw_rad == pytest.approx(math.pi / 2)  # flies east


def test_plan_json_has_step_formation_leader_and_slots():
    m = _mission("source_four_step.toml")
    p = Planner(m, [1, 2, 3])
    tick = p.update(0.0, _states(_homes()))
    plan = json.loads(tick.plan_json())
    assert plan["step"] == 0 and plan["formation"] == "circle" and plan["steps"] == 4
    assert set(plan["slots"]) == {"1", "2", "3"}
    assert plan["leader_ned_m"] == pytest.approx(np.mean(list(_homes().values()), axis=0))
    assert plan["lost"] == [] and plan["done"] is False


def test_origin_shifts_the_mission_into_the_fleet_frame():
    m = loads_mission("[[step]]\nformation = 'circle'\nleader = [10.0, 0.0, 15.0]\n")
    p = Planner(m, [1], origin_ned_m=np.array([100.0, 50.0, -2.0]))
    tick = p.update(0.0, _states({1: [0.0, 0.0, -15.0]}))
    assert tick.leader_ned_m == pytest.approx([110.0, 50.0, -17.0])


def test_planner_refuses_slots_in_an_obstacle_for_its_fleet_size():
    m = loads_mission("[[step]]\nformation = 'line'\nleader = [0.0, 0.0, 15.0]\nheading_deg = 0\n"
                      "[[obstacle]]\npoints = [[11.0, 0.0, 15.0]]\n")
    Planner(m, [1])  # one vehicle at the leader: 11 m away
    with pytest.raises(MissionError):
        Planner(m, [1, 2, 3])


def test_bad_states_and_no_vehicles_do_not_crash():
    m = _mission("source_four_step.toml")
    p = Planner(m, [1, 2])
    tick = p.update(0.0, {})
    assert tick.setpoints == {} and tick.step_index == -1  # nothing to fly, the mission not started
    bad = {1: VehicleState(np.array([np.nan, 0.0, 0.0]), np.zeros(3), 0.0),
           2: VehicleState(np.array([0.0, 0.0, -15.0]), np.zeros(3), 0.0)}
    tick = p.update(0.1, bad)
    assert set(tick.setpoints) == {2}  # vehicle 1 has no valid state yet
    tick = p.update(0.2, _states({1: [0.0, 0.0, -15.0], 2: [0.0, 30.0, -15.0]}, t=0.2), lost={1, 2})
    assert tick.setpoints == {} and {e["type"] for e in tick.events} == {"vehicle_lost"}


# -- loss and rejoin ---------------------------------------------------------------------------

def test_lost_vehicle_becomes_an_obstacle_and_the_others_carry_on():
    m = _mission("s_h1_line_to_triangle_moving.toml")
    r = simulate(m, _homes(), 200.0, KinematicParams(), kill_at_s={2: 15.0})
    lost = r.events_of("vehicle_lost")
    assert [e["sysid"] for e in lost] == [2] and lost[0]["t_s"] == pytest.approx(15.0)
    assert r.done  # the others finish the mission
    assert all(2 not in tk.setpoints for tk in r.ticks if tk.t_s >= 15.0)
    assert r.planner.summary()["vehicles_lost"] == [2]
    json.dumps(r.events), json.dumps(r.planner.summary())  # events and summary are JSON-ready
    last = np.asarray(lost[0]["last_pos_ned_m"])
    pts, _ = r.planner.obstacle_points()
    assert np.min(np.linalg.norm(pts - last, axis=1)) == 0.0  # its last position is an obstacle point
    after = r.t_s >= 15.0
    others = r.pos_ned_m[after][:, [0, 2], :]
    assert np.linalg.norm(others - last, axis=2).min() > 0.5 * R_SAV


def test_vehicle_that_comes_back_rejoins_its_slot():
    m = _mission("s_h1_line_to_triangle_moving.toml")
    r = simulate(m, _homes(), 200.0, KinematicParams(), kill_at_s={2: 15.0}, revive_at_s={2: 25.0})
    assert [e["sysid"] for e in r.events_of("vehicle_rejoined")] == [2]
    assert r.done
    assert r.ticks[-1].slot_error_m[2] <= m.field.f_min_m
    assert not r.planner.lost_points


# -- the §5 scenarios with point masses ---------------------------------------------------------

@pytest.mark.parametrize("name", ["source_four_step.toml", "s_h1_line_to_triangle_moving.toml",
                                  "s_h2_circle_swap.toml"])
@pytest.mark.parametrize("shift", [0, 1])
def test_scenarios_converge_at_every_step_without_coming_closer_than_half_r_sav(name, shift):
    m = _mission(name)
    r = simulate(m, _homes(shift=shift), 300.0, KinematicParams())
    recs = r.planner.step_records
    assert r.done and len(recs) == len(m.steps) and all(rec.reached for rec in recs)
    assert all(rec.max_slot_error_at_reach_m <= m.field.f_min_m for rec in recs)
    assert r.min_separation_m > 0.5 * R_SAV


@pytest.mark.parametrize("name", ["s_h1_line_to_triangle_moving.toml", "s_h2_circle_swap.toml",
                                  "s_h3_power_line.toml", "wall_trap.toml"])
@pytest.mark.parametrize("law", ["velocity", "force"])
def test_scenarios_with_noisy_flight_and_the_source_point_mass(name, law):
    m = _mission(name)
    r = simulate(m, _homes(shift=1), 300.0, KinematicParams(law=law, noise_m_s=0.1, seed=4, a_max_m_s2=2.5))
    assert r.done and r.min_separation_m > 0.5 * R_SAV
    assert r.min_obstacle_distance_m > 0.5 * R_SAV


def test_s_h2_symmetric_deadlock_is_unlocked_by_the_roundabout_escape():
    # homes on the circle's own slots: the 180 deg swap sends all three straight through the centre
    # (without the head-on term k_tan, which otherwise turns them right before they stall, below)
    m = _mission("s_h2_circle_swap.toml")
    m = replace(m, field=replace(m.field, k_tan=0.0))
    r = simulate(m, _homes(shift=1), 300.0, KinematicParams())
    det = r.events_of("minimum_detected")
    assert det and {e["escape"] for e in det} == {"right"}
    assert r.done and r.min_separation_m > 0.5 * R_SAV
    # the default head-on term: they pass round the centre without stalling
    ahead = simulate(_mission("s_h2_circle_swap.toml"), _homes(shift=1), 300.0, KinematicParams())
    assert ahead.done and ahead.events_of("minimum_detected") == [] and ahead.t_done_s < r.t_done_s
    assert ahead.min_separation_m > 0.5 * R_SAV
    # without the escape the stall is still detected; it is a saddle, round-off finally tips it over
    saddle = simulate(replace(m, minima=replace(m.minima, escape="none")), _homes(shift=1), 300.0, KinematicParams())
    assert saddle.events_of("minimum_detected")
    assert saddle.t_done_s is None or saddle.t_done_s > r.t_done_s


def test_s_h3_passes_the_power_line():
    m = _mission("s_h3_power_line.toml")
    r = simulate(m, _homes(), 300.0, KinematicParams())
    assert r.done
    assert r.min_obstacle_distance_m > 0.5 * R_SAV
    assert r.min_separation_m > 0.5 * R_SAV
    assert np.all(r.pos_ned_m[-1][:, 0] > 90.0)  # on the far side


def test_s_h3_as_in_the_source_needs_noise_to_leave_the_saddle():
    m = _mission("s_h3_power_line.toml")
    m = replace(m, minima=replace(m.minima, escape="none"))
    calm = simulate(m, _homes(), 120.0, KinematicParams())
    assert not calm.done and calm.events_of("minimum_detected")  # exactly level: held at the saddle
    noisy = simulate(m, _homes(), 300.0, KinematicParams(noise_m_s=0.05, seed=1))
    assert noisy.done and noisy.min_obstacle_distance_m > 0.5 * R_SAV


def test_wall_traps_without_the_escape_and_is_escaped_with_it():
    m = _mission("wall_trap.toml")
    trapped = simulate(replace(m, minima=replace(m.minima, escape="none")), _homes(), 150.0, KinematicParams())
    assert not trapped.done
    assert len({e["sysid"] for e in trapped.events_of("minimum_detected")}) == 3
    assert trapped.min_obstacle_distance_m > 0.5 * R_SAV
    assert np.all(trapped.pos_ned_m[-1][:, 0] < 40.0)  # still in front of the wall
    free = simulate(m, _homes(), 300.0, KinematicParams())
    assert free.done
    assert free.events_of("minimum_detected") and free.events_of("minimum_escaped")
    assert {e["escape"] for e in free.events_of("minimum_detected")} == {"up"}  # the wall ends soonest upward
    assert free.min_obstacle_distance_m > 0.5 * R_SAV and free.min_separation_m > 0.5 * R_SAV
    assert np.all(free.pos_ned_m[-1][:, 0] > 70.0)
    json.dumps(free.events)
    json.dumps({s: ft.as_dict() for s, ft in free.ticks[-1].field.items()})
    stats = free.planner.minima_stats
    assert stats.detections >= 3 and stats.escapes >= 3


def test_detector_is_quiet_on_a_clear_mission():
    r = simulate(_mission("s_h1_line_to_triangle_moving.toml"), _homes(), 300.0, KinematicParams())
    assert r.events_of("minimum_detected") == []


def _monitor_run(errors_m, push_m: float, no_progress_s: float = 10.0, rate_hz: float = 10.0):
    """Feed a MinimaMonitor one vehicle whose slot error follows errors_m (one per tick), with a
    field of 6 m (never small: it turns round once in 7 s, a slow limit cycle) and a repulsion of
    push_m; returns the events."""
    from groundstation.minima import MinimaMonitor
    from groundstation.params import FieldParams, MinimaParams
    mon = MinimaMonitor(MinimaParams(escape="none", no_progress_s=no_progress_s), FieldParams())
    events = []
    for j, e in enumerate(errors_m):
        pos = np.array([[0.0, 0.0, -15.0]])
        slot = pos + np.array([[e, 0.0, 0.0]])
        w = 2 * np.pi * j / rate_hz / 7.0
        field = np.array([[6.0 * np.cos(w), 6.0 * np.sin(w), 0.0]])
        push = np.array([[-push_m, 0.0, 0.0]])
        events += mon.update(j / rate_hz, [7], pos, slot, field, push, np.zeros((0, 3)), np.zeros(0, dtype=int))
    return events


def test_lack_of_progress_fires_on_an_oscillating_trap_only():
    t = np.arange(0.0, 30.0, 0.1)
    swing = 45.0 + 1.5 * np.sin(2 * np.pi * t / 7.0)  # the SITL wall trap: 44.7..56 m, ~7 s period
    ev = _monitor_run(swing, push_m=3.0)
    assert [e["criterion"] for e in ev] == ["progress"]  # once per stall, though |F| is never small
    assert 9.9 <= ev[0]["t_s"] <= 12.0
    assert _monitor_run(swing, push_m=3.0, no_progress_s=0.0) == []  # the |F| criterion alone misses it
    assert _monitor_run(swing, push_m=0.0) == []  # no repulsion: lagging behind, not trapped
    assert _monitor_run(60.0 - 0.5 * t, push_m=3.0) == []  # closing in at 0.5 m/s is progress
    assert _monitor_run(np.full_like(t, 8.0), push_m=3.0) == []  # within r_sav of the slot: formation business
    growing = _monitor_run(40.0 + 3.0 * t, push_m=3.0)  # held back while the slot moves on (moving VL)
    assert [e["criterion"] for e in growing] == ["progress"]


def test_lagging_follower_limit_cycles_at_the_wall_and_the_progress_criterion_catches_it():
    # the "lag" follower (velocity lag 1 s, 0.3 s delay) oscillates in front of the wall like the
    # SITL X-Cells: the source-style |F| < f_small criterion alone never fires
    m = _mission("wall_trap.toml")
    lag = KinematicParams(law="lag")
    field_only = replace(m, minima=replace(m.minima, escape="none", no_progress_s=0.0))
    blind = simulate(field_only, _homes(), 120.0, lag)
    assert not blind.done and blind.events_of("minimum_detected") == []
    f = np.array([[t.field[s].magnitude_m for s in blind.sysids] for t in blind.ticks if t.t_s > 50.0])
    assert np.median(f) > m.minima.f_small_m and np.mean(f < m.minima.f_small_m) < 0.3  # not a resting minimum
    assert np.all(blind.pos_ned_m[-1][:, 0] < 40.0)
    # the source reproduction (escape none) with the default detector: every vehicle detected, still trapped
    src = simulate(replace(m, minima=replace(m.minima, escape="none")), _homes(), 120.0, lag)
    det = src.events_of("minimum_detected")
    assert not src.done and len({e["sysid"] for e in det}) == 3 and {e["criterion"] for e in det} == {"progress"}
    # the default: detected, escaped upward, past the wall, safe
    free = simulate(m, _homes(), 300.0, lag)
    assert free.done and free.events_of("minimum_escaped")
    assert {e["escape"] for e in free.events_of("minimum_detected")} == {"up"}
    assert np.all(free.pos_ned_m[-1][:, 0] > 70.0)
    assert free.min_obstacle_distance_m > 0.5 * R_SAV and free.min_separation_m > 0.5 * R_SAV


@pytest.mark.parametrize("name", ["source_four_step.toml", "s_h1_line_to_triangle_moving.toml",
                                  "s_h2_circle_swap.toml"])
def test_progress_criterion_is_quiet_on_clear_missions_with_the_lagging_follower(name):
    r = simulate(_mission(name), _homes(shift=1), 300.0, KinematicParams(law="lag"))
    assert r.done and r.events_of("minimum_detected") == []


_HEAD_ON = """
[mission]
name = "head-on swap"
vehicles = 2
[[step]]
formation = "line"
leader = [0.0, 0.0, 8.0]
heading_deg = 0.0
"""


def test_symmetric_head_on_swap_is_held_apart_by_the_default_field():
    # gs-shell's first home layout on the SITL: the line slots swap two vehicles head-on (truth 0.59 m)
    m = loads_mission(_HEAD_ON)
    homes = {1: np.array([7.15, 0.0, -8.0]), 2: np.array([-7.15, 0.0, -8.0])}
    source = replace(m, field=SOURCE_FIELD_PARAMS)
    for law in ("velocity", "lag"):
        r = simulate(source, homes, 120.0, KinematicParams(law=law))
        assert r.min_separation_m < 0.25 * R_SAV  # the source's field lets them (almost) collide
    for law in ("velocity", "force", "lag"):
        r = simulate(m, homes, 120.0, KinematicParams(law=law))
        assert r.done and r.min_separation_m > 0.5 * R_SAV, law
    # each protection alone is not enough for the lagging follower
    for part in ({"k_tan": 0.0}, {"k_sav_s": 0.0}):
        r = simulate(replace(m, field=replace(m.field, **part)), homes, 120.0, KinematicParams(law="lag"))
        assert not r.done or r.min_separation_m < 0.5 * R_SAV, part
