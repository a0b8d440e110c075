"""Issue 13 item 5, GCS link load: many clients and a flooding link do not disturb the vehicle.

* The links' input budget (``autopilot.mavlink.links``: a token bucket of bytes per wall second
  per TCP/UDP link) on a real :class:`LinkManager` with real sockets and a stepped clock: a TCP
  flood is read at the budget and nothing is lost (flow control), a UDP flood over the budget
  is discarded and counted, another link is served in the same poll, the bucket refills on
  wall time and on sim time.
* A real vehicle (``xcell-vehicle``, lockstep) hovering at 5 m with 10 TCP clients and 3 UDP
  listeners, while one TCP client floods 10 000 valid frames per wall second, then as many
  frames' worth of garbage, and one UDP listener sends garbage: a parameter read and a command
  on another link are answered, every client keeps receiving HEARTBEATs, the hover holds by
  the SITL truth, nothing crashes.
"""

from __future__ import annotations

import socket
import time

import numpy as np
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from autopilot.harness.gcs_load import Flooder, LoadClients, garbage_bytes, udp_listeners, valid_frames
from autopilot.harness.vehicle import SimVehicle
from autopilot.mavlink.links import LinkManager, TcpLink, UdpLink

MAV = mavlink2


class SteppedClock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def _poll_until(mgr: LinkManager, cond, wall_s: float = 5.0) -> list:
    out = []
    end = time.monotonic() + wall_s
    while not cond(out) and time.monotonic() < end:
        out += mgr.poll(0.02, 0.0)
    return out


def test_input_budget_tcp_flow_control_and_udp_drops():
    clock = SteppedClock()
    mgr = LinkManager(1, rx_rate_bytes_s=2000, rx_burst_bytes=4000, clock=clock)
    server = mgr.add_url("tcpin:127.0.0.1:0")
    udp_link = mgr.add_url("udpin:127.0.0.1:0")
    flood = socket.create_connection(server.address)
    other = socket.create_connection(server.address)
    udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        _poll_until(mgr, lambda _o: sum(isinstance(lk, TcpLink) for lk in mgr.links) == 2)
        tcp_links = [lk for lk in mgr.links if isinstance(lk, TcpLink)]
        frames = valid_frames(1, 1500)  # ~30 kB: far over the 4 kB burst
        n_frames = 1500
        flood.sendall(frames)
        time.sleep(0.2)
        got = _poll_until(mgr, lambda o: len(o) > 0)
        for _ in range(20):
            got += mgr.poll(0.01, 0.0)
        rx = {lk.name: lk.rx_bytes for lk in tcp_links}
        flood_link = max(tcp_links, key=lambda lk: lk.rx_bytes)
        other_link = next(lk for lk in tcp_links if lk is not flood_link)
        assert rx[flood_link.name] <= 4000, rx  # the burst, not the 30 kB waiting
        assert flood_link.rx_throttled > 0
        # another link is served at once while the flood waits
        other.sendall(valid_frames(1, 3)[:60])
        got = _poll_until(mgr, lambda o: any(lk is other_link for lk, _m in o))
        assert any(lk is other_link for lk, _m in got)
        # time passes: the budget refills at 2000 B/s and every flooded frame arrives (TCP)
        parsed = sum(1 for lk, _m in got if lk is flood_link)
        for _ in range(40):
            clock.t += 1.0
            parsed += sum(1 for lk, _m in _poll_until(mgr, lambda o: len(o) > 0, 1.0) if lk is flood_link)
            if flood_link.rx_bytes >= len(frames):
                break
        assert flood_link.rx_bytes == len(frames)
        assert flood_link.rx_messages == n_frames and flood_link.rx_errors == 0
        # UDP: datagrams over the budget are read and discarded, counted
        clock.t += 10.0  # a full bucket (4000 B)
        junk = garbage_bytes(100, seed=3)
        for _ in range(200):
            udp.sendto(junk, udp_link.local_address)
        time.sleep(0.2)
        for _ in range(5):
            mgr.poll(0.01, 0.0)
        assert 3900 <= udp_link.rx_bytes <= 4100, udp_link.rx_bytes
        assert udp_link.rx_dropped == 200 - udp_link.rx_bytes // 100
        # the bucket also refills on sim time (a lockstep vehicle faster than real time)
        for _ in range(200):
            udp.sendto(junk, udp_link.local_address)
        time.sleep(0.2)
        for _ in range(5):
            mgr.poll(0.01, 10.0)  # 10 s of sim time, no wall time (the stepped clock)
        assert 7900 <= udp_link.rx_bytes <= 8200, udp_link.rx_bytes
        assert udp_link.rx_dropped == 400 - udp_link.rx_bytes // 100
        assert isinstance(udp_link, UdpLink) and udp_link.counters()["rx_dropped"] == udp_link.rx_dropped
        # the operators are told, at a bounded rate: one STATUSTEXT naming the worst link
        mgr.flush(20.0)  # (the udpin link answers our udp socket, its last sender)
        mgr.flush(21.0)  # within BUDGET_REPORT_S: no second report
        udp.settimeout(1.0)
        texts = []
        parser = mavlink2.MAVLink(None)
        try:
            while True:
                texts += [m.text for m in parser.parse_buffer(udp.recv(65536)) or []
                          if m.get_type() == "STATUSTEXT"]
        except OSError:
            pass
        assert len(texts) == 1 and texts[0] in (f"Link {lk.name} over its input budget"
                                                for lk in (udp_link, flood_link)), texts
    finally:
        for s in (flood, other, udp):
            s.close()
        mgr.close()


