"""Fuzzing every MAVLink link of a hovering vehicle (process level, real sockets).

One vehicle (``--speedup 0``: every check below is on sim time, and the seeded fuzz stream is
paced on sim time too) takes off and holds a point in GUIDED.  Then, for 30 s of sim time, two
extra links are fed a seeded stream of hostile input, about 100 inputs per sim second each:

* the TCP server (a second client connection), and
* the UDP API link (127.0.0.1:14540+N: the vehicle sends there; our socket is bound before the
  vehicle starts, so we receive its telemetry and answer to its address).

Input kinds (share of the inputs): random bytes (20 %: 1-300 bytes, 0xFD/0xFE sprinkled in),
truncated frames (15 %), frames with one corrupted byte after the header (15 %: bad CRC),
oversized frames (9 %: payload padded to 255 bytes with random bytes, CRC recomputed, so the
frame is valid but longer than its message), giant chunks (1 %: 4-32 KB of garbage with valid
frames inside, one datagram / one write), well-formed MAVLink 2 (15 % MAVLink 1) messages of
random ids of the ardupilotmega dialect with random field values (30 %: NaN, +-inf, +-0,
float32 extremes, integer type limits, random bytes in strings, random source ids), and
well-formed requests aimed at us (10 %) of the types the vehicle serves without changing the
flight (PARAM_REQUEST_READ/LIST, REQUEST_DATA_STREAM, TIMESYNC, HEARTBEAT, MISSION_REQUEST_*,
MISSION_ACK, FILE_TRANSFER_PROTOCOL, COMMAND_LONG/INT with REQUEST_MESSAGE, GET/SET_MESSAGE_
INTERVAL, GET_HOME_POSITION, REQUEST_AUTOPILOT_CAPABILITIES, REQUEST_PROTOCOL_VERSION or a
command id that is no MAV_CMD), all other fields random.  Messages that could legitimately
change the flight when aimed at us (COMMAND_*, SET_MODE, SET_POSITION_TARGET_*,
SET_ATTITUDE_TARGET, MISSION_*, PARAM_SET, MANUAL_CONTROL, RC_CHANNELS_OVERRIDE, ...) are sent
with a target system that is not ours; other random messages are aimed at us (or broadcast)
half of the time.  The counts of each kind are printed (``-s``).

Meanwhile the main client (the harness's TCP link) asks every sim second for a parameter
(PARAM_REQUEST_READ) and a message (COMMAND_LONG REQUEST_MESSAGE); every one must be answered
within 2 s of sim time, and the nav solution (LOCAL_POSITION_NED) must stay within 2 m of the
hold point.  After the campaign a batch of well-formed but invalid requests aimed at us (NaN /
inf / out-of-range PARAM_SETs, huge MISSION_COUNTs, unknown modes and commands, NaN targets)
must each be rejected with the documented answer and change nothing; both fuzzed links must
still answer a valid request; the processes must still run (the truth log goes on to the end),
stop cleanly, and their stderr must hold no Traceback.
"""

from __future__ import annotations

import math
import random
import select
import socket
import struct
from collections import Counter

from pymavlink.dialects.v20 import ardupilotmega as apm
from pymavlink.generator.mavcrc import x25crc

from tests.vehicle_harness import MAV, Vehicle

INSTANCE = 138
SYSID = INSTANCE + 1
TCP_PORT = 5760 + 10 * INSTANCE
UDP_API_PORT = 14540 + INSTANCE
SEED = 20240607
FUZZ_SIM_S = 30.0
INPUTS_PER_SIM_S = 100  # per link
HOLD_TOLERANCE_M = 2.0
ANSWER_WITHIN_S = 2.0

