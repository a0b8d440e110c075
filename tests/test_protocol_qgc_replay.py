"""QGroundControl's connect sequence, replayed with pymavlink against a real vehicle (process level).

QGroundControl cannot run here (ARCHITECTURE §7), so this file replays what it sends, in its
order, over a real socket to a real ``xcell-vehicle`` (SITL + autopilot, ``--speedup 1``: QGC's
timers are wall-clock timers, and at real time one wall second is one sim second):

1. on the first vehicle HEARTBEAT (type HELICOPTER, autopilot ARDUPILOTMEGA: QGC's APM plugin)
   it starts its own 1 Hz GCS HEARTBEAT and SYSTEM_TIME, and the APM plugin's
   ``initializeStreamRates``: REQUEST_DATA_STREAM for the seven stream groups (QGC's APM
   stream-rate settings 2, 2, 2, 3, 10, 10, 3 Hz) and SET_MESSAGE_INTERVAL(HOME_POSITION, 1 s);
2. the InitialConnectStateMachine, one request at a time: REQUEST_MESSAGE(AUTOPILOT_VERSION)
   (and the REQUEST_AUTOPILOT_CAPABILITIES older QGCs send), REQUEST_MESSAGE(PROTOCOL_VERSION)
   (older QGCs), REQUEST_MESSAGE(AVAILABLE_MODES) (standard modes), REQUEST_MESSAGE of
   COMPONENT_METADATA then COMPONENT_INFORMATION (component information; a refusal is fine,
   QGC moves on), the full parameter download (PARAM_REQUEST_LIST, then PARAM_REQUEST_READ by
   index for every index that did not arrive, in batches of 10), the mission, fence and rally
   downloads (MISSION_REQUEST_LIST with mission_type, MISSION_REQUEST_INT per item with a retry
   after 0.5 s, MISSION_ACK);
3. HOME_POSITION: REQUEST_MESSAGE(HOME_POSITION) and the older GET_HOME_POSITION.

The link is lossy on purpose (seeded): 10 % of the PARAM_VALUEs of the list stream and one
reply per mission list are thrown away by the client, so the re-request paths QGC relies on
are exercised.  The sequence runs twice on one vehicle: over UDP (the vehicle's ``udpout``
API link, the same mechanism as QGC's 14550; our socket is bound before the vehicle starts)
and over a second TCP client.  Before that, a plan (mission, fence, rally) is uploaded the way
QGC uploads one, so the downloads have something to return.

Sim-time bound: the vehicle answers a request at its next GCS poll (every 20 ms of sim time),
so the ~40 strictly sequential round trips of the sequence cost well under 1 s; on top come the
client's own waits for the losses it injects (1 s of quiet to end the parameter stream, 0.5 s
retry timer for one lost reply in each of the 3 lists): about 3.5 s in all.  The test allows
10 s of sim time from the first HEARTBEAT to the last answer (what a QGC user sees as "connect
complete"), and every single request (command, list count, item, parameter batch) must be
answered within 0.5 s of sim time.
"""

from __future__ import annotations

import math
import random
import select
import socket
import struct
import time
from collections import Counter

import pytest
from pymavlink.dialects.v20 import development as mavdev

from autopilot.mavlink.params import standard_registry
from tests.vehicle_harness import Vehicle, home_frame

INSTANCE = 130
SYSID = INSTANCE + 1
COMPID = 1
TCP_PORT = 5760 + 10 * INSTANCE
UDP_API_PORT = 14540 + INSTANCE
D = mavdev

QGC_SYSID, QGC_COMPID = 255, D.MAV_COMP_ID_MISSIONPLANNER
#: QGC's APM stream-rate settings (Hz), in the order its APM plugin requests them
QGC_STREAM_RATES_HZ = ((D.MAV_DATA_STREAM_RAW_SENSORS, 2), (D.MAV_DATA_STREAM_EXTENDED_STATUS, 2),
                       (D.MAV_DATA_STREAM_RC_CHANNELS, 2), (D.MAV_DATA_STREAM_POSITION, 3),
                       (D.MAV_DATA_STREAM_EXTRA1, 10), (D.MAV_DATA_STREAM_EXTRA2, 10),
                       (D.MAV_DATA_STREAM_EXTRA3, 3))
