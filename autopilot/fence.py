"""Geofence zones from the fence mission: inclusion/exclusion polygons and circles (pure).

ArduPilot Copter semantics (FENCE_TYPE bit 4, "polygon"): the vehicle must be inside ALL
inclusion zones (polygons and circles; the intersection, not the union) and outside every
exclusion zone.  Zones are horizontal only (the items' altitudes are ignored); the
altitude and home-circle fences (FENCE_TYPE bits 1 and 2) are in :mod:`autopilot.failsafe`.

Geometry is in the local North-East plane of the navigation frame, in metres
(``north_m``, ``east_m``); :meth:`FenceGeometry.from_items` converts the stored
MAV_MISSION_TYPE_FENCE items (x/y = latitude/longitude * 1e7) with a caller-given
``to_ne(lat_deg, lon_deg) -> (north_m, east_m)``.

Choices:

* Point in polygon by ray casting (crossing number, half-open edge rule: a vertex on the ray
  is counted once, edges along the ray never), so concave polygons work; a self-intersecting
  polygon is read with the even-odd rule.
* The boundary is allowed: a point within :data:`BOUNDARY_TOLERANCE_M` of a zone's edge is
  neither outside an inclusion zone nor inside an exclusion zone (the edge itself is not a
  breach, for both kinds and both shapes).
* Malformed input never raises from :meth:`FenceGeometry.from_items`: a polygon with fewer
  than 3 distinct vertices or no area (mean width under :data:`MIN_POLYGON_WIDTH_M`), a
  truncated vertex group, a circle with a radius that is not positive and finite, or a
  vertex that does not convert to finite metres gives no zone and a line in
  ``FenceGeometry.rejected``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence

from autopilot.mavlink.mission import (
    FENCE_CIRCLE_EXCLUSION,
    FENCE_CIRCLE_INCLUSION,
    FENCE_POLYGON_EXCLUSION,
    FENCE_POLYGON_INCLUSION,
    FENCE_RETURN_POINT,
    MissionItem,
)

#: distance (m) from a zone's edge within which a point counts as on the boundary (allowed)
BOUNDARY_TOLERANCE_M = 1e-6

#: polygons narrower than this (m; mean width = 2 * area / perimeter) are degenerate:
#: collinear vertices, to the ~1 cm resolution of degE7 coordinates (10 x that)
MIN_POLYGON_WIDTH_M = 0.1

#: lat_deg, lon_deg -> (north_m, east_m) in the navigation frame
ToNe = Callable[[float, float], tuple[float, float]]


def _segment_distance_m(pn: float, pe: float, an: float, ae: float, bn: float, be: float) -> float:
    """Distance (m) from point (pn, pe) to the segment a-b (all NE metres)."""
    dn, de = bn - an, be - ae
    len2 = dn * dn + de * de
    if len2 <= 0.0:
        return math.hypot(pn - an, pe - ae)
    u = ((pn - an) * dn + (pe - ae) * de) / len2
    u = 0.0 if u < 0.0 else (1.0 if u > 1.0 else u)
    return math.hypot(pn - (an + u * dn), pe - (ae + u * de))


class PolygonZone:
    """A closed polygon in the NE plane (metres), inclusion (stay inside) or exclusion (stay
    outside).  ``vertices_ne_m``: (north_m, east_m) in order, either winding, not repeated at
    the end.  Raises ValueError for fewer than 3 distinct vertices, non-finite coordinates or
    zero area."""

    __slots__ = ("inclusion", "name", "first_seq", "last_seq", "vertices_ne_m", "area_m2",
                 "_edges", "_n_min", "_n_max", "_e_min", "_e_max", "breach_text")

    def __init__(self, vertices_ne_m: Iterable[tuple[float, float]], inclusion: bool,
                 name: str | None = None, first_seq: int = -1, last_seq: int = -1) -> None:
        pts: list[tuple[float, float]] = []
        for v in vertices_ne_m:
            n, e = float(v[0]), float(v[1])
            if not (math.isfinite(n) and math.isfinite(e)):
                raise ValueError(f"vertex ({n}, {e}) m is not finite")
            if not pts or pts[-1] != (n, e):  # consecutive duplicates carry no edge
                pts.append((n, e))
        if len(pts) > 1 and pts[-1] == pts[0]:  # explicitly closed
            pts.pop()
        if len(pts) < 3:
            raise ValueError(f"polygon needs 3 distinct vertices, has {len(pts)}")
        area2 = perimeter = 0.0
        for i in range(len(pts)):
            (an, ae), (bn, be) = pts[i - 1], pts[i]
            area2 += an * be - bn * ae
            perimeter += math.hypot(bn - an, be - ae)
        if abs(area2) < MIN_POLYGON_WIDTH_M * perimeter:  # 2 * area / perimeter < width
            raise ValueError("polygon has no area (collinear vertices)")
        self.inclusion = bool(inclusion)
        kind = "inclusion" if self.inclusion else "exclusion"
        self.name = name or f"{kind} polygon"
        self.first_seq, self.last_seq = first_seq, last_seq
        self.vertices_ne_m = tuple(pts)
        self.area_m2 = abs(area2) * 0.5
        # edges (a_n, a_e, b_n, b_e), the last vertex to the first included
        self._edges = tuple((pts[i - 1][0], pts[i - 1][1], pts[i][0], pts[i][1])
                            for i in range(len(pts)))
        ns = [p[0] for p in pts]
        es = [p[1] for p in pts]
        self._n_min, self._n_max = min(ns), max(ns)
        self._e_min, self._e_max = min(es), max(es)
        self.breach_text = ("outside " if self.inclusion else "inside ") + self.name

    def __repr__(self) -> str:
        return f"PolygonZone({self.name!r}, {len(self.vertices_ne_m)} vertices)"

    def _crossing_inside(self, n: float, e: float) -> bool:
        """Ray casting (ray towards +north), even-odd; boundary points either way."""
        if n < self._n_min or n > self._n_max or e < self._e_min or e > self._e_max:
            return False
        inside = False
        for an, ae, bn, be in self._edges:
            if (ae > e) != (be > e):  # half-open: straddles the ray's east coordinate
                n_cross = an + (e - ae) * (bn - an) / (be - ae)
                if n < n_cross:
                    inside = not inside
        return inside

    def boundary_distance_m(self, north_m: float, east_m: float) -> float:
        """Distance (m) from the point (NE metres) to the nearest edge."""
        return min(_segment_distance_m(north_m, east_m, an, ae, bn, be)
                   for an, ae, bn, be in self._edges)

    def contains(self, north_m: float, east_m: float) -> bool:
        """The point (NE metres) is inside or on the boundary (closed polygon)."""
        if self._crossing_inside(north_m, east_m):
            return True
        return self.boundary_distance_m(north_m, east_m) <= BOUNDARY_TOLERANCE_M

    def breached(self, north_m: float, east_m: float) -> bool:
        """Inclusion: strictly outside; exclusion: strictly inside (the edge is allowed)."""
        inside = self._crossing_inside(north_m, east_m)
        if inside != self.inclusion:  # looks like a breach: the boundary is allowed
            return self.boundary_distance_m(north_m, east_m) > BOUNDARY_TOLERANCE_M
        return False

    def margin_m(self, north_m: float, east_m: float) -> float:
        """Signed distance (m) to the edge: positive on the allowed side, negative breached."""
        d = self.boundary_distance_m(north_m, east_m)
        if d <= BOUNDARY_TOLERANCE_M:
            return 0.0
        return d if self._crossing_inside(north_m, east_m) == self.inclusion else -d


class CircleZone:
    """A circle in the NE plane: centre (north_m, east_m), ``radius_m``; inclusion (stay
    inside) or exclusion (stay outside).  Raises ValueError for a non-finite centre or a
    radius that is not positive and finite."""

    __slots__ = ("inclusion", "name", "first_seq", "last_seq", "center_ne_m", "radius_m",
                 "breach_text")

    def __init__(self, center_ne_m: tuple[float, float], radius_m: float, inclusion: bool,
                 name: str | None = None, seq: int = -1) -> None:
        n, e, r = float(center_ne_m[0]), float(center_ne_m[1]), float(radius_m)
        if not (math.isfinite(n) and math.isfinite(e)):
            raise ValueError(f"circle centre ({n}, {e}) m is not finite")
        if not (math.isfinite(r) and r > 0.0):
            raise ValueError(f"circle radius {r} m invalid")
        self.inclusion = bool(inclusion)
        kind = "inclusion" if self.inclusion else "exclusion"
        self.name = name or f"{kind} circle"
        self.first_seq = self.last_seq = seq
        self.center_ne_m = (n, e)
        self.radius_m = r
        self.breach_text = ("outside " if self.inclusion else "inside ") + self.name

    def __repr__(self) -> str:
        return f"CircleZone({self.name!r}, r={self.radius_m:g} m)"

    def contains(self, north_m: float, east_m: float) -> bool:
        """Inside or on the circle."""
        c = self.center_ne_m
        return math.hypot(north_m - c[0], east_m - c[1]) - self.radius_m <= BOUNDARY_TOLERANCE_M

    def breached(self, north_m: float, east_m: float) -> bool:
        """Inclusion: strictly outside; exclusion: strictly inside (the circle is allowed)."""
        return self.margin_m(north_m, east_m) < 0.0

    def margin_m(self, north_m: float, east_m: float) -> float:
        """Signed distance (m) to the circle: positive on the allowed side, negative breached."""
        c = self.center_ne_m
        outside_by = math.hypot(north_m - c[0], east_m - c[1]) - self.radius_m
        if abs(outside_by) <= BOUNDARY_TOLERANCE_M:
            return 0.0
        return -outside_by if self.inclusion else outside_by


Zone = PolygonZone | CircleZone


class FenceGeometry:
    """The zones of one fence list (NE metres), the optional return point, and what was
    rejected while building it (see module docstring)."""

    __slots__ = ("zones", "return_point_ne_m", "rejected")

    def __init__(self, zones: Sequence[Zone] = (), return_point_ne_m: tuple[float, float] | None = None,
                 rejected: Sequence[str] = ()) -> None:
        self.zones: tuple[Zone, ...] = tuple(zones)
        #: MAV_CMD_NAV_FENCE_RETURN_POINT (north_m, east_m); not used by the breach tests
        self.return_point_ne_m = return_point_ne_m
        self.rejected: tuple[str, ...] = tuple(rejected)

    def __repr__(self) -> str:
        return f"FenceGeometry({list(self.zones)!r}, rejected={len(self.rejected)})"

    def __bool__(self) -> bool:
        """True when there is at least one zone to check."""
        return bool(self.zones)

    @property
    def inclusion_zones(self) -> tuple[Zone, ...]:
        return tuple(z for z in self.zones if z.inclusion)

    @property
    def exclusion_zones(self) -> tuple[Zone, ...]:
        return tuple(z for z in self.zones if not z.inclusion)

    def breaches(self, north_m: float, east_m: float) -> list[str]:
        """One description per breached zone ("outside inclusion polygon 1", "inside
        exclusion circle 2"); empty when the point (NE metres) is allowed."""
        return [z.breach_text for z in self.zones if z.breached(north_m, east_m)]

    def margin_m(self, north_m: float, east_m: float) -> float:
        """Signed distance (m) to the nearest limit: positive inside the allowed area,
        negative in breach (by how far past the worst edge); ``inf`` without zones."""
        return min((z.margin_m(north_m, east_m) for z in self.zones), default=math.inf)

    @classmethod
    def from_items(cls, items: Sequence[MissionItem], to_ne: ToNe) -> FenceGeometry:
        """Zones from MAV_MISSION_TYPE_FENCE items in upload order.

        Consecutive polygon vertices of one command form a polygon of ``param1`` vertices
        (several polygons of the same kind follow one another, each ``param1`` long);
        circles have their radius (m) in ``param1``; the return point is kept, other
        commands are ignored.  ``to_ne(lat_deg, lon_deg)`` gives (north_m, east_m).  Zones
        are named by kind and a 1-based number per kind, counting accepted zones only
        ("inclusion polygon 2")."""
        zones: list[Zone] = []
        rejected: list[str] = []
        return_point: tuple[float, float] | None = None
        numbers: dict[str, int] = {}

        def ne_of(item: MissionItem) -> tuple[float, float]:
            n, e = to_ne(item.lat_deg, item.lon_deg)[:2]
            return float(n), float(e)

        def add(kind: str, make: Callable[[str], Zone], seqs: str) -> None:
            number = numbers.get(kind, 0) + 1
            try:
                zones.append(make(f"{kind} {number}"))
            except (ValueError, TypeError, OverflowError) as exc:
                rejected.append(f"{kind} at seq {seqs} ignored: {exc}")
                return
            numbers[kind] = number

        i, count = 0, len(items)
        while i < count:
            item = items[i]
            cmd = item.command
            if cmd in (FENCE_POLYGON_INCLUSION, FENCE_POLYGON_EXCLUSION):
                inclusion = cmd == FENCE_POLYGON_INCLUSION
                kind = "inclusion polygon" if inclusion else "exclusion polygon"
                p1 = item.param1
                valid_count = math.isfinite(p1) and p1 >= 1.0 and p1 == int(p1)
                limit = int(p1) if valid_count else count  # malformed: the whole run
                j = i + 1
                while j < count and j - i < limit and items[j].command == cmd \
                        and (items[j].param1 == p1 or (math.isnan(p1) and math.isnan(items[j].param1))):
                    j += 1
                group = items[i:j]
                seqs = f"{group[0].seq}-{group[-1].seq}"

                def make(name: str, group=group, inclusion=inclusion, p1=p1,
                         ok=valid_count) -> Zone:
                    if not ok or len(group) != int(p1):
                        raise ValueError(f"{len(group)} vertices where param1 says {p1:g}")
                    return PolygonZone([ne_of(g) for g in group], inclusion, name,
                                       group[0].seq, group[-1].seq)

                add(kind, make, seqs)
                i = j
                continue
            if cmd in (FENCE_CIRCLE_INCLUSION, FENCE_CIRCLE_EXCLUSION):
                inclusion = cmd == FENCE_CIRCLE_INCLUSION
                kind = "inclusion circle" if inclusion else "exclusion circle"
                add(kind, lambda name, item=item, inclusion=inclusion: CircleZone(
                    ne_of(item), item.param1, inclusion, name, item.seq), str(item.seq))
            elif cmd == FENCE_RETURN_POINT:
                n, e = ne_of(item)
                if math.isfinite(n) and math.isfinite(e):
                    return_point = (n, e)
                else:
                    rejected.append(f"return point at seq {item.seq} ignored: not finite")
            i += 1
        return cls(zones, return_point, rejected)
