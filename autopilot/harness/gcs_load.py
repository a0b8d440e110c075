"""Ground-station load on a running vehicle: many MAVLink clients at once and a flooding one.

    udp = udp_listeners(3)                                  # bind first, then start the vehicle
    v = SimVehicle.start(run, mavlink=[f"udpout:127.0.0.1:{s.getsockname()[1]}" for s in udp])
    load = LoadClients(v.process.tcp_port, n_tcp=9, udp=udp)   # 9 more TCP clients + the listeners
    flood = Flooder.tcp(load.tcp[0], rate_msgs_s=10_000, kind="valid")
    ...
    flood.stop(); load.close()
    load.heartbeats        # HEARTBEATs of the vehicle received per client

:class:`LoadClients` reads every socket in one thread and counts the vehicle's HEARTBEATs per
client (pymavlink parser per socket; every other message is parsed and counted in
``messages``). :class:`Flooder` writes pre-encoded MAVLink 2 frames (``kind="valid"``: GCS
HEARTBEATs, PARAM_REQUEST_READs by index -- each answered by a PARAM_VALUE -- and SYSTEM_TIMEs,
in turn) or random bytes with MAVLink 2 start bytes sprinkled in (``kind="garbage"``) at
``rate_msgs_s`` (garbage: the same byte rate as valid frames), in blocks every 10 ms of wall
time, from its own thread; a socket that cannot take a block (TCP flow control) makes it skip
that block, counted in ``offered``/``sent``. Wall time paces the load: it is about CPU.
"""

from __future__ import annotations

import os
import random
import select
import socket
import threading
import time

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

FLOOD_SYSID = 77
BLOCK_S = 0.01


def udp_listeners(n: int) -> list[socket.socket]:
    """``n`` UDP sockets bound to ephemeral loopback ports (give the vehicle
    ``udpout:127.0.0.1:PORT`` for each)."""
    out = []
    for _ in range(n):
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind(("127.0.0.1", 0))
        s.setblocking(False)
        out.append(s)
    return out


class LoadClients:
    """``n_tcp`` TCP clients of ``127.0.0.1:tcp_port`` plus the ``udp`` listeners, read in one
    thread; ``heartbeats[k]`` / ``messages[k]`` count what client k got (TCP first, then UDP).
    ``udp_peer[j]`` is the address the vehicle sends to listener j from (its udpout link)."""

    def __init__(self, tcp_port: int, n_tcp: int, udp: list[socket.socket], vehicle_sysid: int,
                 connect_timeout_s: float = 10.0) -> None:
        self.vehicle_sysid = vehicle_sysid
        self.tcp: list[socket.socket] = []
        for _ in range(n_tcp):
            s = socket.create_connection(("127.0.0.1", tcp_port), timeout=connect_timeout_s)
            s.setblocking(False)
            self.tcp.append(s)
        self.udp = list(udp)
        self.socks = self.tcp + self.udp
        self.parsers = [_parser() for _ in self.socks]
        self.heartbeats = [0] * len(self.socks)
        self.messages = [0] * len(self.socks)
        self.udp_peer: list[tuple | None] = [None] * len(self.udp)
        self.lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="gcs-load-readers", daemon=True)
        self._thread.start()

    def snapshot(self) -> list[int]:
        """The heartbeat counts now (a copy)."""
        with self.lock:
            return list(self.heartbeats)

    def _run(self) -> None:
        index = {s.fileno(): k for k, s in enumerate(self.socks)}
        live = list(self.socks)
        while not self._stop.is_set() and live:
            try:
                r, _, _ = select.select(live, [], [], 0.1)
            except (OSError, ValueError):
                return
            for s in r:
                k = index[s.fileno()]
                for _ in range(16):
                    try:
                        if k < len(self.tcp):
                            data = s.recv(65536)
                            if not data:
                                live.remove(s)
                                break
                        else:
                            data, addr = s.recvfrom(65536)
                            self.udp_peer[k - len(self.tcp)] = addr
                    except (BlockingIOError, InterruptedError):
                        break
                    except OSError:
                        if s in live and k < len(self.tcp):
                            live.remove(s)
                        break
                    msgs = self.parsers[k].parse_buffer(data) or []
                    hb = sum(1 for m in msgs if m.get_type() == "HEARTBEAT"
                             and m.get_srcSystem() == self.vehicle_sysid)
                    with self.lock:
                        self.heartbeats[k] += hb
                        self.messages[k] += len(msgs)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
        for s in self.socks:
            try:
                s.close()
            except OSError:
                pass


