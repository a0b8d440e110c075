"""UDP transport: one MAVLink link per vehicle on the autopilot's API output 14540+N.

Each autopilot sends (``udpout``) to 127.0.0.1:14540+N; the ground station binds that address
(an :class:`autopilot.mavlink.links.UdpLink` of kind ``udpin``) and answers the address the
vehicle's datagrams come from, so nothing can be sent to a vehicle before it has been heard.
``host`` changes the bind address (e.g. ``0.0.0.0`` for vehicles on another host that were
started with ``--mavlink udpout:THIS_HOST:14540+N``).
"""

from __future__ import annotations

import select
from pathlib import Path
from typing import Any

from autopilot.mavlink.links import API_UDP_BASE_PORT, LOOPBACK, Endpoint, UdpLink
from autopilot.mavlink.tlog import TlogWriter
from groundstation.links import GCS_COMPONENT_ID, GCS_SYSTEM_ID, FleetTransport


def instance_of(sysid: int) -> int:
    """Instance N of MAVLink system id N+1 (ARCHITECTURE §4)."""
    return int(sysid) - 1


class UdpTransport(FleetTransport):
    """See module docstring. ``ports`` overrides the port per sysid (default 14540+N)."""

    name = "udp"

    def __init__(self, sysids: list[int], host: str = LOOPBACK, log_dir: str | Path | None = None,
                 ports: dict[int, int] | None = None) -> None:
        super().__init__(sysids)
        self.links: dict[int, UdpLink] = {}
        self._by_fd: dict[int, int] = {}
        try:
            for sid in self.sysids:
                port = (ports or {}).get(sid, API_UDP_BASE_PORT + instance_of(sid))
                tlog = TlogWriter(Path(log_dir) / f"gcs_sys{sid}_udp{port}.tlog") if log_dir else None
                link = UdpLink(Endpoint("udpin", host, port), f"sys{sid}-udp{port}", GCS_SYSTEM_ID,
                               GCS_COMPONENT_ID, tlog)
                self.links[sid] = link
                self._by_fd[link.fileno()] = sid
        except OSError as exc:
            self.close()
            raise OSError(exc.errno, f"ground station cannot bind UDP {host}:{port} for vehicle {sid}: "
                                     f"{exc.strerror} (another ground station or MAVSDK client?)") from exc

    def poll(self, timeout_s: float, now_s: float) -> list[tuple[int, Any]]:
        links = [lk for lk in self.links.values() if not lk.closed]
        if not links:
            return []
        try:
            ready, _, _ = select.select(links, [], [], max(0.0, timeout_s))
        except (OSError, ValueError):
            return []
        out: list[tuple[int, Any]] = []
        for link in ready:
            sid = self._by_fd.get(link.fileno())
            for chunk in link.read_chunks():
                for msg in link.parse(chunk, now_s):
                    if msg.get_srcSystem() == sid:
                        out.append((sid, msg))
        return out

    def close(self) -> None:
        for lk in self.links.values():
            lk.close()
