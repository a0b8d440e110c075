"""GPS model: latency, noise statistics, Gauss-Markov error, schedule, dropout, HIL_GPS fields."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from sitl.common.geodesy import LocalFrame
from sitl.sensors import GPS_FIX_TYPE_3D_FIX, Gps, GpsConfig

HOME = LocalFrame(42.3601, -71.0942, 20.0)
DT = 1.0 / 400.0


def ned_of(fix) -> tuple[float, float, float]:
    return HOME.lla_to_ned(fix.lat_deg, fix.lon_deg, fix.alt_m)


def test_fix_describes_the_truth_of_latency_ago() -> None:
    cfg = GpsConfig.ideal(latency_s=0.1)
    gps = Gps(HOME, cfg, 0)
    checked = 0
    # accelerating vehicle: n = t^2, e = -3 t, d = -2 t (climbing)
    for k in range(4000):
        t = k * DT
        gps.record_truth(t, t * t, -3.0 * t, -2.0 * t, 2.0 * t, -3.0, -2.0)
        if gps.due(t):
            fix = gps.sample(t)
            td = max(0.0, t - 0.1)
            if t < 0.1:
                continue  # less history than the latency: oldest sample
            n, e, d = ned_of(fix)
            # linear interpolation of t^2 between 400 Hz samples errs by <= dt^2 / 4
            assert n == pytest.approx(td * td, abs=DT * DT / 4 + 1e-7)
            assert e == pytest.approx(-3.0 * td, abs=1e-7)
            assert d == pytest.approx(-2.0 * td, abs=1e-7)
            assert fix.vn_m_s == pytest.approx(2.0 * td, abs=1e-9)
            assert fix.fix_type == GPS_FIX_TYPE_3D_FIX
            assert fix.time_usec == round(t * 1e6)
            checked += 1
    assert checked == 39  # 4 Hz over 10 s, minus the first fix at t = 0


def test_zero_latency_returns_current_truth() -> None:
    gps = Gps(HOME, GpsConfig.ideal(), 0)
    gps.record_truth(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    gps.record_truth(0.5, 5.0, 6.0, -7.0, 1.0, 2.0, 3.0)
    assert ned_of(gps.sample(0.5)) == pytest.approx((5.0, 6.0, -7.0), abs=1e-7)


def test_fixes_are_due_at_4_hz() -> None:
    gps = Gps(HOME, GpsConfig(), 0)
    times = []
    for k in range(4001):
        t = k * DT
        gps.record_truth(t, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        if gps.due(t):
            gps.sample(t)
            times.append(t)
    assert len(times) == 41
    assert np.allclose(np.diff(times), 0.25)


def _errors(cfg: GpsConfig, n_fix: int, seed: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Position (NED m) and velocity errors of n_fix fixes of a vehicle at rest at (10, -5, -30)."""
    gps = Gps(HOME, cfg, seed)
    pos, vel = [], []
    for k in range(n_fix):
        t = k * 0.25
        gps.record_truth(t, 10.0, -5.0, -30.0, 0.0, 0.0, 0.0)
        f = gps.sample(t)
        n, e, d = ned_of(f)
        pos.append((n - 10.0, e + 5.0, d + 30.0))
        vel.append((f.vn_m_s, f.ve_m_s, f.vd_m_s))
    return np.array(pos), np.array(vel)


def test_white_position_and_velocity_noise_match_config() -> None:
    cfg = replace(GpsConfig(), horiz_gm_std_m=0.0, vert_gm_std_m=0.0, latency_s=0.0)
    n = 20_000
    pos, vel = _errors(cfg, n)
    tol = 5.0 / math.sqrt(2 * n)
    for k, s in enumerate((cfg.horiz_white_std_m, cfg.horiz_white_std_m, cfg.vert_white_std_m)):
        assert np.std(pos[:, k]) == pytest.approx(s, rel=tol)
        assert abs(np.mean(pos[:, k])) < 5.0 * s / math.sqrt(n)
    for k, s in enumerate((cfg.horiz_vel_std_m_s, cfg.horiz_vel_std_m_s, cfg.vert_vel_std_m_s)):
        assert np.std(vel[:, k]) == pytest.approx(s, rel=tol)
    assert cfg.vert_white_std_m > cfg.horiz_white_std_m