def _parser() -> mavlink2.MAVLink:
    p = mavlink2.MAVLink(None)
    p.robust_parsing = True
    return p


def valid_frames(target_system: int, n: int) -> bytes:
    """``n`` MAVLink 2 frames from a flooding GCS (sysid :data:`FLOOD_SYSID`): HEARTBEAT,
    PARAM_REQUEST_READ by index, SYSTEM_TIME, in turn."""
    enc = mavlink2.MAVLink(None, srcSystem=FLOOD_SYSID, srcComponent=190)
    out = bytearray()
    for k in range(n):
        if k % 3 == 0:
            m = enc.heartbeat_encode(mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        elif k % 3 == 1:
            m = enc.param_request_read_encode(target_system, 1, b"", k % 50)
        else:
            m = enc.system_time_encode(k * 1000, k)
        out += m.pack(enc)
        enc.seq = (enc.seq + 1) & 0xFF
    return bytes(out)


def garbage_bytes(n_bytes: int, seed: int = 0) -> bytes:
    """Random bytes with a MAVLink 2 start byte (0xFD) every ~20 bytes: fake headers the parser
    must try and reject."""
    rng = random.Random(seed)
    b = bytearray(os.urandom(n_bytes) if seed == 0 else rng.randbytes(n_bytes))
    for i in range(0, n_bytes, 20):
        b[i + rng.randrange(min(20, n_bytes - i))] = 0xFD
    return bytes(b)


class Flooder:
    """Writes ``rate_msgs_s`` frames per wall second to one socket from a thread (see the module
    docstring). ``offered``/``sent`` are bytes; ``blocks_skipped`` counts blocks the socket
    would not take."""

    def __init__(self, sock: socket.socket, dest: tuple | None, rate_msgs_s: float, kind: str,
                 target_system: int) -> None:
        if kind not in ("valid", "garbage"):
            raise ValueError("kind must be 'valid' or 'garbage'")
        per_block = max(1, round(rate_msgs_s * BLOCK_S))
        frames = valid_frames(target_system, per_block)
        self.block = frames if kind == "valid" else garbage_bytes(len(frames))
        self.frames_per_block = per_block
        self.sock, self.dest, self.kind = sock, dest, kind
        self.offered = self.sent = self.blocks = self.blocks_skipped = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"flood-{kind}", daemon=True)
        self._thread.start()

    @classmethod
    def tcp(cls, sock: socket.socket, rate_msgs_s: float, kind: str, target_system: int) -> Flooder:
        return cls(sock, None, rate_msgs_s, kind, target_system)

    @classmethod
    def udp(cls, sock: socket.socket, dest: tuple, rate_msgs_s: float, kind: str, target_system: int) -> Flooder:
        return cls(sock, dest, rate_msgs_s, kind, target_system)

    @property
    def messages_sent(self) -> int:
        """Frames (valid) or frame-sized pieces (garbage) the socket took."""
        return self.sent * self.frames_per_block // max(1, len(self.block))

    def _run(self) -> None:
        next_t = time.monotonic()
        block = self.block
        # datagrams: one frame-sized piece each (what a radio or a router would deliver)
        step = max(1, len(block) // self.frames_per_block)
        rest = b""
        while not self._stop.is_set():
            now = time.monotonic()
            if now < next_t:
                time.sleep(next_t - now)
            next_t += BLOCK_S
            if time.monotonic() - next_t > 0.5:  # far behind (a stalled machine): no catch-up burst
                next_t = time.monotonic()
            self.blocks += 1
            try:
                if self.dest is None:
                    if rest:  # finish the frame cut by the last partial send first
                        n = self.sock.send(rest)
                        self.sent += n
                        rest = rest[n:]
                        if rest:
                            self.blocks_skipped += 1
                            continue
                    self.offered += len(block)
                    n = self.sock.send(block)
                    self.sent += n
                    rest = block[n:]
                else:
                    self.offered += len(block)
                    for i in range(0, len(block), step):
                        self.sent += self.sock.sendto(block[i:i + step], self.dest)
            except (BlockingIOError, InterruptedError):
                self.blocks_skipped += 1
            except OSError:
                return

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(2.0)
