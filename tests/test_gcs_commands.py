"""GCS commands over a real TCP link -> VehicleCommands calls and COMMAND_ACKs."""

from __future__ import annotations

import math
import time

import pytest

from autopilot.vehicle_api import MODES, CommandResult
from sitl.common.geodesy import LocalFrame
from tests.test_gcs_harness import (
    ACCEPTED,
    DENIED,
    FAILED,
    GCS_COMP,
    GCS_SYS,
    ORIGIN,
    UNSUPPORTED,
    Harness,
    M,
    command_long,
    wait_ack,
    wait_msg,
    wait_until,
)

IN_PROGRESS = M.MAV_RESULT_IN_PROGRESS
POS_ONLY = 0b0000_1111_1111_1000  # velocity, acceleration, yaw, yaw rate ignored
POS_YAW = POS_ONLY & ~(1 << 10)
VEL_ONLY_YAW_RATE = 0b0000_0101_1100_0111  # position, acceleration, yaw ignored
ACCEL_ONLY = 0b0000_1100_0011_1111


@pytest.fixture
def h(tmp_path):
    harness = Harness(tmp_path)
    try:
        yield harness
    finally:
        harness.close()


@pytest.fixture
def c(h):
    conn = h.tcp_client()
    assert conn.wait_heartbeat(timeout=5) is not None
    return conn