def _param_read(v: SimVehicle, name: str) -> float:
    v.send(v.mav.param_request_read_send, v.sysid, 1, name.encode(), -1)
    return v.wait_message("PARAM_VALUE", lambda m: m.param_id == name, sim_timeout_s=3.0).param_value


def _answers(v: SimVehicle) -> None:
    """A parameter read and a command on the harness' own link, answered under the flood."""
    assert _param_read(v, "WPNAV_SPEED") > 0
    ack = v.command(MAV.MAV_CMD_REQUEST_MESSAGE, MAV.MAVLINK_MSG_ID_AUTOPILOT_VERSION, sim_timeout_s=3.0)
    assert ack.result == MAV.MAV_RESULT_ACCEPTED


def test_vehicle_hovers_and_answers_under_gcs_load(tmp_path):
    udp = udp_listeners(3)
    v = SimVehicle.start(tmp_path, seed=5, mavlink=[f"udpout:127.0.0.1:{s.getsockname()[1]}" for s in udp])
    floods: list[Flooder] = []
    load = None
    try:
        load = LoadClients(v.process.tcp_port, 9, udp, v.sysid)  # with the harness' link: 10 TCP
        v.set_mode("GUIDED")
        v.arm()
        v.takeoff(5.0)
        v.wait_sim(1.0)
        v.wait_until(lambda: all(p is not None for p in load.udp_peer), 5.0, "telemetry on every UDP listener")
        t0 = v.sim_s
        hb0 = load.snapshot()
        floods.append(Flooder.tcp(load.tcp[0], 10_000, "valid", v.sysid))
        floods.append(Flooder.udp(udp[0], load.udp_peer[0], 2_000, "garbage", v.sysid))
        v.wait_sim(1.5)
        _answers(v)
        floods[0].stop()
        floods.append(Flooder.tcp(load.tcp[0], 10_000, "garbage", v.sysid))
        v.wait_sim(1.5)
        _answers(v)
        for f in floods:
            f.stop()
        t1 = v.sim_s
        v.wait_sim(0.5)
        hb1 = load.snapshot()
        got = [b - a for a, b in zip(hb0, hb1)]
        assert min(got) >= int(t1 - t0) - 1, f"HEARTBEATs per client during the flood: {got}"
        valid, garbage = floods[0], floods[2]
        assert valid.sent > 20_000 and garbage.sent > 20_000, (valid.sent, garbage.sent)
        _h, truth = v.truth()
        t = truth["t_s"]
        pos = np.column_stack([truth["x_n"], truth["y_e"], truth["z_d"]])
        ref = pos[np.searchsorted(t, t0)]
        sel = (t >= t0) & (t <= t1)
        d = pos[sel] - ref
        horiz, vert = np.hypot(d[:, 0], d[:, 1]).max(), np.abs(d[:, 2]).max()
        assert horiz < 1.5 and vert < 0.5, (horiz, vert)
        assert any("over its input budget" in t for t in v.statustexts()), v.statustexts()[-10:]
        assert not v.sitl_status()["crashed"] and v.process.alive()
        assert v.armed()
    finally:
        for f in floods:
            f.stop()
        if load is not None:
            load.close()
        v.stop()
