"""A mission step's ``timeout`` (groundstation/leader.py, mission.py): checked like every key,
and a step not reached in time is reported not reached and the mission goes on."""

from __future__ import annotations

import math
import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest

from groundstation.kinematic import KinematicParams, simulate
from groundstation.leader import Step, VirtualLeader
from groundstation.mission import MissionError, load_mission, loads_mission
from tests.fleet_run import ROOT

TWO_STEPS = """[[step]]
formation = "line"
leader = [0.0, 0.0, 10.0]
timeout = 4.0

[[step]]
formation = "line"
leader = [10.0, 0.0, 10.0]
"""


def test_timeout_is_read_and_optional():
    m = loads_mission(TWO_STEPS, "m.toml")
    assert m.steps[0].timeout_s == 4.0 and m.steps[1].timeout_s is None


@pytest.mark.parametrize("value", ["0.0", "-1", "nan", "inf", '"10"', "true", "[1.0]"])
def test_bad_timeout_names_the_line_and_the_key(value):
    text = TWO_STEPS.replace("timeout = 4.0", f"timeout = {value}")
    with pytest.raises(MissionError) as exc:
        loads_mission(text, "m.toml")
    assert exc.value.key == "step[0].timeout" and exc.value.line == 4, str(exc.value)


def test_xcell_fleet_refuses_a_bad_timeout_with_exit_2_before_starting_anything(tmp_path):
    mission = tmp_path / "bad.toml"
    mission.write_text(TWO_STEPS.replace("timeout = 4.0", "timeout = -3.0"))
    proc = subprocess.run([sys.executable, "-m", "groundstation.cli.fleet", "--count", "2", "--mission", str(mission),
                           "--log-dir", str(tmp_path / "logs")], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert f"{mission}:4: step[0].timeout" in proc.stderr, proc.stderr
    assert not (tmp_path / "logs").exists()


def test_a_step_not_reached_in_time_is_abandoned_and_the_next_starts():
    vl = VirtualLeader([Step("line", timeout_s=3.0), Step("circle", timeout_s=2.0)])
    vl.start(0.0, np.zeros(3))
    assert vl.update(2.9, all_in_slot=False, max_slot_error_m=7.0) == []
    ev = vl.update(3.0, all_in_slot=False, max_slot_error_m=6.5)
    assert [e["type"] for e in ev] == ["step_timeout", "step_started"]
    assert ev[0]["step"] == 0 and ev[0]["max_slot_error_m"] == 6.5 and ev[0]["timeout_s"] == 3.0
    assert vl.index == 1 and vl.records[0].timed_out and not vl.records[0].reached
    assert vl.records[0].as_dict()["timed_out"] is True
    ev = vl.update(5.0, all_in_slot=False, max_slot_error_m=1.0)  # the last step: the mission ends
    assert [e["type"] for e in ev] == ["step_timeout", "mission_done"] and vl.done
    assert vl.update(9.0, all_in_slot=True) == []  # done stays done


def test_a_step_reached_before_its_timeout_is_not_timed_out():
    vl = VirtualLeader([Step("line", timeout_s=3.0, hold_s=5.0), Step("circle")])
    vl.start(0.0, np.zeros(3))
    assert [e["type"] for e in vl.update(1.0, all_in_slot=True)] == ["step_reached"]
    assert vl.update(4.0, all_in_slot=True) == []  # holding past the timeout: no timeout, no advance
    assert [e["type"] for e in vl.update(6.0, all_in_slot=True)] == ["step_started"]
    assert vl.records[0].reached and not vl.records[0].timed_out


def test_a_trapped_fleet_gives_up_the_step_at_its_timeout_and_the_mission_ends():
    """The wall trap with the escape off traps the point-mass fleet for ever (tests/test_gs_planner.py);
    with a timeout on the trapped step, the step is reported not reached and the mission ends."""
    m = load_mission(ROOT / "groundstation" / "missions" / "wall_trap.toml")
    steps = m.steps[:-1] + (replace(m.steps[-1], timeout_s=40.0),)
    trapped = replace(m, minima=replace(m.minima, escape="none"), steps=steps)
    r_sav = m.field.r_sav_m
    radius = 1.3 * r_sav / (2.0 * math.sin(math.pi / 3))
    homes = {k + 1: np.array([radius * math.cos(2 * math.pi * k / 3), radius * math.sin(2 * math.pi * k / 3), -15.0])
             for k in range(3)}
    run = simulate(trapped, homes, 150.0, KinematicParams())
    assert run.done
    last = run.planner.summary()["steps"][-1]
    assert last["timed_out"] and not last["reached"], last
    timeouts = run.events_of("step_timeout")
    assert len(timeouts) == 1 and timeouts[0]["max_slot_error_m"] > m.field.f_min_m
    assert timeouts[0]["t_s"] == pytest.approx(last["t_started_s"] + 40.0, abs=0.11)
    assert np.all(run.pos_ned_m[-1][:, 0] < 40.0)  # it was trapped in front of the wall