#: message types that can change the flight (or the vehicle's plan/configuration) when aimed
#: at us: always sent with a foreign target system
FLIGHT_CHANGING = frozenset({
    "COMMAND_LONG", "COMMAND_INT", "COMMAND_CANCEL", "SET_MODE", "SET_POSITION_TARGET_LOCAL_NED",
    "SET_POSITION_TARGET_GLOBAL_INT", "SET_ATTITUDE_TARGET", "SET_ACTUATOR_CONTROL_TARGET", "PARAM_SET",
    "PARAM_EXT_SET", "MANUAL_CONTROL", "RC_CHANNELS_OVERRIDE", "SET_HOME_POSITION", "SET_GPS_GLOBAL_ORIGIN",
    "FENCE_POINT", "RALLY_POINT", "SET_MAG_OFFSETS", "DIGICAM_CONTROL", "MOUNT_CONTROL", "GIMBAL_CONTROL",
    "LED_CONTROL", "SETUP_SIGNING", "LOG_ERASE"})
#: message types the vehicle handles that only read or change the sending link's own state:
#: sent aimed at us with random field values (commands from HARMLESS_COMMANDS or unknown ids)
AIMED_TYPES = ("PARAM_REQUEST_READ", "PARAM_REQUEST_LIST", "REQUEST_DATA_STREAM", "TIMESYNC", "HEARTBEAT",
               "MISSION_REQUEST_LIST", "MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK",
               "FILE_TRANSFER_PROTOCOL", "COMMAND_LONG", "COMMAND_INT")
HARMLESS_COMMANDS = (MAV.MAV_CMD_REQUEST_MESSAGE, MAV.MAV_CMD_GET_MESSAGE_INTERVAL, MAV.MAV_CMD_SET_MESSAGE_INTERVAL,
                     MAV.MAV_CMD_GET_HOME_POSITION, MAV.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
                     MAV.MAV_CMD_REQUEST_PROTOCOL_VERSION)
KIND_WEIGHTS = (("random_bytes", 0.20), ("truncated", 0.15), ("bad_crc", 0.15), ("oversized_frame", 0.09),
                ("giant_chunk", 0.01), ("random_message", 0.30), ("aimed_request", 0.10))
INT_RANGES = {"uint8_t": (0, 255), "int8_t": (-128, 127), "uint16_t": (0, 65535), "int16_t": (-32768, 32767),
              "uint32_t": (0, 2**32 - 1), "int32_t": (-(2**31), 2**31 - 1), "uint64_t": (0, 2**64 - 1),
              "int64_t": (-(2**63), 2**63 - 1)}
SPECIAL_FLOATS = (math.nan, math.inf, -math.inf, 0.0, -0.0, 3.4e38, -3.4e38, 1.4e-45, -1.0, 1e10, 65535.0)


