"""AUTO: a mission uploaded over the MAVLink mission protocol is flown (process level)."""

from __future__ import annotations

import math

import numpy as np

from sitl.common.geodesy import LocalFrame
from tests.vehicle_harness import MAV, Vehicle

INSTANCE = 113


def _upload(v: Vehicle, items) -> int:
    """Upload MISSION_ITEM_INTs the way a GCS does; returns the MISSION_ACK type."""
    m = v.m
    m.mav.mission_count_send(m.target_system, 1, len(items), MAV.MAV_MISSION_TYPE_MISSION)
    while True:
        msg = v.wait_until(lambda x: x.get_type() in ("MISSION_REQUEST", "MISSION_REQUEST_INT",
                                                       "MISSION_ACK"), 10.0, "mission request")
        if msg.get_type() == "MISSION_ACK":
            return msg.type
        seq, frame, cmd, p1, p2, p3, p4, lat, lon, alt = items[msg.seq]
        m.mav.mission_item_int_send(m.target_system, 1, seq, frame, cmd, 0, 1, p1, p2, p3, p4,
                                    int(lat * 1e7), int(lon * 1e7), alt, MAV.MAV_MISSION_TYPE_MISSION)


def test_auto_flies_takeoff_waypoints_and_rtl(tmp_path):
    with Vehicle(INSTANCE, tmp_path) as v:
        v.wait_until(lambda m: m.get_type() == "HOME_POSITION" or (
            m.get_type() == "GLOBAL_POSITION_INT" and m.lat != 0), 30, "position")
        gp = v.wait_until(lambda m: m.get_type() == "GLOBAL_POSITION_INT" and m.lat != 0, 10, "gp")
        lat0, lon0 = gp.lat * 1e-7, gp.lon * 1e-7
        here = LocalFrame(lat0, lon0, 0.0)
        wp1 = here.ned_to_lla(40.0, 0.0, 0.0)
        wp2 = here.ned_to_lla(40.0, 30.0, 0.0)
        rel = MAV.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
        items = [
            (0, MAV.MAV_FRAME_GLOBAL_INT, MAV.MAV_CMD_NAV_WAYPOINT, 0, 0, 0, 0, lat0, lon0, 0.0),
            (1, rel, MAV.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0.0, 0.0, 10.0),
            (2, rel, MAV.MAV_CMD_NAV_WAYPOINT, 2.0, 2.0, 0, 0, wp1[0], wp1[1], 10.0),
            (3, rel, MAV.MAV_CMD_DO_CHANGE_SPEED, 1, 3.0, -1, 0, 0.0, 0.0, 0.0),
            (4, rel, MAV.MAV_CMD_NAV_WAYPOINT, 0, 2.0, 0, 0, wp2[0], wp2[1], 12.0),
            (5, rel, MAV.MAV_CMD_NAV_RETURN_TO_LAUNCH, 0, 0, 0, 0, 0.0, 0.0, 0.0),
        ]
        assert _upload(v, items) == MAV.MAV_MISSION_ACCEPTED
        assert v.set_mode("LOITER") == 0
        v.wait_until(lambda m: m.get_type() == "SYS_STATUS"
                     and m.onboard_control_sensors_health & MAV.MAV_SYS_STATUS_AHRS, 30, "AHRS")
        t0 = v.sim_s
        while v.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1) != 0:
            v.wait_sim(v.sim_s + 1.0)
            assert v.sim_s - t0 < 30
        assert v.set_mode("AUTO") == 0
        reached = set()
        def done(m):
            if m.get_type() == "MISSION_ITEM_REACHED":
                reached.add(m.seq)
            return m.get_type() == "HEARTBEAT" and not m.base_mode & MAV.MAV_MODE_FLAG_SAFETY_ARMED
        v.wait_until(done, 200.0, "mission flown and disarmed")
        _, truth = v.stop()
    assert {1, 2, 4} <= reached, reached
    # the helicopter passed both waypoints (truth, within the GPS's absolute error)
    home = v  # noqa: F841
    pos = np.column_stack([truth["x_n"], truth["y_e"]])
    origin = pos[0]
    for n, e in ((40.0, 0.0), (40.0, 30.0)):
        d = np.min(np.hypot(pos[:, 0] - origin[0] - n, pos[:, 1] - origin[1] - e))
        assert d < 3.0, (n, e, d)
    assert math.hypot(*(pos[-1] - origin)) < 3.0  # back home
    assert np.max(-truth["z_d"]) > 9.0