MSG_PROTOCOL_VERSION = 300  # not in pymavlink 2.4.50's dialects; the vehicle does not know it
MSG_COMPONENT_INFORMATION = 395
MSG_COMPONENT_METADATA = 397
CONNECT_BOUND_SIM_S = 10.0
REPLY_BOUND_SIM_S = 0.5
PARAM_LOSS = 0.10
MISSION_RETRY_S = 0.5
PARAM_QUIET_S = 1.0
RATE_WINDOW_S = 3.0

CAPS = D.MAV_PROTOCOL_CAPABILITY_MAVLINK2 | D.MAV_PROTOCOL_CAPABILITY_MISSION_INT \
    | D.MAV_PROTOCOL_CAPABILITY_COMMAND_INT | D.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE \
    | D.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY | D.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
#: further bits the vehicle's profile advertises (telemetry.CAPABILITIES, README)
CAPS_PROFILE = D.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT \
    | D.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED \
    | D.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT \
    | D.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST

MISSION, FENCE, RALLY = D.MAV_MISSION_TYPE_MISSION, D.MAV_MISSION_TYPE_FENCE, D.MAV_MISSION_TYPE_RALLY
ITEM_FIELDS = ("seq", "frame", "command", "autocontinue", "param1", "param2", "param3", "param4",
               "x", "y", "z", "mission_type")


def f32(x: float) -> float:
    return struct.unpack("<f", struct.pack("<f", x))[0]


