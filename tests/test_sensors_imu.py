"""IMU model: noise, bias, quantisation, specific force, faults, suspension, vibration.

Statistical checks use 5-sigma bounds computed from the sample size (std of a sample
standard deviation of N normals ~ sigma / sqrt(2 N); of a mean ~ sigma / sqrt(N)).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from sitl.sensors import Imu, ImuConfig, isolator_coefficients
from sitl.sensors.config import G0_M_S2

DT = 1.0 / 400.0


def run(imu: Imu, n: int, p=0.0, q=0.0, r=0.0, fx=0.0, fy=0.0, fz=0.0, omega=0.0) -> np.ndarray:
    """n samples at constant truth; columns ax ay az gx gy gz."""
    s = imu.sample
    return np.array([s(k * DT, p, q, r, fx, fy, fz, omega) for k in range(n)])


def noise_only(**kw) -> ImuConfig:
    """Default white noise and quantisation, no bias or scale error."""
    return replace(
        ImuConfig(), gyro_turn_on_bias_std_rad_s=0.0, gyro_bias_rw_rad_s_rts=0.0,
        gyro_scale_error_std=0.0, accel_turn_on_bias_std_m_s2=0.0, accel_bias_rw_m_s2_rts=0.0,
        accel_scale_error_std=0.0, **kw,
    )


def test_white_noise_std_matches_density_times_sqrt_rate() -> None:
    cfg = noise_only()
    n = 40_000
    out = run(Imu(cfg, 11), n, p=0.1, q=-0.2, r=0.05, fx=0.3, fy=-0.1, fz=-9.81)
    truth = np.array([0.3, -0.1, -9.81, 0.1, -0.2, 0.05])
    err = out - truth
    sg = cfg.gyro_noise_density_rad_s_rthz * math.sqrt(cfg.rate_hz)
    sa = cfg.accel_noise_density_m_s2_rthz * math.sqrt(cfg.rate_hz)
    # quantisation adds q^2 / 12 of variance (noise >> step, so it dithers)
    exp_g = math.sqrt(sg**2 + cfg.gyro_resolution_rad_s**2 / 12.0)
    exp_a = math.sqrt(sa**2 + cfg.accel_resolution_m_s2**2 / 12.0)
    tol = 5.0 / math.sqrt(2.0 * n)
    for k in range(3):
        assert np.std(err[:, k]) == pytest.approx(exp_a, rel=tol)
        assert np.std(err[:, 3 + k]) == pytest.approx(exp_g, rel=tol)
        assert abs(np.mean(err[:, k])) < 5.0 * exp_a / math.sqrt(n)
        assert abs(np.mean(err[:, 3 + k])) < 5.0 * exp_g / math.sqrt(n)
    # axes independent
    c = np.corrcoef(err.T)
    assert np.max(np.abs(c - np.eye(6))) < 5.0 / math.sqrt(n)


def test_turn_on_bias_and_scale_error_spread_matches_config() -> None:
    cfg = ImuConfig()
    m = 1500
    imus = [Imu(cfg, seed) for seed in range(m)]
    gb = np.array([i.gyro_turn_on_bias_rad_s for i in imus])
    ab = np.array([i.accel_turn_on_bias_m_s2 for i in imus])
    gs = np.array([i.gyro_scale_error for i in imus])
    tol = 5.0 / math.sqrt(2.0 * m)
    for k in range(3):
        assert np.std(gb[:, k]) == pytest.approx(cfg.gyro_turn_on_bias_std_rad_s, rel=tol)
        assert np.std(ab[:, k]) == pytest.approx(cfg.accel_turn_on_bias_std_m_s2, rel=tol)
        assert np.std(gs[:, k]) == pytest.approx(cfg.gyro_scale_error_std, rel=tol)


def test_output_mean_is_scaled_truth_plus_turn_on_bias() -> None:
    cfg = replace(ImuConfig(), gyro_bias_rw_rad_s_rts=0.0, accel_bias_rw_m_s2_rts=0.0)
    imu = Imu(cfg, 5)
    n = 20_000
    truth = np.array([1.0, -2.0, -9.81, 0.5, -0.3, 1.2])
    out = run(imu, n, p=0.5, q=-0.3, r=1.2, fx=1.0, fy=-2.0, fz=-9.81)
    gain = 1.0 + np.array(imu.accel_scale_error + imu.gyro_scale_error)
    bias = np.array(imu.accel_turn_on_bias_m_s2 + imu.gyro_turn_on_bias_rad_s)
    expected = truth * gain + bias
    sg = cfg.gyro_noise_density_rad_s_rthz * math.sqrt(cfg.rate_hz)
    sa = cfg.accel_noise_density_m_s2_rthz * math.sqrt(cfg.rate_hz)
    sig = np.array([sa] * 3 + [sg] * 3)
    assert np.all(np.abs(out.mean(axis=0) - expected) < 5.0 * sig / math.sqrt(n))
    assert np.any(np.abs(bias) > 10.0 * sig / math.sqrt(n))  # the bias is really there


def test_bias_random_walk_increments_match_density() -> None:
    cfg = replace(
        ImuConfig.ideal(), gyro_bias_rw_rad_s_rts=1e-3, accel_bias_rw_m_s2_rts=2e-3
    )
    imu = Imu(cfg, 8)
    n = 20_000
    out = run(imu, n, p=0.2, fz=-9.81)
    err = out - np.array([0.0, 0.0, -9.81, 0.2, 0.0, 0.0])
    # with no white noise the error is the bias itself, and it is what the IMU reports
    assert err[-1, 3:] == pytest.approx(imu.gyro_bias_rad_s, abs=1e-12)
    assert err[-1, :3] == pytest.approx(imu.accel_bias_m_s2, abs=1e-12)
    inc = np.diff(err, axis=0)
    tol = 5.0 / math.sqrt(2.0 * (n - 1))
    for k in range(3):
        assert np.std(inc[:, 3 + k]) == pytest.approx(1e-3 * math.sqrt(DT), rel=tol)
        assert np.std(inc[:, k]) == pytest.approx(2e-3 * math.sqrt(DT), rel=tol)
        lag1 = np.corrcoef(inc[:-1, 3 + k], inc[1:, 3 + k])[0, 1]
        assert abs(lag1) < 5.0 / math.sqrt(n)  # a walk: independent increments


def test_quantisation_steps_are_the_thesis_resolution() -> None:
    cfg = ImuConfig.ideal(gyro_resolution_rad_s=math.radians(0.0027), accel_resolution_m_s2=0.002 * G0_M_S2)
    imu = Imu(cfg, 0)
    qg, qa = cfg.gyro_resolution_rad_s, cfg.accel_resolution_m_s2
    ramp = np.linspace(0.0, 20.0, 2001)
    out = np.array([imu.sample(k * DT, x * qg, 0.0, 0.0, x * qa, 0.0, 0.0) for k, x in enumerate(ramp)])
    for col, q in ((3, qg), (0, qa)):
        levels = out[:, col] / q
        assert np.allclose(levels, np.round(levels), atol=1e-9)
        steps = np.diff(np.unique(np.round(levels)))
        assert np.all(steps == 1.0)
        assert len(np.unique(np.round(levels))) == 21
        assert np.max(np.abs(out[:, col] - ramp * q)) <= 0.5 * q + 1e-15


def test_helicopter_resting_on_ground_reads_minus_g_on_z() -> None:
    # ideal: exactly -g quantised
    imu = Imu(ImuConfig.ideal(accel_resolution_m_s2=0.002 * G0_M_S2), 0)
    ax, ay, az, gx, gy, gz = imu.sample(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, -9.81)
    assert (ax, ay, gx, gy, gz) == (0.0, 0.0, 0.0, 0.0, 0.0)
    assert abs(az + 9.81) <= 0.001 * G0_M_S2
    # default (realistic) sensor: within its configured bias and scale-error spread
    cfg = ImuConfig()
    spread = 5.0 * math.hypot(cfg.accel_turn_on_bias_std_m_s2, 9.81 * cfg.accel_scale_error_std)
    for seed in range(20):
        out = run(Imu(cfg, seed), 400, fz=-9.81)
        m = out.mean(axis=0)
        assert abs(m[2] + 9.81) < spread
        assert abs(m[0]) < spread and abs(m[1]) < spread


def test_gyro_bias_jump_applies_from_now_on_and_accumulates() -> None:
    imu = Imu(ImuConfig.ideal(), 0)
    before = imu.sample(0.0, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0)
    assert before[3:] == pytest.approx((0.1, 0.2, 0.3))
    imu.add_gyro_bias_jump(0.05, -0.1, 0.02)
    after = imu.sample(DT, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0)
    assert after[3:] == pytest.approx((0.15, 0.1, 0.32))
    imu.add_gyro_bias_jump(0.05, 0.0, 0.0)
    assert imu.sample(2 * DT, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0)[3] == pytest.approx(0.2)
    assert imu.gyro_fault_bias_rad_s == pytest.approx((0.1, -0.1, 0.02))
    imu.set_gyro_fault_bias(0.0, 0.0, 0.0)
    assert imu.sample(3 * DT, 0.1, 0.2, 0.3, 0.0, 0.0, 0.0)[3:] == pytest.approx((0.1, 0.2, 0.3))
    assert after[:3] == before[:3]  # accelerometer untouched
    imu.set_accel_fault_bias(0.0, 0.0, 1.5)
    assert imu.sample(4 * DT, 0.0, 0.0, 0.0, 0.0, 0.0, -9.81)[2] == pytest.approx(-8.31)


def test_saturation_at_full_scale() -> None:
    imu = Imu(ImuConfig.ideal(gyro_range_rad_s=5.0, accel_range_m_s2=50.0), 0)
    ax, ay, az, gx, gy, gz = imu.sample(0.0, 9.0, -9.0, 1.0, 80.0, -80.0, 3.0)
    assert (ax, ay, az, gx, gy, gz) == (50.0, -50.0, 3.0, 5.0, -5.0, 1.0)


def _steady_gain(imu: Imu, f_hz: float, axis: int, settle_s: float = 2.5) -> float:
    """Amplitude ratio of the gyro output to a unit sine on all three rates."""
    w = 2.0 * math.pi * f_hz
    n = int((settle_s + 1.0) / DT)
    m = int(1.0 / DT)
    t = np.arange(n) * DT
    u = np.sin(w * t)
    y = np.array([imu.sample(t[k], u[k], u[k], u[k], 0.0, 0.0, 0.0)[3 + axis] for k in range(n)])
    a = np.column_stack([np.sin(w * t[-m:]), np.cos(w * t[-m:])])
    c, *_ = np.linalg.lstsq(a, y[-m:], rcond=None)
    return math.hypot(c[0], c[1])


def test_suspension_dc_gain_is_one() -> None:
    cfg = ImuConfig.ideal(suspension_enabled=True)
    for f in cfg.suspension_freq_hz:
        a11, a12, a21, a22, b1, b2 = isolator_coefficients(f, cfg.suspension_zeta, DT)
        # fixed point of the recursion for a constant input u is y = u, y_dot = 0
        assert a11 + b1 == pytest.approx(1.0, abs=1e-12)
        assert a21 + b2 == pytest.approx(0.0, abs=1e-9)
    imu = Imu(cfg, 0)
    imu.sample(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    out = [imu.sample(k * DT, 0.3, -0.2, 0.1, 0.0, 0.0, 0.0) for k in range(1, 2000)]
    assert out[-1][3:] == pytest.approx((0.3, -0.2, 0.1), abs=1e-6)
    # lightly damped: the step overshoots by exp(-pi zeta / sqrt(1 - zeta^2)) ~ 85 %. The
    # samples are exact points of the continuous response, so the sampled peak misses the true
    # one by at most (w dt)^2 / 8 of the 1.85 peak value: ~1 % of the overshoot at 12.5 Hz.
    peak = max(o[3] for o in out)
    z = cfg.suspension_zeta
    assert peak / 0.3 - 1.0 == pytest.approx(math.exp(-math.pi * z / math.sqrt(1 - z * z)), rel=0.02)


def test_suspension_resonates_at_its_natural_frequency() -> None:
    cfg = ImuConfig.ideal(suspension_enabled=True)
    z = cfg.suspension_zeta
    freqs = np.arange(8.0, 13.6, 0.1)
    gains = np.array([[_steady_gain(Imu(cfg, 0), f, ax) for ax in range(3)] for f in freqs])
    for ax, fs in enumerate(cfg.suspension_freq_hz):
        f_peak = freqs[np.argmax(gains[:, ax])]
        assert abs(f_peak - fs * math.sqrt(1 - 2 * z * z)) <= 0.1 + 1e-9  # sweep step
        # exact ZOH discretisation: continuous |G(jw)| times the hold's sinc(w dt / 2)
        for f, g in zip(freqs, gains[:, ax], strict=True):
            ws, w = 2 * math.pi * fs, 2 * math.pi * f
            g_c = ws**2 / abs(complex(ws**2 - w**2, 2 * z * ws * w))
            x = w * DT / 2
            assert g == pytest.approx(g_c * math.sin(x) / x, rel=2e-3)
    assert gains.max() > 0.9 / (2 * z)  # ~10x amplification at resonance


def test_suspension_is_off_by_default_and_passes_rates_through() -> None:
    assert ImuConfig().suspension_enabled is False
    imu = Imu(ImuConfig.ideal(), 0)
    assert _steady_gain(imu, 9.0, 1) == pytest.approx(1.0, abs=1e-9)


def test_rotor_vibration_appears_at_omega_and_two_omega() -> None:
    omega = 167.0  # rad/s, 26.6 Hz; blade pass 53.2 Hz
    cfg = ImuConfig.ideal(accel_vib_1p_m_s2=(0.0, 0.0, 0.4), accel_vib_2p_m_s2=(0.0, 0.0, 1.0))
    n = 4000
    out = run(Imu(cfg, 0), n, fz=-9.81, omega=omega)
    t = np.arange(n) * DT
    y = out[:, 2] + 9.81
    ws = (omega, 2 * omega, 3 * omega)
    a = np.column_stack([f(w * t) for w in ws for f in (np.sin, np.cos)] + [np.ones(n)])
    c, *_ = np.linalg.lstsq(a, y, rcond=None)
    for k, amp in enumerate((0.4, 1.0, 0.0)):
        assert math.hypot(c[2 * k], c[2 * k + 1]) == pytest.approx(amp, abs=1e-9)
    assert c[-1] == pytest.approx(0.0, abs=1e-9)
    assert run(Imu(ImuConfig.ideal(), 0), 10, fz=-9.81, omega=omega)[:, 2] == pytest.approx(-9.81)


def test_same_seed_same_samples_and_block_boundaries_are_seamless() -> None:
    a = run(Imu(ImuConfig(), 42), 5000, p=0.1, fz=-9.81)
    b = run(Imu(ImuConfig(), 42), 5000, p=0.1, fz=-9.81)
    c = run(Imu(replace(ImuConfig(), block_len=7), 42), 5000, p=0.1, fz=-9.81)
    d = run(Imu(ImuConfig(), 43), 5000, p=0.1, fz=-9.81)
    assert np.array_equal(a, b)
    assert np.allclose(a, c, atol=1e-12)  # block size is a speed knob only
    assert not np.array_equal(a, d)


def test_multiplicative_noise_scales_with_the_signal() -> None:
    cfg = ImuConfig.ideal(gyro_mult_noise_std=0.05)
    n = 20_000
    for rate in (0.5, 2.0):
        out = run(Imu(cfg, 1), n, p=rate)
        assert np.std(out[:, 3]) == pytest.approx(0.05 * rate, rel=5.0 / math.sqrt(2 * n))
    assert np.all(run(Imu(cfg, 1), 100)[:, 3] == 0.0)
