"""The ground station's transports and per-vehicle session, on real sockets and a real Zenoh
router, with a scripted vehicle on the other end (real pymavlink frames). Fast (seconds)."""

from __future__ import annotations

import json
import socket
import threading
import time

import numpy as np
import pytest

from autopilot.mavlink.wire import MAV, new_mav
from groundstation.links import GCS_SYSTEM_ID
from groundstation.links.udp import UdpTransport
from groundstation.links.zenoh import ZenohTransport, open_session
from groundstation.vehicle_link import VehicleSession, convert_ned
from sitl.common.geodesy import LocalFrame
from tests.fleet_run import free_tcp_port

FLEET = LocalFrame(42.3572, -71.0963, 5.0)


def _frames(vehicle, *msgs) -> bytes:
    return b"".join(m.pack(vehicle) for m in msgs)


def _wire(vehicle, msg):
    """``msg`` as the ground station receives it: packed by the vehicle, parsed back."""
    return new_mav(255, 190).parse_buffer(msg.pack(vehicle))[0]


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


# --- frames -----------------------------------------------------------------------------------

def test_fleet_and_vehicle_frames_round_trip():
    origin = LocalFrame(*FLEET.ned_to_lla(8.26, -3.0, 0.2))  # a vehicle's EKF origin
    p_fleet = np.array([15.0, -7.5, -15.0])
    p_local = convert_ned(p_fleet, FLEET, origin)
    np.testing.assert_allclose(p_local, p_fleet - [8.26, -3.0, 0.2], atol=1e-4)  # flat-earth scale: um
    np.testing.assert_allclose(convert_ned(p_local, origin, FLEET), p_fleet, atol=1e-9)


# --- the session (what the ground station says to one vehicle) ------------------------------

def _session_with_origin(sysid=3) -> tuple[VehicleSession, LocalFrame]:
    ses = VehicleSession(sysid, FLEET, tick_ms=100)
    v = new_mav(sysid, 1)
    origin = LocalFrame(*FLEET.ned_to_lla(5.0, 5.0, 0.0))
    ses.handle(_wire(v, v.gps_global_origin_encode(int(origin.lat_deg * 1e7), int(origin.lon_deg * 1e7),
                                                   int(origin.alt_m * 1000), 0)))
    return ses, origin


def _types(msgs):
    return [m.get_type() + (f":{m.command}" if m.get_type() == "COMMAND_LONG" else "") for m in msgs]


