"""The SITL's text control socket (UDP 127.0.0.1:4660+N): ``status``, ``flush``, ``fault ...``, ``stop``."""

from __future__ import annotations

import json
import select
import socket
import time

from autopilot.harness.launch import control_port

#: commands that may be sent again when the reply is slow (doing them twice is harmless)
IDEMPOTENT = frozenset({"status", "flush"})


def control_command(instance: int, text: str, timeout_s: float = 3.0, host: str = "127.0.0.1",
                    port: int | None = None) -> str:
    """Send one command to SITL instance N's control socket and return its reply.
    ``status`` and ``flush`` are sent again every 0.5 s until answered; other commands (not
    idempotent: ``fault``) are sent once. TimeoutError after ``timeout_s`` wall seconds."""
    addr = (host, control_port(instance) if port is None else port)
    repeat = text.strip() in IDEMPOTENT
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind((host, 0))
        deadline = time.monotonic() + timeout_s
        s.sendto(text.encode(), addr)
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise TimeoutError(f"no reply to {text!r} from {addr}")
            r, _, _ = select.select([s], [], [], min(0.5, left) if repeat else left)
            if r:
                return s.recvfrom(65536)[0].decode("utf-8", "replace")
            if repeat:
                s.sendto(text.encode(), addr)


def control_status(instance: int, timeout_s: float = 3.0, port: int | None = None) -> dict:
    """The SITL's ``status`` reply, parsed."""
    return json.loads(control_command(instance, "status", timeout_s, port=port))
