"""HIL link faults (scenario ``[hil_link]``): loss, duplication, delay and reordering of the
datagrams between the SITL and its autopilot — the functional core; ``sitl.process`` applies it.

Every datagram's fate is a pure function of the run's seed, its direction, its MAVLink message
id, its time stamp (``time_usec``, the first payload field of every stamped HIL message; a
per-type counter for the others) and how many times that same datagram has been offered before
(a lockstep resend is a new attempt with a fresh draw). So a run is reproducible whatever the
wall clock does: the same step's HIL_SENSOR is lost, or not, on every run with that seed.

* ``loss``: the datagram is dropped;
* ``duplicate``: it is delivered twice (the copy right behind the original);
* ``delay_ms``: every copy is held that long (one way);
* ``reorder``: every copy is held a further uniform 0..``delay_ms``, so later datagrams can
  overtake earlier ones.
"""

from __future__ import annotations

import hashlib
import heapq
import struct
from typing import NamedTuple

from sitl.scenario import HilLink

TO_AUTOPILOT = "to_autopilot"
FROM_AUTOPILOT = "from_autopilot"
_DIR_CODE = {TO_AUTOPILOT: 1, FROM_AUTOPILOT: 2}
_KEY = struct.Struct("<QBIQI")
_U64 = 2.0 ** 64
_MAX_TRACKED = 8192


def frame_identity(data: bytes) -> tuple[int, int | None]:
    """(message id, time_usec or None) of the first MAVLink frame in ``data`` (-1: not MAVLink)."""
    if len(data) >= 10 and data[0] == 0xFD:
        msg_id, start, n = data[7] | (data[8] << 8) | (data[9] << 16), 10, data[1]
    elif len(data) >= 6 and data[0] == 0xFE:
        msg_id, start, n = data[5], 6, data[1]
    else:
        return -1, None
    if msg_id in _STAMPED:
        payload = bytes(data[start:start + min(n, 8)]).ljust(8, b"\0")  # MAVLink 2 trims zeros
        return msg_id, struct.unpack("<Q", payload)[0]
    return msg_id, None


#: HIL_SENSOR, HIL_GPS, HIL_STATE_QUATERNION, HIL_ACTUATOR_CONTROLS: time_usec comes first
_STAMPED = frozenset({107, 113, 115, 93})


class Fate(NamedTuple):
    """What happens to one datagram: the delays (s) of the copies delivered (empty: lost)."""

    delays_s: tuple[float, ...]

    @property
    def lost(self) -> bool:
        return not self.delays_s


class LinkFaults:
    """Decides each datagram's fate (see the module docstring). ``counts`` per direction:
    offered, lost, duplicated."""

    def __init__(self, cfg: HilLink, seed: int = 0) -> None:
        self.cfg = cfg
        self.seed = int(seed) & 0xFFFFFFFFFFFFFFFF
        self._attempts: dict[tuple, int] = {}
        self._counters: dict[tuple[int, int], int] = {}
        self.counts = {d: {"offered": 0, "lost": 0, "duplicated": 0} for d in _DIR_CODE}

    def applies(self, direction: str) -> bool:
        d = self.cfg.direction
        return self.cfg.active and (d == "both" or d == direction)

    def _uniforms(self, direction: str, msg_id: int, stamp: int, attempt: int) -> tuple[float, float, float]:
        key = _KEY.pack(self.seed, _DIR_CODE[direction], msg_id & 0xFFFFFFFF, stamp & 0xFFFFFFFFFFFFFFFF,
                        attempt & 0xFFFFFFFF)
        h = hashlib.blake2b(key, digest_size=24).digest()
        a, b, c = struct.unpack("<QQQ", h)
        return a / _U64, b / _U64, c / _U64

    def fate(self, direction: str, data: bytes) -> Fate:
        """The fate of ``data`` sent in ``direction`` (TO_AUTOPILOT or FROM_AUTOPILOT)."""
        if not self.applies(direction):
            return Fate((0.0,))
        msg_id, stamp = frame_identity(data)
        code = _DIR_CODE[direction]
        if stamp is None:
            ck = (code, msg_id)
            stamp = self._counters.get(ck, 0)
            self._counters[ck] = stamp + 1
        ident = (code, msg_id, stamp)
        attempt = self._attempts.get(ident, 0)
        if len(self._attempts) > _MAX_TRACKED:
            self._attempts.clear()  # old steps are never offered again
        self._attempts[ident] = attempt + 1
        c = self.counts[direction]
        c["offered"] += 1
        u_loss, u_dup, u_jit = self._uniforms(direction, msg_id, stamp, attempt)
        cfg = self.cfg
        if u_loss < cfg.loss:
            c["lost"] += 1
            return Fate(())
        base = cfg.delay_ms * 1e-3
        delay = base + (u_jit * base if cfg.reorder else 0.0)
        if u_dup < cfg.duplicate:
            c["duplicated"] += 1
            return Fate((delay, delay))
        return Fate((delay,))


class DelayLine:
    """Datagrams held until their due time (any clock, seconds); FIFO among equal times."""

    def __init__(self) -> None:
        self._heap: list[tuple[float, int, bytes]] = []
        self._seq = 0

    def push(self, due_s: float, data: bytes) -> None:
        heapq.heappush(self._heap, (due_s, self._seq, data))
        self._seq += 1

    def pop_due(self, now_s: float) -> list[bytes]:
        out = []
        heap = self._heap
        while heap and heap[0][0] <= now_s:
            out.append(heapq.heappop(heap)[2])
        return out

    def next_due_s(self) -> float | None:
        return self._heap[0][0] if self._heap else None

    def __len__(self) -> int:
        return len(self._heap)
