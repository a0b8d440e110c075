"""SYSTEMID core (autopilot/sysid.py): waveforms, phases, parameter checks, open/closed loop,
and the mode's refusals and way back on a real FlightCore (no sockets)."""

import math
from types import SimpleNamespace

import numpy as np
import pytest

from autopilot import sysid
from autopilot.sysid import Manoeuvre, SystemIdConfig


def test_3211_and_doublet_shapes():
    T = 0.3
    t = np.arange(0.0, 8 * T, 0.01) + 0.005
    v = np.array([sysid.unit_3211(x, T) for x in t])
    k = t / T
    assert np.all(v[k < 3] == 1) and np.all(v[(k > 3) & (k < 5)] == -1)
    assert np.all(v[(k > 5) & (k < 6)] == 1) and np.all(v[(k > 6) & (k < 7)] == -1)
    assert np.all(v[k > 7] == 0) and sysid.unit_3211(-0.1, T) == 0.0
    assert sysid.unit_doublet(0.1, T) == 1 and sysid.unit_doublet(0.4, T) == -1
    assert sysid.unit_doublet(0.7, T) == 0


def test_chirp_sweeps_between_the_frequencies():
    f0, f1, dur = 0.5, 5.0, 20.0
    t = np.arange(0.0, dur, 0.001)
    x = np.array([sysid.unit_chirp(s, f0, f1, dur) for s in t])
    zc = t[1:][np.diff(np.sign(x)) != 0]
    f_inst = 0.5 / np.diff(zc)  # half a period between zero crossings
    t_mid = 0.5 * (zc[1:] + zc[:-1])
    expected = f0 * (f1 / f0) ** (t_mid / dur)
    assert np.allclose(f_inst, expected, rtol=0.05)
    assert expected[0] < 0.6 and expected[-1] > 4.5
    assert np.max(np.abs(x)) <= 1.0


def test_phases_envelope_and_injection():
    c = SystemIdConfig(axis=1, magnitude=0.02, waveform=2, t_fade_in_s=1.0, t_rec_s=3.0, t_fade_out_s=2.0,
                       f_start_hz=1.0, f_stop_hz=2.0)
    m = Manoeuvre(c, 10.0)
    assert [m.phase(t) for t in (10.5, 12.0, 14.5, 16.1)] == ["fade_in", "record", "fade_out", "done"]
    assert m.envelope(10.5) == pytest.approx(0.5) and m.envelope(12.0) == 1.0
    assert m.envelope(15.0) == pytest.approx(0.5) and m.envelope(16.5) == 0.0
    assert abs(m.injection(12.3)) <= 0.02
    # a 3211 does not fade in: it starts after the settling wait
    m3 = Manoeuvre(SystemIdConfig(magnitude=0.01, t_fade_in_s=1.0, t_rec_s=2.1, t_fade_out_s=0.0), 0.0)
    assert m3.injection(0.5) == 0.0 and m3.injection(1.1) == pytest.approx(0.01)


def test_open_loop_holds_the_axis_and_closed_loop_adds():
    c = SystemIdConfig(magnitude=0.01, t_fade_in_s=0.0, t_rec_s=2.1, t_fade_out_s=1.0, t_unit_s=0.3,
                       open_loop=True)
    m = Manoeuvre(c, 0.0)
    assert m.apply(0.1, 0.05) == pytest.approx(0.06)
    assert m.apply(0.2, 0.09) == pytest.approx(0.06)  # the live output is ignored (frozen at 0.05)
    assert m.apply(2.6, 0.09) == pytest.approx(0.5 * 0.05 + 0.5 * 0.09)  # blended back
    mc = Manoeuvre(SystemIdConfig(magnitude=0.01, t_fade_in_s=0.0, t_rec_s=2.1, open_loop=False), 0.0)
    assert mc.apply(0.2, 0.09) == pytest.approx(0.10)


def test_open_loop_hold_is_the_trim_not_an_instant():
    """Over the fade-in the axis stays closed loop and the hold value is the controller
    output's low-pass: an output swinging +-0.01 rad at 3 Hz around 0.05 holds ~0.05."""
    m = Manoeuvre(SystemIdConfig(magnitude=0.01, t_fade_in_s=3.0, t_rec_s=2.1, t_unit_s=0.3, open_loop=True), 0.0)
    t = 0.0
    while t < 3.0:
        out = 0.05 + 0.01 * math.sin(2 * math.pi * 3.0 * t)
        assert m.apply(t, out) == pytest.approx(out)  # closed loop, no injection yet
        t += 0.0025
    assert m.held == pytest.approx(0.05, abs=0.002)
    assert m.apply(3.1, 0.2) == pytest.approx(m.held + 0.01)  # frozen + the 3211's first unit