class GroundStation:
    """A ground station on one socket (TCP client, or a bound UDP port answering the vehicle's
    address), MAVLink 2 with pymavlink's ``development`` dialect (common + standard modes), as
    system 255 / component 190 (QGC's identity).  Every message from the vehicle is kept in
    ``log`` as (arrival sim time, message); sim time is the newest ``time_boot_ms`` heard on
    this link.  HEARTBEAT (GCS) and SYSTEM_TIME go out every wall second, as QGC sends them."""

    def __init__(self, sock: socket.socket, kind: str, seed: int = 0) -> None:
        self.sock = sock
        self.kind = kind
        self.peer = None
        self.mav = D.MAVLink(self, srcSystem=QGC_SYSID, srcComponent=QGC_COMPID)
        self.mav.robust_parsing = True
        self.log: list[tuple[float, object]] = []
        self.sim_s = 0.0
        self.bad_frames = 0
        self.rng = random.Random(seed)
        self._hb_wall = 0.0
        self.round_trips = 0
        self.latencies: list[tuple[str, float]] = []
        self.wall_deadline = time.monotonic() + 120.0
        self.last_index = 0

    @classmethod
    def tcp(cls, port: int, seed: int = 0) -> GroundStation:
        s = socket.create_connection(("127.0.0.1", port), timeout=5.0)
        s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        s.settimeout(None)  # blocking sends; reads use select + MSG_DONTWAIT (no internal wait)
        return cls(s, "tcp", seed)

    @classmethod
    def udp(cls, port: int, seed: int = 0) -> GroundStation:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", port))
        return cls(s, "udp", seed)

    def close(self) -> None:
        self.sock.close()

    # -- transport (pymavlink calls ``write``) ----------------------------------------------
    def write(self, buf: bytes) -> None:
        if self.kind == "tcp":
            self.sock.sendall(buf)
        elif self.peer is not None:
            self.sock.sendto(buf, self.peer)

    def _read(self, timeout_s: float) -> list[bytes]:
        r, _, _ = select.select([self.sock], [], [], timeout_s)
        if not r:
            return []
        chunks = []
        while True:
            try:
                if self.kind == "tcp":
                    data = self.sock.recv(65536, socket.MSG_DONTWAIT)
                    if not data:
                        raise ConnectionError("vehicle closed the TCP connection")
                else:
                    data, addr = self.sock.recvfrom(65536, socket.MSG_DONTWAIT)
                    self.peer = addr
            except BlockingIOError:
                break
            chunks.append(data)
            if len(chunks) >= 64:
                break
        return chunks

    def drain(self) -> None:
        """Read (and keep) whatever is queued on the socket, without waiting."""
        while True:
            n = len(self.log)
            self.poll(0.0)
            if len(self.log) == n:
                return

    def poll(self, timeout_s: float = 0.05) -> None:
        for data in self._read(timeout_s):
            for m in self.mav.parse_buffer(data) or []:
                if m.get_type() == "BAD_DATA":
                    self.bad_frames += 1
                    continue
                if m.get_srcSystem() != SYSID:
                    continue
                tb = getattr(m, "time_boot_ms", None)
                if tb is not None:
                    self.sim_s = max(self.sim_s, tb * 1e-3)
                self.log.append((self.sim_s, m))
        now = time.monotonic()
        if now - self._hb_wall >= 1.0 and (self.kind == "tcp" or self.peer is not None):
            self._hb_wall = now
            self.mav.heartbeat_send(D.MAV_TYPE_GCS, D.MAV_AUTOPILOT_INVALID, D.MAV_MODE_MANUAL_ARMED,
                                    0, D.MAV_STATE_ACTIVE)
            self.mav.system_time_send(int(time.time() * 1e6), 0)

    # -- waiting ------------------------------------------------------------------------------
    def mark(self) -> int:
        return len(self.log)

    def wait(self, pred, sim_timeout_s: float, what: str, since: int | None = None):
        """The first message from log index ``since`` (default: now) satisfying ``pred``;
        raises TimeoutError after ``sim_timeout_s`` of sim time. ``last_index`` is then the
        log index just after it."""
        i = self.mark() if since is None else since
        t_end = self.sim_s + sim_timeout_s
        while True:
            while i < len(self.log):
                m = self.log[i][1]
                i += 1
                if pred(m):
                    self.last_index = i
                    return m
            if self.sim_s > t_end:
                raise TimeoutError(f"{self.kind}: {what} not within {sim_timeout_s} s of sim time")
            if time.monotonic() > self.wall_deadline:
                raise TimeoutError(f"{self.kind}: wall-clock safety net while waiting for {what}")
            self.poll()

    def idle(self, sim_s: float) -> None:
        t_end = self.sim_s + sim_s
        while self.sim_s < t_end:
            if time.monotonic() > self.wall_deadline:
                raise TimeoutError("wall-clock safety net while idling")
            self.poll()

    def since(self, t_s: float, mtype: str) -> list:
        return [m for t, m in self.log if t >= t_s and m.get_type() == mtype]

    def _timed(self, what: str, t0: float) -> None:
        self.round_trips += 1
        self.latencies.append((what, self.sim_s - t0))

    # -- requests -----------------------------------------------------------------------------
    def command(self, cmd: int, *params: float, expect: str | None = None, tries: int = 3):
        """COMMAND_LONG as QGC sends it (retries count the confirmation field up); returns
        (COMMAND_ACK, the expected message or None)."""
        p = list(params) + [0.0] * (7 - len(params))
        for confirmation in range(tries):
            mark, t0 = self.mark(), self.sim_s
            self.mav.command_long_send(SYSID, COMPID, cmd, confirmation, *p)
            try:
                ack = self.wait(lambda m: m.get_type() == "COMMAND_ACK" and m.command == cmd, 1.5,
                                f"COMMAND_ACK {cmd}", mark)
            except TimeoutError:
                if confirmation == tries - 1:
                    raise
                continue
            msg = None
            if expect is not None and ack.result == D.MAV_RESULT_ACCEPTED:
                msg = self.wait(lambda m: m.get_type() == expect, 1.0, expect, mark)
            self._timed(f"command {cmd}", t0)
            return ack, msg
        raise AssertionError("unreachable")

    def request_message(self, msg_id: int, expect: str | None = None, param2: float = 0.0):
        return self.command(D.MAV_CMD_REQUEST_MESSAGE, msg_id, param2, expect=expect)

    def download_params(self, loss: float = PARAM_LOSS):
        """PARAM_REQUEST_LIST, then PARAM_REQUEST_READ by index for what did not arrive (the
        client drops ``loss`` of the stream on purpose). Returns (index -> PARAM_VALUE, stream
        arrival count per index, number of indices re-requested, set of param_count seen)."""
        mark, t0 = self.mark(), self.sim_s
        self.mav.param_request_list_send(SYSID, 0)  # QGC: MAV_COMP_ID_ALL
        got: dict[int, object] = {}
        arrivals: Counter = Counter()
        counts: set[int] = set()
        i, last_rx = mark, self.sim_s
        while self.sim_s - last_rx < PARAM_QUIET_S or not counts:
            if self.sim_s - t0 > 5.0:
                raise TimeoutError("parameter stream never started")
            self.poll()
            for _, m in self.log[i:]:
                if m.get_type() == "PARAM_VALUE":
                    last_rx = self.sim_s
                    arrivals[m.param_index] += 1
                    counts.add(m.param_count)
                    if self.rng.random() >= loss:
                        got.setdefault(m.param_index, m)
            i = len(self.log)
        self._timed("param list", t0)
        count = max(counts)
        missing = sorted(set(range(count)) - set(got))
        for k in range(0, len(missing), 10):  # QGC's batches
            batch = missing[k:k + 10]
            for _attempt in range(3):
                left = [idx for idx in batch if idx not in got]
                if not left:
                    break
                mark, t1 = self.mark(), self.sim_s
                for idx in left:
                    self.mav.param_request_read_send(SYSID, COMPID, b"", idx)
                try:
                    self.wait(lambda m, left=left: m.get_type() == "PARAM_VALUE" and m.param_index == left[-1],
                              1.0, f"PARAM_VALUE {left[-1]}", mark)
                except TimeoutError:
                    pass
                for _, m in self.log[mark:]:
                    if m.get_type() == "PARAM_VALUE" and m.param_index in left:
                        got.setdefault(m.param_index, m)
                        counts.add(m.param_count)
                self._timed("param read batch", t1)
        return got, arrivals, len(missing), counts

    def download_list(self, mission_type: int, drop_seq: int | None = None):
        """QGC's MissionManager download: MISSION_REQUEST_LIST, MISSION_REQUEST_INT per item (a
        reply for ``drop_seq`` is thrown away once: retry after 0.5 s), MISSION_ACK."""
        mark0 = mark = self.mark()
        t0 = self.sim_s
        self.mav.mission_request_list_send(SYSID, COMPID, mission_type)
        cnt = self.wait(lambda m: m.get_type() == "MISSION_COUNT" and m.mission_type == mission_type,
                        REPLY_BOUND_SIM_S, f"MISSION_COUNT type {mission_type}", mark)
        self._timed(f"count {mission_type}", t0)
        items, retries, dropped = [], 0, False
        requests: Counter = Counter()
        for seq in range(cnt.count):
            while True:
                mark, t1 = self.mark(), self.sim_s
                self.mav.mission_request_int_send(SYSID, COMPID, seq, mission_type)
                requests[seq] += 1
                try:
                    it = self.wait(lambda m, seq=seq: m.get_type() == "MISSION_ITEM_INT" and m.seq == seq
                                   and m.mission_type == mission_type, MISSION_RETRY_S, f"item {seq}", mark)
                except TimeoutError:
                    retries += 1
                    assert retries <= 5, f"mission type {mission_type} item {seq}: no reply after 5 retries"
                    continue
                if seq == drop_seq and not dropped:
                    dropped = True  # lost on the way: the client waits for its retry timer
                    retries += 1
                    self.idle(MISSION_RETRY_S)
                    continue
                self._timed(f"item {mission_type}/{seq}", t1)
                items.append(it)
                break
        self.mav.mission_ack_send(SYSID, COMPID, D.MAV_MISSION_ACCEPTED, mission_type)
        self.idle(0.05)
        replies = Counter(m.seq for _, m in self.log[mark0:]
                          if m.get_type() in ("MISSION_ITEM_INT", "MISSION_ITEM") and m.mission_type == mission_type)
        return cnt, items, retries, requests, replies

    def upload_list(self, mission_type: int, items: list[tuple]) -> int:
        """QGC's plan upload: MISSION_COUNT, answer each MISSION_REQUEST(_INT) with a
        MISSION_ITEM_INT; returns the MISSION_ACK result."""
        mark = self.mark()
        self.mav.mission_count_send(SYSID, COMPID, len(items), mission_type)
        while True:
            m = self.wait(lambda x: x.get_type() in ("MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK")
                          and x.mission_type == mission_type, 2.0, "mission request", mark)
            mark = self.last_index
            if m.get_type() == "MISSION_ACK":
                return m.type
            frame, cmd, p1, p2, p3, p4, x, y, z = items[m.seq]
            self.mav.mission_item_int_send(SYSID, COMPID, m.seq, frame, cmd, 0, 1, p1, p2, p3, p4, x, y, z,
                                           mission_type)


