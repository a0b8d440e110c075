"""Wind field (sitl.environment.wind): steady-wind convention, 1-cosine gusts, frames, turbulence.

Convention: wind vectors are the air-mass velocity over ground; the steady wind direction is
where the wind blows FROM, clockwise from north. A wind from north blows south: north < 0.
"""

import math

import pytest

from sitl.common.frames import dcm_ned_to_body
from sitl.environment.dryden import DrydenTurbulence
from sitl.environment.wind import OneMinusCosineGust, SteadyWind, WindField

LEVEL_NORTH = dcm_ned_to_body(0.0, 0.0, 0.0)


@pytest.mark.parametrize(
    ("from_deg", "expected"),
    [
        (0.0, (-10.0, 0.0)),  # from north: air moves south
        (90.0, (0.0, -10.0)),  # from east: air moves west
        (180.0, (10.0, 0.0)),
        (270.0, (0.0, 10.0)),
        (225.0, (10.0 / math.sqrt(2), 10.0 / math.sqrt(2))),  # from south-west: to north-east
    ],
)
def test_steady_wind_direction_is_where_it_blows_from(from_deg, expected):
    n, e, d = SteadyWind(10.0, from_deg).ned()
    assert (n, e) == pytest.approx(expected, abs=1e-12)
    assert d == 0.0


def test_steady_vertical_wind_is_ned_down():
    assert SteadyWind(0.0, 0.0, down_m_s=-1.5).ned() == pytest.approx((0.0, 0.0, -1.5))


def test_one_minus_cosine_gust_shape_peak_and_duration():
    g = OneMinusCosineGust(start_s=2.0, duration_s=4.0, amplitude_ned_m_s=(0.0, 6.0, -2.0))
    assert g.ned(1.99) == (0.0, 0.0, 0.0)
    assert g.ned(2.0) == (0.0, 0.0, 0.0)
    assert g.ned(6.0) == (0.0, 0.0, 0.0)
    assert g.ned(7.0) == (0.0, 0.0, 0.0)
    assert g.ned(4.0) == pytest.approx((0.0, 6.0, -2.0))  # peak at the midpoint
    assert g.ned(3.0) == pytest.approx((0.0, 3.0, -1.0))  # half amplitude at a quarter
    assert g.ned(5.0) == pytest.approx((0.0, 3.0, -1.0))
    ts = [2.0 + 4.0 * k / 4000 for k in range(4001)]
    east = [g.ned(t)[1] for t in ts]
    assert max(east) == pytest.approx(6.0, abs=1e-5)
    assert ts[east.index(max(east))] == pytest.approx(4.0, abs=1e-3)
    # smooth start and end: the slope tends to zero at both ends
    assert g.ned(2.0 + 1e-3)[1] < 1e-5
    assert g.ned(6.0 - 1e-3)[1] < 1e-5
    # area = A * T / 2
    area = sum(east) * (4.0 / 4000)
    assert area == pytest.approx(12.0, rel=1e-3)


def test_gust_duration_must_be_positive():
    with pytest.raises(ValueError):
        OneMinusCosineGust(0.0, 0.0, (1.0, 0.0, 0.0))


def test_mean_wind_adds_steady_wind_and_overlapping_gusts():
    field = WindField(
        SteadyWind(5.0, 0.0),
        gusts=[OneMinusCosineGust(1.0, 2.0, (2.0, 0.0, 0.0)),
               OneMinusCosineGust(1.5, 1.0, (0.0, 0.0, 1.0))],
    )
    assert field.mean_wind_ned(0.0) == pytest.approx((-5.0, 0.0, 0.0))
    assert field.mean_wind_ned(2.0) == pytest.approx((-3.0, 0.0, 1.0))
    assert field.mean_wind_ned(10.0) == pytest.approx((-5.0, 0.0, 0.0))
    # pure: same time, same answer, in any order
    assert field.mean_wind_ned(1.7) == field.mean_wind_ned(1.7)


