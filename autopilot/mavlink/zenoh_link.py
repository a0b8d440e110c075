"""The Zenoh MAVLink link: one more :class:`~autopilot.mavlink.links.Link` of a vehicle.

Keys (ARCHITECTURE §5, FLEET_PROTOCOL §B), ``<sysid>`` the decimal MAVLink system id:

* ``xcell/<sysid>/mavlink/tx`` - every MAVLink frame this vehicle sends on the link, one Zenoh
  sample per frame (the bytes a UDP link would carry in one datagram);
* ``xcell/<sysid>/mavlink/rx`` - MAVLink bytes for the vehicle, any number of whole or
  partial frames per sample (the link's parser reassembles them, as on TCP).

Parameters, missions, commands, telemetry streams and SET_MESSAGE_INTERVAL therefore work
over Zenoh exactly as over UDP: the GCS server sees just another link.

Threading: Zenoh delivers ``rx`` samples on its own thread; the callback puts the bytes in a
:class:`~autopilot.mavlink.wakequeue.WakeQueue`, whose pipe is :meth:`fileno`, so the link
manager's single ``select`` wakes up for Zenoh input like for a socket, and
:meth:`read_chunks` (on the loop's thread) drains it. Nothing else is shared between the
threads.
"""

from __future__ import annotations

import logging
from typing import Any

from autopilot.mavlink.links import Link
from autopilot.mavlink.tlog import TlogWriter
from autopilot.mavlink.wakequeue import WakeQueue

log = logging.getLogger(__name__)

#: bound on queued rx samples; beyond it the oldest are dropped (counted in rx_dropped)
MAX_RX_QUEUE = 4096


def tx_key(sysid: int) -> str:
    """Key of the frames the vehicle ``sysid`` sends."""
    return f"xcell/{int(sysid)}/mavlink/tx"


def rx_key(sysid: int) -> str:
    """Key of the MAVLink bytes for the vehicle ``sysid``."""
    return f"xcell/{int(sysid)}/mavlink/rx"


class ZenohLink(Link):
    """MAVLink over a Zenoh session (see module docstring). ``session`` is an open
    ``zenoh.Session``; the link declares its publisher and subscriber on it and undeclares
    them on close (the session itself belongs to the caller)."""

    kind = "zenoh"

    def __init__(self, session: Any, name: str, system_id: int, component_id: int,
                 tlog: TlogWriter | None = None, key_sysid: int | None = None) -> None:
        super().__init__(name, system_id, component_id, tlog)
        sysid = system_id if key_sysid is None else key_sysid
        self.tx_key = tx_key(sysid)
        self.rx_key = rx_key(sysid)
        self._rx = WakeQueue(MAX_RX_QUEUE)
        try:
            self._pub = session.declare_publisher(self.tx_key)
            self._sub = session.declare_subscriber(self.rx_key, self._on_sample)
        except Exception:
            self._rx.close()
            raise

    # -- Zenoh thread -----------------------------------------------------------------------
    def _on_sample(self, sample: Any) -> None:
        if self.closed:
            return
        try:
            data = sample.payload.to_bytes()
        except Exception:
            self.rx_errors += 1
            return
        if not data:
            return
        self._rx.put(data)

    # -- loop thread ------------------------------------------------------------------------
    @property
    def rx_dropped(self) -> int:
        """rx samples dropped because the loop fell MAX_RX_QUEUE behind (Zenoh links have no
        input budget, so the base class' budget counter stays 0 here)."""
        return self._rx.dropped + getattr(self, "_rx_dropped_budget", 0)

    @rx_dropped.setter
    def rx_dropped(self, value: int) -> None:
        self._rx_dropped_budget = int(value)

    def fileno(self) -> int:
        return self._rx.fileno()

    def read_chunks(self) -> list[bytes]:
        return self._rx.drain()

    def _write(self, frame: bytes) -> bool:
        try:
            self._pub.put(frame)
        except Exception as exc:  # session closed or broken: count, never raise
            self.tx_errors += 1
            log.debug("link %s: put failed: %r", self.name, exc)
            return False
        return True

    def _close_socket(self) -> None:
        for ent in (self._sub, self._pub):
            try:
                ent.undeclare()
            except Exception:
                pass
        self._rx.close()