class Fuzzer:
    """Seeded source of hostile input for one link (see module docstring); counts what it made."""

    def __init__(self, seed: int) -> None:
        self.rng = random.Random(seed)
        self.mav = apm.MAVLink(None, srcSystem=1, srcComponent=1)
        self.classes = [apm.mavlink_map[k] for k in sorted(apm.mavlink_map)]
        self.kinds = [k for k, _ in KIND_WEIGHTS]
        self.weights = [w for _, w in KIND_WEIGHTS]
        self.sent: Counter = Counter()
        self.aimed_classes = [apm.mavlink_map[getattr(apm, f"MAVLINK_MSG_ID_{n}")] for n in AIMED_TYPES]
        self.unknown_commands = [c for c in range(1, 65536) if c not in apm.enums["MAV_CMD"]]
        self.retargeted = 0
        self.aimed_at_us = 0
        self.mavlink1 = 0

    # -- field values ---------------------------------------------------------------------
    def _number(self, ftype: str):
        r = self.rng
        if ftype in ("float", "double"):
            if r.random() < 0.4:
                return r.choice(SPECIAL_FLOATS)
            return r.uniform(-1.0, 1.0) * 10.0 ** r.randint(-3, 9)
        lo, hi = INT_RANGES.get(ftype, (0, 255))
        if r.random() < 0.3:
            return r.choice((lo, hi, 0, 1, max(lo, -1)))
        return r.randint(lo, hi)

    def _target(self, flight_changing: bool) -> int:
        r = self.rng
        if flight_changing:
            self.retargeted += 1
            return r.choice([s for s in range(1, 256) if s != SYSID])
        x = r.random()
        if x < 0.4:
            self.aimed_at_us += 1
            return SYSID
        return 0 if x < 0.5 else r.randint(1, 255)

    def message(self, safe_only: bool = False, aimed: bool = False) -> bytes:
        """One well-formed frame of a random message type with random field values (``aimed``:
        one of AIMED_TYPES, addressed to us)."""
        r = self.rng
        while True:
            cls = r.choice(self.aimed_classes if aimed else self.classes)
            flight_changing = not aimed and (cls.msgname in FLIGHT_CHANGING or cls.msgname.startswith("MISSION_")
                                             or cls.msgname == "FILE_TRANSFER_PROTOCOL")
            values = []
            for name, ftype in zip(cls.fieldnames, cls.fieldtypes):
                length = cls.array_lengths[cls.ordered_fieldnames.index(name)]
                if aimed and name == "target_system":
                    values.append(r.choice((SYSID, SYSID, 0)))
                elif aimed and name == "target_component":
                    values.append(r.choice((1, 1, 0, r.randint(0, 255))))
                elif aimed and name == "command":
                    values.append(r.choice(HARMLESS_COMMANDS) if r.random() < 0.7 else r.choice(self.unknown_commands))
                elif name in ("target_system", "target"):
                    values.append(self._target(flight_changing))
                elif ftype == "char":
                    values.append(r.randbytes(r.randint(0, max(1, length))))
                elif length:
                    values.append([self._number(ftype) for _ in range(length)])
                else:
                    values.append(self._number(ftype))
            if safe_only and flight_changing:
                continue
            self.mav.srcSystem, self.mav.srcComponent = r.randint(1, 255), r.randint(0, 255)
            v1 = r.random() < 0.15 and cls.id < 256
            try:
                frame = cls(*values).pack(self.mav, force_mavlink1=v1)
            except (struct.error, OverflowError, ValueError, TypeError):
                continue  # e.g. a float beyond float32: not representable on the wire
            self.mav.seq = (self.mav.seq + 1) % 256
            self.mavlink1 += v1
            return frame

    def _oversized(self) -> bytes:
        r = self.rng
        frame = self.message()
        while frame[0] != 0xFD:
            frame = self.message()
        header, payload = bytearray(frame[:10]), bytearray(frame[10:-2])
        payload += r.randbytes(255 - len(payload))
        header[1] = len(payload)
        msg_id = header[7] | header[8] << 8 | header[9] << 16
        crc = x25crc(bytes(header[1:]) + bytes(payload))
        crc.accumulate([apm.mavlink_map[msg_id].crc_extra])
        return bytes(header + payload) + struct.pack("<H", crc.crc)

    def _random_bytes(self, n: int) -> bytes:
        r = self.rng
        data = bytearray(r.randbytes(n))
        for _ in range(r.randint(0, 3)):
            data[r.randrange(n)] = r.choice((0xFD, 0xFE))
        return bytes(data)

    def next(self) -> bytes:
        r = self.rng
        kind = r.choices(self.kinds, self.weights)[0]
        self.sent[kind] += 1
        if kind == "random_bytes":
            return self._random_bytes(r.randint(1, 300))
        if kind == "truncated":
            frame = self.message()
            return frame[:r.randint(1, len(frame) - 1)]
        if kind == "bad_crc":
            frame = bytearray(self.message())
            start = 10 if frame[0] == 0xFD else 6
            i = r.randrange(start, len(frame))
            frame[i] ^= r.randint(1, 255)
            return bytes(frame)
        if kind == "oversized_frame":
            return self._oversized()
        if kind == "aimed_request":
            self.aimed_at_us += 1
            return self.message(aimed=True)
        if kind == "giant_chunk":
            parts, size = [], r.randint(4096, 32768)
            while sum(map(len, parts)) < size:
                parts.append(self.message(safe_only=True) if r.random() < 0.3 else self._random_bytes(200))
            return b"".join(parts)
        return self.message()


