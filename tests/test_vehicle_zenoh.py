"""Process tests of the autopilot's Zenoh side (FLEET_PROTOCOL §B): a real vehicle (SITL +
autopilot, lockstep, ``--speedup 0``) and a real Zenoh session in the test.

* ``--zenoh-connect`` to a router the test opens: the liveliness token, HEARTBEAT, a
  parameter read, a stream rate change and GPS_GLOBAL_ORIGIN requested over
  ``xcell/<sysid>/mavlink/tx|rx``; the state JSON at 10 Hz of sim time in the fleet frame of
  ``--fleet-origin``; the token disappears when the vehicle stops.
* ``--zenoh-listen``: the test's peer connects to the vehicle; the token disappears when the
  autopilot process is killed (no clean shutdown).
"""

from __future__ import annotations

import json
import os
import signal
import socket
import threading
import time

import pytest
import zenoh
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mav2

from autopilot.harness.launch import VehicleConfig, VehicleProcess, free_instances
from sitl.common.geodesy import LocalFrame
from sitl.world.airframe import DEFAULT_HOME

MAV = mavutil.mavlink


def _free_tcp_port() -> int:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def _session(mode: str, listen=(), connect=()):
    cfg = zenoh.Config()
    cfg.insert_json5("mode", json.dumps(mode))
    cfg.insert_json5("scouting/multicast/enabled", "false")
    if listen:
        cfg.insert_json5("listen/endpoints", json.dumps(list(listen)))
    if connect:
        cfg.insert_json5("connect/endpoints", json.dumps(list(connect)))
    return zenoh.open(cfg)


class ZenohGcs:
    """A ground station on Zenoh: MAVLink from ``xcell/<sysid>/mavlink/tx``, to ``.../rx``,
    the state JSON and the liveliness of ``xcell/<sysid>/alive``."""

    def __init__(self, session, v: VehicleProcess, wall_timeout_s: float = 90.0) -> None:
        self.v = v
        self.sysid = v.sysid
        self.deadline = time.monotonic() + wall_timeout_s
        self.lock = threading.Lock()
        self.msgs: list = []
        self.states: list[dict] = []
        self.alive: list[str] = []  # "PUT" / "DELETE" of the vehicle's token
        self._parser = mav2.MAVLink(None)
        self._parser.robust_parsing = True
        self.enc = mav2.MAVLink(None, srcSystem=255, srcComponent=190)
        key = f"xcell/{self.sysid}"
        self._subs = [
            session.declare_subscriber(f"{key}/mavlink/tx", self._on_tx),
            session.declare_subscriber(f"{key}/state", self._on_state),
            session.liveliness().declare_subscriber(f"{key}/alive", self._on_alive, history=True),
        ]
        self.rx = session.declare_publisher(f"{key}/mavlink/rx")

    def _on_tx(self, sample) -> None:
        with self.lock:
            for m in self._parser.parse_buffer(sample.payload.to_bytes()) or []:
                self.msgs.append(m)

    def _on_state(self, sample) -> None:
        with self.lock:
            self.states.append(json.loads(sample.payload.to_bytes()))

    def _on_alive(self, sample) -> None:
        with self.lock:
            self.alive.append(str(sample.kind).rsplit(".", 1)[-1])

    def errors(self) -> str:
        try:
            with open(self.v.stderr_path) as f:
                return f.read()[-3000:]
        except OSError:
            return ""

    def wait(self, pred, what: str):
        while True:
            with self.lock:
                r = pred()
            if r:
                return r
            if time.monotonic() > self.deadline:
                raise TimeoutError(f"wall timeout waiting for {what}\n{self.errors()}")
            time.sleep(0.01)

    def of_type(self, t: str) -> list:
        return [m for m in self.msgs if m.get_type() == t and m.get_srcSystem() == self.sysid]

    def send(self, msg) -> None:
        self.rx.put(msg.pack(self.enc))

    def sim_s(self) -> float:
        with self.lock:
            return self.states[-1]["t_s"] if self.states else 0.0

    def close(self) -> None:
        for s in self._subs:
            s.undeclare()
        self.rx.undeclare()