# --------------------------------------------------------------------------------------------
# the plan and the sequence
# --------------------------------------------------------------------------------------------

def plan() -> dict[int, list[tuple]]:
    """A QGC-like plan: (frame, command, param1..4, x, y, z) per item."""
    home = home_frame()

    def at(n: float, e: float) -> tuple[int, int]:
        lat, lon, _ = home.ned_to_lla(n, e, 0.0)
        return round(lat * 1e7), round(lon * 1e7)

    rel, glob, mis = D.MAV_FRAME_GLOBAL_RELATIVE_ALT, D.MAV_FRAME_GLOBAL, D.MAV_FRAME_MISSION
    h = at(0.0, 0.0)
    mission = [(glob, D.MAV_CMD_NAV_WAYPOINT, 0, 0, 0, 0, h[0], h[1], f32(home.alt_m)),
               (rel, D.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 12.0)]
    for k in range(8):
        a = 2 * math.pi * k / 8
        mission.append((rel, D.MAV_CMD_NAV_WAYPOINT, float(k % 3), 2.0, 0, 0,
                        *at(60 * math.cos(a), 60 * math.sin(a)), 10.0 + 1.5 * k))
    mission += [(mis, D.MAV_CMD_DO_CHANGE_SPEED, 1, 4.0, -1, 0, 0, 0, 0.0),
                (rel, D.MAV_CMD_NAV_LOITER_TIME, 5.0, 0, 0, 0, *at(10.0, -10.0), 15.0),
                (mis, D.MAV_CMD_CONDITION_YAW, 90.0, 20.0, 1, 0, 0, 0, 0.0),
                (rel, D.MAV_CMD_NAV_RETURN_TO_LAUNCH, 0, 0, 0, 0, 0, 0, 0.0)]
    fence = [(glob, D.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, 4, 0, 0, 0, *at(n, e), 0.0)
             for n, e in ((150, -150), (150, 150), (-150, 150), (-150, -150))]
    fence += [(glob, D.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION, 15.0, 0, 0, 0, *at(40, 40), 0.0),
              (rel, D.MAV_CMD_NAV_FENCE_RETURN_POINT, 0, 0, 0, 0, *at(-5, 5), 20.0)]
    rally = [(rel, D.MAV_CMD_NAV_RALLY_POINT, 0, 0, 0, 0, *at(n, e), 20.0 + n / 10)
             for n, e in ((30, 0), (-30, 20), (0, -45))]
    return {MISSION: mission, FENCE: fence, RALLY: rally}


