"""ISA troposphere (sitl.environment.isa) against published standard-atmosphere values."""

import math

import pytest

from sitl.environment.isa import isa, isa_density


def test_sea_level_is_the_standard_day():
    t_k, p_pa, rho = isa(0.0)
    assert t_k == pytest.approx(288.15, abs=1e-9)
    assert p_pa == pytest.approx(101325.0, abs=1e-6)
    assert rho == pytest.approx(1.2250, abs=1e-4)


def test_density_at_50_m_matches_the_spec_trim_density():
    # spec AMBIG-3 / §7: rho = 1.2192 reproduces Appendix A; ISA(50 m) = 1.2191
    assert isa_density(50.0) == pytest.approx(1.2191, abs=1e-4)


@pytest.mark.parametrize(
    ("alt_m", "t_k", "p_pa", "rho"),
    [
        (1000.0, 281.65, 89874.6, 1.11164),  # ISA table values
        (3000.0, 268.65, 70108.5, 0.90912),
        (11000.0, 216.65, 22632.1, 0.36392),
        (-500.0, 291.40, 107477.0, 1.28486),
    ],
)
def test_isa_matches_standard_table(alt_m, t_k, p_pa, rho):
    t, p, r = isa(alt_m)
    assert t == pytest.approx(t_k, abs=0.01)
    assert p == pytest.approx(p_pa, rel=2e-5)
    assert r == pytest.approx(rho, rel=5e-5)


def test_isothermal_layer_above_tropopause():
    t, p, r = isa(20000.0)
    assert t == pytest.approx(216.65, abs=0.01)
    assert p == pytest.approx(5474.89, rel=1e-4)
    assert r == pytest.approx(0.088035, rel=1e-4)
    # continuous across the tropopause
    assert isa(11000.0 - 1e-6)[1] == pytest.approx(isa(11000.0 + 1e-6)[1], rel=1e-9)


def test_fast_density_equals_full_state_and_ideal_gas_law():
    for alt in (-1000.0, 0.0, 37.5, 50.0, 400.0, 2500.0, 10999.0, 15000.0):
        t, p, r = isa(alt)
        assert isa_density(alt) == pytest.approx(r, rel=1e-12)
        assert p / (287.05287 * t) == pytest.approx(r, rel=1e-12)


def test_density_falls_with_altitude():
    rhos = [isa_density(h) for h in range(-1000, 20001, 250)]
    assert all(a > b for a, b in zip(rhos, rhos[1:], strict=False))
    assert all(math.isfinite(r) and r > 0 for r in rhos)


@pytest.mark.parametrize("alt_m", [-6000.0, 25000.0])
def test_out_of_range_altitude_is_rejected(alt_m):
    with pytest.raises(ValueError):
        isa(alt_m)
    with pytest.raises(ValueError):
        isa_density(alt_m)