def _start(tmp_path, autopilot_args: list[str]) -> VehicleProcess:
    (n,) = free_instances(1)
    v = VehicleProcess(VehicleConfig(instance=n, speedup=0.0, log_dir=str(tmp_path / "logs"),
                                     state_dir=str(tmp_path / "state"), autopilot_args=autopilot_args))
    v.start()
    return v


def test_zenoh_connect_mavlink_state_and_liveliness(tmp_path):
    endpoint = f"tcp/127.0.0.1:{_free_tcp_port()}"
    router = _session("router", listen=[endpoint])
    home = LocalFrame(*DEFAULT_HOME[:3])
    fleet = LocalFrame(*home.ned_to_lla(-100.0, 0.0, 0.0))  # the vehicle is 100 m north of it
    v = _start(tmp_path, ["--zenoh-connect", endpoint, "--fleet-origin",
                          f"{fleet.lat_deg:.9f},{fleet.lon_deg:.9f},{fleet.alt_m:.3f}"])
    g = ZenohGcs(router, v)
    try:
        g.wait(lambda: "PUT" in g.alive, "the liveliness token")
        hb = g.wait(lambda: g.of_type("HEARTBEAT"), "a HEARTBEAT on mavlink/tx")[0]
        assert hb.type == MAV.MAV_TYPE_HELICOPTER and hb.autopilot == MAV.MAV_AUTOPILOT_ARDUPILOTMEGA
        # a parameter read over mavlink/rx
        g.send(g.enc.param_request_read_encode(g.sysid, 1, b"SYSID_THISMAV", -1))
        pv = g.wait(lambda: [m for m in g.of_type("PARAM_VALUE") if m.param_id == "SYSID_THISMAV"],
                    "PARAM_VALUE SYSID_THISMAV")[0]
        assert pv.param_value == g.sysid
        # the state JSON: 10 Hz of sim time, in the fleet frame once the EKF origin exists
        g.wait(lambda: g.states and g.states[-1]["nav_ok"], "a state with nav_ok")
        t_nav = g.sim_s()
        g.wait(lambda: g.states[-1]["t_s"] >= t_nav + 3.0, "3 s of sim time of states")
        with g.lock:
            # the states of exactly 3 s of sim time (the vehicle may run further before the wait sees it)
            window = [s for s in g.states if t_nav <= s["t_s"] <= t_nav + 3.0 + 1e-6]
        dts = [b["t_s"] - a["t_s"] for a, b in zip(window, window[1:])]
        assert all(0.0999 <= dt <= 0.1101 for dt in dts), dts
        assert 27 <= len(window) <= 32
        s = window[-1]
        assert s["sysid"] == g.sysid and s["frame"] == "fleet"
        assert s["origin"] == pytest.approx([fleet.lat_deg, fleet.lon_deg, fleet.alt_m], abs=1e-6)
        assert s["pos_ned_m"] == pytest.approx([100.0, 0.0, 0.0], abs=5.0), s
        assert s["mode"] == "STABILIZE" and s["armed"] is False and s["landed"] is True
        assert s["time_usec"] == round(s["t_s"] * 1e6) and len(s["euler_rad"]) == 3
        # the EKF origin for a ground station's conversion: announced once when it is set,
        # in the state JSON, and on request (REQUEST_MESSAGE) over Zenoh
        with g.lock:
            announced = g.of_type("GPS_GLOBAL_ORIGIN")
        assert len(announced) == 1, "GPS_GLOBAL_ORIGIN not announced when the origin was set"
        assert s["ekf_origin"][:2] == pytest.approx([announced[0].latitude * 1e-7,
                                                     announced[0].longitude * 1e-7], abs=2e-7)
        g.send(g.enc.command_long_encode(g.sysid, 1, MAV.MAV_CMD_REQUEST_MESSAGE, 0,
                                         MAV.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN, 0, 0, 0, 0, 0, 0))
        org = g.wait(lambda: g.of_type("GPS_GLOBAL_ORIGIN")[1:], "GPS_GLOBAL_ORIGIN")[-1]
        ekf = LocalFrame(org.latitude * 1e-7, org.longitude * 1e-7, org.altitude * 1e-3)
        n, e, d = fleet.lla_to_ned(ekf.lat_deg, ekf.lon_deg, ekf.alt_m)
        assert (n, e) == pytest.approx((100.0, 0.0), abs=5.0)
        # stream rates are per link, over Zenoh too: ATTITUDE at 50 Hz of sim time
        g.send(g.enc.command_long_encode(g.sysid, 1, MAV.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                         MAV.MAVLINK_MSG_ID_ATTITUDE, 20_000, 0, 0, 0, 0, 0))
        ack = g.wait(lambda: [a for a in g.of_type("COMMAND_ACK")
                              if a.command == MAV.MAV_CMD_SET_MESSAGE_INTERVAL], "the ACK")[-1]
        assert ack.result == MAV.MAV_RESULT_ACCEPTED
        t0_ms = g.wait(lambda: g.of_type("ATTITUDE"), "ATTITUDE")[-1].time_boot_ms + 100
        g.wait(lambda: g.of_type("ATTITUDE")[-1].time_boot_ms >= t0_ms + 2000, "2 s of ATTITUDE")
        with g.lock:
            n_att = sum(1 for m in g.of_type("ATTITUDE") if t0_ms < m.time_boot_ms <= t0_ms + 2000)
        assert 95 <= n_att <= 101, n_att
    finally:
        v.stop()
    try:
        g.deadline = time.monotonic() + 10.0
        g.wait(lambda: "DELETE" in g.alive, "the token to disappear after the vehicle stopped")
    finally:
        g.close()
        router.close()


