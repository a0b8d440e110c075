"""Local tangent-plane (flat-earth) conversions between NED metres and WGS-84 latitude/longitude.

The simulation integrates position in a local NED frame whose origin is the *home* point
(lat_deg, lon_deg, alt_m; alt is height above the WGS-84 ellipsoid, used here as MSL: no geoid
model). This module maps that NED position to geodetic coordinates and back with the
linearised ("flat-earth") model around home::

    lat = lat0 + n / (M + h0)
    lon = lon0 + e / ((N + h0) cos lat0)
    alt = h0 - d

with M the meridian radius of curvature and N the prime-vertical radius of curvature of the
WGS-84 ellipsoid at the home latitude. n and e are thereby distances *along* the surface
at home height, d is minus the height change.

Accuracy: the map is exact at home and its own exact inverse (round trip to machine
precision). It is a *flat-earth grid* (an equirectangular projection about home), not a
Cartesian tangent plane: n and e are surface distances along the meridian and the parallel
through home (at home height), and level flight at constant d follows the ellipsoid.
Measured on the ellipsoid, distances from home are exact to < 1 mm at 1 km along the axes;
off the axes the meridians' convergence adds about r^2 tan(lat) sin^2(b) cos(b) / (2 R)
(b the bearing): at 45 deg latitude and b = 45 deg, 3 cm at 1 km, 0.25 m at 3 km, 2.7 m
at 10 km.
Measured against an exact Cartesian tangent plane the difference is mostly the curvature
drop r^2 / (2 R): 0.08 m at 1 km, 0.7 m at 3 km, 8 m at 10 km, vertical (the flat-earth
assumption the model itself makes). Fine for the few-km fields this SITL flies; not for
long ranges or near the poles (|lat| > 89 deg, where cos lat -> 0, is refused).

Hot paths: build one :class:`LocalFrame` and call its methods; they are plain scalar
arithmetic on precomputed constants. The module-level functions take a frame or a
(lat_deg, lon_deg, alt_m) tuple for convenience.
"""

from __future__ import annotations

import math

#: WGS-84 semi-major axis, m
WGS84_A_M = 6378137.0
#: WGS-84 flattening
WGS84_F = 1.0 / 298.257223563
#: WGS-84 first eccentricity squared
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)

_DEG = math.pi / 180.0
_RAD = 180.0 / math.pi


def radii_of_curvature_m(lat_deg: float) -> tuple[float, float]:
    """WGS-84 radii of curvature at geodetic latitude lat_deg: (meridian M, prime vertical N), m."""
    s = math.sin(lat_deg * _DEG)
    w2 = 1.0 - WGS84_E2 * s * s
    n_pv = WGS84_A_M / math.sqrt(w2)
    m_mer = WGS84_A_M * (1.0 - WGS84_E2) / (w2 * math.sqrt(w2))
    return m_mer, n_pv


class LocalFrame:
    """Flat-earth NED tangent frame at a home point (lat_deg, lon_deg, alt_m).

    Attributes (read-only by convention): ``lat_deg``, ``lon_deg``, ``alt_m`` of home;
    ``meridian_radius_m`` (M), ``prime_vertical_radius_m`` (N); ``m_per_deg_lat`` and
    ``m_per_deg_lon``, the local scale factors in metres per degree.
    """

    __slots__ = (
        "lat_deg", "lon_deg", "alt_m", "meridian_radius_m", "prime_vertical_radius_m",
        "m_per_deg_lat", "m_per_deg_lon", "_deg_per_m_lat", "_deg_per_m_lon",
    )

    def __init__(self, lat_deg: float, lon_deg: float, alt_m: float = 0.0) -> None:
        if not -89.0 <= lat_deg <= 89.0:
            raise ValueError(f"home latitude {lat_deg} deg outside the flat-earth model's +-89 deg")
        self.lat_deg = float(lat_deg)
        self.lon_deg = float(lon_deg)
        self.alt_m = float(alt_m)
        m_mer, n_pv = radii_of_curvature_m(self.lat_deg)
        self.meridian_radius_m = m_mer
        self.prime_vertical_radius_m = n_pv
        self.m_per_deg_lat = (m_mer + self.alt_m) * _DEG
        self.m_per_deg_lon = (n_pv + self.alt_m) * math.cos(self.lat_deg * _DEG) * _DEG
        self._deg_per_m_lat = 1.0 / self.m_per_deg_lat
        self._deg_per_m_lon = 1.0 / self.m_per_deg_lon

    def __repr__(self) -> str:
        return (
            f"LocalFrame(lat_deg={self.lat_deg!r}, lon_deg={self.lon_deg!r}, alt_m={self.alt_m!r})"
        )

    def ned_to_lla(self, n_m: float, e_m: float, d_m: float) -> tuple[float, float, float]:
        """NED position from home (m) -> (lat_deg, lon_deg, alt_m)."""
        return (
            self.lat_deg + n_m * self._deg_per_m_lat,
            self.lon_deg + e_m * self._deg_per_m_lon,
            self.alt_m - d_m,
        )

    def lla_to_ned(
        self, lat_deg: float, lon_deg: float, alt_m: float
    ) -> tuple[float, float, float]:
        """(lat_deg, lon_deg, alt_m) -> NED position from home (m). Longitude wraps at +-180."""
        dlon = lon_deg - self.lon_deg
        if dlon > 180.0:
            dlon -= 360.0
        elif dlon < -180.0:
            dlon += 360.0
        return (
            (lat_deg - self.lat_deg) * self.m_per_deg_lat,
            dlon * self.m_per_deg_lon,
            self.alt_m - alt_m,
        )


#: a home given either as a frame or as (lat_deg, lon_deg, alt_m)
HomeLike = LocalFrame | tuple[float, float, float]


def as_frame(home: HomeLike) -> LocalFrame:
    """The LocalFrame for home (returned unchanged if it already is one)."""
    if isinstance(home, LocalFrame):
        return home
    lat, lon, alt = home
    return LocalFrame(lat, lon, alt)


def ned_to_lla(home: HomeLike, n_m: float, e_m: float, d_m: float) -> tuple[float, float, float]:
    """NED position (m) relative to home -> (lat_deg, lon_deg, alt_m). See :class:`LocalFrame`."""
    return as_frame(home).ned_to_lla(n_m, e_m, d_m)


def lla_to_ned(
    home: HomeLike, lat_deg: float, lon_deg: float, alt_m: float
) -> tuple[float, float, float]:
    """(lat_deg, lon_deg, alt_m) -> NED position (m) relative to home. See :class:`LocalFrame`."""
    return as_frame(home).lla_to_ned(lat_deg, lon_deg, alt_m)


def lla_to_ecef_m(lat_deg: float, lon_deg: float, alt_m: float) -> tuple[float, float, float]:
    """Exact WGS-84 geodetic -> ECEF (x, y, z) in m (for checks of the flat-earth error)."""
    lat = lat_deg * _DEG
    lon = lon_deg * _DEG
    s, c = math.sin(lat), math.cos(lat)
    n_pv = WGS84_A_M / math.sqrt(1.0 - WGS84_E2 * s * s)
    return (
        (n_pv + alt_m) * c * math.cos(lon),
        (n_pv + alt_m) * c * math.sin(lon),
        (n_pv * (1.0 - WGS84_E2) + alt_m) * s,
    )


def deg_to_e7(angle_deg: float) -> int:
    """Degrees -> MAVLink degE7 integer (rounded to nearest)."""
    return int(round(angle_deg * 1e7))


def e7_to_deg(angle_e7: int) -> float:
    """MAVLink degE7 integer -> degrees."""
    return angle_e7 * 1e-7