def test_session_asks_for_the_origin_then_mode_arm_takeoff_with_retries():
    ses = VehicleSession(3, FLEET, tick_ms=100)
    first = ses.tick(0.0)
    assert _types(first) == ["HEARTBEAT", f"COMMAND_LONG:{MAV.MAV_CMD_GET_HOME_POSITION}"]
    assert first[0].type == MAV.MAV_TYPE_GCS
    assert ses.tick(0.1) == []  # heartbeat at 1 Hz of sim time, origin request once a second
    ses, _ = _session_with_origin()
    ses.goal = "airborne"
    ses.takeoff_alt_m = 15.0
    v = new_mav(3, 1)
    hb = v.heartbeat_encode(MAV.MAV_TYPE_HELICOPTER, MAV.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, 0)
    ses.handle(_wire(v, hb))
    assert f"COMMAND_LONG:{MAV.MAV_CMD_DO_SET_MODE}" in _types(ses.tick(1.0))
    guided = v.heartbeat_encode(MAV.MAV_TYPE_HELICOPTER, MAV.MAV_AUTOPILOT_ARDUPILOTMEGA, 1, 4, 0)  # custom mode 4
    ses.handle(_wire(v, guided))
    out = ses.tick(1.1)
    assert _types(out) == [f"COMMAND_LONG:{MAV.MAV_CMD_COMPONENT_ARM_DISARM}"]
    ses.handle(_wire(v, v.command_ack_encode(MAV.MAV_CMD_COMPONENT_ARM_DISARM, MAV.MAV_RESULT_FAILED,
                                             0, 0, 255, 190)))
    assert ses.tick(1.5) == []  # refused: try again 1 s of sim time later
    assert _types(ses.tick(2.2)) == ["HEARTBEAT", f"COMMAND_LONG:{MAV.MAV_CMD_COMPONENT_ARM_DISARM}"]
    ses.handle(_wire(v, v.heartbeat_encode(MAV.MAV_TYPE_HELICOPTER, MAV.MAV_AUTOPILOT_ARDUPILOTMEGA,
                                           MAV.MAV_MODE_FLAG_SAFETY_ARMED | 1, 4, 0)))
    out = ses.tick(2.3)
    assert _types(out) == [f"COMMAND_LONG:{MAV.MAV_CMD_NAV_TAKEOFF}"] and out[0].param7 == 15.0
    # the rotor is still running up: TEMPORARILY_REJECTED -> again after 1 s of sim time
    ses.handle(_wire(v, v.command_ack_encode(MAV.MAV_CMD_NAV_TAKEOFF, MAV.MAV_RESULT_TEMPORARILY_REJECTED,
                                             0, 0, 255, 190)))
    assert ses.tick(2.8) == []
    assert _types(ses.tick(3.3)) == ["HEARTBEAT", f"COMMAND_LONG:{MAV.MAV_CMD_NAV_TAKEOFF}"]
    ses.handle(_wire(v, v.command_ack_encode(MAV.MAV_CMD_NAV_TAKEOFF, MAV.MAV_RESULT_IN_PROGRESS, 0, 0, 255, 190)))
    assert ses.tick(4.0) == []  # climbing: wait for the final ACK, do not resend
    assert not ses.airborne
    ses.handle(_wire(v, v.command_ack_encode(MAV.MAV_CMD_NAV_TAKEOFF, MAV.MAV_RESULT_ACCEPTED, 0, 0, 255, 190)))
    assert ses.airborne and ses.takeoff_tries == 2


def test_session_setpoint_release_and_tick_stamps():
    ses, origin = _session_with_origin(sysid=7)
    v = new_mav(7, 1)
    ses.handle(_wire(v, v.local_position_ned_encode(1299, 1.0, 2.0, -3.0, 0, 0, 0)))  # 1 ms short of a tick
    assert not ses.has_tick(13)
    ses.handle(_wire(v, v.local_position_ned_encode(1300, 1.0, 2.0, -3.0, 0.5, 0, 0)))
    assert ses.has_tick(13) and not ses.has_tick(14)
    pos, vel = ses.fleet_state()
    np.testing.assert_allclose(pos, [6.0, 7.0, -3.0], atol=0.02)  # origin in 1e-7 deg: ~1 cm
    sp = ses.setpoint(1.3, np.array([10.0, 0.0, -15.0]), np.array([1.0, 0.0, 0.0]), 0.5)
    assert sp.get_type() == "SET_POSITION_TARGET_LOCAL_NED" and sp.coordinate_frame == MAV.MAV_FRAME_LOCAL_NED
    assert sp.time_boot_ms == 1300 and sp.target_system == 7
    np.testing.assert_allclose([sp.x, sp.y, sp.z], [5.0, -5.0, -15.0], atol=0.02)
    assert not sp.type_mask & 0b111 and not sp.type_mask & 0b111000 and not sp.type_mask & (1 << 10)
    rel = ses.release(13)
    assert rel.get_type() == "NAMED_VALUE_INT" and rel.value == 13 and rel.time_boot_ms == 1300
    assert rel.name in (b"FLEET_TICK", "FLEET_TICK")


# --- UDP ------------------------------------------------------------------------------------------

