"""Barometer (ISA pressure, noise, drift) and magnetometer (field, rotation, offsets)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from sitl.common.frames import body_to_ned
from sitl.sensors import (
    Baro,
    BaroConfig,
    Mag,
    MagConfig,
    earth_field_ned_gauss,
    isa_pressure_altitude_m,
    isa_temperature_pressure,
)

# U.S. Standard Atmosphere 1976 table, geometric altitude (T in K, p in Pa, 5 significant
# figures)
ISA_TABLE = {0.0: (288.15, 101325.0), 1000.0: (281.65, 89876.0), 5000.0: (255.68, 54048.0),
             11000.0: (216.77, 22700.0), 15000.0: (216.65, 12111.0)}


@pytest.mark.parametrize("alt", sorted(ISA_TABLE))
def test_isa_matches_the_standard_atmosphere_table(alt: float) -> None:
    t_k, p_pa = isa_temperature_pressure(alt)
    t_ref, p_ref = ISA_TABLE[alt]
    assert t_k == pytest.approx(t_ref, abs=0.01)
    assert p_pa == pytest.approx(p_ref, rel=1e-4)
    assert isa_pressure_altitude_m(p_pa) == pytest.approx(alt, abs=1e-6)


def test_ideal_baro_reads_isa_and_its_altitude() -> None:
    baro = Baro(BaroConfig.ideal(), 0)
    p_hpa, alt_m, temp_c = baro.sample(0.0, 123.0)
    assert p_hpa == pytest.approx(isa_temperature_pressure(123.0)[1] / 100.0, rel=1e-12)
    assert alt_m == pytest.approx(123.0, abs=1e-6)
    assert temp_c == pytest.approx(15.0 - 0.0065 * 123.0, abs=1e-3)


def test_baro_altitude_tracks_truth_within_its_noise() -> None:
    cfg = replace(BaroConfig(), drift_std_pa=0.0)
    baro = Baro(cfg, 4)
    n = 20_000
    alts = np.linspace(0.0, 300.0, n)  # a 400 s climb at 50 Hz
    out = np.array([baro.sample(k / cfg.rate_hz, h) for k, h in enumerate(alts)])
    err = out[:, 1] - alts
    # 1 Pa of noise is 1 / (rho g) m of altitude; rho from the ISA at each altitude
    rho = np.array([isa_temperature_pressure(h)[1] / (287.05287 * isa_temperature_pressure(h)[0])
                    for h in alts])
    z = err * rho * 9.80665 / cfg.noise_std_pa  # normalised: unit variance if right
    assert np.std(z) == pytest.approx(1.0, rel=5.0 / math.sqrt(2 * n))
    assert abs(np.mean(z)) < 5.0 / math.sqrt(n)
    assert np.max(np.abs(err)) < 6.0 * cfg.noise_std_pa / (1.19 * 9.80665)


def test_baro_drift_is_slow_bounded_gauss_markov() -> None:
    cfg = BaroConfig.ideal(drift_std_pa=10.0, drift_tau_s=1.0)
    baro = Baro(cfg, 2)
    n = 50_000
    p = np.array([baro.sample(k / cfg.rate_hz, 0.0)[0] * 100.0 for k in range(n)]) - 101325.0
    assert p[0] == pytest.approx(0.0, abs=1e-6)  # starts at zero (just zeroed)
    a = math.exp(-1.0 / (cfg.rate_hz * cfg.drift_tau_s))
    n_eff = n * (1 - a) / (1 + a)
    assert np.std(p) == pytest.approx(10.0, rel=5.0 / math.sqrt(2 * n_eff))
    lag1 = np.corrcoef(p[:-1], p[1:])[0, 1]
    assert lag1 == pytest.approx(a, abs=5.0 * math.sqrt((1 - a * a) / n))
    assert baro.drift_pa == pytest.approx(p[-1], abs=1e-6)


def test_earth_field_components_from_intensity_inclination_declination() -> None:
    n, e, d = earth_field_ned_gauss(0.5, 60.0, 0.0)
    assert (n, e, d) == pytest.approx((0.25, 0.0, 0.5 * math.sqrt(3) / 2))
    n, e, d = earth_field_ned_gauss(0.5, 60.0, 90.0)
    assert (n, e) == pytest.approx((0.0, 0.25))


def test_level_mag_reads_the_earth_field_with_default_magnitude() -> None:
    cfg = MagConfig.ideal()
    m = Mag(cfg, 0).sample(0.0, 0.0, 0.0, 0.0)
    assert m == pytest.approx(earth_field_ned_gauss(0.5, 60.0, 0.0))
    assert math.hypot(*m) == pytest.approx(0.5)
    assert cfg.field_intensity_gauss == 0.5 and cfg.inclination_deg == 60.0


def test_yaw_90_deg_rotates_the_horizontal_field() -> None:
    mag = Mag(MagConfig.ideal(), 0)
    h = 0.5 * math.cos(math.radians(60.0))
    z = 0.5 * math.sin(math.radians(60.0))
    # nose east: magnetic north is to port (-y body)
    assert mag.sample(0.0, 0.0, 0.0, math.pi / 2) == pytest.approx((0.0, -h, z), abs=1e-12)
    # nose south: north is behind
    assert mag.sample(0.0, 0.0, 0.0, math.pi) == pytest.approx((-h, 0.0, z), abs=1e-12)


def test_magnitude_is_attitude_invariant_and_rotation_is_consistent() -> None:
    mag = Mag(MagConfig.ideal(declination_deg=-14.0), 0)
    rng = np.random.default_rng(0)
    for phi, theta, psi in rng.uniform([-1.0, -1.0, -3.1], [1.0, 1.0, 3.1], size=(50, 3)):
        m = mag.sample(0.0, phi, theta, psi)
        assert math.hypot(*m) == pytest.approx(0.5, rel=1e-12)
        assert body_to_ned(m, phi, theta, psi) == pytest.approx(mag.field_ned_gauss, abs=1e-12)


def test_mag_noise_and_hard_iron_match_config() -> None:
    cfg = MagConfig(hard_iron_gauss=(0.05, -0.02, 0.01), hard_iron_std_gauss=0.0)
    mag = Mag(cfg, 6)
    n = 20_000
    out = np.array([mag.sample(k * 0.01, 0.1, -0.05, 1.0) for k in range(n)])
    clean = np.array(Mag(MagConfig.ideal(), 0).sample(0.0, 0.1, -0.05, 1.0))
    err = out - clean
    for k in range(3):
        assert np.mean(err[:, k]) == pytest.approx(cfg.hard_iron_gauss[k], abs=5 * 0.003 / math.sqrt(n))
        assert np.std(err[:, k]) == pytest.approx(cfg.noise_std_gauss, rel=5.0 / math.sqrt(2 * n))
    spread = np.array([Mag(MagConfig(), s).hard_iron_gauss for s in range(1000)])
    assert np.std(spread, axis=0) == pytest.approx([0.005] * 3, rel=5.0 / math.sqrt(2000))
