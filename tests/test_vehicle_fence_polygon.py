"""Polygon geofence from the fence mission, in flight (process level; autopilot/fence.py).

A real ``xcell-vehicle`` (``--speedup 0``, everything waits on sim time): a concave inclusion
polygon around the take-off spot (north edge 30 m north of it) is uploaded over the MAVLink
mission protocol (MISSION_COUNT / MISSION_ITEM_INT, MAV_MISSION_TYPE_FENCE), FENCE_TYPE = 4
(polygons only: the altitude and FENCE_RADIUS circle fences are off) and FENCE_ENABLE = 1.
Hovering at 10 m inside trips nothing; a GUIDED goto 60 m north (outside the polygon, well
inside the 300 m FENCE_RADIUS) is cut off at the polygon edge by a STATUSTEXT naming the
zone and a switch to RTL; the helicopter stops within twice its stopping distance
(WPNAV_SPEED 5 m/s at WPNAV_ACCEL 2.5 m/s^2: 5 m) past the edge and comes back inside.
"""

from __future__ import annotations

from sitl.common.geodesy import LocalFrame
from tests.vehicle_harness import MAV, Vehicle, upload_items

INSTANCE = 170
RTL, GUIDED = 6, 4
FENCE = MAV.MAV_MISSION_TYPE_FENCE
EDGE_N_M = 30.0  # north edge of the polygon, from the take-off spot
#: concave (a notch in the south side), (north_m, east_m) from the take-off spot
POLYGON_NE_M = [(-30.0, -30.0), (EDGE_N_M, -30.0), (EDGE_N_M, 30.0), (-30.0, 30.0), (-10.0, 0.0)]
STOP_M = 5.0 ** 2 / (2.0 * 2.5)  # stopping distance at WPNAV_SPEED / WPNAV_ACCEL (defaults)


def set_param(v: Vehicle, name: str, value: float) -> float:
    v.m.mav.param_set_send(v.m.target_system, 1, name.encode(), value, MAV.MAV_PARAM_TYPE_REAL32)
    echo = v.wait_until(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == name, 3.0, f"{name} echo")
    return echo.param_value


def test_leaving_an_inclusion_polygon_reports_the_zone_and_rtls_at_the_edge(tmp_path):
    with Vehicle(INSTANCE, tmp_path) as v:
        gp = v.wait_until(lambda m: m.get_type() == "GLOBAL_POSITION_INT" and m.lat != 0, 30.0, "position")
        lp = v.wait_until(lambda m: m.get_type() == "LOCAL_POSITION_NED", 2.0, "local position")
        n0, e0 = lp.x, lp.y  # where gp is (on the ground, at rest)
        here = LocalFrame(gp.lat * 1e-7, gp.lon * 1e-7, 0.0)
        vertices = [here.ned_to_lla(n, e, 0.0)[:2] for n, e in POLYGON_NE_M]
        items = [(MAV.MAV_FRAME_GLOBAL_INT, MAV.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
                  len(vertices), 0, 0, 0, round(lat * 1e7), round(lon * 1e7), 0.0) for lat, lon in vertices]
        assert upload_items(v, FENCE, items) == MAV.MAV_MISSION_ACCEPTED
        assert set_param(v, "FENCE_TYPE", 4) == 4
        assert set_param(v, "FENCE_ENABLE", 1) == 1
        v.take_off(10.0)
        z_home = v.msgs["HOME_POSITION"][-1].z
        n_texts = len(v.msgs.get("STATUSTEXT", []))
        v.wait_sim(v.sim_s + 2.0)
        assert not [m.text for m in v.msgs.get("STATUSTEXT", [])[n_texts:] if "Fence" in m.text]  # inside
        v.goto_local(n0 + 2.0 * EDGE_N_M, e0, z_home - 10.0)  # 60 m north: outside, < FENCE_RADIUS
        t_cmd = v.sim_s
        text = v.wait_until(lambda m: m.get_type() == "STATUSTEXT" and "Fence breach" in m.text, 30.0,
                            "fence breach STATUSTEXT")
        n_before = v.local_position()[0] - n0  # the last telemetry before the text and the first after
        n_after = v.wait_until(lambda m: m.get_type() == "LOCAL_POSITION_NED", 1.0, "position").x - n0
        v.wait_until(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == RTL, 3.0, "RTL after the breach")
        v.wait_until(lambda m: m.get_type() == "LOCAL_POSITION_NED" and m.x - n0 < EDGE_N_M - 1.0, 30.0,
                     "back inside the polygon")
        assert v.msgs["HEARTBEAT"][-1].custom_mode == RTL
        north = [m.x - n0 for m in v.msgs["LOCAL_POSITION_NED"] if m.time_boot_ms * 1e-3 >= t_cmd]
        v.stop()
    print(f"breach '{text.text}' between {n_before:.2f} and {n_after:.2f} m north (edge {EDGE_N_M:g} m); "
          f"farthest north {max(north):.2f} m")
    assert text.text == "Fence breach: outside inclusion polygon 1, RTL"
    # at the edge: reported between two 20 Hz telemetry samples (<= 0.25 m apart at 5 m/s)
    assert n_before < EDGE_N_M + 1.0 and EDGE_N_M <= n_after < EDGE_N_M + 1.0
    assert EDGE_N_M < max(north) < EDGE_N_M + 2.0 * STOP_M
    with open(v.stderr.name) as f:
        stderr = f.read()
    assert "Traceback" not in stderr
    # the geometry was built once from the uploaded list (not per failsafe check)
    assert stderr.count("fence: 1 zone(s) from 5 item(s)") == 1, stderr
