"""GCS server over real sockets: identity, mode names, AUTOPILOT_VERSION, connect sequence.

Also holds the harness the other ``test_gcs_*`` files import: a recording
:class:`VehicleCommands`, a filled-in :class:`VehicleStatus`, and a server polled from a
background thread on sim time (``SIM_STEP_S`` per poll, a few times faster than real time).
Instance numbers 30+ keep the ports (TCP 5760+10N, UDP 14540+N) away from real vehicles.
"""

from __future__ import annotations

import itertools
import socket
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from pymavlink import mavutil

from autopilot.mavlink import telemetry as tm
from autopilot.mavlink.gcs import GcsServer
from autopilot.mavlink.mission import MissionStore
from autopilot.mavlink.params import standard_registry
from autopilot.vehicle_api import MODES, CommandResult, VehicleStatus

ACCEPTED, TEMP_REJECTED, DENIED, UNSUPPORTED, FAILED = 0, 1, 2, 3, 4
GCS_SYS, GCS_COMP = 255, 190
SIM_STEP_S = 0.01
M = mavutil.mavlink

_instances = itertools.count(30)


def _ports_free(instance: int) -> bool:
    """TCP 5760+10N and UDP 14540+N (and the test's udpin port 14700+N) can be bound now."""
    for kind, port in ((socket.SOCK_STREAM, 5760 + 10 * instance),
                       (socket.SOCK_DGRAM, 14540 + instance), (socket.SOCK_DGRAM, 14700 + instance)):
        s = socket.socket(socket.AF_INET, kind)
        try:
            if kind == socket.SOCK_STREAM:
                s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
        finally:
            s.close()
    return True


def next_instance() -> int:
    """A fresh instance number (30+) per server whose ports are free: never reused within a
    run, and skipping instances other tests or vehicles on this machine are using."""
    while True:
        n = next(_instances)
        if _ports_free(n):
            return n


class RecordingVehicle:
    """VehicleCommands that records every call and answers ``results[name]`` (ACCEPTED by
    default)."""

    def __init__(self) -> None:
        self.calls: list[tuple[str, tuple]] = []
        self.results: dict[str, CommandResult] = {}

    def _rec(self, name: str, *args: Any) -> CommandResult:
        self.calls.append((name, args))
        return self.results.get(name, CommandResult(ACCEPTED))

    def named(self, name: str) -> list[tuple]:
        return [a for n, a in list(self.calls) if n == name]

    def arm(self, force: bool = False) -> CommandResult:
        return self._rec("arm", force)

    def disarm(self, force: bool = False) -> CommandResult:
        return self._rec("disarm", force)

    def set_mode(self, name: str) -> CommandResult:
        return self._rec("set_mode", name)

    def takeoff(self, altitude_rel_m: float) -> CommandResult:
        return self._rec("takeoff", altitude_rel_m)

    def land(self) -> CommandResult:
        return self._rec("land")

    def return_to_launch(self) -> CommandResult:
        return self._rec("return_to_launch")

    def goto_ned(self, north_m, east_m, down_m, yaw_rad=None, speed_m_s=None) -> CommandResult:
        return self._rec("goto_ned", north_m, east_m, down_m, yaw_rad)

    def goto_global(self, lat_deg, lon_deg, alt_rel_m, yaw_rad=None) -> CommandResult:
        return self._rec("goto_global", lat_deg, lon_deg, alt_rel_m, yaw_rad)

    def set_velocity_ned(self, vn, ve, vd, yaw_rad=None, yaw_rate_rad_s=None) -> CommandResult:
        return self._rec("set_velocity_ned", vn, ve, vd, yaw_rad, yaw_rate_rad_s)

    def set_yaw(self, yaw_rad, rate_rad_s=None, relative=False) -> CommandResult:
        return self._rec("set_yaw", yaw_rad, rate_rad_s, relative)

    def set_speed(self, speed_m_s) -> CommandResult:
        return self._rec("set_speed", speed_m_s)

    def set_home(self, lat_deg, lon_deg, alt_m) -> CommandResult:
        return self._rec("set_home", lat_deg, lon_deg, alt_m)


ORIGIN = (42.3601, -71.0942, 10.0)  # lat, lon, alt AMSL of the EKF origin


def healthy_status(**changes: Any) -> VehicleStatus:
    """A vehicle on the ground, navigation healthy, 3-D fix, home 2 m above the origin."""
    lat0, lon0, alt0 = ORIGIN
    s = VehicleStatus(
        time_s=0.0, armed=False, mode="STABILIZE", landed=True, landed_state=1,
        nav_healthy=True, nav_aligned=True, position_ned_m=(1.0, 2.0, -0.5),
        velocity_ned_m_s=(0.0, 0.0, 0.0), euler_rad=(0.01, -0.02, 0.5),
        lat_deg=lat0, lon_deg=lon0, alt_msl_m=alt0 + 0.5, alt_rel_m=-1.5,
        origin_lat_deg=lat0, origin_lon_deg=lon0, origin_alt_m=alt0,
        home_lat_deg=lat0, home_lon_deg=lon0, home_alt_m=alt0 + 2.0, home_set=True,
        accel_m_s2=(0.0, 0.0, -9.81), gyro_rad_s=(0.001, 0.002, -0.003),
        mag_gauss=(0.2, 0.01, 0.45), pressure_hpa=1012.9, temperature_c=21.5,
        gps_fix_type=3, gps_satellites=12, gps_lat_deg=lat0, gps_lon_deg=lon0,
        gps_alt_m=alt0 + 0.4, gps_eph=0.9, gps_epv=1.4, fuel_fraction=0.8)
    for k, v in changes.items():
        setattr(s, k, v)
    return s


