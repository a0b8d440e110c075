"""Ground-station transports: how MAVLink bytes reach each vehicle of the fleet.

Two real transports with one small interface (:class:`FleetTransport`), so the ground-station
loop (:mod:`groundstation.process`) does not care which one carries the bytes:

* :mod:`groundstation.links.udp` - one MAVLink UDP link per vehicle: the ground station binds
  127.0.0.1:14540+N (the autopilot's ``udpout`` for API clients, ARCHITECTURE §4) and answers
  the sender's address;
* :mod:`groundstation.links.zenoh` - MAVLink bytes over ``xcell/<sysid>/mavlink/tx|rx``, the
  vehicles' liveliness tokens ``xcell/<sysid>/alive``, the ``state`` JSON, and the fleet's own
  keys ``xcell/fleet/plan`` and ``xcell/fleet/events`` (ARCHITECTURE §5).

Every vehicle gets its own :class:`autopilot.mavlink.links.Link` object (own parser, own
MAVLink 2 encoder and sequence counter, own ``.tlog``) with the ground station's identity:
system id 255 (``SYSID_MYGCS``'s default, so the vehicles' GCS failsafe counts our heartbeat),
component 190 (MAV_COMP_ID_MISSIONPLANNER).
"""

from __future__ import annotations

from typing import Any

#: MAVLink identity of the ground station
GCS_SYSTEM_ID = 255
GCS_COMPONENT_ID = 190


class FleetTransport:
    """What the ground-station loop needs from a transport (base class; see module docstring).

    ``poll`` returns decoded MAVLink messages as ``(sysid, message)`` pairs in arrival order
    per vehicle; only messages whose source system is that vehicle's are returned.
    """

    name = "none"

    def __init__(self, sysids: list[int]) -> None:
        self.sysids = [int(s) for s in sysids]
        #: one :class:`autopilot.mavlink.links.Link` per vehicle, by system id
        self.links: dict[int, Any] = {}
        self._last_flush_s = -1.0

    def poll(self, timeout_s: float, now_s: float) -> list[tuple[int, Any]]:
        raise NotImplementedError

    def send(self, sysid: int, msg: Any, now_s: float) -> bool:
        """Pack ``msg`` with the vehicle's link encoder and send it; False if it could not."""
        link = self.links.get(int(sysid))
        return link is not None and link.send_message(msg, now_s)

    def alive(self, sysid: int) -> bool | None:
        """Liveliness of the vehicle: True / False when the transport knows, None when it
        cannot tell (UDP)."""
        return None

    def latest_state(self, sysid: int) -> dict | None:
        """The newest ``xcell/<sysid>/state`` JSON (Zenoh only; None otherwise)."""
        return None

    def publish_plan(self, plan: dict) -> None:
        """Publish the fleet plan (Zenoh ``xcell/fleet/plan``; no-op on UDP)."""

    def publish_event(self, event: dict) -> None:
        """Publish one fleet event (Zenoh ``xcell/fleet/events``; no-op on UDP)."""

    def flush(self, now_s: float) -> None:
        """Flush the links' tlogs, at most once per second of sim time."""
        if now_s - self._last_flush_s < 1.0 and now_s >= self._last_flush_s:
            return
        self._last_flush_s = now_s
        for lk in self.links.values():
            if lk.tlog is not None:
                lk.tlog.flush()

    def counters(self) -> dict[int, dict[str, int]]:
        return {sid: lk.counters() for sid, lk in self.links.items()}

    def close(self) -> None:
        """Close every link (idempotent)."""
