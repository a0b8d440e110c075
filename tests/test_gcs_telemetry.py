"""Telemetry builders and per-link stream schedules (no sockets).

Every message is packed by a MAVLink 2 encoder and parsed back by a fresh pymavlink parser,
so the tests see what a client sees.
"""

from __future__ import annotations

import math
import socket

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink2
from pymavlink.dialects.v20 import development as mavdev

from autopilot.mavlink import telemetry as tm
from autopilot.mavlink.gcs import GcsServer
from autopilot.mavlink.mission import MissionStore
from autopilot.mavlink.params import standard_registry
from autopilot.vehicle_api import MODES
from tests.test_gcs_harness import ORIGIN, RecordingVehicle, healthy_status, next_instance

M = mavlink2
SYSID = 7


def roundtrip(msg, dialect=mavlink2):
    enc = mavlink2.MAVLink(None, SYSID, 1)
    out = dialect.MAVLink(None).parse_buffer(bytes(msg.pack(enc))) or []
    assert len(out) == 1
    assert out[0].get_type() == msg.get_type()  # decoded, not BAD_DATA / UNKNOWN_<id>
    return out[0]


@pytest.fixture
def telem():
    return tm.Telemetry(SYSID)


def mavsdk_health(sys_status) -> dict[str, bool]:
    """MAVSDK's Telemetry health flags from SYS_STATUS (its documented ArduPilot rules)."""
    present, health = sys_status.onboard_control_sensors_present, \
        sys_status.onboard_control_sensors_health

    def ok(bit):
        return bool(present & bit) and bool(health & bit)

    gps = ok(M.MAV_SYS_STATUS_SENSOR_GPS)
    return {"gyro": ok(M.MAV_SYS_STATUS_SENSOR_3D_GYRO),
            "accel": ok(M.MAV_SYS_STATUS_SENSOR_3D_ACCEL),
            "mag": ok(M.MAV_SYS_STATUS_SENSOR_3D_MAG), "global": gps, "local": gps,
            "armable": bool(health & M.MAV_SYS_STATUS_PREARM_CHECK)}


def test_heartbeat_base_mode_follows_ardupilot_copter(telem):
    custom = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    for mode, number in MODES.items():
        for armed in (False, True):
            hb = roundtrip(telem.heartbeat(healthy_status(mode=mode, armed=armed)))
            assert hb.custom_mode == number
            assert hb.base_mode & custom
            assert bool(hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED) == armed
            assert bool(hb.base_mode & M.MAV_MODE_FLAG_GUIDED_ENABLED) == (
                mode in ("AUTO", "GUIDED", "LOITER", "RTL", "POSHOLD", "BRAKE"))
            assert mavutil.mode_string_v10(hb) == mode  # pymavlink / MAVProxy names it


def test_system_status_standby_active_critical(telem):
    def state(**kw):
        return roundtrip(telem.heartbeat(healthy_status(**kw))).system_status

    assert state(landed=True) == M.MAV_STATE_STANDBY
    assert state(armed=True, landed=False) == M.MAV_STATE_ACTIVE
    assert state(armed=True, landed=False, nav_healthy=False) == M.MAV_STATE_CRITICAL


def test_sys_status_gives_mavsdk_health_all_ok_when_ready(telem):
    ss = roundtrip(telem.sys_status(healthy_status()))
    assert all(mavsdk_health(ss).values()), mavsdk_health(ss)
    assert ss.onboard_control_sensors_present & M.MAV_SYS_STATUS_AHRS
    assert ss.onboard_control_sensors_health & M.MAV_SYS_STATUS_AHRS
    assert ss.battery_remaining == 80


def test_sys_status_reports_what_is_missing(telem):
    no_fix = mavsdk_health(roundtrip(telem.sys_status(healthy_status(gps_fix_type=1))))
    assert not no_fix["global"] and not no_fix["armable"] and no_fix["gyro"]
    no_nav = roundtrip(telem.sys_status(healthy_status(nav_healthy=False)))
    assert not no_nav.onboard_control_sensors_health & M.MAV_SYS_STATUS_AHRS
    assert not mavsdk_health(no_nav)["armable"]
    no_imu = mavsdk_health(roundtrip(telem.sys_status(healthy_status(accel_m_s2=(0, 0, 0)))))
    assert not no_imu["gyro"] and not no_imu["accel"]
    flying = roundtrip(telem.sys_status(healthy_status(armed=True, landed=False,
                                                       gps_fix_type=3)))
    assert mavsdk_health(flying)["armable"]  # last pre-arm result kept while armed
    assert flying.onboard_control_sensors_enabled & M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS


def test_geofence_bits_follow_ardupilot(telem):
    fence = M.MAV_SYS_STATUS_GEOFENCE
    off = roundtrip(telem.sys_status(healthy_status()))
    assert not off.onboard_control_sensors_present & fence
    assert off.onboard_control_sensors_health & fence  # healthy unless breached (MAVProxy)
    on = roundtrip(tm.Telemetry(SYSID, fence_enabled=lambda: True).sys_status(
        healthy_status(fence_breached=True)))
    assert on.onboard_control_sensors_present & fence
    assert on.onboard_control_sensors_enabled & fence
    assert not on.onboard_control_sensors_health & fence


