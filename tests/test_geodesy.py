"""Flat-earth NED <-> WGS-84 conversions around a home point."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sitl.common.geodesy import (
    LocalFrame,
    deg_to_e7,
    e7_to_deg,
    lla_to_ecef_m,
    lla_to_ned,
    ned_to_lla,
    radii_of_curvature_m,
)

# Length of one degree on the WGS-84 ellipsoid (standard geodesy tables, km to 3 decimals,
# so they are good to +-0.5 m): latitude degree centred on lat, longitude degree at lat.
DEG_LAT_KM = {0.0: 110.574, 15.0: 110.649, 30.0: 110.852, 45.0: 111.132, 60.0: 111.412}
DEG_LON_KM = {0.0: 111.320, 15.0: 107.550, 30.0: 96.486, 45.0: 78.847, 60.0: 55.800}


@pytest.mark.parametrize("lat", sorted(DEG_LAT_KM))
def test_degree_lengths_match_wgs84_tables(lat: float) -> None:
    f = LocalFrame(lat, 10.0, 0.0)
    assert f.m_per_deg_lat == pytest.approx(DEG_LAT_KM[lat] * 1e3, abs=1.0)
    assert f.m_per_deg_lon == pytest.approx(DEG_LON_KM[lat] * 1e3, abs=1.0)


def test_111_km_north_is_about_one_degree_of_latitude() -> None:
    lat, lon, alt = ned_to_lla((45.0, 7.0, 0.0), 111_132.0, 0.0, 0.0)
    assert lat == pytest.approx(46.0, abs=1e-5)  # table value +-0.5 m is 5e-6 deg
    assert lon == 7.0
    assert alt == 0.0


def test_radii_of_curvature_at_equator_and_pole() -> None:
    a, f = 6378137.0, 1.0 / 298.257223563
    b = a * (1.0 - f)
    m0, n0 = radii_of_curvature_m(0.0)
    assert n0 == pytest.approx(a, rel=1e-12)
    assert m0 == pytest.approx(b * b / a, rel=1e-12)
    m90, n90 = radii_of_curvature_m(90.0)
    assert m90 == pytest.approx(a * a / b, rel=1e-12)
    assert n90 == pytest.approx(a * a / b, rel=1e-12)


def test_round_trip_ned_lla_ned_is_exact() -> None:
    rng = np.random.default_rng(3)
    for lat0, lon0, h0 in ((42.36, -71.09, 12.0), (-33.9, 151.2, 50.0), (0.0, 179.99, 0.0)):
        f = LocalFrame(lat0, lon0, h0)
        for n, e, d in rng.uniform(-10_000.0, 10_000.0, size=(200, 3)):
            lat, lon, alt = f.ned_to_lla(n, e, d)
            n2, e2, d2 = f.lla_to_ned(lat, lon, alt)
            assert (n2, e2, d2) == pytest.approx((n, e, d), abs=1e-6)
            # module-level functions agree with the frame methods
            assert lla_to_ned((lat0, lon0, h0), lat, lon, alt) == pytest.approx((n2, e2, d2))


def test_longitude_wraps_across_the_antimeridian() -> None:
    f = LocalFrame(0.0, 179.999, 0.0)
    lat, lon, alt = f.ned_to_lla(0.0, 500.0, 0.0)
    assert lon > 180.0  # not normalised on the way out
    n, e, d = f.lla_to_ned(lat, lon - 360.0, alt)
    assert e == pytest.approx(500.0, abs=1e-6)


def test_distances_along_axes_match_the_ellipsoid_within_a_millimetre_at_1_km() -> None:
    f = LocalFrame(45.0, 7.0, 0.0)
    x0 = lla_to_ecef_m(45.0, 7.0, 0.0)
    for n, e in ((1000.0, 0.0), (-1000.0, 0.0), (0.0, 1000.0), (0.0, -1000.0)):
        x = lla_to_ecef_m(*f.ned_to_lla(n, e, 0.0))
        # the chord is shorter than the 1 km surface arc by s^3 / (24 R^2) ~ 1e-6 m
        assert math.dist(x0, x) == pytest.approx(1000.0, abs=1e-3)


def test_down_is_minus_altitude() -> None:
    f = LocalFrame(10.0, 20.0, 300.0)
    assert f.ned_to_lla(0.0, 0.0, -50.0)[2] == 350.0
    assert f.lla_to_ned(10.0, 20.0, 250.0) == (0.0, 0.0, 50.0)


def test_degE7_helpers_round_trip() -> None:
    assert deg_to_e7(42.3601234) == 423601234
    assert deg_to_e7(-71.0912345) == -710912345
    assert e7_to_deg(423601234) == pytest.approx(42.3601234, abs=1e-9)


def test_poles_are_refused() -> None:
    with pytest.raises(ValueError):
        LocalFrame(89.5, 0.0, 0.0)
