"""Links: several TCP clients, per-link stream rates, garbage, drops, UDP endpoints, tlogs."""

from __future__ import annotations

import random
import socket
import struct
import time

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from autopilot.mavlink.links import Link, LinkManager, default_urls, parse_url
from tests.test_gcs_harness import (
    ACCEPTED,
    GCS_SYS,
    Harness,
    M,
    command_long,
    next_instance,
    wait_ack,
    wait_msg,
    wait_until,
)


def sim_rate_hz(conn, mtype: str, sim_span_s: float, since_s: float = 0.0,
                timeout: float = 10.0) -> float:
    """Rate of ``mtype`` on ``conn`` measured on the vehicle's own time stamps
    (time_boot_ms) over at least ``sim_span_s`` sim seconds, ignoring messages stamped
    before sim time ``since_s`` (queued before a rate change)."""
    stamps: list[int] = []
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        m = conn.recv_match(type=mtype, blocking=True, timeout=0.5)
        if m is None or m.time_boot_ms < since_s * 1e3:
            continue
        stamps.append(m.time_boot_ms)
        if (stamps[-1] - stamps[0]) * 1e-3 >= sim_span_s:
            break
    assert len(stamps) >= 2, f"no {mtype} stream"
    return (len(stamps) - 1) / ((stamps[-1] - stamps[0]) * 1e-3)


def drain(conn, wall_s: float = 0.3) -> list:
    out = []
    deadline = time.monotonic() + wall_s
    while time.monotonic() < deadline:
        m = conn.recv_match(blocking=True, timeout=0.05)
        if m is not None:
            out.append(m)
    return out


@pytest.fixture
def h(tmp_path):
    harness = Harness(tmp_path)
    try:
        yield harness
    finally:
        harness.close()


def test_url_parsing_and_defaults():
    assert parse_url("tcpin:127.0.0.1:5800").kind == "tcpin"
    assert parse_url("udp::14600") == parse_url("udpin:127.0.0.1:14600")
    assert default_urls(3) == ["tcpin:127.0.0.1:5790", "udpout:127.0.0.1:14550",
                               "udpout:127.0.0.1:14543"]
    for bad in ("serial:/dev/ttyS0:57600", "tcpin:127.0.0.1", "udpout:host:notaport",
                "tcp:127.0.0.1:5760"):
        with pytest.raises(ValueError):
            parse_url(bad)


def test_a_bad_extra_url_fails_cleanly_and_frees_the_ports(tmp_path):
    instance = next_instance()
    with pytest.raises(ValueError):
        Harness(tmp_path, instance=instance, extra_urls=["bogus:1:2"])
    with Harness(tmp_path, instance=instance) as h:  # same ports again: nothing leaked
        assert h.tcp_client().wait_heartbeat(timeout=5) is not None


def test_two_tcp_clients_at_once_and_acks_go_to_the_requester_only(h):
    a = h.tcp_client(source_system=255)
    b = h.tcp_client(source_system=254)
    assert a.wait_heartbeat(timeout=5) is not None
    assert b.wait_heartbeat(timeout=5) is not None
    assert wait_until(lambda: len(h.server.links.active) == 4)  # 2 UDP outputs + 2 TCP
    command_long(b, h.sysid, M.MAV_CMD_NAV_LAND)
    ack = wait_ack(b, M.MAV_CMD_NAV_LAND)
    assert ack is not None and ack.target_system == 254
    assert [m for m in drain(a) if m.get_type() == "COMMAND_ACK"] == []