def test_ekf_status_flags(telem):
    healthy = roundtrip(telem.ekf_status_report(healthy_status())).flags
    assert healthy == 831  # attitude, velocities, positions, predicted positions
    aligned = roundtrip(telem.ekf_status_report(healthy_status(nav_healthy=False))).flags
    assert aligned & M.EKF_ATTITUDE and not aligned & M.EKF_POS_HORIZ_ABS
    raw = roundtrip(telem.ekf_status_report(healthy_status(nav_healthy=False,
                                                           nav_aligned=False))).flags
    assert raw == M.EKF_UNINITIALIZED


def test_position_messages_scale_and_frames(telem):
    st = healthy_status(velocity_ned_m_s=(1.25, -0.5, -2.0), euler_rad=(0.1, -0.2, -math.pi / 2),
                        alt_rel_m=12.345, alt_msl_m=22.345)
    gp = roundtrip(telem.global_position_int(st, 3.5))
    assert gp.time_boot_ms == 3500
    assert gp.lat == round(ORIGIN[0] * 1e7) and gp.relative_alt == 12345
    assert (gp.vx, gp.vy, gp.vz) == (125, -50, -200)
    assert gp.hdg == 27000
    lp = roundtrip(telem.local_position_ned(st, 3.5))
    assert (lp.x, lp.y, lp.z) == pytest.approx(st.position_ned_m)
    hud = roundtrip(telem.vfr_hud(st))
    assert hud.heading == 270 and hud.climb == pytest.approx(2.0)
    assert hud.groundspeed == pytest.approx(math.hypot(1.25, 0.5), rel=1e-6)
    att = roundtrip(telem.attitude(st, 3.5))
    assert (att.roll, att.pitch, att.yaw) == pytest.approx((0.1, -0.2, -math.pi / 2))
    gps = roundtrip(telem.gps_raw_int(st, 3.5))
    assert gps.fix_type == 3 and gps.eph == 90 and gps.satellites_visible == 12
    ext = roundtrip(telem.extended_sys_state(healthy_status(landed_state=2)))
    assert ext.landed_state == M.MAV_LANDED_STATE_IN_AIR
    assert ext.vtol_state == M.MAV_VTOL_STATE_UNDEFINED  # MAVSDK: not a VTOL


def test_servo_outputs_map_hil_controls_to_microseconds(telem):
    st = healthy_status(actuators=(-1.0, 0.0, 1.0, 0.5, 0.25))
    so = roundtrip(telem.servo_output_raw(st, 1.0))
    assert (so.servo1_raw, so.servo2_raw, so.servo3_raw, so.servo4_raw, so.servo5_raw) == (
        1000, 1500, 2000, 1750, 1250)


def test_every_message_packs_even_from_nonsense_values(telem):
    nan = math.nan
    st = healthy_status(position_ned_m=(nan, 1e12, -1e12), velocity_ned_m_s=(nan, nan, 1e9),
                        euler_rad=(nan, math.inf, nan), lat_deg=nan, lon_deg=1e9,
                        alt_msl_m=-1e12, gps_eph=nan, gps_fix_type=99, fuel_fraction=nan,
                        actuators=(nan, 7.0, -7.0, math.inf, nan, 0.3),
                        target_position_ned_m=(1.0, 2.0, -3.0), target_yaw_rad=0.2,
                        accel_m_s2=(1e9, nan, 0.0), temperature_c=1e9, wp_distance_m=1e9)
    built = 0
    for mid in sorted(telem.supported_ids - {tm.AVAILABLE_MODES}):
        msg = telem.build(mid, st, 1e7)
        if msg is not None:
            back = roundtrip(msg, mavdev if mid in (tm.CURRENT_MODE, tm.AVAILABLE_MODES) else mavlink2)
            assert back.get_type() == msg.get_type()  # packed, sent and parsed back
            built += 1
    assert built >= 15  # nonsense values must not make a message unbuildable


def test_available_modes_enumerate_every_mode_once(telem):
    msgs = [roundtrip(m, mavdev) for m in telem.available_modes(0)]
    assert [m.mode_index for m in msgs] == list(range(1, len(MODES) + 1))
    assert {m.mode_name: m.custom_mode for m in msgs} == MODES
    assert all(m.number_modes == len(MODES) for m in msgs)
    standard = [m.standard_mode for m in msgs if m.standard_mode]
    assert len(standard) == len(set(standard))
    loiter = next(m for m in msgs if m.mode_name == "LOITER")
    assert loiter.standard_mode == mavdev.MAV_STANDARD_MODE_POSITION_HOLD
    assert telem.available_modes(len(MODES) + 1) == []
    cur = roundtrip(telem.current_mode(healthy_status(mode="RTL")), mavdev)
    assert cur.custom_mode == MODES["RTL"]
    assert cur.standard_mode == mavdev.MAV_STANDARD_MODE_SAFE_RECOVERY


