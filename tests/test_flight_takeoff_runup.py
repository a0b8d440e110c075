"""The flight core takes a take-off asked for during the rotor run-up (MAVSDK's ``arm();
takeoff()``): accepted at once, the climb held until the rotor is spooled, cancelled by a mode
change or a disarm; and the command protocol answers it IN_PROGRESS 0 until the climb begins.

Pure: a :class:`~autopilot.flight.FlightCore` stepped at 400 Hz on a navigation solution that
stays where it is put (no physics), and :class:`~autopilot.mavlink.progress.CommandProgress`
judging its status snapshots.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from autopilot.control.controller import ControlLimits
from autopilot.control.design import NominalDesignModel, design
from autopilot.flight import ACCEPTED, FlightCore
from autopilot.mavlink.progress import IN_PROGRESS, CommandProgress, command_key
from autopilot.mavlink.wire import MAV
from autopilot.process import DEFAULT_WEIGHTS
from sitl.model.options import PHYSICAL

DT = 0.0025
TAKEOFF = MAV.MAV_CMD_NAV_TAKEOFF


@pytest.fixture(scope="module")
def schedule():
    return design(NominalDesignModel(), weights=DEFAULT_WEIGHTS)


@pytest.fixture
def fc(schedule):
    fc = FlightCore(schedule, ControlLimits.from_actuators(PHYSICAL.limits))
    fc.nav = SimpleNamespace(pos_ned_m=np.array([0.0, 0.0, -0.3]), vel_ned_m_s=np.zeros(3),
                             euler_rad=np.zeros(3), body_rate_rad_s=np.zeros(3))
    fc.t = 0.0
    fc.update(0.0, DT, fc.nav, True, 3)
    return fc


def run_for(fc: FlightCore, seconds: float, on_step=None) -> None:
    for _ in range(int(round(seconds / DT))):
        fc.update(fc.t + DT, DT, fc.nav, True, 3)
        if on_step is not None:
            on_step(fc)


def test_takeoff_during_runup_is_accepted_and_climbs_once_the_rotor_is_spooled(fc):
    assert fc.set_mode("GUIDED").result == ACCEPTED
    assert fc.arm().result == ACCEPTED
    t_arm = fc.t
    r = fc.takeoff(10.0)
    assert r.result == ACCEPTED and fc.phase == "spool" and not fc.rotor_spooled()
    assert any("rotor is at speed" in text for _, text in fc.status.statustexts)
    started = []
    run_for(fc, 12.0, lambda c: started or (c.phase == "takeoff" and started.append(c.t)))
    spool = fc.p.spool_time_s + fc.p.spool_settle_s
    assert started and started[0] - t_arm == pytest.approx(spool, abs=2 * DT)
    assert fc.target_ned[2] == pytest.approx(-0.3 - 10.0)  # 10 m above where it stood


@pytest.mark.parametrize("cancel", ["mode", "disarm"])
def test_a_mode_change_or_a_disarm_during_the_runup_cancels_the_takeoff(fc, cancel):
    fc.set_mode("GUIDED")
    fc.arm()
    assert fc.takeoff(8.0).result == ACCEPTED
    run_for(fc, 3.0)
    if cancel == "mode":
        fc.set_mode("LOITER")
    else:
        fc.disarm()
    run_for(fc, 10.0)
    assert fc.phase != "takeoff" and fc.pending_takeoff_alt_m is None


def test_progress_stays_in_progress_0_every_half_second_until_the_climb_begins(fc):
    """The command protocol side: IN_PROGRESS 0 at once and at each update period of the run-up."""
    mav = MAV.MAVLink(None, srcSystem=1, srcComponent=1)
    prog = CommandProgress(mav)
    fc.set_mode("GUIDED")
    fc.arm()
    assert fc.takeoff(10.0).result == ACCEPTED
    fc._fill_status()
    key = command_key(TAKEOFF, (0, 0, 0, 0, 0, 0, 10.0))
    assert prog.start(TAKEOFF, key, (255, 190), "link", fc.status, fc.t) == (IN_PROGRESS, 0)
    acks = []
    run_for(fc, 11.0, lambda c: acks.extend((c.t, m) for _, m in prog.tick(c.status, c.t).sends))
    runup = [(t, m) for t, m in acks if t < fc.p.spool_time_s + fc.p.spool_settle_s]
    assert len(runup) >= 18 and all(m.result == IN_PROGRESS and m.progress == 0 for _, m in runup)
    gaps = np.diff([t for t, _ in runup])
    assert np.allclose(gaps, 0.5, atol=2 * DT), gaps