def test_message_intervals_are_per_link(h):
    a = h.tcp_client(source_system=255)
    b = h.tcp_client(source_system=254)
    a.wait_heartbeat(timeout=5)
    b.wait_heartbeat(timeout=5)
    command_long(a, h.sysid, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, 50_000)
    assert wait_ack(a, M.MAV_CMD_SET_MESSAGE_INTERVAL).result == ACCEPTED
    command_long(a, h.sysid, M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_VFR_HUD, -1)
    assert wait_ack(a, M.MAV_CMD_SET_MESSAGE_INTERVAL).result == ACCEPTED
    changed_s = h.t
    rate_a = sim_rate_hz(a, "ATTITUDE", 2.0, changed_s)
    rate_b = sim_rate_hz(b, "ATTITUDE", 2.0, changed_s)
    assert 18.0 <= rate_a <= 22.0  # asked for 20 Hz
    assert 3.5 <= rate_b <= 4.5  # default EXTRA1 rate, 4 Hz
    assert [m for m in drain(a, 0.5) if m.get_type() == "VFR_HUD"] == []
    assert wait_msg(b, "VFR_HUD") is not None
    # REQUEST_DATA_STREAM on b: position group to 10 Hz, a unaffected
    b.mav.request_data_stream_send(h.sysid, 1, M.MAV_DATA_STREAM_POSITION, 10, 1)
    time.sleep(0.1)
    changed_s = h.t
    assert 9.0 <= sim_rate_hz(b, "GLOBAL_POSITION_INT", 2.0, changed_s) <= 11.0
    assert 3.5 <= sim_rate_hz(a, "GLOBAL_POSITION_INT", 2.0, changed_s) <= 4.5


def test_garbage_on_a_link_does_not_break_it_or_the_others(h):
    a = h.tcp_client(source_system=255)
    b = h.tcp_client(source_system=254)
    a.wait_heartbeat(timeout=5)
    b.wait_heartbeat(timeout=5)
    rng = random.Random(1234)
    garbage = bytes(rng.randrange(256) for _ in range(4000))
    garbage += b"\xfd\xff\x00\x00\x00" + b"\xfe\xff"  # frame starts with absurd lengths
    a.write(garbage)
    a.write(bytes(300))  # a real GCS keeps talking; padding ends any bogus "frame" in flight
    command_long(a, h.sysid, M.MAV_CMD_NAV_LAND)
    ack = wait_ack(a, M.MAV_CMD_NAV_LAND)
    assert ack is not None and ack.result == ACCEPTED
    tcp_a = next(lk for lk in h.server.links.active if GCS_SYS in {s for s, _ in lk.peers})
    assert tcp_a.rx_errors > 0
    command_long(b, h.sysid, M.MAV_CMD_NAV_RETURN_TO_LAUNCH)
    assert wait_ack(b, M.MAV_CMD_NAV_RETURN_TO_LAUNCH) is not None


def test_parser_never_raises_on_random_bytes():
    link = _MemoryLink()
    rng = random.Random(99)
    good = mavlink2.MAVLink(None, 255, 190)
    frame = bytes(good.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(good))
    n_good = 0
    for _ in range(200):
        chunk = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 400)))
        link.parse(chunk, 1.0)
        msgs = link.parse(bytes(300) + frame, 1.0)
        n_good += sum(1 for m in msgs if m.get_type() == "COMMAND_LONG")
    assert n_good == 200
    assert link.rx_errors > 0


class _MemoryLink(Link):
    """A Link without a socket (for the parser property test)."""

    def __init__(self) -> None:
        super().__init__("mem", 1, 1)

    def fileno(self) -> int:
        return -1

    def read_chunks(self) -> list[bytes]:
        return []

    def _write(self, frame: bytes) -> bool:
        return True

    def _close_socket(self) -> None:
        pass


def test_a_client_dropping_mid_stream_does_not_break_the_others(h):
    a = h.tcp_client(source_system=255)
    b = h.tcp_client(source_system=254)
    a.wait_heartbeat(timeout=5)
    b.wait_heartbeat(timeout=5)
    a.mav.param_request_list_send(h.sysid, 1)  # start the parameter stream ...
    assert wait_msg(a, "PARAM_VALUE") is not None
    sock = a.port  # ... and reset the connection in the middle of it
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
    sock.close()
    assert wait_until(lambda: len(h.server.links.active) == 3)
    seen: set[int] = set()
    b.mav.param_request_list_send(h.sysid, 1)
    deadline = time.monotonic() + 10
    while time.monotonic() < deadline and len(seen) < len(h.registry):
        m = b.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.5)
        if m is not None:
            seen.add(m.param_index)
    assert seen == set(range(len(h.registry)))
    command_long(b, h.sysid, M.MAV_CMD_NAV_LAND)
    assert wait_ack(b, M.MAV_CMD_NAV_LAND) is not None