class SideLink:
    """A fuzzed link: a TCP client of the vehicle, or our bound UDP API port.  Incoming bytes are
    drained (and parsed only when ``parse`` is set)."""

    def __init__(self, kind: str) -> None:
        self.kind = kind
        if kind == "tcp":
            self.sock = socket.create_connection(("127.0.0.1", TCP_PORT), timeout=10.0)
        else:
            self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self.sock.bind(("127.0.0.1", UDP_API_PORT))
            self.sock.settimeout(10.0)
        self.peer = None
        self.parse = False
        self.parser = apm.MAVLink(None)
        self.parser.robust_parsing = True
        self.inbox: list = []
        self.rx_bytes = 0
        self.mav = apm.MAVLink(self, srcSystem=254, srcComponent=190)  # a second ground station

    def write(self, data: bytes) -> None:
        if self.kind == "tcp":
            self.sock.sendall(data)
        else:
            self.sock.sendto(data, self.peer)

    def drain(self) -> None:
        while select.select([self.sock], [], [], 0.0)[0]:
            if self.kind == "tcp":
                data = self.sock.recv(65536)
                assert data, "the vehicle closed the fuzzed TCP link"
            else:
                data, self.peer = self.sock.recvfrom(65536)
            self.rx_bytes += len(data)
            if self.parse:
                self.inbox += [m for m in self.parser.parse_buffer(data) or []
                               if m.get_type() != "BAD_DATA" and m.get_srcSystem() == SYSID]

    def mark(self) -> int:
        """Inbox index from which replies to a request sent now will be."""
        self.drain()
        return len(self.inbox)

    def resync(self) -> None:
        """Zeros complete whatever partial frame the vehicle's parser holds; then start parsing."""
        self.write(bytes(300))
        self.drain()
        self.parse = True
        self.inbox.clear()

    def close(self) -> None:
        self.sock.close()


def wait_side(v: Vehicle, link: SideLink, pred, sim_timeout_s: float, what: str, since: int):
    """The first message on ``link`` from inbox index ``since`` (take ``link.mark()`` before
    sending the request) satisfying ``pred``, pumping the main link meanwhile."""
    t_end = v.sim_s + sim_timeout_s
    i = since
    while v.sim_s < t_end:
        v.pump(0.02)
        link.drain()
        for m in link.inbox[i:]:
            if pred(m):
                return m
        i = len(link.inbox)
    raise TimeoutError(f"{link.kind}: {what} not within {sim_timeout_s} s of sim time")


def side_command(v: Vehicle, link: SideLink, cmd: int, *params: float) -> int:
    p = list(params) + [0.0] * (7 - len(params))
    for confirmation in range(3):
        mark = link.mark()
        link.mav.command_long_send(SYSID, 1, cmd, confirmation, *p)
        try:
            return wait_side(v, link, lambda m: m.get_type() == "COMMAND_ACK" and m.command == cmd, 1.5,
                             f"ACK {cmd}", mark).result
        except TimeoutError:
            if confirmation == 2:
                raise
    raise AssertionError("unreachable")


def test_fuzzed_links_do_not_disturb_a_hovering_vehicle(tmp_path):
    udp = SideLink("udp")  # bound before the vehicle starts: it sends its API stream here
    try:
        report = _campaign(tmp_path, udp)  # asserts hover, answers and rejections inside
    finally:
        udp.close()
    # thousands of inputs on both links, as the note reports
    assert all(sum(kinds.values()) > 1000 for kinds in report["inputs"].values()), report["inputs"]


