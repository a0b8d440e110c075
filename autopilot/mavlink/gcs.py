"""The autopilot's GCS side: links, parameters, missions, commands, telemetry in one object.

Wiring (the autopilot process loop)::

    gcs = GcsServer(instance, flight_core, registry, mission_store, log_dir,
                    extra_urls=args.mavlink, reboot_cb=request_restart)
    ...
    gcs.poll(t_sim_s, status)          # 50-100 times per sim second, at most once per step
    ...
    gcs.close()

:meth:`GcsServer.poll` reads every link (one ``select``; ``wall_timeout_s`` > 0 lets an idle
loop wait for input), dispatches each message (HEARTBEAT bookkeeping, PARAM_* to the one
:class:`ParamService`, MISSION_* to the one :class:`MissionService`, commands and targets to
the vehicle), runs both services' ``tick`` and the commands' (IN_PROGRESS updates and final
ACKs of long commands, sent to the link and sender of the command), reports vehicle events (home changed ->
HOME_POSITION to all links and ``MissionStore.set_home``; mode changed -> CURRENT_MODE;
current mission item changed -> MISSION_CURRENT; items reached -> MISSION_ITEM_REACHED, from
``status.mission_items_reached`` or ``vehicle.mission_runner.reached``, lists this server
drains), drains ``status.statustexts`` into
STATUSTEXT on every link, sends the telemetry due on each link and flushes.  Everything is
scheduled on the sim time passed in; nothing reads a clock.

Routing: replies to a request go to the link it came on (PARAM_VALUE answering a
PARAM_REQUEST_READ too; the PARAM_VALUE of a PARAM_SET goes to every link); service output produced later
(``tick``: mission upload retries) goes to the link its target system/component was last
heard on; messages without target fields (PARAM_VALUE, STATUSTEXT, MISSION_CURRENT,
HOME_POSITION) go to every link.  Our own messages echoed back by a router are ignored.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

from autopilot.mavlink import telemetry as tm
from autopilot.mavlink.commands import CommandHandler, Outbox
from autopilot.mavlink.links import LOOPBACK, Link, LinkManager, default_urls
from autopilot.mavlink.mission import MissionService, MissionStore
from autopilot.mavlink.params import ParamRegistry, ParamService
from autopilot.mavlink.wire import MAV, addressed_to
from autopilot.vehicle_api import VehicleCommands, VehicleStatus

log = logging.getLogger(__name__)

MAV_TYPE_GCS = MAV.MAV_TYPE_GCS
DEFAULT_MY_GCS_SYSID = 255
_MISSING = object()

BANNER = ("X-Cell 60 SITL autopilot (ArduCopter 4.5 protocol profile)", "Frame: HELI")


class GcsServer:
    """See module docstring.

    ``instance`` N: system id N+1 (or the registry's SYSID_THISMAV), default endpoints
    ``tcpin:127.0.0.1:5760+10N``, ``udpout:127.0.0.1:14550``, ``udpout:127.0.0.1:14540+N``
    (``default_links=False`` leaves only ``extra_urls``).  ``log_dir`` None: no tlogs.
    ``group_rates_hz`` overrides :data:`telemetry.DEFAULT_GROUP_RATES_HZ` per
    MAV_DATA_STREAM group (e.g. ``telemetry.ARDUPILOT_COPTER_GROUP_RATES_HZ``).
    ``reboot_cb()`` runs after the ACK of an accepted PREFLIGHT_REBOOT_SHUTDOWN went out.
    """

    def __init__(self, instance: int, vehicle: VehicleCommands, registry: ParamRegistry,
                 mission_store: MissionStore, log_dir: str | Path | None,
                 extra_urls: Iterable[str] = (), reboot_cb: Callable[[], None] | None = None,
                 *, default_links: bool = True, host: str = LOOPBACK, component_id: int = 1,
                 group_rates_hz: Mapping[int, float] | None = None, max_tcp_clients: int = 16,
                 sync_home_to_mission: bool = True, banner: Iterable[str] = BANNER) -> None:
        self.instance = int(instance)
        sysid = int(registry.get("SYSID_THISMAV")) if "SYSID_THISMAV" in registry \
            else self.instance + 1
        self.system_id = sysid
        self.component_id = int(component_id)
        self.vehicle = vehicle
        self.reboot_cb = reboot_cb
        self.sync_home_to_mission = bool(sync_home_to_mission)
        self.banner = tuple(banner)
        self.params = ParamService(registry, system_id=sysid, component_id=self.component_id)
        self.missions = MissionService(mission_store, system_id=sysid,
                                       component_id=self.component_id)
        self.telemetry = tm.Telemetry(sysid, self.component_id,
                                      mission_current=self.missions.mission_current_message,
                                      comm_errors=self._comm_errors,
                                      fence_enabled=self._fence_enabled)
        self.commands = CommandHandler(vehicle, self.telemetry, system_id=sysid,
                                       component_id=self.component_id,
                                       mission_service=self.missions, reboot_cb=reboot_cb)
        self._defaults_s = tm.default_intervals_s(group_rates_hz)
        self._streamable = self.telemetry.supported_ids - {tm.AVAILABLE_MODES}
        self._param_types = self.params.HANDLED_TYPES
        self._mission_types = self.missions.HANDLED_TYPES
        self._peer_link: dict[tuple[int, int], Link] = {}
        self._closed_rx_errors = 0
        self._last_gcs_heartbeat_s: float | None = None
        self._last_now: float | None = None
        self._home_key: tuple | None = None
        self._home_raw: tuple | None = None  # the unrounded home of the last poll (skips the rounding)
        self._mode_seen: str | None = None
        self._mission_seq_seen: int | None = None
        self._closed = False
        self.links = LinkManager(sysid, self.component_id, log_dir,
                                 max_tcp_clients=max_tcp_clients, on_open=self._on_open,
                                 on_close=self._on_close)
        if "XC_GCS_RX_BPS" in registry:  # the links' input budget (links.py), live
            self._apply_rx_budget()
            self._remove_rx_listener = registry.add_listener(lambda _c: self._apply_rx_budget(),
                                                             prefix="XC_GCS_RX_BPS")
        urls = (default_urls(self.instance, host) if default_links else []) + list(extra_urls)
        try:
            self.links.add_urls(urls)
        except Exception:
            self.close()
            raise

    # -- public ---------------------------------------------------------------------------
    @property
    def last_gcs_heartbeat_s(self) -> float | None:
        """Sim time of the last HEARTBEAT from our ground station on any link: MAV_TYPE_GCS
        and system id SYSID_MYGCS (ArduPilot: only SYSID_MYGCS keeps the GCS failsafe quiet;
        other ground stations, e.g. MAVSDK's default 245, do not).  None: none since start or
        since sim time last went backwards.  ``Link.last_gcs_heartbeat_s`` counts any GCS."""
        return self._last_gcs_heartbeat_s

    @property
    def mission_store(self) -> MissionStore:
        return self.missions.store

    def poll(self, now_sim_s: float, status: VehicleStatus, wall_timeout_s: float = 0.0) -> int:
        """One service round at sim time ``now_sim_s`` (see module doc). Returns the number
        of messages received."""
        if self._closed:
            return 0
        now = float(now_sim_s)
        if self._last_now is not None and now < self._last_now:
            # sim time restarted (SITL restart, reboot): restart every schedule and forget
            # heartbeat times of the old timeline
            self._last_gcs_heartbeat_s = None
            for lk in self.links.active:
                lk.last_gcs_heartbeat_s = None
                if lk.streams is not None:
                    lk.streams.reset_phase()
        self._last_now = now
        received = self.links.poll(wall_timeout_s, now)
        texts: list[tuple[int, str]] = []
        for link, msg in received:
            self._dispatch(link, msg, status, now, texts)
        for m in self.params.tick(now):
            self._route(m, now)
        for m in self.missions.tick(now):
            self._route(m, now)
        progress = self.commands.tick(status, now)
        for route, m in progress.sends:
            self._route(m, now, route)
        texts.extend(progress.texts)
        self._events(status, now)
        self._report_texts(status, texts, now)
        self._send_streams(status, now)
        self.links.flush(now)
        if self.commands.reboot_requested:
            self.commands.reboot_requested = False
            if self.reboot_cb is not None:
                try:
                    self.reboot_cb()
                except Exception:
                    log.exception("reboot callback failed")
        return len(received)

    def broadcast(self, msg: Any) -> int:
        """Send ``msg`` (a pymavlink message object) on every link now."""
        return self.links.broadcast(msg, self._last_now or 0.0)

    def send_statustext(self, severity: int, text: str) -> None:
        """Report ``text`` (MAV_SEVERITY) on every link now."""
        for m in self.telemetry.statustexts([(severity, text)]):
            self.broadcast(m)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        links = getattr(self, "links", None)
        if links is not None:
            links.close()
        self.params.close()
        remove = getattr(self, "_remove_rx_listener", None)
        if remove is not None:
            remove()

    def __enter__(self) -> GcsServer:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- links ----------------------------------------------------------------------------
    def _on_open(self, link: Link) -> None:
        link.streams = tm.LinkStreams(self._defaults_s, self._streamable)

    def _on_close(self, link: Link) -> None:
        self._closed_rx_errors += link.rx_errors
        for key in [k for k, lk in self._peer_link.items() if lk is link]:
            del self._peer_link[key]

    def _apply_rx_budget(self) -> None:
        self.links.rx_rate_bytes_s = float(self.params.registry.get("XC_GCS_RX_BPS"))

    def _my_gcs_sysid(self) -> int:
        """SYSID_MYGCS (255 without the parameter): the ground station whose heartbeats
        keep the GCS failsafe quiet."""
        reg = self.params.registry
        return int(reg.get("SYSID_MYGCS")) if "SYSID_MYGCS" in reg else DEFAULT_MY_GCS_SYSID

    def _fence_enabled(self) -> bool:
        reg = self.params.registry
        return "FENCE_ENABLE" in reg and bool(reg.get("FENCE_ENABLE"))

    def _comm_errors(self) -> int:
        return self._closed_rx_errors + sum(lk.rx_errors for lk in self.links.active)

    # -- incoming ---------------------------------------------------------------------------
    def _dispatch(self, link: Link, msg: Any, status: VehicleStatus, now: float,
                  texts: list[tuple[int, str]]) -> None:
        try:
            src = (int(msg.get_srcSystem()), int(msg.get_srcComponent()))
            mtype = msg.get_type()
        except Exception:
            return
        if src == (self.system_id, self.component_id):
            return  # our own traffic echoed back
        link.peers.add(src)
        self._peer_link[src] = link
        try:
            if mtype == "HEARTBEAT":
                if int(msg.type) == MAV_TYPE_GCS:
                    link.last_gcs_heartbeat_s = now
                    if src[0] == self._my_gcs_sysid():
                        self._last_gcs_heartbeat_s = now
                return
            if mtype in self._param_types:
                if mtype == "PARAM_REQUEST_LIST" and addressed_to(msg, self.system_id,
                                                                  self.component_id):
                    texts.extend((MAV.MAV_SEVERITY_INFO, t) for t in self.banner)
                replies = self.params.handle(msg, now)
                if mtype == "PARAM_REQUEST_READ":
                    # a read is answered on its link only (ArduPilot: on the requesting
                    # channel); a set's new value goes to every link. Broadcasting reads would
                    # let one link's requests multiply into every link's output
                    for m in replies:
                        link.send_message(m, now)
                    return
                for m in replies:
                    self._route(m, now, link)
                return
            if mtype in self._mission_types:
                for m in self.missions.handle(msg, now):
                    self._route(m, now, link)
                return
            box = Outbox()
            if self.commands.handle(msg, link.streams, status, now, box, route=link):
                for m in box.reply:
                    link.send_message(m, now)
                for m in box.broadcast:
                    self.links.broadcast(m, now)
                texts.extend(box.texts)
        except Exception:  # one bad message must not stop the loop
            log.exception("handling %s from %s on %s failed", mtype, src, link.name)

    def _route(self, msg: Any, now: float, link: Link | None = None) -> None:
        tsys = getattr(msg, "target_system", None)
        if not tsys:
            self.links.broadcast(msg, now)
            return
        if link is not None and not link.closed:
            link.send_message(msg, now)
            return
        target = self._peer_link.get((tsys, getattr(msg, "target_component", 0)))
        if target is None:
            target = next((lk for (s, _c), lk in self._peer_link.items() if s == tsys), None)
        if target is None or target.closed:
            self.links.broadcast(msg, now)
        else:
            target.send_message(msg, now)

    # -- outgoing ---------------------------------------------------------------------------
    def _events(self, status: VehicleStatus, now: float) -> None:
        raw = (status.home_set, status.home_lat_deg, status.home_lon_deg, status.home_alt_m)
        if raw != self._home_raw:  # (the same raw home rounds to the same key)
            self._home_raw = raw
            key = (bool(status.home_set), round(status.home_lat_deg, 7),
                   round(status.home_lon_deg, 7), round(status.home_alt_m, 2))
        else:
            key = self._home_key
        if key != self._home_key:
            self._home_key = key
            if status.home_set:
                if self.sync_home_to_mission:  # first: a GCS reacting to HOME_POSITION by
                    # downloading the mission gets the new home at seq 0
                    self.missions.store.set_home(status.home_lat_deg, status.home_lon_deg,
                                                 status.home_alt_m)
                home = self.telemetry.home_position(status, now)
                if home is not None:
                    self.links.broadcast(home, now)
        mode = status.mode
        if mode != self._mode_seen:
            if self._mode_seen is not None:
                self.links.broadcast(self.telemetry.current_mode(status, now), now)
            self._mode_seen = mode
        seq = self.missions.store.current_seq
        if seq != self._mission_seq_seen:
            if self._mission_seq_seen is not None:
                self.links.broadcast(self.missions.mission_current_message(), now)
            self._mission_seq_seen = seq
        reached = self._reached_list(status)
        if reached:
            seqs = list(reached)
            reached.clear()
            for s in seqs:
                self.links.broadcast(self.missions.item_reached_message(int(s)), now)

    def _reached_list(self, status: VehicleStatus) -> list | None:
        """Mission items reached since the last poll: ``status.mission_items_reached`` or the
        vehicle's ``mission_runner.reached`` (a list this server drains)."""
        reached = getattr(status, "mission_items_reached", None)
        if reached is None:
            runner = getattr(self.vehicle, "mission_runner", None)
            reached = getattr(runner, "reached", None)
        return reached if isinstance(reached, list) else None

    def _report_texts(self, status: VehicleStatus, texts: list[tuple[int, str]],
                      now: float) -> None:
        pending = getattr(status, "statustexts", None)
        vehicle_texts: list[tuple[int, str]] = []
        if pending:
            vehicle_texts = list(pending)
            pending.clear()
        if not vehicle_texts and not texts:
            return
        # a command's reason is not repeated when the vehicle already said it
        extra = [t for t in texts if not any(t[1] in v[1] for v in vehicle_texts)]
        for m in self.telemetry.statustexts(vehicle_texts + extra):
            self.links.broadcast(m, now)

    def _send_streams(self, status: VehicleStatus, now: float) -> None:
        cache: dict[int, Any] = {}
        build = self.telemetry.build
        for link in self.links.active:
            streams = link.streams
            if streams is None or now < streams.next_due_s or link.closed or not link.can_send:
                continue
            for mid in streams.due(now):
                m = cache.get(mid, _MISSING)
                if m is _MISSING:
                    try:
                        m = build(mid, status, now)
                    except Exception:
                        log.exception("building message %d failed", mid)
                        m = None
                    cache[mid] = m
                if m is not None:
                    link.send_message(m, now)