class Harness:
    """A :class:`GcsServer` polled on sim time by a background thread."""

    def __init__(self, tmp_path: Path, instance: int | None = None,
                 status: VehicleStatus | None = None, vehicle: Any = None,
                 sim_step_s: float = SIM_STEP_S, **server_kw: Any) -> None:
        self.instance = next_instance() if instance is None else instance
        self.sysid = self.instance + 1
        self.tcp_port = 5760 + 10 * self.instance
        self.api_udp_port = 14540 + self.instance
        self.status = status if status is not None else healthy_status()
        self.vehicle = vehicle if vehicle is not None else RecordingVehicle()
        self.registry = standard_registry(self.sysid)
        self.store = MissionStore()
        self.log_dir = tmp_path / f"logs{self.instance}"
        self.server = GcsServer(self.instance, self.vehicle, self.registry, self.store,
                                self.log_dir, **server_kw)
        self.sim_step_s = sim_step_s
        self.t = 0.0
        self.lock = threading.Lock()
        self.errors: list[BaseException] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()
        self._clients: list[Any] = []

    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                with self.lock:
                    self.t += self.sim_step_s
                    self.server.poll(self.t, self.status, 0.0)
                time.sleep(0.001)
        except BaseException as exc:  # surfaced by close()
            self.errors.append(exc)

    def update(self, **changes: Any) -> None:
        with self.lock:
            for k, v in changes.items():
                setattr(self.status, k, v)

    def tcp_client(self, source_system: int = GCS_SYS, source_component: int = GCS_COMP):
        c = mavutil.mavlink_connection(f"tcp:127.0.0.1:{self.tcp_port}",
                                       source_system=source_system,
                                       source_component=source_component,
                                       autoreconnect=False)
        self._clients.append(c)
        return c

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=5)
        for c in self._clients:
            try:
                c.close()
            except Exception:
                pass
        self.server.close()
        if self.errors:
            raise self.errors[0]

    def __enter__(self) -> Harness:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def wait_msg(conn: Any, mtype: str | list[str], cond: Callable[[Any], bool] = lambda m: True,
             timeout: float = 5.0) -> Any:
    """The first message of ``mtype`` satisfying ``cond`` within ``timeout`` wall s, or None."""
    deadline = time.monotonic() + timeout
    while True:
        left = deadline - time.monotonic()
        if left <= 0:
            return None
        m = conn.recv_match(type=mtype, blocking=True, timeout=min(left, 0.5))
        if m is not None and cond(m):
            return m


def wait_ack(conn: Any, command: int, timeout: float = 5.0) -> Any:
    return wait_msg(conn, "COMMAND_ACK", lambda m: m.command == command, timeout)


def command_long(conn: Any, sysid: int, command: int, *params: float, comp: int = 1) -> None:
    p = list(params) + [0.0] * (7 - len(params))
    conn.mav.command_long_send(sysid, comp, command, 0, *p)


def wait_until(pred: Callable[[], bool], timeout: float = 5.0) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(0.01)
    return pred()


@pytest.fixture
def harness(tmp_path):
    h = Harness(tmp_path)
    try:
        yield h
    finally:
        h.close()


# ------------------------------------------------------------------------------------------
# Tests
# ------------------------------------------------------------------------------------------


def test_heartbeat_identifies_an_ardupilot_helicopter_with_the_instance_system_id(harness):
    c = harness.tcp_client()
    hb = c.wait_heartbeat(timeout=5)
    assert hb is not None
    assert hb.get_srcSystem() == harness.sysid and hb.get_srcComponent() == 1
    assert hb.type == M.MAV_TYPE_HELICOPTER
    assert hb.autopilot == M.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert hb.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.system_status == M.MAV_STATE_STANDBY
    assert c.target_system == harness.sysid


def test_pymavlink_names_the_modes_and_sees_mode_and_arming_changes(harness):
    c = harness.tcp_client()
    c.wait_heartbeat(timeout=5)
    mapping = c.mode_mapping()
    for name, number in MODES.items():
        assert mapping[name] == number
    assert c.flightmode == "STABILIZE"
    harness.update(mode="GUIDED", armed=True, landed=False, landed_state=2)
    hb = wait_msg(c, "HEARTBEAT", lambda m: m.custom_mode == MODES["GUIDED"])
    assert hb is not None
    assert c.flightmode == "GUIDED"
    assert c.motors_armed()
    assert hb.base_mode & M.MAV_MODE_FLAG_GUIDED_ENABLED
    assert hb.system_status == M.MAV_STATE_ACTIVE