def run_connect_sequence(gs: GroundStation, seed: int) -> dict:
    """Replay QGC's connect sequence on ``gs``; returns what it saw and when."""
    out: dict = {}
    gs.drain()  # what queued up before QGC "connected" (a UDP buffer holds stale telemetry)
    gs.log.clear()
    gs.sim_s = 0.0
    while gs.sim_s == 0.0:
        assert time.monotonic() < gs.wall_deadline, "no telemetry"
        gs.poll()
    hb = gs.wait(lambda m: m.get_type() == "HEARTBEAT", 3.0, "vehicle HEARTBEAT")
    gs.poll(0.0)
    out["t0"] = gs.sim_s
    out["heartbeat"] = hb
    # APM plugin initializeVehicle -> initializeStreamRates
    for stream, hz in QGC_STREAM_RATES_HZ:
        gs.mav.request_data_stream_send(SYSID, COMPID, stream, hz, 1)
    out["home_interval_ack"], _ = gs.command(D.MAV_CMD_SET_MESSAGE_INTERVAL,
                                             D.MAVLINK_MSG_ID_HOME_POSITION, 1e6)
    out["t_streams"] = gs.sim_s
    # InitialConnectStateMachine
    out["version_ack"], out["version"] = gs.request_message(D.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                                                            "AUTOPILOT_VERSION")
    out["caps_ack"], out["version_old"] = gs.command(D.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1,
                                                     expect="AUTOPILOT_VERSION")
    out["protocol_ack"], _ = gs.request_message(MSG_PROTOCOL_VERSION)
    mark = gs.mark()
    out["modes_ack"], _ = gs.request_message(D.MAVLINK_MSG_ID_AVAILABLE_MODES, "AVAILABLE_MODES")
    gs.idle(0.1)
    out["modes"] = [m for _, m in gs.log[mark:] if m.get_type() == "AVAILABLE_MODES"]
    out["metadata_ack"], _ = gs.request_message(MSG_COMPONENT_METADATA)
    out["compinfo_ack"], _ = gs.request_message(MSG_COMPONENT_INFORMATION)
    out["params"] = gs.download_params()
    rng = random.Random(seed)
    out["lists"] = {}
    for mtype in (MISSION, FENCE, RALLY):
        n = len(plan()[mtype])
        out["lists"][mtype] = gs.download_list(mtype, drop_seq=rng.randrange(n))
    out["home_ack"], out["home"] = gs.request_message(D.MAVLINK_MSG_ID_HOME_POSITION, "HOME_POSITION")
    out["get_home_ack"], _ = gs.command(D.MAV_CMD_GET_HOME_POSITION, expect="HOME_POSITION")
    out["t_done"] = gs.sim_s
    out["round_trips"] = gs.round_trips
    out["latencies"] = list(gs.latencies)
    # QGC now sits on the fly view: measure the requested stream rates
    gs.idle(0.3)
    t_rate = gs.sim_s
    gs.idle(RATE_WINDOW_S)
    out["rate_window"] = (t_rate, gs.sim_s)
    out["bad_frames"] = gs.bad_frames
    out["acks_mission"] = [m for _, m in gs.log if m.get_type() == "MISSION_ACK"]
    out["log"] = list(gs.log)
    return out


