"""A minimal lockstep HIL client for process tests: knows only the contract (ARCHITECTURE §4).

It binds an ephemeral UDP port, says HEARTBEAT to the SITL's HIL port, and answers every
HIL_SENSOR with HIL_ACTUATOR_CONTROLS stamped with the sample's time_usec.

:meth:`LockstepClient.fly` returns at the first sample stamped at or after its target time and
leaves that sample unanswered (the SITL holds sim time there, so a test can look at it, send a
control command or stay silent); the next :meth:`~LockstepClient.fly` answers it first. When the
SITL resends a sample the client has already answered (the answer was lost), the client sends
its last answer again, so a lost datagram does not hang the pair.

:func:`control_command` / :func:`control_status` (the SITL's text control socket, UDP 4660 + N)
are the public harness' (:mod:`autopilot.harness.sitl_control`), re-exported here.
"""

from __future__ import annotations

import select
import socket
import time
from collections.abc import Callable

from autopilot.harness.sitl_control import control_command, control_status
from sitl.common.hil.codec import (
    HilGpsFix,
    HilSensorSample,
    HilStateQuaternion,
    SensorReceiver,
    autopilot_encoder,
)

__all__ = ["PARKED_CONTROLS", "LockstepClient", "control_command", "control_status"]

#: rotor stopped: cyclic and pedal centred, collective at its minimum, engine off
PARKED_CONTROLS = (0.0, 0.0, -1.0, 0.0, 0.0)


class LockstepClient:
    def __init__(self, instance: int = 0, host: str = "127.0.0.1", port: int | None = None):
        self.addr = (host, 4560 + instance if port is None else port)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((host, 0))
        self.enc = autopilot_encoder(instance)
        self.rx = SensorReceiver()
        self.sensors: list[HilSensorSample] = []
        self.gps: list[HilGpsFix] = []
        self.truth: list[HilStateQuaternion] = []
        #: time_usec of the HIL_SENSOR sample :meth:`fly` returned at and left unanswered
        self.pending_usec: int | None = None
        #: time_usec of the last sample answered (-1: none yet)
        self.answered_usec = -1
        #: answers sent again because the SITL resent an already answered sample
        self.reanswers = 0
        self._last_answer: bytes | None = None

    def hello(self) -> None:
        self.sock.sendto(self.enc.heartbeat(), self.addr)

    def _keep(self, msgs: list) -> None:
        for m in msgs:
            if isinstance(m, HilSensorSample):
                self.sensors.append(m)
            elif isinstance(m, HilGpsFix):
                self.gps.append(m)
            elif isinstance(m, HilStateQuaternion):
                self.truth.append(m)

    def receive(self, timeout_s: float) -> list:
        """Messages that arrive within ``timeout_s`` (returns at the first datagram batch)."""
        r, _, _ = select.select([self.sock], [], [], timeout_s)
        out = []
        while r:
            data, _ = self.sock.recvfrom(65536)
            out += self.rx.feed(data)
            r, _, _ = select.select([self.sock], [], [], 0)
        self._keep(out)
        return out

    def answer(self, time_usec: int, controls: tuple | list, armed: bool) -> None:
        """Send HIL_ACTUATOR_CONTROLS for the sample stamped ``time_usec``."""
        frame = self.enc.hil_actuator_controls(time_usec, controls, armed)
        self.sock.sendto(frame, self.addr)
        self._last_answer = frame
        self.answered_usec = time_usec
        if self.pending_usec is not None and time_usec >= self.pending_usec:
            self.pending_usec = None

    def fly(self, until_usec: int, controls: Callable[[int], tuple] = lambda t: PARKED_CONTROLS,
            armed: bool | Callable[[int], bool] = False, wall_timeout_s: float = 60.0) -> int:
        """Answer HIL_SENSOR samples until one stamped >= ``until_usec``; returns its time and
        leaves it unanswered (see the module docstring). ``controls(time_usec)`` gives the
        controls for a sample; ``armed`` is a flag or a function of time_usec."""
        deadline = time.monotonic() + wall_timeout_s
        armed_of = armed if callable(armed) else (lambda t, a=bool(armed): a)
        last = self.answered_usec
        if self.pending_usec is not None:
            if self.pending_usec >= until_usec:
                return self.pending_usec
            last = self.pending_usec
            self.answer(last, controls(last), armed_of(last))
        else:
            self.hello()
        while time.monotonic() < deadline:
            stale0 = self.rx.stats.stale
            msgs = self.receive(0.5)
            new = False
            for m in msgs:
                if isinstance(m, HilSensorSample) and m.time_usec > last:
                    new = True
                    last = m.time_usec
                    if last >= until_usec:
                        self.pending_usec = last
                        return last
                    self.answer(last, controls(last), armed_of(last))
            if not new:
                if self.rx.stats.stale > stale0 and self._last_answer is not None:
                    self.sock.sendto(self._last_answer, self.addr)  # the SITL resent: ours was lost
                    self.reanswers += 1
                elif not msgs:
                    self.hello()
        raise TimeoutError(f"SITL did not reach {until_usec} us (last {last})")

    def listen(self, duration_s: float) -> list[tuple[float, object]]:
        """Stay silent for ``duration_s`` of wall time; return every message that arrived as
        ``(wall time s, message)``, repeats included (each datagram is decoded on its own, so
        a resent sample shows up again with its stamp). New messages are also kept as usual."""
        out: list[tuple[float, object]] = []
        end = time.monotonic() + duration_s
        while True:
            left = end - time.monotonic()
            if left <= 0:
                return out
            r, _, _ = select.select([self.sock], [], [], left)
            if not r:
                continue
            data, _ = self.sock.recvfrom(65536)
            now = time.monotonic()
            out += [(now, m) for m in SensorReceiver().feed(data)]
            self._keep(self.rx.feed(data))

    def close(self) -> None:
        self.sock.close()