def test_headwind_and_crosswind_in_body_axes():
    field = WindField(SteadyWind(10.0, 0.0))
    # nose north into a wind from north: air moves aft along the body, u_wind = -10
    assert field.wind_body(0.0, LEVEL_NORTH) == pytest.approx((-10.0, 0.0, 0.0), abs=1e-12)
    # nose east: the air moves south = to starboard, v_wind = +10
    east = dcm_ned_to_body(0.0, 0.0, math.pi / 2)
    assert field.wind_body(0.0, east) == pytest.approx((0.0, 10.0, 0.0), abs=1e-12)
    # no turbulence: NED needs no attitude
    assert field.wind_ned(0.0) == pytest.approx((-10.0, 0.0, 0.0))


def test_calm_field_is_zero():
    s = WindField().sample(3.0, LEVEL_NORTH, 10.0, 50.0)
    assert s.ned == (0.0, 0.0, 0.0) and s.body == (0.0, 0.0, 0.0)
    assert s.turbulence_body == (0.0, 0.0, 0.0) and (s.q_g, s.r_g) == (0.0, 0.0)


def test_turbulence_enters_body_axes_and_rotates_into_ned():
    dcm = dcm_ned_to_body(0.1, -0.05, 1.0)
    field = WindField(SteadyWind(4.0, 30.0, 0.5),
                      turbulence=DrydenTurbulence("moderate", 0.01, seed=3, airspeed_m_s=8.0))
    for k in range(1, 50):
        t = 0.01 * k
        s = field.sample(t, dcm, 8.0, 40.0)
        mean = field.mean_wind_ned(t)
        mean_body = [sum(dcm[i][j] * mean[j] for j in range(3)) for i in range(3)]
        ug = s.turbulence_body
        assert s.body == pytest.approx([mean_body[i] + ug[i] for i in range(3)], abs=1e-12)
        turb_ned = [sum(dcm[i][j] * ug[i] for i in range(3)) for j in range(3)]
        assert s.ned == pytest.approx([mean[j] + turb_ned[j] for j in range(3)], abs=1e-12)
        assert math.hypot(*ug) > 0.0
        assert (s.q_g, s.r_g) == (field.turbulence.q_g, field.turbulence.r_g)


def test_turbulence_is_held_on_its_sample_grid_and_matches_direct_stepping():
    dt = 0.01
    field = WindField(turbulence=DrydenTurbulence("light", dt, seed=8, airspeed_m_s=12.0))
    direct = DrydenTurbulence("light", dt, seed=8, airspeed_m_s=12.0)
    for k in range(1, 300):
        t = k * dt
        # RK4-like queries: t, t + dt/2 twice; all inside sample k
        a = field.turbulence_body(t, 12.0, 50.0)
        b = field.turbulence_body(t + 0.5 * dt, 12.0, 50.0)
        c = field.turbulence_body(t + 0.5 * dt, 12.0, 50.0)
        assert a == b == c
        assert a == direct.step(12.0, 50.0)


def test_turbulence_catches_up_over_skipped_samples():
    dt = 0.01
    field = WindField(turbulence=DrydenTurbulence("light", dt, seed=8, airspeed_m_s=12.0))
    direct = DrydenTurbulence("light", dt, seed=8, airspeed_m_s=12.0)
    got = field.turbulence_body(0.5, 12.0, 50.0)  # 50 samples at once
    for _ in range(49):
        direct.step(12.0, 50.0)
    assert got == direct.step(12.0, 50.0)


def test_turbulence_refuses_to_go_back_in_time():
    field = WindField(turbulence=DrydenTurbulence("light", 0.01, seed=1))
    field.turbulence_body(1.0, 5.0, 50.0)
    with pytest.raises(ValueError):
        field.turbulence_body(0.5, 5.0, 50.0)
    with pytest.raises(ValueError):
        field.wind_ned(2.0)  # attitude needed to rotate turbulence into NED