@pytest.fixture(scope="module")
def qgc(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("qgc")
    udp = GroundStation.udp(UDP_API_PORT, seed=1)  # bound before the vehicle starts
    runs = {}
    try:
        with Vehicle(INSTANCE, tmp, speedup=1.0) as v:
            v.m.close()  # the harness's own TCP client is not used here
            v.m = None
            planner = GroundStation.tcp(TCP_PORT, seed=0)
            try:
                planner.wait(lambda m: m.get_type() == "HEARTBEAT", 3.0, "HEARTBEAT")
                runs["upload"] = {t: planner.upload_list(t, items) for t, items in plan().items()}
            finally:
                planner.close()
            runs["udp"] = run_connect_sequence(udp, seed=11)
            tcp = GroundStation.tcp(TCP_PORT, seed=2)
            try:
                runs["tcp"] = run_connect_sequence(tcp, seed=12)
            finally:
                tcp.close()
            assert v.proc.poll() is None, v.errors()
            v.stop()
            with open(v.stderr.name) as f:
                runs["stderr"] = f.read()
    finally:
        udp.close()
    return runs


LINKS = ["udp", "tcp"]


def test_plan_upload_accepted(qgc):
    assert qgc["upload"] == {MISSION: D.MAV_MISSION_ACCEPTED, FENCE: D.MAV_MISSION_ACCEPTED,
                             RALLY: D.MAV_MISSION_ACCEPTED}


def test_vehicle_reported_no_error(qgc):
    assert "Traceback" not in qgc["stderr"]
    assert "failed" not in qgc["stderr"]


@pytest.mark.parametrize("link", LINKS)
def test_connect_sequence_completes_within_sim_time_bound(qgc, link):
    r = qgc[link]
    took = r["t_done"] - r["t0"]
    worst = max((lat, what) for what, lat in r["latencies"] if what != "param list")
    print(f"{link}: QGC connect sequence {took:.2f} s of sim time, {r['round_trips']} round trips, "
          f"slowest single answer {worst[1]} {worst[0]:.3f} s")
    assert took <= CONNECT_BOUND_SIM_S
    singles = [(lat, what) for what, lat in r["latencies"] if what != "param list"]
    assert max(singles)[0] <= REPLY_BOUND_SIM_S, max(singles)
    assert r["bad_frames"] == 0
    assert not [a for a in r["acks_mission"] if a.type != D.MAV_MISSION_ACCEPTED]


@pytest.mark.parametrize("link", LINKS)
def test_heartbeat_selects_qgc_apm_copter_plugin(qgc, link):
    hb = qgc[link]["heartbeat"]
    assert hb.type == D.MAV_TYPE_HELICOPTER
    assert hb.autopilot == D.MAV_AUTOPILOT_ARDUPILOTMEGA
    assert hb.get_srcComponent() == COMPID


@pytest.mark.parametrize("link", LINKS)
def test_autopilot_version_capabilities(qgc, link):
    r = qgc[link]
    assert r["version_ack"].result == D.MAV_RESULT_ACCEPTED
    assert (r["version_ack"].target_system, r["version_ack"].target_component) == (QGC_SYSID, QGC_COMPID)
    v = r["version"]
    assert v.capabilities & CAPS == CAPS
    assert v.capabilities & CAPS_PROFILE == CAPS_PROFILE
    # no FTP bit: QGC would otherwise fetch parameters over MAVLink FTP, which is NAKed
    assert not v.capabilities & D.MAV_PROTOCOL_CAPABILITY_FTP
    major, minor = (v.flight_sw_version >> 24) & 0xFF, (v.flight_sw_version >> 16) & 0xFF
    assert major == 4 and minor >= 0  # QGC picks its Copter 4.x parameter metadata
    assert v.uid != 0
    # the older request gives the same message
    assert r["caps_ack"].result == D.MAV_RESULT_ACCEPTED
    old = r["version_old"]
    assert (old.capabilities, old.flight_sw_version, old.uid) == (v.capabilities, v.flight_sw_version, v.uid)


@pytest.mark.parametrize("link", LINKS)
def test_optional_requests_are_answered_not_ignored(qgc, link):
    """PROTOCOL_VERSION, COMPONENT_METADATA, COMPONENT_INFORMATION: the vehicle does not serve
    them, and must say so with an ACK (QGC moves on at once instead of after its timeouts)."""
    r = qgc[link]
    for key in ("protocol_ack", "metadata_ack", "compinfo_ack"):
        assert r[key].result in (D.MAV_RESULT_FAILED, D.MAV_RESULT_UNSUPPORTED, D.MAV_RESULT_DENIED), key


@pytest.mark.parametrize("link", LINKS)
def test_standard_modes_enumerated_once_each(qgc, link):
    r = qgc[link]
    assert r["modes_ack"].result == D.MAV_RESULT_ACCEPTED
    modes = r["modes"]
    n = modes[0].number_modes
    assert sorted(m.mode_index for m in modes) == list(range(1, n + 1))
    by_custom = {m.custom_mode: m.mode_name for m in modes}
    for number, name in ((0, "STABILIZE"), (3, "AUTO"), (4, "GUIDED"), (5, "LOITER"), (6, "RTL"), (9, "LAND")):
        assert by_custom.get(number) == name, by_custom


@pytest.mark.parametrize("link", LINKS)
def test_parameter_download_complete_without_duplicates(qgc, link):
    got, arrivals, re_requested, counts = qgc[link]["params"]
    reg = standard_registry(system_id=SYSID)
    n = len(reg)
    assert counts == {n}  # one param_count in every PARAM_VALUE
    # the stream sent every index exactly once, in one pass
    assert sorted(arrivals) == list(range(n))
    assert set(arrivals.values()) == {1}
    # the client lost some on purpose and got each back by index
    assert re_requested > 0
    assert sorted(got) == list(range(n))
    names = [got[i].param_id for i in range(n)]
    assert names == list(reg.names())
    assert len(set(names)) == n
    for i, d in enumerate(reg.definitions()):
        m = got[i]
        assert m.param_index == i
        assert m.param_type == d.param_type, d.name
        assert m.param_value == f32(float(d.default)), d.name  # fresh state dir: defaults
    assert got[names.index("SYSID_THISMAV")].param_value == SYSID


@pytest.mark.parametrize("link", LINKS)
def test_mission_fence_rally_download_match_the_upload(qgc, link):
    r = qgc[link]
    sent = plan()
    home = r["home"]
    for mtype in (MISSION, FENCE, RALLY):
        cnt, items, retries, requests, replies = r["lists"][mtype]
        assert cnt.count == len(sent[mtype])
        assert (cnt.target_system, cnt.target_component) == (QGC_SYSID, QGC_COMPID)
        assert [it.seq for it in items] == list(range(cnt.count))
        # one reply per request (no duplicates, none missing, nothing unasked), and only the
        # reply the client threw away was asked for again
        assert replies == requests
        assert retries == 1 and sum(requests.values()) == cnt.count + 1
        for it, want in zip(items, sent[mtype]):
            frame, cmd, p1, p2, p3, p4, x, y, z = want
            got = (it.frame, it.command, it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z)
            if mtype == MISSION and it.seq == 0:
                # seq 0 is the vehicle's home (ArduPilot convention)
                assert it.command == D.MAV_CMD_NAV_WAYPOINT
                assert abs(it.x - home.latitude) <= 2 and abs(it.y - home.longitude) <= 2
                continue
            assert got == (frame, cmd, f32(p1), f32(p2), f32(p3), f32(p4), x, y, f32(z)), it.seq
            assert it.mission_type == mtype and it.autocontinue == 1


@pytest.mark.parametrize("link", LINKS)
def test_home_position_served(qgc, link):
    r = qgc[link]
    assert r["home_ack"].result == D.MAV_RESULT_ACCEPTED
    assert r["get_home_ack"].result == D.MAV_RESULT_ACCEPTED
    assert r["home_interval_ack"].result == D.MAV_RESULT_ACCEPTED
    home = home_frame()
    h = r["home"]
    assert abs(h.latitude * 1e-7 - home.lat_deg) < 5e-5  # ~5 m: the GPS's absolute error is ~1 m
    assert abs(h.longitude * 1e-7 - home.lon_deg) < 5e-5


@pytest.mark.parametrize("link", LINKS)
def test_requested_stream_rates(qgc, link):
    r = qgc[link]
    t0, t1 = r["rate_window"]
    window = t1 - t0
    seen = Counter(m.get_type() for t, m in r["log"] if t0 < t <= t1)
    for mtype, hz in (("ATTITUDE", 10), ("VFR_HUD", 10), ("GLOBAL_POSITION_INT", 3), ("SYS_STATUS", 2),
                      ("SYSTEM_TIME", 3), ("HOME_POSITION", 1)):
        expected = hz * window
        assert abs(seen[mtype] - expected) <= max(1.5, 0.2 * expected), (mtype, seen[mtype], expected)
    assert seen["HEARTBEAT"] >= math.floor(window) - 1
