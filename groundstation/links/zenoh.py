"""Zenoh transport: MAVLink over ``xcell/<sysid>/mavlink/tx|rx`` plus the fleet keys.

Keys (ARCHITECTURE §5, FLEET_PROTOCOL §B):

* subscribes ``xcell/*/mavlink/tx`` (every frame a vehicle sends, one sample per datagram) and
  publishes the ground station's frames for vehicle ``s`` on ``xcell/<s>/mavlink/rx``;
* subscribes ``xcell/*/state`` (the vehicles' JSON state; kept as the latest per vehicle, for
  monitoring - the fleet clock itself reads the MAVLink LOCAL_POSITION_NED, which travels on
  the same key, in order, as the vehicle's other MAVLink messages);
* follows the liveliness tokens ``xcell/*/alive`` (with history, so tokens declared before we
  started count): :meth:`ZenohTransport.alive` is False once a vehicle's token is gone;
* publishes ``xcell/fleet/plan`` (JSON, on change) and ``xcell/fleet/events`` (JSON, one
  sample per event).

Threading: Zenoh calls the callbacks on its own threads. They only append to deques / set
dictionary entries and write one byte to a non-blocking pipe; :meth:`ZenohTransport.poll`
(the loop's thread) selects on the pipe's read end, then drains and parses.

:func:`open_session` opens a session with multicast scouting off and explicit endpoints: mode
``router`` for the embedded router of ``xcell-fleet`` (listening on ``tcp/127.0.0.1:7447`` by
default), ``client``/``peer`` to join an existing router.
"""

from __future__ import annotations

import json
import logging
import select
from pathlib import Path
from typing import Any

import zenoh

from autopilot.mavlink.links import Link
from autopilot.mavlink.tlog import TlogWriter
from autopilot.mavlink.wakequeue import WakeQueue
from groundstation.links import GCS_COMPONENT_ID, GCS_SYSTEM_ID, FleetTransport

log = logging.getLogger(__name__)

DEFAULT_ROUTER_ENDPOINT = "tcp/127.0.0.1:7447"
PLAN_KEY = "xcell/fleet/plan"
EVENTS_KEY = "xcell/fleet/events"
MAX_QUEUE = 65536


def open_session(mode: str = "router", listen: list[str] | None = None,
                 connect: list[str] | None = None) -> zenoh.Session:
    """A Zenoh session, multicast scouting off, with the given endpoints (see module doc)."""
    if mode not in ("router", "peer", "client"):
        raise ValueError(f"zenoh mode {mode!r}: expected router, peer or client")
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("scouting/multicast/enabled", "false")
    if listen:
        conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
    elif mode != "client":
        conf.insert_json5("listen/endpoints", "[]")
    if connect:
        conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
    return zenoh.open(conf)


def _sysid_of(key: str) -> int | None:
    parts = key.split("/")
    if len(parts) < 3 or parts[0] != "xcell":
        return None
    try:
        return int(parts[1])
    except ValueError:
        return None


class _VehiclePeer(Link):
    """The ground station's MAVLink link to one vehicle over Zenoh: its parser, encoder and
    tlog; frames go out on ``xcell/<sysid>/mavlink/rx``, input is fed by the transport."""

    kind = "zenoh"

    def __init__(self, session: zenoh.Session, sysid: int, tlog: TlogWriter | None) -> None:
        super().__init__(f"sys{sysid}-zenoh", GCS_SYSTEM_ID, GCS_COMPONENT_ID, tlog)
        self._pub = session.declare_publisher(f"xcell/{int(sysid)}/mavlink/rx")

    def fileno(self) -> int:  # input arrives through the transport's pipe
        return -1

    def read_chunks(self) -> list[bytes]:
        return []

    def _write(self, frame: bytes) -> bool:
        try:
            self._pub.put(bytes(frame))
        except Exception as exc:  # closed session: count, never raise
            self.tx_errors += 1
            log.debug("zenoh put for %s failed: %r", self.name, exc)
            return False
        return True

    def _close_socket(self) -> None:
        try:
            self._pub.undeclare()
        except Exception:
            pass