def _campaign(tmp_path, udp: SideLink) -> dict:
    report: dict = {}
    with Vehicle(INSTANCE, tmp_path) as v:
        v.keep.add("SYS_STATUS")
        v.take_off(10.0)
        v.wait_sim(v.sim_s + 5.0)
        hold = v.local_position()
        v.goto_local(*hold)
        v.wait_sim(v.sim_s + 3.0)
        udp.drain()
        assert udp.peer is not None, "no telemetry on the UDP API link"
        tcp = SideLink("tcp")
        try:
            fuzz = {"tcp": Fuzzer(SEED), "udp": Fuzzer(SEED + 1)}
            links = {"tcp": tcp, "udp": udp}
            t0 = v.sim_s
            t_end = t0 + FUZZ_SIM_S
            n_sent = {"tcp": 0, "udp": 0}
            worst_dev = 0.0
            pending: dict[str, float] = {}
            latencies: dict[str, list[float]] = {"param": [], "command": []}
            late: list[str] = []
            next_probe = t0
            errors_comm0 = v.msgs["SYS_STATUS"][-1].errors_comm
            while v.sim_s < t_end:
                due = int(INPUTS_PER_SIM_S * (v.sim_s - t0))
                for name, link in links.items():
                    while n_sent[name] < due:
                        link.write(fuzz[name].next())
                        n_sent[name] += 1
                    link.drain()
                m = v.pump(0.02)
                if m is not None:
                    t = m.get_type()
                    if t == "LOCAL_POSITION_NED":
                        worst_dev = max(worst_dev, math.dist((m.x, m.y, m.z), hold))
                    elif t == "PARAM_VALUE" and m.param_id == "WPNAV_SPEED" and "param" in pending:
                        latencies["param"].append(v.sim_s - pending.pop("param"))
                    elif t == "COMMAND_ACK" and m.command == MAV.MAV_CMD_REQUEST_MESSAGE and "command" in pending:
                        assert m.result == MAV.MAV_RESULT_ACCEPTED
                        latencies["command"].append(v.sim_s - pending.pop("command"))
                for key, t_sent in list(pending.items()):
                    if v.sim_s - t_sent > ANSWER_WITHIN_S:
                        late.append(f"{key} sent at {t_sent:.1f} s")
                        pending.pop(key)
                if v.sim_s >= next_probe:
                    next_probe += 1.0
                    if "param" not in pending:
                        v.m.mav.param_request_read_send(SYSID, 1, b"WPNAV_SPEED", -1)
                        pending["param"] = v.sim_s
                    if "command" not in pending:
                        v.m.mav.command_long_send(SYSID, 1, MAV.MAV_CMD_REQUEST_MESSAGE, 0,
                                                  MAV.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0)
                        pending["command"] = v.sim_s
            report["inputs"] = {name: dict(f.sent) for name, f in fuzz.items()}
            report["retargeted"] = {name: f.retargeted for name, f in fuzz.items()}
            report["aimed_at_us"] = {name: f.aimed_at_us for name, f in fuzz.items()}
            report["mavlink1"] = {name: f.mavlink1 for name, f in fuzz.items()}
            print(f"fuzz inputs over {FUZZ_SIM_S:.0f} s of sim time: {report['inputs']}; well-formed frames "
                  f"retargeted to other systems {report['retargeted']}, aimed at us {report['aimed_at_us']}, "
                  f"as MAVLink 1 {report['mavlink1']}; answers param {len(latencies['param'])} "
                  f"(max {max(latencies['param'], default=0):.2f} s), command {len(latencies['command'])} "
                  f"(max {max(latencies['command'], default=0):.2f} s); worst deviation from hold {worst_dev:.2f} m")
            assert sum(n_sent.values()) >= 2 * INPUTS_PER_SIM_S * FUZZ_SIM_S - 10
            assert not late, late
            assert len(latencies["param"]) >= FUZZ_SIM_S - 3 and len(latencies["command"]) >= FUZZ_SIM_S - 3
            assert worst_dev <= HOLD_TOLERANCE_M
            v.wait_sim(v.sim_s + 1.0)
            assert v.msgs["SYS_STATUS"][-1].errors_comm > errors_comm0  # the garbage was seen and counted

            _invalid_requests_are_rejected(v, tcp, hold)
            # the fuzzed UDP link still answers a valid request on that link
            udp.resync()
            assert side_command(v, udp, MAV.MAV_CMD_REQUEST_MESSAGE, MAV.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == 0
            assert udp.rx_bytes > 0 and tcp.rx_bytes > 0
        finally:
            tcp.close()
        assert v.proc.poll() is None, v.errors()
        t_last = v.sim_s
        _, truth = v.stop()
        assert v.proc.returncode == 0
        with open(v.stderr.name) as f:
            stderr = f.read()
    assert truth["t_s"][-1] >= t_last - 1.0  # the SITL stepped (in lockstep with the autopilot) to the end
    assert "Traceback" not in stderr, stderr[-3000:]
    return report


def _invalid_requests_are_rejected(v: Vehicle, tcp: SideLink, hold) -> None:
    """Well-formed but invalid requests aimed at us, on the fuzzed TCP link (a second GCS):
    each gets the documented rejection and nothing changes."""
    tcp.resync()
    mav = tcp.mav

    def param_echo(name: str, value: float, ptype: int = MAV.MAV_PARAM_TYPE_REAL32):
        mark = tcp.mark()
        mav.param_set_send(SYSID, 1, name.encode(), value, ptype)
        return wait_side(v, tcp, lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == name, 2.0,
                         f"PARAM_VALUE {name}", mark)

    n_text = len(v.msgs.get("STATUSTEXT", []))
    for name, value, ptype, kept in (("WPNAV_SPEED", math.nan, 9, 500.0), ("WPNAV_SPEED", math.inf, 9, 500.0),
                                     ("WPNAV_SPEED", -math.inf, 9, 500.0), ("WPNAV_SPEED", 1e9, 9, 500.0),
                                     ("RTL_ALT", 1.5, 6, 1500.0), ("RTL_ALT", 1e12, 6, 1500.0),
                                     ("FS_GCS_ENABLE", 7, 2, 0.0), ("FS_GCS_ENABLE", 1, 200, 0.0)):
        assert param_echo(name, value, ptype).param_value == kept, (name, value)
    mark = tcp.mark()
    mav.param_set_send(SYSID, 1, b"NO_SUCH_PARAM", 1.0, 9)
    wait_side(v, tcp, lambda m: m.get_type() == "STATUSTEXT" and "unknown parameter" in m.text, 2.0, "unknown name",
              mark)
    texts = [m.text for m in v.msgs.get("STATUSTEXT", [])[n_text:]]
    assert any("not finite" in t for t in texts) and any("out of range" in t for t in texts), texts

    def mission_ack(count: int, mtype: int) -> int:
        mark = tcp.mark()
        mav.mission_count_send(SYSID, 1, count, mtype)
        return wait_side(v, tcp, lambda m: m.get_type() == "MISSION_ACK" and m.mission_type == mtype, 2.0,
                         "MISSION_ACK", mark).type

    assert mission_ack(65535, MAV.MAV_MISSION_TYPE_MISSION) == MAV.MAV_MISSION_NO_SPACE
    assert mission_ack(251, MAV.MAV_MISSION_TYPE_FENCE) == MAV.MAV_MISSION_NO_SPACE
    assert mission_ack(5, 99) == MAV.MAV_MISSION_UNSUPPORTED
    mark = tcp.mark()
    mav.mission_request_int_send(SYSID, 1, 60000, MAV.MAV_MISSION_TYPE_MISSION)
    ack = wait_side(v, tcp, lambda m: m.get_type() == "MISSION_ACK", 2.0, "ACK", mark)
    assert ack.type == MAV.MAV_MISSION_INVALID_SEQUENCE
    mav.mission_set_current_send(SYSID, 1, 9999)
    mav.mission_item_int_send(SYSID, 1, 0, 0, 16, 0, 1, math.nan, 0, 0, 0, 2**31 - 1, 2**31 - 1, math.inf, 0)
    mark = tcp.mark()
    mav.mission_request_list_send(SYSID, 1, MAV.MAV_MISSION_TYPE_MISSION)
    count = wait_side(v, tcp, lambda m: m.get_type() == "MISSION_COUNT", 2.0, "MISSION_COUNT", mark).count
    assert count <= 1  # still no mission (home only)

    C = MAV
    for cmd, params, want in (
            (C.MAV_CMD_DO_SET_MODE, (math.nan, math.nan), C.MAV_RESULT_DENIED),
            (C.MAV_CMD_DO_SET_MODE, (1, 999), C.MAV_RESULT_FAILED),
            (C.MAV_CMD_COMPONENT_ARM_DISARM, (math.nan,), C.MAV_RESULT_UNSUPPORTED),
            (C.MAV_CMD_COMPONENT_ARM_DISARM, (0.5,), C.MAV_RESULT_UNSUPPORTED),
            (C.MAV_CMD_DO_CHANGE_SPEED, (1, math.nan), C.MAV_RESULT_FAILED),
            (C.MAV_CMD_DO_CHANGE_SPEED, (1, -math.inf), C.MAV_RESULT_FAILED),
            (C.MAV_CMD_CONDITION_YAW, (720, 10, 1, 0), C.MAV_RESULT_FAILED),
            (C.MAV_CMD_DO_REPOSITION, (-1, 0, 0, 0, math.nan, math.nan, 20), C.MAV_RESULT_DENIED),
            (C.MAV_CMD_DO_SET_HOME, (0, 0, 0, 0, 1000.0, 1000.0, 0), C.MAV_RESULT_DENIED),
            (C.MAV_CMD_SET_MESSAGE_INTERVAL, (math.nan, 1e6), C.MAV_RESULT_DENIED),
            (C.MAV_CMD_REQUEST_MESSAGE, (math.inf,), C.MAV_RESULT_DENIED),
            (C.MAV_CMD_REQUEST_MESSAGE, (1e9,), C.MAV_RESULT_FAILED),
            (C.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, (1,), C.MAV_RESULT_FAILED),  # armed
            (65000, (), C.MAV_RESULT_UNSUPPORTED)):
        assert side_command(v, tcp, cmd, *params) == want, (cmd, params)
    mark = tcp.mark()
    mav.set_mode_send(SYSID, C.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 999)
    ack = wait_side(v, tcp, lambda m: m.get_type() == "COMMAND_ACK" and m.command == C.MAVLINK_MSG_ID_SET_MODE,
                    2.0, "SET_MODE ACK", mark)
    assert ack.result == C.MAV_RESULT_FAILED
    # NaN / inf / out-of-range guided targets (no ACK in MAVLink): must be ignored
    nan, inf = math.nan, math.inf
    mav.set_position_target_local_ned_send(0, SYSID, 1, C.MAV_FRAME_LOCAL_NED, 0b0000_1111_1111_1000,
                                           nan, nan, nan, 0, 0, 0, 0, 0, 0, 0, 0)
    mav.set_position_target_local_ned_send(0, SYSID, 1, C.MAV_FRAME_LOCAL_OFFSET_NED, 0b0000_1111_1111_1000,
                                           inf, -inf, 0, 0, 0, 0, 0, 0, 0, nan, 0)
    mav.set_position_target_local_ned_send(0, SYSID, 1, C.MAV_FRAME_LOCAL_NED, 0b0000_1111_1100_0111,
                                           0, 0, 0, inf, nan, -inf, 0, 0, 0, 0, 0)
    mav.set_position_target_global_int_send(0, SYSID, 1, C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, 0b0000_1111_1111_1000,
                                            2**31 - 1, -(2**31), nan, 0, 0, 0, 0, 0, 0, 0, 0)
    mark = tcp.mark()
    mav.command_int_send(SYSID, 1, C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, C.MAV_CMD_DO_REPOSITION, 0, 0,
                         -1, 0, 0, nan, 2**31 - 1, 2**31 - 1, inf)
    ack = wait_side(v, tcp, lambda m: m.get_type() == "COMMAND_ACK" and m.command == C.MAV_CMD_DO_REPOSITION, 2.0,
                    "COMMAND_INT ACK", mark)
    assert ack.result == C.MAV_RESULT_DENIED  # latitude 214.7 deg
    # nothing changed: still GUIDED, armed, holding, parameters as they were
    t_check = v.sim_s
    v.wait_sim(t_check + 5.0)
    hb = v.msgs["HEARTBEAT"][-1]
    assert hb.custom_mode == 4 and hb.base_mode & C.MAV_MODE_FLAG_SAFETY_ARMED
    dev = max(math.dist((m.x, m.y, m.z), hold) for m in v.msgs["LOCAL_POSITION_NED"]
              if m.time_boot_ms * 1e-3 >= t_check - 8.0)
    assert dev <= HOLD_TOLERANCE_M, dev
    for name, value in (("WPNAV_SPEED", 500.0), ("RTL_ALT", 1500.0), ("FS_GCS_ENABLE", 0.0)):
        mark = tcp.mark()
        mav.param_request_read_send(SYSID, 1, name.encode(), -1)
        got = wait_side(v, tcp, lambda m, name=name: m.get_type() == "PARAM_VALUE" and m.param_id == name, 2.0, name,
                        mark)
        assert got.param_value == value, name