@pytest.mark.parametrize("kw, word", [
    ({"axis": 0}, "SID_AXIS"), ({"axis": 6}, "SID_AXIS"), ({"waveform": 3}, "SID_WAVEFORM"),
    ({"magnitude": 0.0}, "SID_MAGNITUDE"), ({"magnitude": 0.5}, "SID_MAGNITUDE"),
    ({"t_rec_s": 1.0}, "shorter"), ({"t_rec_s": 0.0}, "SID_T_REC"),
    ({"waveform": 2, "f_start_hz": 5.0, "f_stop_hz": 1.0}, "SID_F_START_HZ"),
])
def test_bad_parameters_are_named(kw, word):
    bad = SystemIdConfig(**kw).problems()
    assert bad and any(word in b for b in bad)
    with pytest.raises(ValueError):
        Manoeuvre(SystemIdConfig(**kw), 0.0)


@pytest.fixture(scope="module")
def schedule():
    from autopilot.control.design import NominalDesignModel, design
    from autopilot.process import DEFAULT_WEIGHTS

    return design(NominalDesignModel(), weights=DEFAULT_WEIGHTS)


def _core(schedule):
    from autopilot.control.controller import ControlLimits
    from autopilot.flight import FlightCore
    from sitl.model.options import PHYSICAL

    return FlightCore(schedule, ControlLimits.from_actuators(PHYSICAL.limits))


def _nav(pos=(0.0, 0.0, -10.0)):
    return SimpleNamespace(pos_ned_m=pos, vel_ned_m_s=(0.0, 0.0, 0.0), euler_rad=(0.0, 0.0, 0.0),
                           body_rate_rad_s=(0.0, 0.0, 0.0))


def test_mode_refusals_on_the_flight_core(schedule):
    fc = _core(schedule)
    fc.update(0.0, 0.0025, _nav(), True, 3)
    r = fc.set_mode("SYSTEMID")
    assert r.result != 0 and "disarmed" in r.text
    assert any("SYSTEMID refused: disarmed" in t for _, t in fc.status.statustexts)
    fc.armed = True
    r = fc.set_mode("SYSTEMID")
    assert r.result != 0 and "on the ground" in r.text
    fc.landed, fc.phase, fc.mode = False, "fly", "GUIDED"
    fc.p.sid_magnitude = 0.0
    r = fc.set_mode("SYSTEMID")
    assert r.result != 0 and "SID_MAGNITUDE" in r.text and fc.mode == "GUIDED"


def test_mode_runs_and_goes_back(schedule):
    fc = _core(schedule)
    fc.armed, fc.landed, fc.phase, fc.mode = True, False, "fly", "LOITER"
    fc.spool, fc.spool_start_s = 1.0, -100.0
    fc.nav = _nav()
    fc.p.sid_t_fade_in_s, fc.p.sid_t_rec_s, fc.p.sid_t_fade_out_s = 0.0, 2.1, 0.0
    fc.t = 1.0
    assert fc.set_mode("SYSTEMID").result == 0 and fc.mode == "SYSTEMID"
    hil = []
    t = 1.0
    while t < 3.5:
        t += 0.0025
        hil.append(fc.update(t, 0.0025, _nav(), True, 3)[0])
    assert fc.mode == "LOITER" and fc.target_ned == (0.0, 0.0, -10.0)
    assert fc.sysid.last_completed is not None
    hil = np.array(hil)
    span = 0.2 * 2  # lon range -0.2..0.2 rad maps onto -1..1
    assert np.ptp(hil[:800]) >= 2 * fc.p.sid_magnitude / span * 0.99  # +-magnitude injected
    # a failsafe's mode change ends the manoeuvre at once
    fc.mode = "LOITER"
    assert fc.set_mode("SYSTEMID").result == 0
    assert fc.set_mode("RTL").result == 0 and not fc.sysid.active and fc.mode == "RTL"
    assert math.isfinite(hil[-1])