class ZenohTransport(FleetTransport):
    """See module docstring. ``session`` belongs to the caller (it is not closed here)."""

    name = "zenoh"

    def __init__(self, sysids: list[int], session: zenoh.Session, log_dir: str | Path | None = None) -> None:
        super().__init__(sysids)
        self.session = session
        self.links: dict[int, _VehiclePeer] = {}
        self._rx = WakeQueue(MAX_QUEUE)  # (sysid, bytes) from the Zenoh threads
        self._states: dict[int, dict] = {}
        self._alive: dict[int, bool] = {}
        self._open = True
        for sid in self.sysids:
            tlog = TlogWriter(Path(log_dir) / f"gcs_sys{sid}_zenoh.tlog") if log_dir else None
            self.links[sid] = _VehiclePeer(session, sid, tlog)
        self._plan_pub = session.declare_publisher(PLAN_KEY)
        self._event_pub = session.declare_publisher(EVENTS_KEY)
        self._subs = [
            session.declare_subscriber("xcell/*/mavlink/tx", self._on_tx),
            session.declare_subscriber("xcell/*/state", self._on_state),
            session.liveliness().declare_subscriber("xcell/*/alive", self._on_alive, history=True),
        ]

    # -- Zenoh threads ------------------------------------------------------------------------
    def _on_tx(self, sample: Any) -> None:
        sid = _sysid_of(str(sample.key_expr))
        if sid is None or sid not in self.links:
            return
        try:
            data = sample.payload.to_bytes()
        except Exception:
            return
        self._rx.put((sid, data))

    def _on_state(self, sample: Any) -> None:
        sid = _sysid_of(str(sample.key_expr))
        if sid is None:
            return
        try:
            obj = json.loads(sample.payload.to_bytes())
        except (ValueError, UnicodeDecodeError):
            return
        if isinstance(obj, dict):
            self._states[sid] = obj

    def _on_alive(self, sample: Any) -> None:
        sid = _sysid_of(str(sample.key_expr))
        if sid is None:
            return
        self._alive[sid] = sample.kind == zenoh.SampleKind.PUT
        self._rx.wake()

    # -- loop thread ---------------------------------------------------------------------------
    def poll(self, timeout_s: float, now_s: float) -> list[tuple[int, Any]]:
        if not len(self._rx):
            try:
                select.select([self._rx], [], [], max(0.0, timeout_s))
            except (OSError, ValueError):
                return []
        out: list[tuple[int, Any]] = []
        for sid, data in self._rx.drain():
            link = self.links[sid]
            for msg in link.parse(data, now_s):
                if msg.get_srcSystem() == sid:
                    out.append((sid, msg))
        return out

    @property
    def rx_dropped(self) -> int:
        """MAVLink samples dropped because the loop fell MAX_QUEUE behind."""
        return self._rx.dropped

    def alive(self, sysid: int) -> bool | None:
        return self._alive.get(int(sysid))

    def latest_state(self, sysid: int) -> dict | None:
        return self._states.get(int(sysid))

    def publish_plan(self, plan: dict | str) -> None:
        self._put(self._plan_pub, plan)

    def publish_event(self, event: dict) -> None:
        self._put(self._event_pub, event)

    @staticmethod
    def _put(pub: Any, obj: dict | str) -> None:
        try:
            pub.put(obj.encode() if isinstance(obj, str) else json.dumps(obj, default=_json_default).encode())
        except Exception as exc:
            log.debug("zenoh publish failed: %r", exc)

    def close(self) -> None:
        if not self._open:
            return
        for ent in [*self._subs, self._plan_pub, self._event_pub]:
            try:
                ent.undeclare()
            except Exception:
                pass
        for lk in self.links.values():
            lk.close()
        self._open = False
        self._rx.close()


def _json_default(obj: Any) -> Any:
    try:
        return obj.tolist()  # numpy arrays and scalars
    except AttributeError:
        return str(obj)