def test_udp_transport_answers_the_vehicle_it_heard():
    port = _free_udp_port()
    tr = UdpTransport([4], ports={4: port})
    veh = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    veh.bind(("127.0.0.1", 0))
    try:
        v, other = new_mav(4, 1), new_mav(9, 1)
        data = _frames(v, v.heartbeat_encode(2, 3, 0, 0, 0)) + _frames(other, other.heartbeat_encode(2, 3, 0, 0, 0))
        veh.sendto(data, ("127.0.0.1", port))
        got = []
        deadline = time.monotonic() + 5
        while not got and time.monotonic() < deadline:
            got = tr.poll(0.1, 0.0)
        assert [(s, m.get_type(), m.get_srcSystem()) for s, m in got] == [(4, "HEARTBEAT", 4)]  # not sysid 9
        assert tr.send(4, new_mav(GCS_SYSTEM_ID, 190).heartbeat_encode(6, 8, 0, 0, 4), 0.0)
        veh.settimeout(5)
        data, _ = veh.recvfrom(1000)
        parser = new_mav(1, 1)
        msg = parser.parse_buffer(data)[0]
        assert msg.get_type() == "HEARTBEAT" and msg.get_srcSystem() == GCS_SYSTEM_ID
    finally:
        veh.close()
        tr.close()


# --- Zenoh ----------------------------------------------------------------------------------------

@pytest.fixture
def router_and_vehicle_session():
    ep = f"tcp/127.0.0.1:{free_tcp_port()}"
    router = open_session("router", listen=[ep])
    vehicle = open_session("client", connect=[ep])
    yield router, vehicle
    vehicle.close()
    router.close()


def _wait(pred, timeout_s=5.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(0.02)
    return False


def test_zenoh_transport_mavlink_liveliness_state_and_plan(router_and_vehicle_session):
    router, vsess = router_and_vehicle_session
    tr = ZenohTransport([5], router)
    rx, plans = [], []
    sub_rx = vsess.declare_subscriber("xcell/5/mavlink/rx", lambda s: rx.append(s.payload.to_bytes()))
    sub_plan = vsess.declare_subscriber("xcell/fleet/plan", lambda s: plans.append(json.loads(s.payload.to_bytes())))
    try:
        token = vsess.liveliness().declare_token("xcell/5/alive")
        assert _wait(lambda: tr.alive(5) is True)
        v = new_mav(5, 1)
        pub = vsess.declare_publisher("xcell/5/mavlink/tx")
        vsess.declare_publisher("xcell/5/state").put(json.dumps({"sysid": 5, "t_s": 1.0}).encode())
        time.sleep(0.2)
        pub.put(_frames(v, v.local_position_ned_encode(100, 1, 2, 3, 0, 0, 0)))
        got: list = []
        assert _wait(lambda: got.extend(tr.poll(0.05, 0.0)) or bool(got))
        assert [(s, m.get_type()) for s, m in got] == [(5, "LOCAL_POSITION_NED")]
        assert _wait(lambda: tr.latest_state(5) == {"sysid": 5, "t_s": 1.0})
        assert tr.send(5, new_mav(GCS_SYSTEM_ID, 190).heartbeat_encode(6, 8, 0, 0, 4), 0.0)
        tr.publish_plan({"step": 2, "formation": "line"})
        assert _wait(lambda: rx and plans)
        assert new_mav(1, 1).parse_buffer(rx[0])[0].get_type() == "HEARTBEAT"
        assert plans == [{"step": 2, "formation": "line"}]
        token.undeclare()  # the vehicle's process ends -> its token goes
        assert _wait(lambda: tr.alive(5) is False)
    finally:
        sub_rx.undeclare()
        sub_plan.undeclare()
        tr.close()


def test_zenoh_poll_wakes_up_on_input(router_and_vehicle_session):
    router, vsess = router_and_vehicle_session
    tr = ZenohTransport([6], router)
    try:
        pub = vsess.declare_publisher("xcell/6/mavlink/tx")
        time.sleep(0.2)
        v = new_mav(6, 1)
        threading.Timer(0.3, lambda: pub.put(_frames(v, v.heartbeat_encode(2, 3, 0, 0, 0)))).start()
        t0 = time.monotonic()
        got = tr.poll(5.0, 0.0)
        assert got and time.monotonic() - t0 < 3.0  # woken by the sample, not by the timeout
    finally:
        tr.close()
