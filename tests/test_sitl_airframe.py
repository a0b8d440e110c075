"""Faults change the dynamics as specified: :class:`SimulatedAirframe` alone (no sockets, no clock).

The airframe starts in the air, in the physical profile's hover trim at z_d = -20 m, and flies
the trimmed HIL controls (``sitl.model.trim.trim(PHYSICAL, 0)`` mapped through the
``ActuatorLimits`` channel ranges). Each fault kind is compared with the same airframe flown
without it from the same state and seed; faults are commanded with the run-time syntax
(``fault <kind> key=value``), which starts them at the next step.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from sitl.model.faults import NO_FAULTS
from sitl.model.options import PHYSICAL
from sitl.model.params import XCELL_60
from sitl.model.state import OMEGA, PHI, PSI, THETA, ZD, R, servo_index
from sitl.model.trim import trim
from sitl.model.xcell import OUTPUT_NAMES
from sitl.scenario import fault_bit_legend, parse_scenario
from sitl.sensors import ImuConfig
from sitl.world.airframe import STEP_S, SimulatedAirframe

LIMITS = PHYSICAL.limits.ranges()
HOVER = trim(PHYSICAL, 0.0)
LON, LAT, COL, PED, THR = range(5)
BITS = fault_bit_legend()
#: the model outputs that are the blade pitches the rotors see (after servo limits and faults)
_PITCH = tuple(OUTPUT_NAMES.index(k) for k in ("delta_lon", "delta_lat", "delta_col", "delta_r"))


def hil_command(channel: int, pitch_rad: float) -> float:
    """HIL command (-1..1) of a blade pitch: -1 -> low end, +1 -> high end of the range."""
    lo, hi = LIMITS[channel]
    return 2.0 * (pitch_rad - lo) / (hi - lo) - 1.0


def half_range(channel: int) -> float:
    lo, hi = LIMITS[channel]
    return 0.5 * (hi - lo)


HOVER_HIL = tuple(hil_command(ch, HOVER.controls[ch]) for ch in range(4)) + (HOVER.engine_command,)


def with_channel(channel: int, value: float) -> tuple[float, ...]:
    c = list(HOVER_HIL)
    c[channel] = value
    return tuple(c)


def hovering(seed: int = 0, fault: str | None = None, scenario=None) -> SimulatedAirframe:
    """An airframe at the hover trim 20 m up (and a fault commanded for the first step)."""
    af = SimulatedAirframe(scenario, seed=seed)
    x = list(HOVER.state)
    x[ZD] = -20.0
    af.x = x
    if fault is not None:
        af.command_fault(fault)
    return af


def fly(af: SimulatedAirframe, seconds: float, controls=HOVER_HIL, armed: bool = True):
    """Fly ``seconds`` with fixed HIL controls; arrays of the states after each step, the IMU
    samples (acc x3, gyro x3), the GPS fixes, the throttle and the blade pitches (rad, lon lat
    col ped, the model's outputs at the start of each step)."""
    xs, imu, gps, thr, pitch = [], [], [], [], []
    out = af._out  # the loads and diagnostics sense() evaluates (the process loop reads them too)
    for _ in range(round(seconds / STEP_S)):
        s, fix = af.sense()
        imu.append(s[1:7])
        if fix is not None:
            gps.append(fix)
        pitch.append([out[i] for i in _PITCH])
        thr.append(af.extras()[3])
        af.advance(controls, armed)
        xs.append(af.x)
    return SimpleNamespace(x=np.array(xs), imu=np.array(imu), gps=gps, throttle=np.array(thr),
                           pitch=np.array(pitch))


def pos(trace, channel: int) -> np.ndarray:
    """Servo (blade-pitch) position of a channel after each step, rad."""
    return trace.x[:, servo_index(channel, 1)]


def test_the_trimmed_hover_holds_without_faults():
    tr = fly(hovering(), 1.0)
    for i in (PHI, THETA):
        assert np.max(np.abs(tr.x[:, i] - HOVER.state[i])) < 0.01
    assert np.max(np.abs(tr.x[:, OMEGA] - XCELL_60.omega_nom)) < 0.01 * XCELL_60.omega_nom
    assert np.max(np.abs(tr.x[:, ZD] + 20.0)) < 0.1


def test_actuator_loe_halves_the_blade_pitch_response_of_that_channel():
    step = with_channel(LON, hil_command(LON, 0.04))  # lon cyclic trims at 0: a 0.04 rad step
    nominal = fly(hovering(), 0.5, step)
    af = hovering(fault="fault actuator_loe channel=lon factor=0.5")
    faulty = fly(af, 0.5, step)
    assert af.faults_mask() == 1 << BITS["actuator_loe.lon"]
    assert pos(nominal, LON)[-1] == pytest.approx(0.04, rel=1e-3)
    np.testing.assert_allclose(pos(faulty, LON), 0.5 * pos(nominal, LON), rtol=1e-9, atol=1e-15)
    # only that channel: the others follow their commands as without the fault
    np.testing.assert_allclose(pos(faulty, COL), pos(nominal, COL), rtol=1e-12)


def test_actuator_stuck_freezes_the_servo_position():
    up = with_channel(COL, HOVER_HIL[COL] + 0.3)
    nominal = fly(hovering(), 0.5, up)
    faulty = fly(hovering(fault="fault actuator_stuck channel=col"), 0.5, up)
    where = HOVER.state[servo_index(COL, 1)]
    assert np.all(pos(faulty, COL) == where) and np.all(faulty.pitch[:, COL] == where)  # stuck
    assert pos(nominal, COL)[-1] - HOVER.controls[COL] == pytest.approx(0.3 * half_range(COL), rel=1e-3)
    at = fly(hovering(fault="fault actuator_stuck channel=col at=0.5"), 0.2, up)
    lo, hi = LIMITS[COL]
    assert np.all(at.pitch[:, COL] == lo + 0.75 * (hi - lo))  # stuck at the given command


def test_a_servo_freed_from_a_stuck_at_fault_moves_on_from_where_it_was_stuck():
    af = hovering(fault="fault actuator_stuck channel=col at=0.5")
    stuck = fly(af, 0.1)
    af.command_fault("fault clear target=all")
    freed = fly(af, 0.1)
    pitch = np.concatenate([stuck.pitch[:, COL], freed.pitch[:, COL]])
    slew = PHYSICAL.limits.rate_cyc_rad_s * STEP_S
    assert np.max(np.abs(np.diff(pitch))) <= slew * (1 + 1e-9)


def test_actuator_bias_shifts_the_servo_position_by_bias_times_half_range():
    nominal = fly(hovering(), 1.0)
    af = hovering(fault="fault actuator_bias channel=lat bias=0.1")
    faulty = fly(af, 1.0)
    assert af.faults_mask() == 1 << BITS["actuator_bias.lat"]
    shift = pos(faulty, LAT) - pos(nominal, LAT)
    assert shift[-1] == pytest.approx(0.1 * half_range(LAT), rel=1e-6)  # settled servo


def test_actuator_rate_limit_limits_the_servo_slew():
    full = with_channel(LON, 1.0)  # a step to the end of the range
    rate = 0.2
    nominal = fly(hovering(), 0.5, full)
    faulty = fly(hovering(fault=f"fault actuator_rate_limit channel=lon rate_rad_s={rate}"), 0.5, full)
    slew_nominal = np.max(np.abs(np.diff(pos(nominal, LON)))) / STEP_S
    slew_faulty = np.max(np.abs(np.diff(pos(faulty, LON)))) / STEP_S
    assert slew_nominal > 2.0 * rate
    assert slew_faulty <= rate * (1 + 1e-9)
    assert slew_faulty >= 0.99 * rate  # it slews at the limit
    assert pos(faulty, LON)[-1] < pos(nominal, LON)[-1]


def test_engine_power_loss_makes_the_rotor_speed_droop():
    nominal = fly(hovering(), 1.0)
    af = hovering(fault="fault engine_power factor=0.3")
    faulty = fly(af, 1.0)
    assert af.faults_mask() == 1 << BITS["engine_power"]
    assert faulty.throttle[-1] == 1.0 and nominal.throttle[-1] < 1.0  # out of throttle authority
    assert faulty.x[-1, OMEGA] < nominal.x[-1, OMEGA] - 0.05 * XCELL_60.omega_nom
    assert np.all(np.diff(faulty.x[200:, OMEGA]) < 0)  # still drooping


def test_tail_rotor_loss_makes_it_yaw():
    nominal = fly(hovering(), 1.0)
    faulty = fly(hovering(fault="fault tail_rotor factor=0"), 1.0)
    assert abs(nominal.x[-1, R]) < 0.05
    assert abs(faulty.x[-1, R]) > 1.0  # spinning up about the mast
    assert abs(faulty.x[-1, PSI] - nominal.x[-1, PSI]) > 0.5


def test_payload_increases_mass_so_it_sinks_at_the_same_collective():
    nominal = fly(hovering(), 0.5)
    af = hovering(fault="fault payload mass_kg=1.0 position_body_m=[0, 0, 0]")
    faulty = fly(af, 0.5)
    m = XCELL_60.m
    assert af.model.mass_kg == pytest.approx(m + 1.0)
    sink = faulty.x[-1, ZD] - nominal.x[-1, ZD]
    rigid = 0.5 * XCELL_60.g * 1.0 / (m + 1.0) * 0.5 ** 2  # same thrust, more weight
    # the descent's extra inflow gives back some thrust: less than the rigid estimate
    assert 0.5 * rigid < sink < 1.05 * rigid


def test_cg_shift_pitches_and_rolls_it_towards_the_shift():
    """The thrust acts at the hub: with the c.g. moved forward it pulls the nose down (theta
    falls); moved to starboard it rolls right (phi grows)."""
    nominal = fly(hovering(), 0.5)
    fwd = fly(hovering(fault="fault cg_shift offset_body_m=[0.05, 0, 0]"), 0.5)
    right = fly(hovering(fault="fault cg_shift offset_body_m=[0, 0.05, 0]"), 0.5)
    assert fwd.x[-1, THETA] - nominal.x[-1, THETA] < -0.05
    assert right.x[-1, PHI] - nominal.x[-1, PHI] > 0.05


def test_gps_loss_gives_no_fix():
    nominal = fly(hovering(), 1.0)
    faulty = fly(hovering(fault="fault gps_loss"), 1.0)
    assert len(faulty.gps) == len(nominal.gps) >= 4
    assert all(f.fix_type >= 3 for f in nominal.gps)
    assert all(f.fix_type < 2 for f in faulty.gps)


def test_gyro_bias_jump_shifts_the_gyro_output_by_the_bias():
    bias = np.array([0.01, -0.02, 0.005])
    nominal = fly(hovering(seed=4), 0.5)
    faulty = fly(hovering(seed=4, fault="fault gyro_bias_jump bias_rad_s=[0.01, -0.02, 0.005]"), 0.5)
    assert np.array_equal(faulty.x, nominal.x)  # a sensor fault: the physics is untouched
    q = ImuConfig().gyro_resolution_rad_s
    shift = faulty.imu[:, 3:] - nominal.imu[:, 3:]
    assert np.all(np.abs(shift - bias) <= q * (1 + 1e-6))  # per sample, within quantisation
    assert np.array_equal(faulty.imu[:, :3], nominal.imu[:, :3])  # the accelerometer is not hit


def test_throttle_channel_faults_act_on_the_engine_command():
    af = hovering(fault="fault actuator_bias channel=thr bias=-0.5")
    fly(af, 0.01)
    assert af.last_cmd[THR] == pytest.approx(HOVER_HIL[THR] - 0.5)
    af = hovering(fault="fault actuator_stuck channel=thr at=0.2")
    fly(af, 0.01)
    assert af.last_cmd[THR] == pytest.approx(0.2)


def test_clear_restores_the_nominal_airframe():
    af = hovering(fault="fault actuator_bias channel=lat bias=0.2")
    af.command_fault("fault gyro_bias_jump bias_rad_s=[0.01, 0, 0]")
    af.command_fault("fault gps_loss")
    af.command_fault("fault engine_power factor=0.3")
    faulty = fly(af, 0.5)
    assert af.faults_mask() == (1 << BITS["actuator_bias.lat"]) | (1 << BITS["gyro_bias_jump"]) | (
        1 << BITS["gps_loss"]) | (1 << BITS["engine_power"])
    assert all(f.fix_type < 2 for f in faulty.gps)
    af.command_fault("fault clear target=all")
    after = fly(af, 1.0)
    assert af.faults_mask() == 0
    assert af.model.faults == NO_FAULTS
    assert af.sensors.imu.gyro_fault_bias_rad_s == (0.0, 0.0, 0.0)
    assert after.gps and all(f.fix_type >= 3 for f in after.gps)
    assert pos(after, LAT)[-1] == pytest.approx(HOVER.controls[LAT], abs=1e-6)  # bias gone
    assert after.throttle[-1] < 1.0  # the governor has authority again


def _active_steps(t_s: float, duration_s: float) -> list[int]:
    """time_usec of the steps a scheduled tail_rotor fault is active in."""
    sc = parse_scenario(f'[[fault]]\nt = {t_s!r}\nkind = "tail_rotor"\nfactor = 0.5\n'
                        f'duration = {duration_s!r}\n')
    af = hovering(scenario=sc)
    bit = 1 << BITS["tail_rotor"]
    active = []
    for _ in range(round((t_s + 2 * duration_s) / STEP_S)):
        af.sense()
        mask = af.faults_mask()
        assert mask in (0, bit)
        if mask:
            active.append(af.time_usec)
        af.advance(HOVER_HIL, True)
    return active


def test_scheduled_fault_is_active_exactly_over_its_interval():
    active = _active_steps(0.25, 0.125)  # times exact in binary
    assert active == list(range(250_000, 375_000, round(STEP_S * 1e6)))


def test_scheduled_fault_duration_is_exact_for_decimal_times():
    active = _active_steps(0.1, 0.05)
    assert active == list(range(100_000, 150_000, round(STEP_S * 1e6)))


def test_hover_trim_controls_map_back_to_the_trimmed_blade_pitch():
    af = hovering()
    cmd = af.command_from_controls(HOVER_HIL, True)
    for ch in range(4):
        assert cmd[ch] == pytest.approx(HOVER.controls[ch], abs=1e-12)
    assert cmd[THR] == HOVER.engine_command
    assert af.command_from_controls(HOVER_HIL, False)[THR] == 0.0  # disarmed: engine off
    assert math.isclose(af.command_from_controls((1, 1, 1, 1, 1), True)[COL], LIMITS[COL][1])
