"""Fence zones from the fence mission (pure geometry, autopilot/fence.py).

Polygons and circles in the local NE plane (metres); ArduPilot Copter semantics: inside every
inclusion zone, outside every exclusion zone; the edge itself is allowed.
"""

from __future__ import annotations

import math

import pytest

from autopilot.fence import CircleZone, FenceGeometry, PolygonZone
from autopilot.mavlink.mission import (
    FENCE,
    FENCE_CIRCLE_EXCLUSION,
    FENCE_CIRCLE_INCLUSION,
    FENCE_POLYGON_EXCLUSION,
    FENCE_POLYGON_INCLUSION,
    FENCE_RETURN_POINT,
    FRAME_GLOBAL_INT,
    MissionItem,
    MissionStore,
)
from sitl.common.geodesy import LocalFrame

SQUARE = [(-10.0, -10.0), (10.0, -10.0), (10.0, 10.0), (-10.0, 10.0)]
#: a "U" open to the north: the notch 0 < e < 10 for n > -10 is outside
U_SHAPE = [(-20.0, -10.0), (20.0, -10.0), (20.0, 0.0), (-10.0, 0.0), (-10.0, 10.0),
           (20.0, 10.0), (20.0, 20.0), (-20.0, 20.0)]

HOME = LocalFrame(47.397742, 8.545594, 488.0)


def to_ne(lat_deg: float, lon_deg: float) -> tuple[float, float]:
    return HOME.lla_to_ned(lat_deg, lon_deg, HOME.alt_m)[:2]


def fence_item(seq: int, command: int, n_m: float, e_m: float, param1: float = 0.0) -> MissionItem:
    lat, lon, _ = HOME.ned_to_lla(n_m, e_m, 0.0)
    return MissionItem.at(seq, command, lat, lon, 0.0, frame=FRAME_GLOBAL_INT, param1=param1,
                          mission_type=FENCE)


def polygon_items(first_seq: int, command: int, vertices) -> list[MissionItem]:
    return [fence_item(first_seq + k, command, n, e, len(vertices)) for k, (n, e) in enumerate(vertices)]


def test_convex_polygon_inclusion_breaches_only_outside():
    zone = PolygonZone(SQUARE, inclusion=True, name="inclusion polygon 1")
    fence = FenceGeometry([zone])
    for n, e in ((0.0, 0.0), (9.9, 9.9), (-9.9, 5.0), (0.0, -9.99)):
        assert fence.breaches(n, e) == [], (n, e)
    for n, e in ((10.1, 0.0), (0.0, -10.1), (30.0, 30.0), (-10.5, -10.5)):
        assert fence.breaches(n, e) == ["outside inclusion polygon 1"], (n, e)
    # either winding gives the same zone
    reversed_zone = PolygonZone(list(reversed(SQUARE)), inclusion=True)
    assert reversed_zone.contains(0.0, 0.0) and not reversed_zone.contains(10.1, 0.0)


def test_concave_polygon_notch_is_outside_and_the_arms_inside():
    zone = PolygonZone(U_SHAPE, inclusion=True)
    assert zone.contains(0.0, -5.0) and zone.contains(0.0, 15.0)  # the two arms
    assert zone.contains(-15.0, 5.0)  # the base below the notch
    assert not zone.contains(5.0, 5.0)  # inside the notch: between the arms, above the base
    assert zone.breached(5.0, 5.0) and not zone.breached(-15.0, 5.0)
    # on the ray through a reflex vertex (east = 0 and east = 10 are vertex coordinates)
    assert zone.contains(-15.0, 0.0) and zone.contains(-15.0, 10.0)
    assert not zone.contains(25.0, 0.0) and not zone.contains(-25.0, 10.0)
    assert zone.area_m2 == pytest.approx(40.0 * 30.0 - 30.0 * 10.0)


def test_the_edge_is_allowed_for_inclusion_and_exclusion():
    inc = PolygonZone(SQUARE, inclusion=True)
    exc = PolygonZone(SQUARE, inclusion=False)
    for n, e in ((10.0, 0.0), (-10.0, 3.0), (10.0, 10.0), (0.0, -10.0)):  # edges and a vertex
        assert not inc.breached(n, e) and not exc.breached(n, e), (n, e)
        assert inc.margin_m(n, e) == 0.0 and exc.margin_m(n, e) == 0.0
    circle_in = CircleZone((0.0, 0.0), 5.0, inclusion=True)
    circle_out = CircleZone((0.0, 0.0), 5.0, inclusion=False)
    assert not circle_in.breached(3.0, 4.0) and not circle_out.breached(3.0, 4.0)
    assert circle_in.breached(3.0, 4.01) and circle_out.breached(3.0, 3.99)