def test_arm_disarm_and_force_arm_call_the_vehicle_and_ack(h, c):
    command_long(c, h.sysid, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    ack = wait_ack(c, M.MAV_CMD_COMPONENT_ARM_DISARM)
    assert ack is not None and ack.result == ACCEPTED
    assert (ack.target_system, ack.target_component) == (GCS_SYS, GCS_COMP)
    command_long(c, h.sysid, M.MAV_CMD_COMPONENT_ARM_DISARM, 1, 21196)
    assert wait_ack(c, M.MAV_CMD_COMPONENT_ARM_DISARM).result == ACCEPTED
    command_long(c, h.sysid, M.MAV_CMD_COMPONENT_ARM_DISARM, 0)
    assert wait_ack(c, M.MAV_CMD_COMPONENT_ARM_DISARM).result == ACCEPTED
    assert h.vehicle.named("arm") == [(False,), (True,)]
    assert h.vehicle.named("disarm") == [(False,)]


def test_a_refused_arm_acks_the_vehicle_result_and_reports_the_reason(h, c):
    h.vehicle.results["arm"] = CommandResult(DENIED, "PreArm: no 3D GPS fix")
    command_long(c, h.sysid, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    ack = wait_ack(c, M.MAV_CMD_COMPONENT_ARM_DISARM)
    assert ack is not None and ack.result == DENIED
    text = wait_msg(c, "STATUSTEXT", lambda m: "PreArm" in m.text)
    assert text is not None and "no 3D GPS fix" in text.text


def test_mode_changes_by_do_set_mode_set_mode_message_and_pymavlink_set_mode(h, c):
    c.set_mode("GUIDED")  # pymavlink: COMMAND_LONG DO_SET_MODE, custom mode from the mapping
    ack = wait_ack(c, M.MAV_CMD_DO_SET_MODE)
    assert ack is not None and ack.result == ACCEPTED
    c.mav.set_mode_send(h.sysid, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, MODES["LOITER"])
    ack = wait_ack(c, M.MAVLINK_MSG_ID_SET_MODE)  # ArduPilot acks SET_MODE with its msg id
    assert ack is not None and ack.result == ACCEPTED
    command_long(c, h.sysid, M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 99)
    ack = wait_ack(c, M.MAV_CMD_DO_SET_MODE)
    assert ack is not None and ack.result == FAILED
    command_long(c, h.sysid, M.MAV_CMD_DO_SET_MODE, 0, MODES["RTL"])  # no custom-mode flag
    assert wait_ack(c, M.MAV_CMD_DO_SET_MODE).result == DENIED
    command_long(c, h.sysid, M.MAV_CMD_DO_SET_STANDARD_MODE, 6)  # MAV_STANDARD_MODE_MISSION
    assert wait_ack(c, M.MAV_CMD_DO_SET_STANDARD_MODE).result == ACCEPTED
    assert h.vehicle.named("set_mode") == [("GUIDED",), ("LOITER",), ("AUTO",)]


def test_takeoff_land_and_rtl_commands(h, c):
    h.update(armed=True, mode="GUIDED")
    command_long(c, h.sysid, M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 12.5)
    ack = wait_ack(c, M.MAV_CMD_NAV_TAKEOFF)
    assert (ack.result, ack.progress) == (IN_PROGRESS, 0)
    assert (ack.target_system, ack.target_component) == (GCS_SYS, GCS_COMP)
    # the vehicle reports it is up and holding: the final ACK follows on the same link
    h.update(time_s=h.t + 1.0, landed=False, landed_state=2, position_ned_m=(1.0, 2.0, -13.0),
             target_position_ned_m=(1.0, 2.0, -13.0))
    ack = wait_msg(c, "COMMAND_ACK", lambda m: m.command == M.MAV_CMD_NAV_TAKEOFF
                   and m.result != IN_PROGRESS)
    assert ack is not None and ack.result == ACCEPTED
    assert (ack.target_system, ack.target_component) == (GCS_SYS, GCS_COMP)
    h.update(landed=True, landed_state=1, armed=False)  # on the ground: LAND has nothing to wait for
    command_long(c, h.sysid, M.MAV_CMD_NAV_LAND)
    assert wait_ack(c, M.MAV_CMD_NAV_LAND).result == ACCEPTED
    h.vehicle.results["return_to_launch"] = CommandResult(FAILED)
    command_long(c, h.sysid, M.MAV_CMD_NAV_RETURN_TO_LAUNCH)
    assert wait_ack(c, M.MAV_CMD_NAV_RETURN_TO_LAUNCH).result == FAILED
    c.mav.command_int_send(h.sysid, 1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                           M.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 0, 0, 7.0)
    assert wait_ack(c, M.MAV_CMD_NAV_TAKEOFF).result == IN_PROGRESS
    assert h.vehicle.named("takeoff") == [(12.5,), (7.0,)]
    assert h.vehicle.named("land") == [()] and h.vehicle.named("return_to_launch") == [()]


def test_unknown_command_is_unsupported_and_touches_nothing(h, c):
    before = list(h.vehicle.calls)
    command_long(c, h.sysid, M.MAV_CMD_DO_SET_SERVO, 5, 1500)
    assert wait_ack(c, M.MAV_CMD_DO_SET_SERVO).result == UNSUPPORTED
    c.mav.command_int_send(h.sysid, 1, 0, 31000, 0, 0, 1, 2, 3, 4, 5, 6, 7)
    assert wait_ack(c, 31000).result == UNSUPPORTED
    assert h.vehicle.calls == before


def test_commands_for_another_system_are_ignored(h, c):
    command_long(c, h.sysid + 100, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    command_long(c, h.sysid, M.MAV_CMD_NAV_LAND)  # then one for us, as a marker
    assert wait_ack(c, M.MAV_CMD_NAV_LAND) is not None
    assert h.vehicle.named("arm") == []


def test_position_target_local_ned_position_mask_goes_to_goto_ned(h, c):
    # LOCAL_NED: from the EKF origin, the frame LOCAL_POSITION_NED reports (home, 2 m above
    # the origin, plays no part)
    c.mav.set_position_target_local_ned_send(0, h.sysid, 1, M.MAV_FRAME_LOCAL_NED, POS_ONLY,
                                             10.0, -5.0, -20.0, 9, 9, 9, 9, 9, 9, 1.0, 1.0)
    assert wait_until(lambda: h.vehicle.named("goto_ned"))
    n, e, d, yaw = h.vehicle.named("goto_ned")[0]
    assert (n, e, d) == (10.0, -5.0, -20.0) and yaw is None
    # LOCAL_OFFSET_NED: offset from the current position (1, 2, -0.5), yaw used
    c.mav.set_position_target_local_ned_send(0, h.sysid, 1, M.MAV_FRAME_LOCAL_OFFSET_NED,
                                             POS_YAW, 3.0, 0.0, -1.0, 0, 0, 0, 0, 0, 0, 0.25, 0)
    assert wait_until(lambda: len(h.vehicle.named("goto_ned")) == 2)
    n, e, d, yaw = h.vehicle.named("goto_ned")[1]
    assert (n, e, d) == pytest.approx((4.0, 2.0, -1.5)) and yaw == pytest.approx(0.25)
    assert h.vehicle.named("set_velocity_ned") == []


def test_position_target_local_ned_velocity_mask_goes_to_set_velocity(h, c):
    c.mav.set_position_target_local_ned_send(0, h.sysid, 1, M.MAV_FRAME_LOCAL_NED,
                                             VEL_ONLY_YAW_RATE, 50, 50, 50, 1.0, 2.0, -0.5,
                                             0, 0, 0, 0.0, 0.3)
    assert wait_until(lambda: h.vehicle.named("set_velocity_ned"))
    vn, ve, vd, yaw, rate = h.vehicle.named("set_velocity_ned")[0]
    assert (vn, ve, vd) == (1.0, 2.0, -0.5) and yaw is None and rate == pytest.approx(0.3)
    # BODY_NED: forward velocity rotated by the current yaw (0.5 rad)
    c.mav.set_position_target_local_ned_send(0, h.sysid, 1, M.MAV_FRAME_BODY_NED,
                                             VEL_ONLY_YAW_RATE | (1 << 11), 0, 0, 0, 2.0, 0.0,
                                             0.0, 0, 0, 0, 0, 0)
    assert wait_until(lambda: len(h.vehicle.named("set_velocity_ned")) == 2)
    vn, ve, vd, yaw, rate = h.vehicle.named("set_velocity_ned")[1]
    assert (vn, ve) == pytest.approx((2.0 * math.cos(0.5), 2.0 * math.sin(0.5)), abs=1e-6)
    assert rate is None
    # acceleration-only targets are not in the seam: nothing is called
    c.mav.set_position_target_local_ned_send(0, h.sysid, 1, M.MAV_FRAME_LOCAL_NED, ACCEL_ONLY,
                                             0, 0, 0, 0, 0, 0, 1, 1, 1, 0, 0)
    command_long(c, h.sysid, M.MAV_CMD_NAV_LAND)  # marker: processed after the target
    assert wait_ack(c, M.MAV_CMD_NAV_LAND) is not None
    assert len(h.vehicle.named("set_velocity_ned")) == 2 and h.vehicle.named("goto_ned") == []


def test_position_target_global_falls_back_to_ned_when_goto_global_is_unsupported(h, c):
    lat0, lon0, alt0 = ORIGIN
    lat, lon = lat0 + 0.0002, lon0 - 0.0003
    c.mav.set_position_target_global_int_send(0, h.sysid, 1,
                                              M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, POS_ONLY,
                                              round(lat * 1e7), round(lon * 1e7), 15.0,
                                              0, 0, 0, 0, 0, 0, 0, 0)
    assert wait_until(lambda: h.vehicle.named("goto_global"))
    glat, glon, galt, _ = h.vehicle.named("goto_global")[0]
    assert (glat, glon, galt) == pytest.approx((lat, lon, 15.0), abs=1e-7)
    assert h.vehicle.named("goto_ned") == []  # accepted: no fallback
    h.vehicle.results["goto_global"] = CommandResult(UNSUPPORTED)
    c.mav.set_position_target_global_int_send(0, h.sysid, 1, M.MAV_FRAME_GLOBAL_INT, POS_ONLY,
                                              round(lat * 1e7), round(lon * 1e7),
                                              alt0 + 30.0, 0, 0, 0, 0, 0, 0, 0, 0)
    assert wait_until(lambda: h.vehicle.named("goto_ned"))
    n, e, d, _ = h.vehicle.named("goto_ned")[0]
    en, ee, ed = LocalFrame(*ORIGIN).lla_to_ned(round(lat * 1e7) * 1e-7,
                                                round(lon * 1e7) * 1e-7, alt0 + 30.0)
    assert (n, e, d) == pytest.approx((en, ee, ed), abs=1e-3)
    assert h.vehicle.named("goto_global")[1][2] == pytest.approx(28.0)  # AMSL -> above home


def test_mavsdk_style_goto_switches_to_guided_then_repositions(h, c):
    lat0, lon0, alt0 = ORIGIN
    h.update(mode="LOITER")
    c.mav.command_int_send(h.sysid, 1, M.MAV_FRAME_GLOBAL_INT, M.MAV_CMD_DO_REPOSITION, 0, 0,
                           -1, M.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, 0, 0,
                           round((lat0 + 1e-4) * 1e7), round(lon0 * 1e7), alt0 + 12.0)
    ack = wait_ack(c, M.MAV_CMD_DO_REPOSITION)
    assert ack is not None and ack.result == ACCEPTED
    assert h.vehicle.calls[-2] == ("set_mode", ("GUIDED",))
    name, (lat, lon, alt_rel, _yaw) = h.vehicle.calls[-1]
    assert name == "goto_global" and alt_rel == pytest.approx(10.0)
    c.mav.command_int_send(h.sysid, 1, M.MAV_FRAME_GLOBAL_INT, M.MAV_CMD_DO_REPOSITION, 0, 0,
                           -1, 0, 0, 0, round(lat0 * 1e7), round(lon0 * 1e7), alt0 + 12.0)
    assert wait_ack(c, M.MAV_CMD_DO_REPOSITION).result == DENIED  # not GUIDED, no flag


def test_message_interval_commands_ack_and_reject_unknown_messages(h, c):
    command_long(c, h.sysid, M.MAV_CMD_SET_MESSAGE_INTERVAL,
                 M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 1e6)
    assert wait_ack(c, M.MAV_CMD_SET_MESSAGE_INTERVAL).result == ACCEPTED
    command_long(c, h.sysid, M.MAV_CMD_GET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE)
    mi = wait_msg(c, "MESSAGE_INTERVAL")
    assert mi is not None and mi.interval_us == 1_000_000
    command_long(c, h.sysid, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ADSB_VEHICLE, 1e5)
    assert wait_ack(c, M.MAV_CMD_SET_MESSAGE_INTERVAL).result == DENIED


def test_home_position_request_fails_until_home_is_set(h, c):
    h.update(home_set=False)
    command_long(c, h.sysid, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION)
    assert wait_ack(c, M.MAV_CMD_REQUEST_MESSAGE).result == FAILED
    h.update(home_set=True)
    command_long(c, h.sysid, M.MAV_CMD_GET_HOME_POSITION)
    assert wait_ack(c, M.MAV_CMD_GET_HOME_POSITION).result == ACCEPTED
    home = wait_msg(c, "HOME_POSITION")
    assert home is not None
    assert home.latitude == round(ORIGIN[0] * 1e7) and home.altitude == round((ORIGIN[2] + 2) * 1e3)
    assert home.z == pytest.approx(-2.0, abs=1e-6)  # 2 m above the origin, NED


def test_set_home_speed_yaw_and_mission_commands(h, c):
    command_long(c, h.sysid, M.MAV_CMD_DO_SET_HOME, 1)
    command_long(c, h.sysid, M.MAV_CMD_DO_SET_HOME, 0, 0, 0, 0, 42.0, -71.0, 55.0)
    command_long(c, h.sysid, M.MAV_CMD_DO_CHANGE_SPEED, 1, 4.5, -1)
    command_long(c, h.sysid, M.MAV_CMD_CONDITION_YAW, 90, 30, 1, 0)
    command_long(c, h.sysid, M.MAV_CMD_MISSION_START)  # disarmed: FAILED, as ArduPilot
    command_long(c, h.sysid, M.MAV_CMD_DO_SET_MISSION_CURRENT, 3)  # no mission: FAILED
    results = {}
    deadline = time.monotonic() + 5
    while len(results) < 5 and time.monotonic() < deadline:
        m = c.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.5)
        if m is not None:
            results.setdefault(m.command, []).append(m.result)
    assert results[M.MAV_CMD_DO_SET_HOME] == [ACCEPTED, ACCEPTED]
    assert results[M.MAV_CMD_DO_CHANGE_SPEED] == [ACCEPTED]
    assert results[M.MAV_CMD_CONDITION_YAW] == [ACCEPTED]
    assert results[M.MAV_CMD_MISSION_START] == [FAILED]
    assert results[M.MAV_CMD_DO_SET_MISSION_CURRENT] == [FAILED]
    assert h.vehicle.named("set_home") == [(None, None, None), (42.0, -71.0, 55.0)]
    assert h.vehicle.named("set_speed") == [(4.5,)]
    (yaw, rate, relative), = h.vehicle.named("set_yaw")
    assert yaw == pytest.approx(math.pi / 2) and rate == pytest.approx(math.radians(30))
    assert relative is False


def test_reboot_runs_the_callback_after_the_ack_and_is_refused_when_armed(tmp_path):
    rebooted = []
    with Harness(tmp_path, reboot_cb=lambda: rebooted.append(True)) as h:
        c = h.tcp_client()
        c.wait_heartbeat(timeout=5)
        h.update(armed=True)
        command_long(c, h.sysid, M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 1)
        assert wait_ack(c, M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN).result == FAILED
        h.update(armed=False)
        command_long(c, h.sysid, M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 1)
        assert wait_ack(c, M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN).result == ACCEPTED
        assert wait_until(lambda: rebooted == [True])
        command_long(c, h.sysid, M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 2)  # shutdown
        assert wait_ack(c, M.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN).result == UNSUPPORTED


def test_ftp_requests_are_nakked_back_to_the_sender(h, c):
    payload = [0] * 251
    payload[0], payload[2], payload[3] = 7, 1, 4  # seq 7, session 1, OpenFileRO
    name = b"@PARAM/param.pck"
    payload[4] = len(name)
    payload[12:12 + len(name)] = list(name)
    c.mav.file_transfer_protocol_send(0, h.sysid, 1, payload)
    ftp = wait_msg(c, "FILE_TRANSFER_PROTOCOL")
    assert ftp is not None
    assert (ftp.target_system, ftp.target_component) == (GCS_SYS, GCS_COMP)
    p = list(ftp.payload)
    assert p[0] | (p[1] << 8) == 8 and p[2] == 1  # seq + 1, same session
    assert p[3] == 129 and p[5] == 4  # NAK of OpenFileRO


def test_gcs_heartbeats_are_tracked_but_other_heartbeats_are_not(h, c):
    assert h.server.last_gcs_heartbeat_s is None
    c.mav.heartbeat_send(M.MAV_TYPE_ONBOARD_CONTROLLER, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    command_long(c, h.sysid, M.MAV_CMD_NAV_LAND)
    assert wait_ack(c, M.MAV_CMD_NAV_LAND) is not None
    assert h.server.last_gcs_heartbeat_s is None
    t_before = h.t
    c.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    assert wait_until(lambda: h.server.last_gcs_heartbeat_s is not None)
    assert h.server.last_gcs_heartbeat_s >= t_before


def test_only_gcs_heartbeats_from_sysid_mygcs_reset_the_gcs_failsafe_timer(h, c):
    """ArduPilot's SYSID_MYGCS (default 255): a ground station with another system id, e.g.
    MAVSDK's default 245, is served but does not keep the GCS failsafe quiet."""
    other = h.tcp_client(source_system=245)
    assert other.wait_heartbeat(timeout=5) is not None
    other.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    command_long(other, h.sysid, M.MAV_CMD_NAV_LAND)  # marker: the heartbeat was handled
    assert wait_ack(other, M.MAV_CMD_NAV_LAND) is not None
    assert h.server.last_gcs_heartbeat_s is None
    assert any(lk.last_gcs_heartbeat_s is not None for lk in h.server.links.active)  # link-level: any GCS
    # SYSID_MYGCS = 245: now that one counts and 255 does not
    c.param_set_send("SYSID_MYGCS", 245)
    pv = wait_msg(c, "PARAM_VALUE", lambda m: m.param_id == "SYSID_MYGCS")
    assert pv is not None and pv.param_value == 245
    t_before = h.t
    other.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    assert wait_until(lambda: h.server.last_gcs_heartbeat_s is not None)
    heard = h.server.last_gcs_heartbeat_s
    assert heard >= t_before
    c.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)  # system id 255
    command_long(c, h.sysid, M.MAV_CMD_NAV_LAND)
    assert wait_ack(c, M.MAV_CMD_NAV_LAND) is not None
    assert h.server.last_gcs_heartbeat_s == heard


def test_param_set_is_echoed_and_stored(h, c):
    c.param_set_send("RTL_ALT", 2500)
    pv = wait_msg(c, "PARAM_VALUE", lambda m: m.param_id == "RTL_ALT")
    assert pv is not None and pv.param_value == 2500
    assert h.registry.get("RTL_ALT") == 2500
