"""Navigation EKF against synthetic trajectories with the brief's small-UAV MEMS sensor figures.

Truth and sensors come from tests/nav_synth.py (seeded generators). The filter is configured
with its defaults, which are the same sensor figures; only the magnetic reference field is set
to the one the synthetic magnetometer uses.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot.navigation import (
    EKF_GPS_GLITCHING,
    EKF_POS_HORIZ_ABS,
    NavConfig,
    NavFilter,
    ekf_status_flags,
    strapdown_step,
)

try:  # tests/ on sys.path (rootdir-relative imports) or tests as a package
    import nav_synth as ns
except ImportError:  # pragma: no cover
    from tests import nav_synth as ns

SPEC = ns.SensorSpec()
DEG = math.pi / 180.0
HEADINGS = (0.3, 2.0, -2.5, 4.0)


def nav_config(**kw) -> NavConfig:
    return NavConfig(mag_declination_rad=SPEC.mag_declination_rad,
                     mag_inclination_rad=SPEC.mag_inclination_rad,
                     mag_field_gauss=SPEC.mag_field_gauss, **kw)


def rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x))))


def stationary_run(seed: int, heading_rad: float, duration_s: float = 6.0,
                   spec: ns.SensorSpec = SPEC, **run_kw):
    truth = ns.build_truth(ns.stationary_plan(duration_s, heading_rad))
    sens = ns.make_sensors(truth, np.random.default_rng(seed), spec)
    run = ns.run_filter(NavFilter(nav_config()), truth, sens, **run_kw)
    return truth, sens, run


@pytest.fixture(scope="module")
def manoeuvre():
    truth = ns.build_truth(ns.manoeuvre_plan())
    sens = ns.make_sensors(truth, np.random.default_rng(7), SPEC)
    run = ns.run_filter(NavFilter(nav_config()), truth, sens)
    return truth, sens, run


# ------------------------------------------------------------------ strapdown


def test_strapdown_integrates_a_constant_yaw_rate_to_the_exact_heading():
    q = (1.0, 0.0, 0.0, 0.0)
    state = q + (0.0,) * 6
    dt, rate = 1.0 / 400.0, 0.7
    for _ in range(400):
        out = strapdown_step(*state, 0.0, 0.0, rate, 0.0, 0.0, -9.81, dt, 9.81)
        state = out[:10]
    psi = 2.0 * math.atan2(state[3], state[0])
    assert psi == pytest.approx(rate * 1.0, abs=1e-9)
    # hovering: the specific force cancels gravity, the vehicle stays put
    assert max(abs(v) for v in state[4:10]) < 1e-9


def test_strapdown_free_fall_follows_g_t_and_half_g_t_squared():
    state = (1.0, 0.0, 0.0, 0.0) + (0.0,) * 6
    dt = 1.0 / 400.0
    for _ in range(800):
        state = strapdown_step(*state, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, dt, 9.81)[:10]
    assert state[6] == pytest.approx(9.81 * 2.0, rel=1e-12)
    assert state[9] == pytest.approx(0.5 * 9.81 * 4.0, rel=1e-12)


# ------------------------------------------------------------------ alignment


@pytest.mark.parametrize("seed,heading", list(enumerate(HEADINGS)))
def test_static_alignment_is_level_within_1_deg(seed, heading):
    truth, _, run = stationary_run(seed, heading)
    assert run.aligned[-1]
    k = int(np.argmax(run.aligned))
    err = ns.quat_to_euler(run.q[k:]) - truth.euler[k:]
    assert np.max(np.abs(err[:, :2])) < 1.0 * DEG


@pytest.mark.parametrize("seed,heading", list(enumerate(HEADINGS)))
def test_static_alignment_heading_within_1_deg_when_accel_bias_is_observable(seed, heading):
    """With the accelerometer bias along gravity (observable at rest) the heading from the
    tilt-compensated field is within 1 deg; gyro bias, all noise as in the brief."""
    spec = ns.SensorSpec(accel_bias_body=(0.0, 0.0, 0.1))
    truth, _, run = stationary_run(seed, heading, spec=spec)
    k = int(np.argmax(run.aligned))
    err = ns.wrap_pi(ns.quat_to_euler(run.q[k:])[:, 2] - truth.euler[k:, 2])
    assert np.max(np.abs(err)) < 1.0 * DEG


@pytest.mark.parametrize("seed,heading", list(enumerate(HEADINGS)))
def test_static_heading_error_is_only_the_unobservable_accel_bias_coupling(seed, heading):
    """At rest a horizontal accelerometer bias b tilts the level by b/g and, through the dip I,
    the heading by tan(I) times that; nothing at rest can separate them. The alignment error
    equals that prediction, and the reported attitude sigma covers the error."""
    truth, sens, run = stationary_run(seed + 10, heading)
    k = int(np.argmax(run.aligned))
    r_bn = truth.dcm_ned_to_body[k].T
    down_b = r_bn.T @ np.array([0.0, 0.0, 1.0])
    b_h = sens.accel_bias - down_b * (down_b @ sens.accel_bias)
    rb = r_bn @ b_h
    tilt = np.array([rb[1], -rb[0]]) / ns.G
    dip, dec = SPEC.mag_inclination_rad, SPEC.mag_declination_rad
    predicted = np.array([tilt[0], tilt[1],
                          math.tan(dip) * (math.cos(dec) * tilt[0] + math.sin(dec) * tilt[1])])
    err = ns.euler_errors_rad(truth.q[k:k + 1], run.q[k:k + 1])[0]
    assert np.max(np.abs(err - predicted)) < 0.3 * DEG
    sd = run.att_std[np.searchsorted(run.sol_idx, k)]
    assert np.all(np.abs(err) < 3.0 * sd)


def test_filter_reports_not_aligned_until_converged():
    truth, _, run = stationary_run(3, 1.0, status_times=(1.0, 5.0))
    early, late = run.statuses[1.0], run.statuses[5.0]
    assert not early.initialised and not early.aligned and not early.healthy
    assert "not_aligned" in early.reasons
    assert late.aligned and late.healthy and late.reasons == ()
    # aligned only after the alignment window plus convergence, never before
    first = truth.t[int(np.argmax(run.aligned))]
    assert NavConfig().align_time_s < first < 5.0


def test_alignment_window_restarts_while_the_vehicle_moves():
    plan = ns.Plan(duration_s=10.0, course0_rad=1.0,
                   course_rate=(ns.Ramp(0.5, 1.0, 0.6), ns.Ramp(1.5, 1.0, -0.6)))
    truth = ns.build_truth(plan)
    sens = ns.make_sensors(truth, np.random.default_rng(4), SPEC)
    run = ns.run_filter(NavFilter(nav_config()), truth, sens)
    assert run.final_status.align_restarts >= 1
    assert not run.aligned[truth.t < 2.5 + NavConfig().align_time_s].any()
    assert run.aligned[-1]
    err = ns.quat_to_euler(run.q[-1:]) - truth.euler[-1:]
    assert np.max(np.abs(err[0, :2])) < 1.0 * DEG


def test_magnetometer_noise_does_not_pull_the_tilt():
    """Perfect IMU, noisy aiding: the heading-only mag update must leave the (exact) level
    alone. A gain built from the noisy sample itself biased the tilt by degrees."""
    spec = ns.SensorSpec(gyro_noise_rad_s=0.0, accel_noise_m_s2=0.0, gyro_bias_rad_s=0.0,
                         accel_bias_m_s2=0.0)
    truth, _, run = stationary_run(5, 0.3, duration_s=12.0, spec=spec)
    k = int(np.argmax(run.aligned))
    err = ns.euler_errors_rad(truth.q[k:], run.q[k:])
    assert np.max(np.abs(err[:, :2])) < 0.2 * DEG


# ------------------------------------------------------------------ manoeuvres


def test_manoeuvre_attitude_rms_below_1_deg(manoeuvre):
    truth, _, run = manoeuvre
    m = truth.t >= 10.0
    err = ns.attitude_error_rad(truth.q[m], run.q[m])
    assert rms(err) < 1.0 * DEG
    # and every leg separately: accelerate/climb, turn, decelerate, hover yaw turn
    for a, b in ((10.0, 20.0), (20.0, 30.0), (30.0, 42.0), (42.0, 50.0)):
        leg = (truth.t >= a) & (truth.t < b)
        assert rms(ns.attitude_error_rad(truth.q[leg], run.q[leg])) < 1.0 * DEG


def test_manoeuvre_position_rms_below_1_m_and_velocity_rms_below_0_2_m_s(manoeuvre):
    truth, _, run = manoeuvre
    m = truth.t >= 10.0
    assert rms(np.linalg.norm(run.pos[m] - truth.pos_ned[m], axis=1)) < 1.0
    assert rms(np.linalg.norm(run.vel[m] - truth.vel_ned[m], axis=1)) < 0.2


def test_manoeuvre_keeps_the_filter_healthy_with_few_rejections(manoeuvre):
    _, _, run = manoeuvre
    st = run.final_status
    assert st.healthy and st.reasons == ()
    assert st.gps.rejected <= 2
    # 0.999 gates: of ~5000 mag and ~2500 baro samples only a handful fail
    assert st.mag.rejected < 0.005 * st.mag.fused
    assert st.baro.rejected < 0.005 * st.baro.fused


def test_reported_covariance_matches_the_actual_errors(manoeuvre):
    truth, _, run = manoeuvre
    k = run.sol_idx
    m = truth.t[k] >= 5.0
    for err, sd in ((run.pos[k] - truth.pos_ned[k], run.pos_std),
                    (run.vel[k] - truth.vel_ned[k], run.vel_std),
                    (ns.euler_errors_rad(truth.q[k], run.q[k]), run.att_std)):
        z = err[m] / sd[m]
        assert np.all(np.mean(np.abs(z) > 3.0, axis=0) < 0.01)
        assert np.all(np.sqrt(np.mean(z * z, axis=0)) < 1.5)


def test_gyro_bias_converges_from_a_zero_initial_estimate():
    truth = ns.build_truth(ns.manoeuvre_plan())
    sens = ns.make_sensors(truth, np.random.default_rng(8), SPEC)
    run = ns.run_filter(NavFilter(nav_config(gyro_bias_from_rest=False)), truth, sens)
    ts = truth.t[run.sol_idx]
    bias = np.linalg.norm(sens.gyro_bias)
    assert np.linalg.norm(run.gyro_bias[0] - sens.gyro_bias) == pytest.approx(bias)
    for t_check in (10.0, 50.0):
        i = min(np.searchsorted(ts, t_check), len(ts) - 1)
        assert np.linalg.norm(run.gyro_bias[i] - sens.gyro_bias) < 0.1 * bias
    # the horizontal accelerometer bias only becomes observable once the vehicle turns
    err_end = np.linalg.norm(run.accel_bias[-1] - sens.accel_bias)
    assert err_end < 0.3 * np.linalg.norm(sens.accel_bias)


def test_baro_datum_is_calibrated_by_gps_heights(manoeuvre):
    _, _, run = manoeuvre
    s = run.nav.solution()
    assert abs(s.baro_datum_m - SPEC.baro_alt0_m) < 3.0 * s.baro_datum_std_m
    assert s.baro_datum_std_m < 0.5 * SPEC.gps_v_std_m


# ------------------------------------------------------------------ GPS latency


def test_delayed_gps_fusion_beats_treating_the_fix_as_current(manoeuvre):
    truth, sens, delayed = manoeuvre
    as_current = ns.run_filter(NavFilter(nav_config()), truth, sens, reported_latency_s=0.0)
    m = truth.t >= 10.0
    e_delayed = rms(np.linalg.norm(delayed.pos[m] - truth.pos_ned[m], axis=1))
    e_current = rms(np.linalg.norm(as_current.pos[m] - truth.pos_ned[m], axis=1))
    assert e_delayed < 1.0
    assert e_delayed < 0.5 * e_current


def test_gps_older_than_the_fusion_horizon_is_counted_late_and_stays_bounded(manoeuvre):
    truth, sens, _ = manoeuvre
    nav = NavFilter(nav_config(fusion_delay_s=0.05))  # shorter than the 0.1 s GPS latency
    run = ns.run_filter(nav, truth, sens)
    st = run.final_status
    assert st.gps.late == st.gps.fused + st.gps.rejected > 0
    m = truth.t >= 10.0
    assert rms(np.linalg.norm(run.pos[m] - truth.pos_ned[m], axis=1)) < 1.0


# ------------------------------------------------------------------ gates and health


def test_gps_outlier_is_rejected_counted_and_ignored(manoeuvre):
    truth, sens, baseline = manoeuvre
    j = int(np.searchsorted(truth.t[sens.gps_idx], 25.0))  # in the middle of the turn
    bad = sens.gps_pos[j] + np.array([25.0, -10.0, 5.0])
    t_rx = float(truth.t[sens.gps_idx[j]])
    run = ns.run_filter(NavFilter(nav_config()), truth, sens, gps_overrides={j: bad},
                        status_times=(t_rx + 0.05,))
    assert run.final_status.gps.rejected == baseline.final_status.gps.rejected + 1
    assert run.statuses[t_rx + 0.05].pos_horiz_test_ratio > 1.0
    after = truth.t >= t_rx
    assert np.max(np.linalg.norm(run.pos[after] - truth.pos_ned[after], axis=1)) < 1.0
    assert run.final_status.healthy


def test_gps_timeout_makes_the_filter_unhealthy_with_reason():
    _, _, run = stationary_run(6, 0.5, duration_s=16.0, gps_stop_s=12.0,
                               status_times=(11.9, 13.5))
    before, after = run.statuses[11.9], run.statuses[13.5]
    assert before.healthy and before.reasons == ()
    assert not after.healthy and "gps_timeout" in after.reasons
    assert ekf_status_flags(before) & EKF_POS_HORIZ_ABS
    assert not ekf_status_flags(after) & EKF_POS_HORIZ_ABS
    # without GPS the horizontal position uncertainty grows
    assert run.final_status.pos_horiz_std_m > 2.0 * before.pos_horiz_std_m


def test_persistent_gps_jump_is_flagged_then_the_filter_resets_to_gps():
    truth = ns.build_truth(ns.stationary_plan(22.0, 0.5))
    sens = ns.make_sensors(truth, np.random.default_rng(9), SPEC)
    jump = np.array([30.0, 0.0, 0.0])
    over = {j: sens.gps_pos[j] + jump for j, k in enumerate(sens.gps_idx) if truth.t[k] >= 10.0}
    run = ns.run_filter(NavFilter(nav_config()), truth, sens, gps_overrides=over,
                        status_times=(11.5,))
    mid = run.statuses[11.5]
    assert "gps_rejected" in mid.reasons and not mid.healthy
    assert ekf_status_flags(mid) & EKF_GPS_GLITCHING
    st = run.final_status
    assert st.gps_resets == 1
    assert np.linalg.norm(run.pos[-1] - (truth.pos_ned[-1] + jump)) < 2.0
    assert "gps_rejected" not in st.reasons


def test_duplicate_imu_timestamps_are_dropped_and_counted():
    nav = NavFilter(nav_config())
    nav.predict(0.0, (0.0, 0.0, 0.0), (0.0, 0.0, -9.81))
    nav.predict(0.0, (0.0, 0.0, 0.0), (0.0, 0.0, -9.81))
    nav.predict(0.0025, (0.0, 0.0, 0.0), (0.0, 0.0, -9.81))
    st = nav.status()
    assert st.imu_samples == 2 and st.imu_dropped == 1


# ------------------------------------------------------------------ determinism


def test_same_inputs_give_identical_outputs_and_another_seed_differs():
    a = stationary_run(11, 0.8, duration_s=5.0)[2]
    b = stationary_run(11, 0.8, duration_s=5.0)[2]
    c = stationary_run(12, 0.8, duration_s=5.0)[2]
    for x, y in ((a.q, b.q), (a.vel, b.vel), (a.pos, b.pos), (a.accel_bias, b.accel_bias)):
        assert np.array_equal(x, y)
    assert a.final_status == b.final_status
    assert not np.array_equal(a.pos, c.pos)


def test_non_finite_samples_are_dropped_without_poisoning_the_filter():
    _, _, run = stationary_run(13, 0.2, duration_s=4.0)
    nav = run.nav
    t = run.final_status.t_s
    before = nav.solution()
    nav.predict(t + 0.0025, (math.nan, 0.0, 0.0), (0.0, 0.0, -9.81))
    nav.update_gps(t + 0.0025, (math.inf, 0.0, 0.0), (0.0, 0.0, 0.0))
    nav.update_mag(t + 0.0025, (math.nan, 0.1, 0.4))
    nav.update_baro(t + 0.0025, math.nan)
    st = nav.status()
    assert st.imu_dropped == 1
    assert st.gps.rejected == run.final_status.gps.rejected + 1
    assert st.mag.rejected == run.final_status.mag.rejected + 1
    assert st.baro.rejected == run.final_status.baro.rejected + 1
    for k in range(1, 200):  # the filter keeps running on good data
        nav.predict(t + 0.0025 * k, (0.0, 0.0, 0.0), (0.0, 0.0, -9.81))
    assert np.all(np.isfinite(nav.covariance()))
    assert np.all(np.isfinite(nav.solution().pos_ned_m))
    assert before.t_s < nav.solution().t_s


def test_reset_makes_the_filter_equal_to_a_fresh_one():
    truth = ns.build_truth(ns.stationary_plan(5.0, 0.6))
    sens = ns.make_sensors(truth, np.random.default_rng(14), SPEC)
    nav = NavFilter(nav_config())
    first = ns.run_filter(nav, truth, sens)
    nav.reset()
    assert not nav.initialised and not nav.aligned
    again = ns.run_filter(nav, truth, sens)
    assert np.array_equal(first.q, again.q) and np.array_equal(first.pos, again.pos)


def test_covariance_decimation_does_not_change_the_estimate(manoeuvre):
    """The default propagates P every 4th IMU sample; every sample gives the same answer."""
    truth, sens, run4 = manoeuvre
    run1 = ns.run_filter(NavFilter(nav_config(cov_decimation=1)), truth, sens)
    m = truth.t >= 10.0
    assert np.max(np.linalg.norm(run1.pos[m] - run4.pos[m], axis=1)) < 0.05
    assert np.max(ns.attitude_error_rad(run1.q[m], run4.q[m])) < 0.05 * DEG