def test_exclusion_polygon_inside_an_inclusion_polygon():
    fence = FenceGeometry([PolygonZone(U_SHAPE, inclusion=True, name="inclusion polygon 1"),
                           PolygonZone([(-18.0, -8.0), (-12.0, -8.0), (-12.0, -2.0)], inclusion=False,
                                       name="exclusion polygon 1")])
    assert fence.breaches(0.0, -5.0) == []
    assert fence.breaches(-13.0, -6.0) == ["inside exclusion polygon 1"]
    assert fence.breaches(5.0, 5.0) == ["outside inclusion polygon 1"]
    assert fence.breaches(-17.0, -3.0) == []  # inside the inclusion, beside the triangle
    assert [z.name for z in fence.inclusion_zones] == ["inclusion polygon 1"]
    assert [z.name for z in fence.exclusion_zones] == ["exclusion polygon 1"]


def test_circles_inclusion_and_exclusion():
    fence = FenceGeometry([CircleZone((100.0, 0.0), 50.0, inclusion=True, name="inclusion circle 1"),
                           CircleZone((100.0, 20.0), 10.0, inclusion=False, name="exclusion circle 1")])
    assert fence.breaches(100.0, -30.0) == []
    assert fence.breaches(100.0, 25.0) == ["inside exclusion circle 1"]
    assert fence.breaches(0.0, 0.0) == ["outside inclusion circle 1"]
    assert fence.margin_m(100.0, -30.0) == pytest.approx(20.0)  # 20 m to the inclusion edge
    assert fence.margin_m(100.0, 20.0) == pytest.approx(-10.0)  # 10 m deep in the exclusion
    assert fence.margin_m(40.0, 0.0) == pytest.approx(-10.0)


def test_every_inclusion_zone_must_contain_the_vehicle():
    # two overlapping inclusion zones: allowed only in their intersection (ArduPilot Copter)
    fence = FenceGeometry([PolygonZone([(0.0, 0.0), (20.0, 0.0), (20.0, 20.0), (0.0, 20.0)], True,
                                       name="inclusion polygon 1"),
                           CircleZone((20.0, 20.0), 10.0, True, name="inclusion circle 1")])
    assert fence.breaches(18.0, 18.0) == []
    assert fence.breaches(5.0, 5.0) == ["outside inclusion circle 1"]
    assert fence.breaches(25.0, 25.0) == ["outside inclusion polygon 1"]
    assert fence.breaches(-50.0, 0.0) == ["outside inclusion polygon 1", "outside inclusion circle 1"]


def test_empty_fence_allows_everything():
    fence = FenceGeometry.from_items((), to_ne)
    assert not fence and fence.breaches(1e6, -1e6) == [] and fence.margin_m(0.0, 0.0) == math.inf


def test_from_items_builds_zones_from_stored_fence_items():
    items = (polygon_items(0, FENCE_POLYGON_INCLUSION, U_SHAPE)
             + polygon_items(8, FENCE_POLYGON_EXCLUSION, [(-18.0, -8.0), (-12.0, -8.0), (-12.0, -2.0)])
             + polygon_items(11, FENCE_POLYGON_EXCLUSION, [(10.0, 12.0), (15.0, 12.0), (15.0, 18.0),
                                                           (10.0, 18.0)])
             + [fence_item(15, FENCE_CIRCLE_INCLUSION, 0.0, 5.0, param1=60.0),
                fence_item(16, FENCE_CIRCLE_EXCLUSION, -15.0, 15.0, param1=2.0),
                fence_item(17, FENCE_RETURN_POINT, -15.0, 5.0)])
    store = MissionStore()
    store.commit(FENCE, items)  # the store accepts exactly this list
    fence = FenceGeometry.from_items(store.items(FENCE), to_ne)
    assert fence.rejected == ()
    assert [z.name for z in fence.zones] == ["inclusion polygon 1", "exclusion polygon 1",
                                             "exclusion polygon 2", "inclusion circle 1",
                                             "exclusion circle 1"]
    assert [(z.first_seq, z.last_seq) for z in fence.zones] == [(0, 7), (8, 10), (11, 14), (15, 15),
                                                                (16, 16)]
    assert len(fence.zones[0].vertices_ne_m) == 8
    for (n, e), (vn, ve) in zip(U_SHAPE, fence.zones[0].vertices_ne_m):  # degE7: ~1 cm
        assert abs(vn - n) < 0.02 and abs(ve - e) < 0.02
    rp = fence.return_point_ne_m
    assert rp is not None and math.hypot(rp[0] + 15.0, rp[1] - 5.0) < 0.02
    assert fence.breaches(*rp) == []  # the return point is not a zone
    assert fence.breaches(0.0, -5.0) == []
    assert fence.breaches(5.0, 5.0) == ["outside inclusion polygon 1"]
    assert fence.breaches(12.0, 15.0) == ["inside exclusion polygon 2"]
    assert fence.breaches(-15.0, 15.5) == ["inside exclusion circle 1"]
    assert fence.breaches(-19.0, 19.0) == []