def test_autopilot_version_by_request_message_and_by_capabilities_request(harness):
    c = harness.tcp_client()
    c.wait_heartbeat(timeout=5)
    command_long(c, harness.sysid, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    ack = wait_ack(c, M.MAV_CMD_REQUEST_MESSAGE)
    assert ack is not None and ack.result == ACCEPTED
    assert (ack.target_system, ack.target_component) == (GCS_SYS, GCS_COMP)
    av = wait_msg(c, "AUTOPILOT_VERSION")
    assert av is not None
    for cap in (M.MAV_PROTOCOL_CAPABILITY_MAVLINK2, M.MAV_PROTOCOL_CAPABILITY_MISSION_INT,
                M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT, M.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE,
                M.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY, M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT,
                M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST,
                M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED,
                M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT):
        assert av.capabilities & cap, cap
    assert not av.capabilities & M.MAV_PROTOCOL_CAPABILITY_FTP  # FTP is NAKed
    assert av.flight_sw_version >> 24 == tm.PROFILE_VERSION[0]
    command_long(c, harness.sysid, M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1)
    ack = wait_ack(c, M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES)
    assert ack is not None and ack.result == ACCEPTED
    assert wait_msg(c, "AUTOPILOT_VERSION") is not None


def test_qgc_style_connect_sequence_completes(harness):
    """AUTOPILOT_VERSION, full parameter download, mission/fence/rally counts, streams."""
    c = harness.tcp_client()
    c.wait_heartbeat(timeout=5)
    c.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    command_long(c, harness.sysid, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert wait_msg(c, "AUTOPILOT_VERSION") is not None
    command_long(c, harness.sysid, M.MAV_CMD_REQUEST_MESSAGE, 300)  # PROTOCOL_VERSION
    ack = wait_ack(c, M.MAV_CMD_REQUEST_MESSAGE)
    assert ack is not None and ack.result != ACCEPTED  # answered at once, not ignored
    c.mav.param_request_list_send(harness.sysid, 1)
    seen: set[int] = set()
    count = None
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and (count is None or len(seen) < count):
        m = c.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.5)
        if m is not None:
            seen.add(m.param_index)
            count = m.param_count
    assert count == len(harness.registry) and seen == set(range(count))
    for mission_type in (0, 1, 2):
        c.mav.mission_request_list_send(harness.sysid, 1, mission_type)
        mc = wait_msg(c, "MISSION_COUNT", lambda m, t=mission_type: m.mission_type == t)
        assert mc is not None
        assert (mc.target_system, mc.target_component) == (GCS_SYS, GCS_COMP)
        if mc.count:
            c.mav.mission_request_int_send(harness.sysid, 1, 0, mission_type)
            assert wait_msg(c, "MISSION_ITEM_INT") is not None
        c.mav.mission_ack_send(harness.sysid, 1, 0, mission_type)
    c.mav.request_data_stream_send(harness.sysid, 1, M.MAV_DATA_STREAM_ALL, 4, 1)
    assert wait_msg(c, "SYS_STATUS") is not None
    assert harness.server.last_gcs_heartbeat_s is not None


class _Runner:
    def __init__(self) -> None:
        self.reached: list[int] = []


def test_vehicle_events_reach_every_link(harness):
    """Home change, mode change, items reached and status texts are pushed, not polled."""
    harness.vehicle.mission_runner = _Runner()
    c = harness.tcp_client()
    c.wait_heartbeat(timeout=5)
    lat0, lon0, alt0 = ORIGIN
    harness.update(home_lat_deg=lat0 + 0.001, home_alt_m=alt0 + 5.0)
    home = wait_msg(c, "HOME_POSITION")
    assert home is not None and home.latitude == round((lat0 + 0.001) * 1e7)
    assert harness.store.home.lat_deg == pytest.approx(lat0 + 0.001)  # mission seq 0 synced
    harness.update(mode="RTL")
    # CURRENT_MODE (436): decoded by dialects that have it, UNKNOWN_436 by the others
    cur = wait_msg(c, ["CURRENT_MODE", "UNKNOWN_436"],
                   lambda m: getattr(m, "custom_mode", MODES["RTL"]) == MODES["RTL"])
    assert cur is not None
    with harness.lock:
        harness.vehicle.mission_runner.reached.append(2)
        harness.status.statustexts.append((4, "Fuel low: " + "x" * 70))  # over 50 chars
    reached = wait_msg(c, "MISSION_ITEM_REACHED")
    assert reached is not None and reached.seq == 2
    texts = [wait_msg(c, "STATUSTEXT", lambda m: m.severity == 4) for _ in range(2)]
    assert all(texts) and texts[0].text.startswith("Fuel low") and texts[1].chunk_seq == 1
    assert harness.vehicle.mission_runner.reached == [] and harness.status.statustexts == []