def test_gauss_markov_error_has_its_std_and_correlation_time() -> None:
    tau = 5.0
    cfg = replace(GpsConfig.ideal(), horiz_gm_std_m=0.4, vert_gm_std_m=0.8, gm_tau_s=tau)
    n = 40_000
    pos, _ = _errors(cfg, n)
    a = math.exp(-0.25 / tau)
    n_eff = n * (1 - a) / (1 + a)  # effective sample size of an AR(1) sequence
    for k, s in enumerate((0.4, 0.4, 0.8)):
        assert np.std(pos[:, k]) == pytest.approx(s, rel=5.0 / math.sqrt(2 * n_eff))
        lag1 = np.corrcoef(pos[:-1, k], pos[1:, k])[0, 1]
        assert lag1 == pytest.approx(a, abs=5.0 * math.sqrt((1 - a * a) / n))


def test_default_horizontal_error_is_half_a_metre_per_axis() -> None:
    cfg = GpsConfig()
    total_h = math.hypot(cfg.horiz_white_std_m, cfg.horiz_gm_std_m)
    total_v = math.hypot(cfg.vert_white_std_m, cfg.vert_gm_std_m)
    assert total_h == pytest.approx(0.5)  # thesis precision (AMBIG-19)
    assert total_v > total_h
    gps = Gps(HOME, cfg, 0)
    gps.record_truth(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    fix = gps.sample(0.0)
    assert (fix.h_acc_m, fix.v_acc_m) == pytest.approx((total_h, total_v))


def test_dropout_gives_no_fix_and_no_fresh_data_then_recovers() -> None:
    gps = Gps(HOME, GpsConfig(), 3)
    gps.record_truth(0.0, 1.0, 2.0, -3.0, 0.5, 0.0, 0.0)
    good = gps.sample(0.0)
    gps.set_available(False)
    assert not gps.available
    for k in range(1, 5):
        t = 0.25 * k
        gps.record_truth(t, 100.0 * k, 0.0, -3.0, 400.0, 0.0, 0.0)
        bad = gps.sample(t)
        assert bad.fix_type < 2
        assert bad.satellites_visible == 0
        assert (bad.lat_deg, bad.lon_deg, bad.alt_m) == (good.lat_deg, good.lon_deg, good.alt_m)
        assert (bad.vn_m_s, bad.ve_m_s, bad.vd_m_s) == (0.0, 0.0, 0.0)
        assert math.isnan(bad.hdop) and math.isnan(bad.vdop)
        args = bad.hil_gps_args()
        assert args[1] < 2 and args[5] == 65535 and args[6] == 65535 and args[11] == 65535
    gps.set_available(True)
    gps.record_truth(1.25, 500.0, 0.0, -3.0, 400.0, 0.0, 0.0)
    gps.record_truth(1.5, 600.0, 0.0, -3.0, 400.0, 0.0, 0.0)
    fresh = gps.sample(1.5)
    assert fresh.fix_type == GPS_FIX_TYPE_3D_FIX
    assert ned_of(fresh)[0] == pytest.approx(560.0, abs=5.0)  # truth 0.1 s ago + noise


def test_hil_gps_args_are_mavlink_units() -> None:
    gps = Gps(HOME, GpsConfig.ideal(), 0)
    gps.record_truth(2.0, 0.0, 0.0, -10.0, 3.0, 4.0, -1.0)
    f = gps.sample(2.0)
    (time_usec, fix_type, lat, lon, alt, eph, epv, vel, vn, ve, vd, cog, sats) = f.hil_gps_args()
    assert time_usec == 2_000_000 and fix_type == 3
    assert lat == round(HOME.lat_deg * 1e7) and lon == round(HOME.lon_deg * 1e7)
    assert alt == 30_000  # mm, home 20 m + 10 m up
    assert (eph, epv) == (80, 120)  # DOP x 100
    assert (vel, vn, ve, vd) == (500, 300, 400, -100)  # cm/s
    assert cog == round(math.degrees(math.atan2(4.0, 3.0)) * 100)
    assert sats == 12


def test_same_seed_same_fixes() -> None:
    a, _ = _errors(GpsConfig(), 200, seed=9)
    b, _ = _errors(GpsConfig(), 200, seed=9)
    c, _ = _errors(GpsConfig(), 200, seed=10)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)