def test_two_polygons_of_one_kind_back_to_back_are_split_by_their_vertex_count():
    tri = [(0.0, 0.0), (10.0, 0.0), (0.0, 10.0)]
    far = [(100.0, 100.0), (110.0, 100.0), (110.0, 110.0), (100.0, 110.0)]
    items = polygon_items(0, FENCE_POLYGON_EXCLUSION, tri) + polygon_items(3, FENCE_POLYGON_EXCLUSION, far)
    fence = FenceGeometry.from_items(items, to_ne)
    assert [len(z.vertices_ne_m) for z in fence.zones] == [3, 4]
    assert fence.breaches(2.0, 2.0) == ["inside exclusion polygon 1"]
    assert fence.breaches(105.0, 105.0) == ["inside exclusion polygon 2"]
    assert fence.breaches(50.0, 50.0) == []  # between them: not "inside" a merged polygon


def test_degenerate_and_malformed_items_give_no_zone_and_do_not_raise():
    good = polygon_items(0, FENCE_POLYGON_INCLUSION, SQUARE)
    two = [fence_item(4, FENCE_POLYGON_EXCLUSION, 0.0, 0.0, 2), fence_item(5, FENCE_POLYGON_EXCLUSION, 1.0, 1.0, 2)]
    collinear = polygon_items(6, FENCE_POLYGON_EXCLUSION, [(0.0, 0.0), (1.0, 1.0), (2.0, 2.0)])
    repeated = polygon_items(9, FENCE_POLYGON_EXCLUSION, [(3.0, 3.0), (3.0, 3.0), (4.0, 4.0)])
    truncated = polygon_items(12, FENCE_POLYGON_EXCLUSION, [(0.0, 0.0), (5.0, 0.0), (0.0, 5.0)])[:2]
    nan_count = [fence_item(14, FENCE_POLYGON_EXCLUSION, 0.0, 0.0, math.nan)]
    circles = [fence_item(15, FENCE_CIRCLE_EXCLUSION, 0.0, 0.0, 0.0),
               fence_item(16, FENCE_CIRCLE_EXCLUSION, 0.0, 0.0, -5.0),
               fence_item(17, FENCE_CIRCLE_INCLUSION, 0.0, 0.0, math.inf)]
    other = [MissionItem(18, FRAME_GLOBAL_INT, 16, x=0, y=0, mission_type=FENCE)]  # a waypoint
    fence = FenceGeometry.from_items(good + two + collinear + repeated + truncated + nan_count
                                     + circles + other, to_ne)
    assert [z.name for z in fence.zones] == ["inclusion polygon 1"]
    assert len(fence.rejected) == 8, fence.rejected
    assert any("seq 4-5" in r for r in fence.rejected)
    assert fence.breaches(0.0, 0.0) == [] and fence.breaches(20.0, 0.0) == ["outside inclusion polygon 1"]
    for vertices in ([(0.0, 0.0), (1.0, 0.0)], [(0.0, 0.0)] * 5, [(0.0, 0.0), (1.0, 0.0), (0.0, math.nan)],
                     [(0.0, 0.0), (50.0, 0.0), (100.0, 0.0)], [(0.0, 0.0), (50.0, 0.05), (100.0, 0.0)]):
        with pytest.raises(ValueError):
            PolygonZone(vertices, inclusion=True)
    with pytest.raises(ValueError):
        CircleZone((0.0, 0.0), 0.0, inclusion=True)


def test_an_explicitly_closed_ring_is_the_same_polygon():
    closed = PolygonZone(SQUARE + [SQUARE[0]], inclusion=True)
    assert len(closed.vertices_ne_m) == 4 and closed.area_m2 == pytest.approx(400.0)
