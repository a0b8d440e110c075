"""The autopilot's Zenoh side: options, state JSON (pure), and the Zenoh MAVLink link and
liveliness token on real in-process Zenoh sessions (a router on a free loopback port)."""

from __future__ import annotations

import json
import socket
import threading
import time
from types import SimpleNamespace

import pytest
import zenoh
from pymavlink.dialects.v20 import ardupilotmega as mav2

from autopilot.mavlink.links import LinkManager
from autopilot.zenoh_side import ZenohOptions, ZenohSide, build_config, check_endpoint, state_message
from sitl.common.geodesy import LocalFrame

# ------------------------------------------------------------------------------- options


def test_endpoints_checked():
    assert check_endpoint(" tcp/127.0.0.1:7447 ") == "tcp/127.0.0.1:7447"
    assert check_endpoint("udp/[::1]:7447") == "udp/[::1]:7447"
    assert check_endpoint("unixsock-stream//tmp/z.sock") == "unixsock-stream//tmp/z.sock"
    for bad in ("127.0.0.1:7447", "tcp/127.0.0.1", "tcp/127.0.0.1:70000", "http/x:1", "tcp/:x"):
        with pytest.raises(ValueError):
            check_endpoint(bad)


def test_mode_defaults_and_conflicts():
    assert not ZenohOptions.parse().enabled
    assert ZenohOptions.parse(connect=["tcp/127.0.0.1:7447"]).resolved_mode == "client"
    assert ZenohOptions.parse(listen=["tcp/127.0.0.1:0"]).resolved_mode == "peer"
    assert ZenohOptions.parse(["tcp/127.0.0.1:7447"], ["tcp/127.0.0.1:0"]).resolved_mode == "peer"
    assert ZenohOptions.parse(["tcp/127.0.0.1:7447"], mode="peer").resolved_mode == "peer"
    with pytest.raises(ValueError, match="cannot listen"):
        ZenohOptions.parse(["tcp/127.0.0.1:7447"], ["tcp/127.0.0.1:0"], "client")
    with pytest.raises(ValueError, match="needs"):
        ZenohOptions.parse(mode="peer")
    with pytest.raises(ValueError):
        ZenohOptions.parse(["tcp/127.0.0.1:7447"], mode="router")


def test_config_has_multicast_scouting_off():
    cfg = build_config(ZenohOptions.parse(["tcp/127.0.0.1:7447"]))
    text = json.loads(cfg.get_json("scouting/multicast/enabled"))
    assert text is False
    assert json.loads(cfg.get_json("mode")) == "client"
    assert json.loads(cfg.get_json("connect/endpoints")) == ["tcp/127.0.0.1:7447"]


# ------------------------------------------------------------------------------- state JSON


def _status(pos=(1.0, 2.0, -3.0), vel=(0.5, -0.25, 0.0)):
    return SimpleNamespace(position_ned_m=pos, velocity_ned_m_s=vel, euler_rad=(0.01, -0.02, 1.5),
                           mode="GUIDED", armed=True, landed=False)


def test_state_in_the_local_frame():
    ekf = LocalFrame(42.0, -71.0, 10.0)
    m = state_message(3, 1_300_000, _status(), True, ekf, tick=13)
    assert m == {"sysid": 3, "t_s": 1.3, "time_usec": 1_300_000, "pos_ned_m": [1.0, 2.0, -3.0],
                 "vel_ned_m_s": [0.5, -0.25, 0.0], "euler_rad": [0.01, -0.02, 1.5],
                 "origin": [42.0, -71.0, 10.0], "frame": "local",
                 "ekf_origin": [42.0, -71.0, 10.0], "mode": "GUIDED",
                 "armed": True, "landed": False, "nav_ok": True, "tick": 13}
    json.dumps(m, allow_nan=False)


def test_state_in_the_fleet_frame():
    fleet = LocalFrame(42.0, -71.0, 10.0)
    lat, lon, alt = fleet.ned_to_lla(100.0, -50.0, -2.0)  # EKF origin 100 m N, 50 m W, 2 m up
    ekf = LocalFrame(lat, lon, alt)
    m = state_message(3, 2_000_000, _status(), True, ekf, fleet)
    assert m["frame"] == "fleet" and m["origin"] == [42.0, -71.0, 10.0]
    assert m["ekf_origin"] == [lat, lon, alt]
    assert m["pos_ned_m"] == pytest.approx([101.0, -48.0, -5.0], abs=2e-3)
    assert m["vel_ned_m_s"] == [0.5, -0.25, 0.0]
    assert "tick" not in m


