"""SensorSuite: schedule, HIL_SENSOR fields_updated bits, seeding and independence, HIL encoding."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from sitl.common.geodesy import LocalFrame
from sitl.sensors import (
    HIL_SENSOR_UPDATED_ACCEL,
    HIL_SENSOR_UPDATED_BARO,
    HIL_SENSOR_UPDATED_GYRO,
    HIL_SENSOR_UPDATED_MAG,
    GpsConfig,
    MagConfig,
    SensorSuite,
    SensorSuiteConfig,
)

HOME = (42.3601, -71.0942, 20.0)
DT = 1.0 / 400.0


def fly(suite: SensorSuite, seconds: float, t0: float = 0.0) -> tuple[list, list]:
    """Hover-ish truth with a slow turn and climb; returns (HIL_SENSOR samples, GPS fixes)."""
    sens, fixes = [], []
    k0 = int(round(t0 / DT))
    for k in range(k0, k0 + int(round(seconds / DT))):
        t = k * DT
        psi = 0.1 * t
        sens.append(suite.imu_sample(t, 0.01, -0.02, 0.1, 0.2, -0.1, -9.81, 0.02, -0.01, psi,
                                     0.5 * t, 0.2 * t, -1.0 * t, 0.5, 0.2, -1.0, 167.0))
        if suite.gps_due(t):
            fixes.append(suite.gps_sample(t))
    return sens, fixes


def test_rates_and_fields_updated_bits() -> None:
    sens, fixes = fly(SensorSuite(HOME, seed=0), 2.0)
    flags = np.array([s.fields_updated for s in sens])
    imu_bits = HIL_SENSOR_UPDATED_ACCEL | HIL_SENSOR_UPDATED_GYRO
    assert imu_bits == 0x3F and HIL_SENSOR_UPDATED_MAG == 0x1C0
    assert HIL_SENSOR_UPDATED_BARO == (1 << 9) | (1 << 11) | (1 << 12)
    assert np.all(flags & imu_bits == imu_bits)
    assert np.sum((flags & HIL_SENSOR_UPDATED_MAG) == HIL_SENSOR_UPDATED_MAG) == 200  # 100 Hz
    assert np.sum((flags & HIL_SENSOR_UPDATED_BARO) == HIL_SENSOR_UPDATED_BARO) == 100  # 50 Hz
    assert np.all(flags & (1 << 10) == 0)  # no differential pressure sensor
    assert flags[0] == imu_bits | HIL_SENSOR_UPDATED_MAG | HIL_SENSOR_UPDATED_BARO
    assert len(fixes) == 8  # 4 Hz
    # values are held between updates
    assert sens[1].xmag == sens[0].xmag and sens[1].abs_pressure == sens[0].abs_pressure
    assert sens[4].xmag != sens[0].xmag and sens[8].abs_pressure != sens[0].abs_pressure


def test_hil_sensor_sample_carries_sensible_values() -> None:
    sens, fixes = fly(SensorSuite(HOME, seed=1), 1.0)
    s = sens[-1]
    assert s.time_usec == round((len(sens) - 1) * DT * 1e6)
    assert s.zacc == pytest.approx(-9.81, abs=0.5)
    assert s.zgyro == pytest.approx(0.1, abs=0.05)
    assert np.hypot.reduce([s.xmag, s.ymag, s.zmag]) == pytest.approx(0.5, abs=0.05)
    assert s.pressure_alt == pytest.approx(HOME[2] + 1.0, abs=2.0)
    assert s.abs_pressure == pytest.approx(1010.9, abs=0.5)
    assert s.temperature == 25.0 and s.diff_pressure == 0.0
    assert fixes[-1].fix_type == 3


def test_same_seed_is_deterministic_and_seeds_differ() -> None:
    a = fly(SensorSuite(HOME, seed=7), 1.0)
    b = fly(SensorSuite(HOME, seed=7), 1.0)
    c = fly(SensorSuite(HOME, seed=8), 1.0)
    assert a == b
    assert a[0] != c[0] and a[1] != c[1]


def test_one_sensors_config_does_not_change_anothers_noise() -> None:
    base = SensorSuiteConfig()
    other = replace(base, gps=replace(GpsConfig(), horiz_white_std_m=3.0, rate_hz=10.0),
                    mag=replace(MagConfig(), noise_std_gauss=0.05))
    sa, fa = fly(SensorSuite(HOME, base, seed=3), 1.0)
    sb, fb = fly(SensorSuite(HOME, other, seed=3), 1.0)
    imu = [s[1:7] for s in sa]
    assert imu == [s[1:7] for s in sb]  # IMU identical
    assert [s.abs_pressure for s in sa] == [s.abs_pressure for s in sb]  # baro identical
    assert [s.xmag for s in sa] != [s.xmag for s in sb]  # mag changed, as configured
    assert len(fb) > len(fa)


def test_gps_dropout_through_the_suite() -> None:
    suite = SensorSuite(LocalFrame(*HOME), seed=0)
    fly(suite, 0.5)
    suite.set_gps_available(False)
    _, fixes = fly(suite, 0.5, t0=0.5)
    assert len(fixes) == 2 and all(f.fix_type < 2 for f in fixes)
    suite.set_gps_available(True)
    _, fixes = fly(suite, 0.5, t0=1.0)
    assert len(fixes) == 2 and all(f.fix_type == 3 for f in fixes)


def test_ideal_suite_reports_truth() -> None:
    suite = SensorSuite(HOME, SensorSuiteConfig.ideal(), seed=0)
    s = suite.imu_sample(0.0, 0.1, 0.2, 0.3, 1.0, 2.0, -9.0, 0.0, 0.0, 0.0,
                         3.0, 4.0, -5.0, 1.0, 0.0, 0.0)
    assert s[1:7] == pytest.approx((1.0, 2.0, -9.0, 0.1, 0.2, 0.3))
    assert s.pressure_alt == pytest.approx(25.0, abs=1e-6)
    fix = suite.gps_sample(0.0)
    assert LocalFrame(*HOME).lla_to_ned(fix.lat_deg, fix.lon_deg, fix.alt_m) == pytest.approx(
        (3.0, 4.0, -5.0), abs=1e-6)


def test_samples_encode_as_mavlink_hil_messages() -> None:
    mavlink = pytest.importorskip("pymavlink.dialects.v20.common")
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    sens, fixes = fly(SensorSuite(HOME, seed=0), 0.5)
    msg = mav.hil_sensor_encode(*sens[-1])
    buf = msg.pack(mav)
    back = mav.parse_char(buf)
    assert back.get_type() == "HIL_SENSOR"
    assert back.fields_updated == sens[-1].fields_updated
    assert back.zacc == pytest.approx(sens[-1].zacc, rel=1e-6)
    gps = mav.hil_gps_encode(*fixes[-1].hil_gps_args())
    back = mav.parse_char(gps.pack(mav))
    assert back.get_type() == "HIL_GPS"
    assert back.lat == fixes[-1].lat_e7 and back.fix_type == 3
