"""The autopilot's Zenoh side (FLEET_PROTOCOL §B, ARCHITECTURE §5): session, keys, state JSON.

* :class:`ZenohOptions` / :func:`build_config` - the session configuration from the command
  line: ``--zenoh-connect`` / ``--zenoh-listen`` endpoints (``tcp/HOST:PORT``, ...), mode
  ``peer`` or ``client`` (default client when only connect endpoints are given, else peer),
  multicast scouting always off (the fleet uses explicit endpoints and routers).
* :func:`state_message` - the ``xcell/<sysid>/state`` JSON object (pure): sim time, NED
  position and velocity, attitude, origin, frame, mode, armed, landed, nav_ok.
* :class:`ZenohSide` - the open session of one vehicle: the liveliness token
  ``xcell/<sysid>/alive`` (declared while the process runs; it disappears when the process
  stops or dies, since the session's transport closes), the MAVLink link
  (:class:`autopilot.mavlink.zenoh_link.ZenohLink` added to the GCS's link manager), and
  :meth:`ZenohSide.publish_json` for ``xcell/<sysid>/<suffix>`` (``state`` here,
  ``estimates`` for the identification).

No Zenoh session exists unless one of the Zenoh options is given (zero cost otherwise).
"""

from __future__ import annotations

import json
import logging
import math
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

from sitl.common.geodesy import LocalFrame

log = logging.getLogger(__name__)

ZENOH_MODES = ("peer", "client")
_ENDPOINT = re.compile(r"^(tcp|udp|tls|quic|ws|unixsock-stream)/(.+)$")
_HOST_PORT = re.compile(r"^(\[[0-9A-Fa-f:.]+\]|[^:\[\]]+):(\d+)$")


def state_key(sysid: int) -> str:
    return f"xcell/{int(sysid)}/state"


def alive_key(sysid: int) -> str:
    return f"xcell/{int(sysid)}/alive"


def check_endpoint(endpoint: str) -> str:
    """A Zenoh locator ``PROTO/ADDRESS`` (``tcp/127.0.0.1:7447``); for tcp, udp, tls, quic
    and ws the address must be HOST:PORT with PORT 0..65535. Returns it stripped; raises
    ValueError with the reason otherwise."""
    ep = endpoint.strip()
    m = _ENDPOINT.match(ep)
    if m is None:
        raise ValueError(f"Zenoh endpoint {endpoint!r}: expected PROTO/ADDRESS, e.g. "
                         "tcp/127.0.0.1:7447 (PROTO one of tcp, udp, tls, quic, ws, unixsock-stream)")
    proto, addr = m.groups()
    if proto != "unixsock-stream":
        hp = _HOST_PORT.match(addr.split("#", 1)[0])
        if hp is None or not 0 <= int(hp.group(2)) <= 65535:
            raise ValueError(f"Zenoh endpoint {endpoint!r}: address must be HOST:PORT with "
                             "PORT 0..65535")
    return ep


@dataclass(frozen=True)
class ZenohOptions:
    """The ``--zenoh-*`` options (see module docstring). ``mode`` None = the default."""

    connect: tuple[str, ...] = ()
    listen: tuple[str, ...] = ()
    mode: str | None = None

    @classmethod
    def parse(cls, connect: Iterable[str] = (), listen: Iterable[str] = (),
              mode: str | None = None) -> ZenohOptions:
        """Validated options; raises ValueError with a message for the user."""
        c = tuple(check_endpoint(e) for e in connect)
        ls = tuple(check_endpoint(e) for e in listen)
        if mode is not None and mode not in ZENOH_MODES:
            raise ValueError(f"--zenoh-mode {mode!r}: expected one of {', '.join(ZENOH_MODES)}")
        if mode is not None and not c and not ls:
            raise ValueError("--zenoh-mode needs --zenoh-connect or --zenoh-listen")
        if mode == "client" and ls:
            raise ValueError("--zenoh-mode client cannot listen (--zenoh-listen): use peer mode")
        if mode == "client" and not c:
            raise ValueError("--zenoh-mode client needs --zenoh-connect (a router or peer to join)")
        return cls(c, ls, mode)

    @property
    def enabled(self) -> bool:
        return bool(self.connect or self.listen)

    @property
    def resolved_mode(self) -> str:
        if self.mode is not None:
            return self.mode
        return "client" if self.connect and not self.listen else "peer"


def build_config(opts: ZenohOptions) -> Any:
    """The ``zenoh.Config`` of ``opts`` (multicast scouting off)."""
    import zenoh

    cfg = zenoh.Config()
    cfg.insert_json5("mode", json.dumps(opts.resolved_mode))
    cfg.insert_json5("scouting/multicast/enabled", "false")
    if opts.connect:
        cfg.insert_json5("connect/endpoints", json.dumps(list(opts.connect)))
    if opts.listen:
        cfg.insert_json5("listen/endpoints", json.dumps(list(opts.listen)))
    return cfg


def _finite_list(v: Sequence[float]) -> list[float] | None:
    out = [float(x) for x in v]
    return out if all(math.isfinite(x) for x in out) else None


