"""The mission report's pure core: cross-track error per leg flown, from a track and the items'
MISSION_ITEM_REACHED / MISSION_CURRENT times (no processes)."""

from __future__ import annotations

import numpy as np
import pytest

from autopilot.harness.mission_report import horizontal_speed_m_s, leg_errors, segment_distance_m
from autopilot.mavlink.mission import NAV_LOITER_TURNS, NAV_TAKEOFF, NAV_WAYPOINT, MissionItem
from sitl.common.geodesy import LocalFrame

FRAME = LocalFrame(42.3601, -71.0942, 6.5)


def item(seq: int, n: float, e: float, command: int = NAV_WAYPOINT, **kw) -> MissionItem:
    lat, lon, _ = FRAME.ned_to_lla(n, e, 0.0)
    return MissionItem.at(seq, command, lat, lon, 20.0, **kw)


def track(points: list[tuple[float, float, float]]) -> np.ndarray:
    """Truth-like records through (t, north, east) points, linear in between, 50 Hz."""
    p = np.array(points, float)
    t = np.arange(p[0, 0], p[-1, 0] + 1e-9, 0.02)
    out = np.zeros(len(t), dtype=[(n, "<f8") for n in ("t_s", "x_n", "y_e", "z_d")])
    out["t_s"], out["x_n"], out["y_e"] = t, np.interp(t, p[:, 0], p[:, 1]), np.interp(t, p[:, 0], p[:, 2])
    out["z_d"] = -20.0
    return out


def test_segment_distance_is_perpendicular_inside_and_to_the_ends_outside():
    d = segment_distance_m(np.array([[50.0, 3.0], [-4.0, 3.0], [110.0, 0.0]]), (0.0, 0.0), (100.0, 0.0))
    assert d == pytest.approx([3.0, 5.0, 10.0])


def test_each_leg_is_judged_over_its_own_time_and_a_bulge_shows_on_its_leg_only():
    items = [item(1, 0, 0, NAV_TAKEOFF), item(2, 100, 0), item(3, 100, 100)]
    # north leg with a 4 m bulge to the east half-way, then a straight east leg
    tr = track([(0, 0, 0), (10, 50, 4), (20, 100, 0), (40, 100, 100)])
    legs = leg_errors(tr, items, [(1, 0.0), (2, 20.0), (3, 40.0)], FRAME)
    assert [(lg.from_seq, lg.to_seq) for lg in legs] == [(1, 2), (2, 3)]
    assert legs[0].max_cross_track_m == pytest.approx(4.0, abs=0.05)
    assert legs[1].max_cross_track_m == pytest.approx(0.0, abs=0.02)  # the items are at 1e-7 deg (~1 cm)


def test_a_leg_starts_when_its_item_became_current():
    items = [item(1, 0, 0, NAV_TAKEOFF), item(2, 100, 0), item(3, 100, 100)]
    # at item 2 it waits 20 s, drifting 6 m west and back (a CONDITION_DELAY, say), then flies east
    tr = track([(0, 0, 0), (20, 100, 0), (30, 100, -6), (40, 100, 0), (60, 100, 100)])
    reached = [(1, 0.0), (2, 20.0), (3, 60.0)]
    from_reach = leg_errors(tr, items, reached, FRAME)
    from_current = leg_errors(tr, items, reached, FRAME, started={3: 40.0})
    assert from_reach[1].max_cross_track_m == pytest.approx(6.0, abs=0.05)
    assert from_current[1].t_start_s == 40.0 and from_current[1].max_cross_track_m < 0.05


@pytest.mark.parametrize("command, expected_max_m", [(NAV_LOITER_TURNS, 0.0), (NAV_WAYPOINT, 10 * np.cos(0.8))])
def test_a_leg_after_a_loiter_starts_where_the_vehicle_left_the_circle(command, expected_max_m):
    items = [item(1, 0, 0, NAV_TAKEOFF), item(2, 100, 0, command, param3=10.0), item(3, 100, 100)]
    # 20 s on a 10 m circle round item 2, leaving it at 0.8 rad (north-east) straight for item 3
    arc = [(20 + k, 100 + 10 * np.cos(k * 0.04), 10 * np.sin(k * 0.04)) for k in range(21)]
    tr = track([(0, 0, 0), (19.9, 100, 0), *arc, (60, 100, 100)])
    legs = leg_errors(tr, items, [(1, 0.0), (2, 20.0), (3, 60.0)], FRAME, started={3: 40.0})
    # a waypoint there: the leg is judged from its position, so the exit line is off it
    assert legs[1].max_cross_track_m == pytest.approx(expected_max_m, abs=0.1)


def test_ground_speed_from_the_track():
    tr = track([(0, 0, 0), (10, 30, 40)])
    assert horizontal_speed_m_s(tr) == pytest.approx(np.full(len(tr), 5.0))