def test_state_unknown_position_is_null():
    fleet = LocalFrame(42.0, -71.0, 10.0)
    m = state_message(1, 0, _status(), True, None, fleet)  # no EKF origin yet
    assert m["pos_ned_m"] is None and m["vel_ned_m_s"] is None and m["nav_ok"] is False
    m = state_message(1, 0, _status(), True, None)
    assert m["origin"] is None
    m = state_message(1, 0, _status(), True, LocalFrame(42, -71, 0), position_known=False)
    assert m["pos_ned_m"] is None and m["nav_ok"] is False
    m = state_message(1, 0, _status(pos=(float("nan"), 0.0, 0.0)), True, LocalFrame(42, -71, 0))
    assert m["pos_ned_m"] is None and m["nav_ok"] is False
    json.dumps(m, allow_nan=False)


# ------------------------------------------------------------------------------- real sessions


def _free_tcp_port() -> int:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


@pytest.fixture
def router():
    port = _free_tcp_port()
    cfg = zenoh.Config()
    cfg.insert_json5("mode", '"router"')
    cfg.insert_json5("scouting/multicast/enabled", "false")
    cfg.insert_json5("listen/endpoints", json.dumps([f"tcp/127.0.0.1:{port}"]))
    r = zenoh.open(cfg)
    yield r, f"tcp/127.0.0.1:{port}"
    r.close()


def _wait(pred, timeout_s=5.0):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.01)
    return False


def test_mavlink_link_both_ways_and_liveliness(router):
    session, endpoint = router
    side = ZenohSide(ZenohOptions.parse([endpoint]), sysid=7)
    alive: list[tuple[str, str]] = []
    tokens = session.liveliness().declare_subscriber(
        "xcell/*/alive", lambda s: alive.append((str(s.key_expr), str(s.kind).rsplit(".", 1)[-1])), history=True)
    got: list[bytes] = []
    lock = threading.Lock()

    def on_tx(sample):
        with lock:
            got.append(sample.payload.to_bytes())

    sub = session.declare_subscriber("xcell/7/mavlink/tx", on_tx)
    states: list[dict] = []
    sst = session.declare_subscriber("xcell/7/state", lambda s: states.append(json.loads(s.payload.to_bytes())))
    rx = session.declare_publisher("xcell/7/mavlink/rx")
    links = LinkManager(7, 1, None)
    try:
        link = side.attach_mavlink(links)
        assert link.name == "zenoh" and link in links.links
        assert _wait(lambda: ("xcell/7/alive", "PUT") in alive)
        time.sleep(0.2)  # subscriptions propagate through the router
        # vehicle -> ground: one sample per frame, the bytes a UDP datagram would carry
        enc_v = links.links[0].encoder
        for _ in range(3):
            assert links.broadcast(enc_v.heartbeat_encode(4, 3, 0, 0, 0), 0.0) == 1
        assert _wait(lambda: len(got) >= 3)
        p = mav2.MAVLink(None)
        with lock:
            frames = [p.parse_buffer(b) for b in got]
        assert all(len(f) == 1 and f[0].get_type() == "HEARTBEAT" for f in frames)
        assert [f[0].get_seq() for f in frames] == [0, 1, 2]
        # ground -> vehicle: a frame split over two samples, then two frames in one sample;
        # select() wakes up for Zenoh input like for a socket
        enc_g = mav2.MAVLink(None, srcSystem=255, srcComponent=190)
        req = enc_g.param_request_read_encode(7, 1, b"SYSID_THISMAV", -1).pack(enc_g)
        rx.put(req[:5])
        rx.put(req[5:])
        t0 = time.monotonic()
        out = []
        while len(out) < 1 and time.monotonic() - t0 < 5:
            out += links.poll(1.0, 0.0)
        assert time.monotonic() - t0 < 0.9, "select did not wake up for the Zenoh sample"
        assert [m.get_type() for _, m in out] == ["PARAM_REQUEST_READ"]
        two = enc_g.heartbeat_encode(6, 8, 0, 0, 0).pack(enc_g) + req
        rx.put(two)
        out = []
        while len(out) < 2 and time.monotonic() - t0 < 5:
            out += links.poll(1.0, 0.0)
        assert [m.get_type() for _, m in out] == ["HEARTBEAT", "PARAM_REQUEST_READ"]
        assert link.rx_errors == 0
        # JSON publisher for other modules
        assert side.publish_json("state", {"t_s": 1.5})
        assert not side.publish_json("state", {"bad": float("nan")})
        assert _wait(lambda: states == [{"t_s": 1.5}])
    finally:
        links.close()
        side.close()
    assert _wait(lambda: ("xcell/7/alive", "DELETE") in alive)
    assert link.closed
    for s in (sub, sst, tokens):
        s.undeclare()
    rx.undeclare()
    assert not side.publish_json("state", {"t_s": 2.0})


def test_client_without_router_is_a_clear_error():
    with pytest.raises(RuntimeError, match="cannot open the Zenoh session"):
        ZenohSide(ZenohOptions.parse([f"tcp/127.0.0.1:{_free_tcp_port()}"]), sysid=1)
