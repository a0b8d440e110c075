"""A minimal lockstep HIL client for process tests: knows only the contract (ARCHITECTURE §4).

It binds an ephemeral UDP port, says HEARTBEAT to the SITL's HIL port, and answers every
HIL_SENSOR with HIL_ACTUATOR_CONTROLS stamped with the sample's time_usec.
"""

from __future__ import annotations

import select
import socket
import time
from collections.abc import Callable

from sitl.common.hil.codec import (
    HilGpsFix, HilSensorSample, HilStateQuaternion, SensorReceiver, autopilot_encoder,
)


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

    def hello(self) -> None:
        self.sock.sendto(self.enc.heartbeat(), self.addr)

    def receive(self, timeout_s: float) -> list:
        """Messages that arrive within ``timeout_s`` (returns at the first datagram batch)."""
        r, _, _ = select.select([self.sock], [], [], timeout_s)
        out = []
        while r:
            data, _ = self.sock.recvfrom(65536)
            out += self.rx.feed(data)
            r, _, _ = select.select([self.sock], [], [], 0)
        for m in out:
            if isinstance(m, HilSensorSample):
                self.sensors.append(m)
            elif isinstance(m, HilGpsFix):
                self.gps.append(m)
            elif isinstance(m, HilStateQuaternion):
                self.truth.append(m)
        return out

    def fly(self, until_usec: int, controls: Callable[[int], tuple] = lambda t: (0.0, 0.0, -1.0, 0.0, 0.0),
            armed: bool = False, wall_timeout_s: float = 60.0) -> int:
        """Answer HIL_SENSOR samples until one stamped >= ``until_usec``; returns its time."""
        deadline = time.monotonic() + wall_timeout_s
        self.hello()
        last = -1
        while time.monotonic() < deadline:
            msgs = self.receive(0.5)
            if not msgs:
                self.hello()
                continue
            for m in msgs:
                if isinstance(m, HilSensorSample) and m.time_usec > last:
                    last = m.time_usec
                    if last >= until_usec:
                        return last
                    self.sock.sendto(self.enc.hil_actuator_controls(last, controls(last), armed), self.addr)
        raise TimeoutError(f"SITL did not reach {until_usec} us (last {last})")

    def close(self) -> None:
        self.sock.close()