def state_message(sysid: int, time_usec: int, status: Any, nav_ok: bool,
                  ekf_origin: LocalFrame | None, fleet_origin: LocalFrame | None = None,
                  tick: int | None = None, position_known: bool = True) -> dict:
    """The ``xcell/<sysid>/state`` object (FLEET_PROTOCOL §B).

    ``status`` is a VehicleStatus (``position_ned_m``/``velocity_ned_m_s`` in the EKF-origin
    local NED frame, m and m/s; ``euler_rad`` roll, pitch, yaw). With ``fleet_origin`` the
    position is converted to the fleet frame through geodetic coordinates ("frame": "fleet",
    "origin" = the fleet origin); the velocity is copied (the NED axes of two frames a distance
    d apart differ by about d / 6371 km rad: < 2e-4 rad within 1 km). Without it, "frame":
    "local" and "origin" is the EKF origin. Before the EKF origin is known the fleet-frame
    position is unknown: ``pos_ned_m`` and ``vel_ned_m_s`` are null and ``nav_ok`` false
    (likewise "origin" is null in the local frame); so are they when ``position_known`` is
    false (the navigation filter is not initialised yet). ``t_s`` = time_usec / 1e6 (the float
    nearest the exact time); ``time_usec`` (integer, exact) and, at a fleet tick, ``tick``
    (the index j) are there for exact matching; ``ekf_origin`` (the vehicle's own EKF origin,
    null until known) is there for converting MAVLink LOCAL_NED setpoints (FLEET_PROTOCOL §C).
    """
    pos = _finite_list(status.position_ned_m) if position_known else None
    vel = _finite_list(status.velocity_ned_m_s) if position_known else None
    ok = bool(nav_ok) and pos is not None and vel is not None
    if fleet_origin is not None:
        frame = "fleet"
        origin: list[float] | None = [fleet_origin.lat_deg, fleet_origin.lon_deg, fleet_origin.alt_m]
        if ekf_origin is None or pos is None:
            pos = vel = None
            ok = False
        else:
            lat, lon, alt = ekf_origin.ned_to_lla(*pos)
            pos = [float(x) for x in fleet_origin.lla_to_ned(lat, lon, alt)]
    else:
        frame = "local"
        origin = None if ekf_origin is None else [ekf_origin.lat_deg, ekf_origin.lon_deg,
                                                  ekf_origin.alt_m]
    ekf = None if ekf_origin is None else [ekf_origin.lat_deg, ekf_origin.lon_deg, ekf_origin.alt_m]
    msg = {"sysid": int(sysid), "t_s": int(time_usec) / 1e6, "time_usec": int(time_usec),
           "pos_ned_m": pos, "vel_ned_m_s": vel,
           "euler_rad": _finite_list(status.euler_rad),
           "origin": origin, "frame": frame, "ekf_origin": ekf, "mode": str(status.mode),
           "armed": bool(status.armed), "landed": bool(status.landed), "nav_ok": ok}
    if tick is not None:
        msg["tick"] = int(tick)
    return msg


class ZenohSide:
    """One vehicle's Zenoh session (see module docstring). Raises RuntimeError with the
    reason when the session cannot be opened (e.g. client mode and no router reachable)."""

    def __init__(self, opts: ZenohOptions, sysid: int) -> None:
        import zenoh

        self.opts = opts
        self.sysid = int(sysid)
        self.link = None
        try:
            self.session = zenoh.open(build_config(opts))
        except Exception as exc:
            where = ", ".join(opts.connect) or ", ".join(opts.listen)
            raise RuntimeError(f"cannot open the Zenoh session ({opts.resolved_mode} mode, "
                               f"{where}): {exc}") from None
        self._publishers: dict[str, Any] = {}
        try:
            self.token = self.session.liveliness().declare_token(alive_key(self.sysid))
        except Exception as exc:
            self.session.close()
            raise RuntimeError(f"cannot declare the liveliness token {alive_key(self.sysid)}: {exc}") from None
        self.published = 0
        self.publish_errors = 0
        self._closed = False

    def attach_mavlink(self, links: Any) -> Any:
        """Add the Zenoh MAVLink link to ``links`` (a LinkManager); returns the link."""
        from autopilot.mavlink.zenoh_link import ZenohLink

        session, sysid = self.session, self.sysid
        self.link = links.add_link(
            lambda name, system_id, component_id, tlog: ZenohLink(
                session, name, system_id, component_id, tlog, key_sysid=sysid), "zenoh")
        return self.link

    def publish_json(self, suffix: str, obj: Any) -> bool:
        """Publish ``obj`` as JSON on ``xcell/<sysid>/<suffix>``; False when it failed (not
        serialisable, session closed). Never raises."""
        if self._closed:
            return False
        key = f"xcell/{self.sysid}/{suffix}"
        try:
            pub = self._publishers.get(key)
            if pub is None:
                pub = self._publishers[key] = self.session.declare_publisher(key)
            pub.put(json.dumps(obj, allow_nan=False))
        except Exception as exc:
            self.publish_errors += 1
            log.debug("publish %s failed: %r", key, exc)
            return False
        self.published += 1
        return True

    def publish_state(self, state: dict) -> bool:
        """Publish a :func:`state_message` object on ``xcell/<sysid>/state``."""
        return self.publish_json("state", state)

    def close(self) -> None:
        """Undeclare everything and close the session (the liveliness token disappears)."""
        if self._closed:
            return
        self._closed = True
        for pub in self._publishers.values():
            try:
                pub.undeclare()
            except Exception:
                pass
        try:
            self.token.undeclare()
        except Exception:
            pass
        try:
            self.session.close()
        except Exception:
            pass