def test_home_position_is_relative_to_the_origin_and_absent_without_home(telem):
    assert telem.home_position(healthy_status(home_set=False)) is None
    home = roundtrip(telem.home_position(healthy_status()))
    assert home.altitude == round((ORIGIN[2] + 2.0) * 1000)
    assert (home.x, home.y, home.z) == pytest.approx((0.0, 0.0, -2.0), abs=1e-6)
    assert list(home.q) == [1.0, 0.0, 0.0, 0.0]


# ------------------------------------------------------------------------------------------
# Stream schedules
# ------------------------------------------------------------------------------------------


def _count(streams: tm.LinkStreams, msg_id: int, t0: float, t1: float, step: float) -> int:
    n = 0
    t = t0
    while t < t1 - 1e-9:
        if msg_id in streams.due(t):
            n += 1
        t += step
    return n


def _streams(rates=None) -> tm.LinkStreams:
    return tm.LinkStreams(tm.default_intervals_s(rates), tm.Telemetry(1).supported_ids)


def test_default_rates_on_sim_time_at_any_poll_rate():
    for step in (0.0025, 0.01, 0.02):
        s = _streams()
        assert _count(s, tm.HEARTBEAT, 0.0, 10.0, step) == 10
        assert _count(_streams(), tm.ATTITUDE, 0.0, 10.0, step) == pytest.approx(
            10 * tm.DEFAULT_GROUP_RATES_HZ[tm.STREAM_EXTRA1], abs=1)


def test_ardupilot_copter_defaults_stream_only_the_heartbeat():
    s = _streams(tm.ARDUPILOT_COPTER_GROUP_RATES_HZ)
    assert set(s.due(0.0)) == {tm.HEARTBEAT}


def test_message_interval_and_data_stream_requests():
    s = _streams()
    assert s.set_interval_us(tm.ATTITUDE, 100_000)
    assert s.interval_us(tm.ATTITUDE) == 100_000
    assert _count(s, tm.ATTITUDE, 0.0, 5.0, 0.0025) == 50
    assert s.set_interval_us(tm.ATTITUDE, -1) and s.interval_us(tm.ATTITUDE) == -1
    assert _count(s, tm.ATTITUDE, 5.0, 10.0, 0.0025) == 0
    assert s.set_interval_us(tm.ATTITUDE, 0)  # back to the default
    assert s.interval_us(tm.ATTITUDE) == round(1e6 / tm.DEFAULT_GROUP_RATES_HZ[tm.STREAM_EXTRA1])
    assert s.set_interval_us(tm.HOME_POSITION, 0)  # no default: stays off
    assert s.interval_us(tm.HOME_POSITION) == -1
    assert not s.set_interval_us(M.MAVLINK_MSG_ID_ADSB_VEHICLE, 1000)
    assert s.interval_us(M.MAVLINK_MSG_ID_ADSB_VEHICLE) == 0  # not available
    assert s.set_group_rate_hz(tm.STREAM_ALL, 10)
    assert all(s.interval_us(mid) == 100_000 for ids in tm.STREAM_GROUPS.values() for mid in ids)
    assert s.set_group_rate_hz(tm.STREAM_POSITION, 0)
    assert s.interval_us(tm.GLOBAL_POSITION_INT) == -1 and s.interval_us(tm.ATTITUDE) == 100_000
    assert not s.set_group_rate_hz(99, 5)


def test_a_pause_does_not_cause_a_burst_and_time_reset_restarts():
    s = _streams()
    s.due(0.0)
    assert tm.ATTITUDE in s.due(100.0)  # long gap: sent once ...
    assert tm.ATTITUDE not in s.due(100.01)  # ... not again straight away
    s.reset_phase()
    assert tm.HEARTBEAT in s.due(0.0)



def test_sim_time_going_back_restarts_streams_and_forgets_gcs_heartbeats():
    n = next_instance()
    port = 14700 + n
    srv = GcsServer(n, RecordingVehicle(), standard_registry(n + 1), MissionStore(), None,
                    extra_urls=[f"udpin:127.0.0.1:{port}"], default_links=False)
    gcs = mavlink2.MAVLink(None, 255, 190)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    parser = mavlink2.MAVLink(None)

    def attitude_stamps() -> set[int]:
        out = set()
        sock.settimeout(0.3)
        try:
            while True:
                out |= {m.time_boot_ms for m in parser.parse_buffer(sock.recv(65536)) or []
                        if m.get_type() == "ATTITUDE"}
        except OSError:
            return out

    try:
        st = healthy_status()
        sock.sendto(bytes(gcs.heartbeat_encode(M.MAV_TYPE_GCS, 8, 0, 0, 0).pack(gcs)),
                    ("127.0.0.1", port))
        srv.poll(50.0, st, 0.5)
        assert srv.last_gcs_heartbeat_s == 50.0
        assert attitude_stamps() == {50000}
        srv.poll(0.5, st)  # the SITL restarted: sim time starts again
        srv.poll(1.6, st)
        assert srv.last_gcs_heartbeat_s is None
        assert attitude_stamps() == {500, 1600}  # schedules restarted on the new timeline
    finally:
        sock.close()
        srv.close()