def _autopilot_pid(vehicle_pid: int) -> int | None:
    """The xcell-autopilot child of the xcell-vehicle process (started by this test)."""
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as f:
                ppid = int(f.read().rsplit(")", 1)[1].split()[1])
            with open(f"/proc/{entry}/cmdline", "rb") as f:
                cmd = f.read()
        except (OSError, ValueError, IndexError):
            continue
        if ppid == vehicle_pid and b"autopilot.cli.autopilot" in cmd:
            return int(entry)
    return None


def test_zenoh_listen_and_token_gone_when_the_autopilot_dies(tmp_path):
    endpoint = f"tcp/127.0.0.1:{_free_tcp_port()}"
    v = _start(tmp_path, ["--zenoh-listen", endpoint])
    session = None
    try:
        deadline = time.monotonic() + 30.0
        while session is None:  # the vehicle's listener appears once it has started
            assert v.alive() and time.monotonic() < deadline, "vehicle not listening"
            try:
                s = _session("peer", connect=[endpoint])
            except zenoh.ZError:
                time.sleep(0.2)
                continue
            session = s
        g = ZenohGcs(session, v)
        g.wait(lambda: "PUT" in g.alive, "the liveliness token")
        g.wait(lambda: g.of_type("HEARTBEAT"), "a HEARTBEAT on mavlink/tx")
        g.wait(lambda: g.states and g.states[-1]["frame"] == "local", "a local-frame state")
        pid = g.wait(lambda: _autopilot_pid(v.proc.pid), "the autopilot's pid")
        os.kill(pid, signal.SIGKILL)
        g.deadline = time.monotonic() + 15.0
        g.wait(lambda: "DELETE" in g.alive, "the token to disappear after the autopilot died")
        g.close()
    finally:
        v.stop()
        if session is not None:
            session.close()