def test_udpout_link_serves_whoever_answers_from_the_target_port(h):
    # the MAVSDK convention: the vehicle sends to 14540+N, the API client listens there
    api = mavutil.mavlink_connection(f"udpin:127.0.0.1:{h.api_udp_port}", source_system=245,
                                     source_component=190)
    try:
        hb = api.wait_heartbeat(timeout=5)
        assert hb is not None and hb.get_srcSystem() == h.sysid
        command_long(api, h.sysid, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        ack = wait_ack(api, M.MAV_CMD_COMPONENT_ARM_DISARM)
        assert ack is not None and ack.result == ACCEPTED and ack.target_system == 245
    finally:
        api.close()


def test_extra_udpin_endpoint_answers_the_sender(tmp_path):
    port = 14700 + next_instance()
    with Harness(tmp_path, extra_urls=[f"udpin:127.0.0.1:{port}"], default_links=False) as h:
        assert [lk.name for lk in h.server.links.active] == [f"udpin{port}"]
        c = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255)
        try:
            c.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            assert c.wait_heartbeat(timeout=5) is not None
            command_long(c, h.sysid, M.MAV_CMD_NAV_LAND)
            assert wait_ack(c, M.MAV_CMD_NAV_LAND) is not None
        finally:
            c.close()


def test_tlog_records_both_directions_and_pymavlink_reads_it(tmp_path):
    h = Harness(tmp_path)
    try:
        c = h.tcp_client()
        c.wait_heartbeat(timeout=5)
        command_long(c, h.sysid, M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert wait_ack(c, M.MAV_CMD_COMPONENT_ARM_DISARM) is not None
        command_long(c, h.sysid, M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        assert wait_msg(c, "AUTOPILOT_VERSION") is not None
        last_sim_s = h.t
    finally:
        h.close()
    tlog = h.log_dir / f"sys{h.sysid}_tcp{h.tcp_port}-1.tlog"
    assert tlog.is_file()
    log = mavutil.mavlink_connection(str(tlog))
    seen: dict[str, list] = {}
    stamps: list[float] = []
    while True:
        m = log.recv_match()
        if m is None:
            break
        seen.setdefault(m.get_type(), []).append(m)
        stamps.append(m._timestamp)
    assert seen["HEARTBEAT"][0].get_srcSystem() == h.sysid  # sent by us
    assert any(m.command == M.MAV_CMD_COMPONENT_ARM_DISARM and m.get_srcSystem() == GCS_SYS
               for m in seen["COMMAND_LONG"])  # received
    assert any(m.command == M.MAV_CMD_COMPONENT_ARM_DISARM for m in seen["COMMAND_ACK"])
    assert "AUTOPILOT_VERSION" in seen
    assert stamps == sorted(stamps)  # sim-time stamps, in order
    assert 0.0 < stamps[-1] <= last_sim_s + 1.0


def test_link_manager_closes_everything(tmp_path):
    mgr = LinkManager(99, 1, tmp_path)
    server = mgr.add_url("tcpin:127.0.0.1:0")
    mgr.add_url("udpin:127.0.0.1:0")
    port = server.address[1]
    s = socket.create_connection(("127.0.0.1", port))
    assert wait_until(lambda: (mgr.poll(0.01, 1.0), len(mgr.links) == 2)[1])
    mgr.close()
    assert mgr.links == []
    s.settimeout(2)
    assert s.recv(10) == b""  # the server side closed the client
    s.close()
