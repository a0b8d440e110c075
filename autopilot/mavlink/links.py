"""MAVLink links of one vehicle: TCP server, UDP outputs and inputs (the imperative shell).

Endpoints (ARCHITECTURE §4; pymavlink URL syntax, ``--mavlink URL``):

* ``tcpin:HOST:PORT`` - a TCP server; every accepted client is its own :class:`Link`
  (MAVProxy ``--master tcp:HOST:PORT``, MAVSDK ``tcp://HOST:PORT``, pymavlink ``tcp:``).
  Default ``tcpin:127.0.0.1:5760+10*N``.
* ``udpout:HOST:PORT`` - we send from our own socket (bound to an ephemeral port) to
  HOST:PORT and accept whatever arrives on that socket as the link's uplink, like ArduPilot
  SITL's ``--out``.  Defaults ``udpout:127.0.0.1:14550`` (QGroundControl listens there) and
  ``udpout:127.0.0.1:14540+N`` (MAVSDK's ``udp://:14540`` convention).
* ``udpin:HOST:PORT`` (also ``udp:``) - we bind HOST:PORT and answer the address the last
  datagram came from (pymavlink ``udpin`` semantics); nothing is sent before a peer is heard.

An empty HOST means 127.0.0.1 (listening sockets bind to loopback unless asked otherwise);
PORT 0 on ``tcpin``/``udpin`` binds an ephemeral port (see ``TcpServer.address``).
``tcp:`` (outbound TCP client) and ``udpbcast:`` are not supported (ValueError).

Per link: its own pymavlink parser (``ardupilotmega`` MAVLink 2 dialect,
``robust_parsing=True``; every parser exception is caught, the parser is reset, the bytes
count as errors, nothing reaches the caller), its own MAVLink 2 encoder (one outgoing
sequence counter per link, as ArduPilot has one per channel), byte/message/error counters,
and its own ``.tlog`` (one file per link, both directions, sim-time stamps; see
:mod:`autopilot.mavlink.tlog`).  Sockets are non-blocking; :meth:`LinkManager.poll` does one
``select`` over all of them.  A TCP client that disconnects, resets or stops reading is
closed and removed without affecting the others; a slow TCP reader gets whole frames queued
up to ``max_tcp_out_bytes``, beyond which frames are dropped (``tx_dropped``).
MAVLink 2 signing (:meth:`LinkManager.set_signing`, policy in :mod:`autopilot.mavlink.signing`)
configures every link's parser and encoder; frames it refuses are counted in ``sign_rejected``.

Input budget (CPU protection against a flooding or babbling peer; pymavlink parses in pure
Python at ~10-60 us per message): every TCP and UDP link may bring in at most
``rx_rate_bytes_s`` bytes per wall second (token bucket, ``rx_burst_bytes`` deep; defaults
:data:`RX_RATE_BYTES_S`, :data:`RX_BURST_BYTES`), whatever they hold (valid frames or garbage).
A TCP link over its budget is simply not read: the bytes wait in the kernel and TCP flow
control slows the sender down; nothing is lost (``rx_throttled`` counts those polls). A UDP
link over its budget has the excess datagrams read and discarded (``rx_dropped``, at most
:data:`MAX_DROPS_PER_POLL` per poll), so what it sends after the flood is not queued behind
stale data. The link that went most over its budget is named in a STATUSTEXT warning ``Link X
over its input budget`` on every link, at most every :data:`BUDGET_REPORT_S` of sim time.
Each link has its own budget, so a flood on one link does not slow the others.
The bucket refills with the longer of the wall time and the sim time since the link's last
read: at real time (``--speedup 1``, where lateness matters) that is wall time, the CPU's
clock; a lockstep vehicle running faster than real time gets its budget per sim second, so a
client paced on sim time is never throttled by the speed of the machine; an autopilot without
a SITL (sim time stands still) still reads on wall time. The budget is far above what a
ground station sends (a fast mission upload is a few kB/s). Other link kinds (Zenoh) are not
budgeted.
"""

from __future__ import annotations

import logging
import select
import socket
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from autopilot.mavlink.tlog import TlogWriter

log = logging.getLogger(__name__)

TCP_BASE_PORT = 5760
QGC_UDP_PORT = 14550
API_UDP_BASE_PORT = 14540
LOOPBACK = "127.0.0.1"

_RECV_BYTES = 65536
_MAX_READS_PER_POLL = 32  # per socket, bounds the time one busy link can take
#: input budget of a TCP/UDP link: bytes per wall second and bucket depth (see module doc)
RX_RATE_BYTES_S = 32768
RX_BURST_BYTES = 8192
#: UDP datagrams over the budget read and discarded per poll, at most
MAX_DROPS_PER_POLL = 256
#: kernel receive buffer of an accepted TCP client (SO_RCVBUF; see TcpLink)
TCP_RCVBUF_BYTES = 65536
#: at most one STATUSTEXT "Link X over its input budget" per this much sim time (s)
BUDGET_REPORT_S = 5.0


def default_urls(instance: int, host: str = LOOPBACK) -> list[str]:
    """The three endpoints of instance ``N`` (ARCHITECTURE §4)."""
    return [f"tcpin:{host}:{TCP_BASE_PORT + 10 * instance}",
            f"udpout:{host}:{QGC_UDP_PORT}",
            f"udpout:{host}:{API_UDP_BASE_PORT + instance}"]


@dataclass(frozen=True)
class Endpoint:
    """A parsed ``--mavlink`` URL: kind is ``tcpin``, ``udpout`` or ``udpin``."""

    kind: str
    host: str
    port: int

    @property
    def url(self) -> str:
        return f"{self.kind}:{self.host}:{self.port}"


_KINDS = {"tcpin": "tcpin", "udpout": "udpout", "udpin": "udpin", "udp": "udpin"}


def parse_url(url: str) -> Endpoint:
    """Parse ``KIND:HOST:PORT`` (pymavlink syntax). Raises ValueError for anything else."""
    parts = url.strip().split(":")
    if len(parts) != 3:
        raise ValueError(f"MAVLink URL {url!r}: expected KIND:HOST:PORT "
                         "(KIND one of tcpin, udpout, udpin, udp)")
    kind, host, port_text = parts
    kind = kind.lower()
    if kind not in _KINDS:
        raise ValueError(f"MAVLink URL {url!r}: unsupported kind {kind!r} "
                         "(supported: tcpin, udpout, udpin, udp)")
    try:
        port = int(port_text)
    except ValueError:
        raise ValueError(f"MAVLink URL {url!r}: port {port_text!r} is not a number") from None
    kind = _KINDS[kind]
    if not 0 <= port < 65536 or (port == 0 and kind == "udpout"):
        raise ValueError(f"MAVLink URL {url!r}: port {port} out of range")
    return Endpoint(kind, host or LOOPBACK, port)


def _new_parser() -> mavlink2.MAVLink:
    p = mavlink2.MAVLink(None)
    p.robust_parsing = True
    return p


class Link:
    """One MAVLink peer connection (base class). See module docstring."""

    kind = "link"

    def __init__(self, name: str, system_id: int, component_id: int,
                 tlog: TlogWriter | None = None) -> None:
        self.name = name
        self.parser = _new_parser()
        self.encoder = mavlink2.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
        self.tlog = tlog
        self.rx_bytes = 0
        self.tx_bytes = 0
        self.rx_messages = 0
        self.tx_messages = 0
        self.rx_errors = 0  # bad frames, parser exceptions
        self.tx_errors = 0  # messages that failed to pack, socket errors
        self.tx_dropped = 0  # frames dropped because a TCP reader fell behind
        self.closed = False
        #: per-link stream schedule, attached by the GCS server (telemetry.LinkStreams)
        self.streams: Any = None
        #: sim time of the last HEARTBEAT from a MAV_TYPE_GCS sender on this link
        self.last_gcs_heartbeat_s: float | None = None
        #: (system id, component id) of every sender heard on this link
        self.peers: set[tuple[int, int]] = set()
        #: MAVLink 2 signing policy (autopilot.mavlink.signing.SigningPolicy), set by the manager
        self.signing: Any = None
        self.sign_rejected = 0  # frames refused by signing (unsigned, bad signature, replay)
        self.tx_suppressed = 0  # frames not sent: unsigned listener and XC_SIGN_TLM_OPEN 0
        #: input budget (bytes this poll may read; None: unbudgeted), set by LinkManager.poll
        self.rx_allowance: int | None = None
        self.rx_throttled = 0  # polls that left input unread: over the budget (TCP)
        self.rx_dropped = 0  # datagrams discarded: over the budget (UDP)

    # -- socket side (subclasses) ---------------------------------------------------------
    def fileno(self) -> int:
        raise NotImplementedError

    @property
    def can_send(self) -> bool:
        """True when the link has somewhere to send to."""
        return not self.closed

    def wants_write(self) -> bool:
        return False

    def read_chunks(self) -> list[bytes]:
        raise NotImplementedError

    def flush(self) -> None:
        """Push queued output (TCP)."""

    def _write(self, frame: bytes) -> bool:
        raise NotImplementedError

    def _close_socket(self) -> None:
        raise NotImplementedError

    # -- MAVLink side ---------------------------------------------------------------------
    def parse(self, data: bytes, now_s: float) -> list[Any]:
        """Feed received bytes; returns the decoded messages (never raises).

        BAD_DATA is counted and dropped; unknown message ids (``UNKNOWN_<id>``) are returned
        (nothing handles them) and logged.
        """
        self.rx_bytes += len(data)
        try:
            msgs = self.parser.parse_buffer(data)
        except Exception as exc:  # garbage must never reach the caller
            self.rx_errors += 1
            log.debug("link %s: parser error %r; parser reset", self.name, exc)
            self.parser = _new_parser()
            if self.signing is not None:
                self.signing.configure_parser(self)
            return []
        if not msgs:
            return []
        out = []
        tlog = self.tlog
        for m in msgs:
            try:
                if m.get_type() == "BAD_DATA":
                    if self.signing is not None and getattr(m, "reason", "") == "Invalid signature":
                        self.sign_rejected += 1
                        self.signing.reject(self, m, now_s)
                    else:
                        self.rx_errors += 1
                    continue
                if tlog is not None:
                    tlog.write(now_s, m.get_msgbuf())
                if self.signing is not None and self.signing.screen(self, m, now_s):
                    continue  # SETUP_SIGNING: handled by the signing policy
            except Exception:
                self.rx_errors += 1
                continue
            out.append(m)
        self.rx_messages += len(out)
        return out

    def send_message(self, msg: Any, now_s: float) -> bool:
        """Pack ``msg`` with this link's encoder (its sequence counter) and send it.

        Returns False when it could not be packed or sent (counted, never raises).
        """
        if self.closed or not self.can_send:
            return False
        if self.signing is not None and not self.signing.may_send(self):
            self.tx_suppressed += 1
            return False
        enc = self.encoder
        try:
            frame = msg.pack(enc)
        except Exception as exc:
            self.tx_errors += 1
            log.warning("link %s: cannot pack %s: %r", self.name, _type_of(msg), exc)
            return False
        enc.seq = (enc.seq + 1) & 0xFF
        if not self._write(frame):
            return False
        self.tx_messages += 1
        self.tx_bytes += len(frame)
        if self.tlog is not None:
            self.tlog.write(now_s, frame)
        return True

    def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        try:
            self._close_socket()
        except OSError:
            pass
        if self.tlog is not None:
            self.tlog.close()

    def counters(self) -> dict[str, int]:
        return {"rx_bytes": self.rx_bytes, "tx_bytes": self.tx_bytes,
                "rx_messages": self.rx_messages, "tx_messages": self.tx_messages,
                "rx_errors": self.rx_errors, "tx_errors": self.tx_errors,
                "tx_dropped": self.tx_dropped, "sign_rejected": self.sign_rejected,
                "tx_suppressed": self.tx_suppressed, "rx_throttled": self.rx_throttled,
                "rx_dropped": self.rx_dropped}

    def __repr__(self) -> str:
        return f"<{type(self).__name__} {self.name}{' closed' if self.closed else ''}>"


def _type_of(msg: Any) -> str:
    try:
        return msg.get_type()
    except Exception:
        return type(msg).__name__


class TcpLink(Link):
    """One accepted TCP client."""

    kind = "tcp"

    def __init__(self, sock: socket.socket, addr: tuple, name: str, system_id: int,
                 component_id: int, tlog: TlogWriter | None = None,
                 max_out_bytes: int = 1 << 20) -> None:
        super().__init__(name, system_id, component_id, tlog)
        sock.setblocking(False)
        try:
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            # a small receive window: a sender over the input budget is held back by TCP flow
            # control at once, instead of filling megabytes of kernel buffer (auto-tuned up to
            # tcp_rmem) that the kernel keeps compacting
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, TCP_RCVBUF_BYTES)
        except OSError:
            pass
        self.sock = sock
        self.address = addr
        self.max_out_bytes = int(max_out_bytes)
        self._out = bytearray()

    def fileno(self) -> int:
        return self.sock.fileno()

    def wants_write(self) -> bool:
        return bool(self._out)

    def read_chunks(self) -> list[bytes]:
        chunks: list[bytes] = []
        allow = self.rx_allowance
        for _ in range(_MAX_READS_PER_POLL):
            want = _RECV_BYTES if allow is None else min(_RECV_BYTES, allow)
            if want <= 0:
                self.rx_throttled += 1  # over the budget: left in the kernel (flow control)
                break
            try:
                data = self.sock.recv(want)
            except (BlockingIOError, InterruptedError):
                break
            except OSError as exc:
                log.info("link %s: %r; closing", self.name, exc)
                self.close()
                break
            if not data:
                log.info("link %s: client closed the connection", self.name)
                self.close()
                break
            chunks.append(data)
            if allow is not None:
                allow -= len(data)
            if len(data) < want:
                break
        return chunks

    def _write(self, frame: bytes) -> bool:
        if self._out:
            if len(self._out) + len(frame) > self.max_out_bytes:
                self.tx_dropped += 1
                return False
            self._out += frame
            return True
        try:
            n = self.sock.send(frame)
        except (BlockingIOError, InterruptedError):
            n = 0
        except OSError as exc:
            log.info("link %s: send failed (%r); closing", self.name, exc)
            self.tx_errors += 1
            self.close()
            return False
        if n < len(frame):
            self._out += frame[n:]
        return True

    def flush(self) -> None:
        if not self._out or self.closed:
            return
        try:
            n = self.sock.send(self._out)
        except (BlockingIOError, InterruptedError):
            return
        except OSError as exc:
            log.info("link %s: send failed (%r); closing", self.name, exc)
            self.tx_errors += 1
            self.close()
            return
        del self._out[:n]

    def _close_socket(self) -> None:
        self._out.clear()
        self.sock.close()


class UdpLink(Link):
    """``udpout`` (fixed destination, replies accepted on our socket) or ``udpin`` (bound
    port, answers the last sender)."""

    kind = "udp"

    def __init__(self, endpoint: Endpoint, name: str, system_id: int, component_id: int,
                 tlog: TlogWriter | None = None) -> None:
        super().__init__(name, system_id, component_id, tlog)
        self.endpoint = endpoint
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            if endpoint.kind == "udpout":
                local = LOOPBACK if endpoint.host.startswith("127.") else ""
                sock.bind((local, 0))
                self.peer: tuple | None = (endpoint.host, endpoint.port)
                self.fixed_peer = True
            else:
                sock.bind((endpoint.host, endpoint.port))
                self.peer = None
                self.fixed_peer = False
            sock.setblocking(False)
        except OSError:
            sock.close()
            raise
        self.sock = sock
        #: address the last datagram came from (the "client" of a udpout link)
        self.last_sender: tuple | None = None

    @property
    def local_address(self) -> tuple:
        return self.sock.getsockname()

    @property
    def can_send(self) -> bool:
        return not self.closed and self.peer is not None

    def fileno(self) -> int:
        return self.sock.fileno()

    def read_chunks(self) -> list[bytes]:
        chunks: list[bytes] = []
        allow = self.rx_allowance
        for _ in range(_MAX_READS_PER_POLL):
            if allow is not None and allow <= 0:
                self._drop_excess()
                break
            try:
                data, addr = self.sock.recvfrom(_RECV_BYTES)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:  # e.g. ICMP port unreachable reported on some systems
                continue
            self.last_sender = addr
            if not self.fixed_peer:
                self.peer = addr
            if data:
                chunks.append(data)
                if allow is not None:
                    allow -= len(data)
        return chunks

    def _drop_excess(self) -> None:
        """Over the budget: discard what is queued (up to MAX_DROPS_PER_POLL datagrams)."""
        for _ in range(MAX_DROPS_PER_POLL):
            try:
                self.sock.recv(_RECV_BYTES)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                continue
            self.rx_dropped += 1

    def _write(self, frame: bytes) -> bool:
        try:
            self.sock.sendto(frame, self.peer)
        except (BlockingIOError, InterruptedError):
            self.tx_dropped += 1
            return False
        except OSError:
            self.tx_errors += 1
            return False
        return True

    def _close_socket(self) -> None:
        self.sock.close()


class TcpServer:
    """A listening TCP socket; accepted clients become :class:`TcpLink` objects."""

    def __init__(self, endpoint: Endpoint, backlog: int = 8) -> None:
        self.endpoint = endpoint
        sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        try:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            sock.bind((endpoint.host, endpoint.port))
            sock.listen(backlog)
            sock.setblocking(False)
        except OSError as exc:
            sock.close()
            raise OSError(exc.errno, f"cannot listen on {endpoint.host}:{endpoint.port}: "
                                     f"{exc.strerror} (another vehicle instance?)") from exc
        self.sock = sock
        self.clients_accepted = 0

    @property
    def address(self) -> tuple:
        return self.sock.getsockname()

    def fileno(self) -> int:
        return self.sock.fileno()

    def accept_all(self) -> list[tuple[socket.socket, tuple]]:
        out = []
        for _ in range(_MAX_READS_PER_POLL):
            try:
                conn, addr = self.sock.accept()
            except (BlockingIOError, InterruptedError):
                break
            except OSError as exc:
                log.debug("accept on %s failed: %r", self.endpoint.url, exc)
                break
            self.clients_accepted += 1
            out.append((conn, addr))
        return out

    def close(self) -> None:
        try:
            self.sock.close()
        except OSError:
            pass


LinkCallback = Callable[[Link], None]


class LinkManager:
    """All links of one vehicle (see module docstring).

    ``on_open(link)`` runs when a link is created (UDP at start, TCP on accept),
    ``on_close(link)`` when a link is closed and removed.  ``log_dir`` None disables tlogs;
    otherwise each link writes ``sys<SYSID>_<link name>.tlog`` there.
    """

    def __init__(self, system_id: int, component_id: int = 1,
                 log_dir: str | Path | None = None, *, max_tcp_clients: int = 16,
                 max_tcp_out_bytes: int = 1 << 20, on_open: LinkCallback | None = None,
                 on_close: LinkCallback | None = None, tlog_flush_s: float = 1.0,
                 rx_rate_bytes_s: float = RX_RATE_BYTES_S, rx_burst_bytes: float = RX_BURST_BYTES,
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.system_id = int(system_id)
        self.component_id = int(component_id)
        self.log_dir = Path(log_dir) if log_dir is not None else None
        self.max_tcp_clients = int(max_tcp_clients)
        self.max_tcp_out_bytes = int(max_tcp_out_bytes)
        self.on_open = on_open
        self.on_close = on_close
        self.tlog_flush_s = float(tlog_flush_s)
        #: input budget of every TCP/UDP link (see module doc); rate 0 disables it
        self.rx_rate_bytes_s = float(rx_rate_bytes_s)
        self.rx_burst_bytes = float(rx_burst_bytes)
        self.clock = clock
        self._rx_tokens: dict[int, tuple[float, float, float]] = {}  # id(link) -> (tokens, wall s, sim s)
        self.servers: list[TcpServer] = []
        self._links: list[Link] = []
        self._names: set[str] = set()
        self._last_flush_s: float | None = None
        self.clients_refused = 0
        #: optional ``tap(link, message)`` called for every decoded message in arrival order,
        #: before the caller handles it (the fleet clock watches for its releases)
        self.on_message: Callable[[Link, Any], None] | None = None
        #: MAVLink 2 signing policy of every link (None: no signing; see :meth:`set_signing`)
        self.signing: Any = None
        #: optional sitl.logcap.LogCap of log_dir, checked at tlog flushes (open tlogs kept)
        self.log_cap: Any = None
        self._budget_seen: dict[int, int] = {}  # id(link) -> rx_throttled + rx_dropped reported
        self._last_budget_report_s: float | None = None

    # -- set-up ---------------------------------------------------------------------------
    def add_url(self, url: str) -> TcpServer | UdpLink:
        return self.add_endpoint(parse_url(url))

    def add_urls(self, urls: Iterable[str]) -> None:
        for url in urls:
            self.add_url(url)

    def add_endpoint(self, ep: Endpoint) -> TcpServer | UdpLink:
        if ep.kind == "tcpin":
            server = TcpServer(ep)
            self.servers.append(server)
            log.info("MAVLink TCP server on %s:%d", *server.address)
            return server
        name = self._unique_name(f"{ep.kind}{ep.port}")
        link = UdpLink(ep, name, self.system_id, self.component_id, self._tlog_for(name))
        self._add_link(link)
        log.info("MAVLink %s %s (local %s:%d)", ep.kind, ep.url, *link.local_address)
        return link

    def add_link(self, factory: Callable[[str, int, int, TlogWriter | None], Link],
                 base_name: str) -> Link:
        """Add a link that is not one of the URL kinds (e.g. the Zenoh link): ``factory(name,
        system_id, component_id, tlog)`` builds it under a unique name with this manager's
        identity and tlog; it is polled like the others (it needs a ``fileno()``)."""
        name = self._unique_name(base_name)
        link = factory(name, self.system_id, self.component_id, self._tlog_for(name))
        self._add_link(link)
        return link

    def _unique_name(self, base: str) -> str:
        name, k = base, 1
        while name in self._names:
            k += 1
            name = f"{base}-{k}"
        self._names.add(name)
        return name

    def _tlog_for(self, name: str) -> TlogWriter | None:
        if self.log_dir is None:
            return None
        try:
            return TlogWriter(self.log_dir / f"sys{self.system_id}_{name}.tlog")
        except OSError as exc:
            log.warning("cannot open tlog for link %s: %r", name, exc)
            return None

    def set_signing(self, policy: Any) -> None:
        """Apply ``policy`` (a :class:`autopilot.mavlink.signing.SigningPolicy`) to every
        link, present and future."""
        self.signing = policy
        for lk in self._links:
            lk.signing = policy
            policy.attach(lk)

    def _add_link(self, link: Link) -> None:
        if self.signing is not None:
            link.signing = self.signing
            self.signing.attach(link)
        self._links.append(link)
        if self.on_open is not None:
            self.on_open(link)

    # -- access ---------------------------------------------------------------------------
    @property
    def links(self) -> list[Link]:
        """Open links (a copy)."""
        return list(self._links)

    @property
    def active(self) -> list[Link]:
        """The open links (the live list: do not modify; links closed during a poll stay in
        it, flagged ``closed``, until the next reap)."""
        return self._links

    def __iter__(self):
        return iter(list(self._links))

    # -- I/O --------------------------------------------------------------------------------
    def poll(self, timeout_s: float, now_s: float) -> list[tuple[Link, Any]]:
        """One ``select`` (waiting up to ``timeout_s`` wall seconds for input), accept new TCP
        clients, read and parse every readable socket.  Returns (link, message) pairs in
        arrival order per link.  Closed links are removed (``on_close``)."""
        readers: list[Any] = [*self.servers, *self._links]
        writers = [lk for lk in self._links if lk.wants_write()]
        if not readers:
            return []
        try:
            r, w, _ = select.select(readers, writers, [], max(0.0, float(timeout_s)))
        except (OSError, ValueError):
            # a socket closed under us: drop closed links and try again next poll
            self._reap()
            return []
        for lk in w:
            lk.flush()
        out: list[tuple[Link, Any]] = []
        for obj in r:
            if isinstance(obj, TcpServer):
                self._accept(obj)
                continue
            link: Link = obj
            if link.closed:
                continue
            budgeted = self.rx_rate_bytes_s > 0 and isinstance(link, TcpLink | UdpLink)
            if budgeted:
                link.rx_allowance = self._refill(link, now_s)
            chunks = link.read_chunks()
            if budgeted:
                tokens, wall, sim = self._rx_tokens[id(link)]
                self._rx_tokens[id(link)] = (tokens - sum(len(c) for c in chunks), wall, sim)
            for chunk in chunks:
                for msg in link.parse(chunk, now_s):
                    out.append((link, msg))
        self._reap()
        tap = self.on_message
        if tap is not None:
            for link, msg in out:
                tap(link, msg)
        return out

    def _refill(self, link: Link, now_sim_s: float) -> int:
        """The link's token bucket after the time since its last read (the longer of wall and
        sim time: see the module doc); returns the bytes it may read."""
        now = self.clock()
        tokens, last, last_sim = self._rx_tokens.get(id(link), (self.rx_burst_bytes, now, now_sim_s))
        elapsed = max(now - last, now_sim_s - last_sim)
        tokens = min(self.rx_burst_bytes, tokens + max(0.0, elapsed) * self.rx_rate_bytes_s)
        self._rx_tokens[id(link)] = (tokens, now, now_sim_s)
        return int(tokens)

    def _accept(self, server: TcpServer) -> None:
        batch = server.accept_all()
        first = server.clients_accepted - len(batch) + 1  # the number of each client in turn
        for k, (conn, addr) in enumerate(batch):
            n_tcp = sum(1 for lk in self._links if isinstance(lk, TcpLink))
            if n_tcp >= self.max_tcp_clients:
                self.clients_refused += 1
                log.warning("TCP %s: refusing client %s (limit %d)", server.endpoint.url,
                            addr, self.max_tcp_clients)
                conn.close()
                continue
            name = self._unique_name(f"tcp{server.endpoint.port}-{first + k}")
            link = TcpLink(conn, addr, name, self.system_id, self.component_id,
                           self._tlog_for(name), self.max_tcp_out_bytes)
            log.info("TCP %s: client %s connected (link %s)", server.endpoint.url, addr, name)
            self._add_link(link)

    def _reap(self) -> None:
        if not any(lk.closed for lk in self._links):
            return
        keep = []
        for lk in self._links:
            if lk.closed:
                self._rx_tokens.pop(id(lk), None)
                self._budget_seen.pop(id(lk), None)
                if self.on_close is not None:
                    self.on_close(lk)
            else:
                keep.append(lk)
        self._links = keep

    def send(self, link: Link, msg: Any, now_s: float) -> bool:
        return link.send_message(msg, now_s)

    def broadcast(self, msg: Any, now_s: float) -> int:
        """Send ``msg`` on every link that can send; returns how many took it."""
        n = 0
        for lk in self._links:
            if lk.can_send and lk.send_message(msg, now_s):
                n += 1
        return n

    def flush(self, now_s: float) -> None:
        """Push queued TCP output; flush tlogs every ``tlog_flush_s`` of sim time; send the
        signing policy's reports (STATUSTEXT on every link)."""
        if self.signing is not None:
            for severity, text in self.signing.tick(now_s):
                self.broadcast(mavlink2.MAVLink_statustext_message(severity, text.encode()[:50]), now_s)
        self._report_budget(now_s)
        for lk in self._links:
            if lk.wants_write():
                lk.flush()
        last = self._last_flush_s
        if last is None or now_s - last >= self.tlog_flush_s or now_s < last:
            self._last_flush_s = now_s
            for lk in self._links:
                if lk.tlog is not None:
                    lk.tlog.flush()
            cap = self.log_cap
            if cap is not None:
                cap.keep = {str(lk.tlog.path.resolve()) for lk in self._links if lk.tlog is not None}
                cap.check(now_s)
        self._reap()

    def _report_budget(self, now_s: float) -> None:
        """A STATUSTEXT (warning, every link) naming the link that went most over its input
        budget since the last report, at most every BUDGET_REPORT_S of sim time."""
        last = self._last_budget_report_s
        if last is not None and 0.0 <= now_s - last < BUDGET_REPORT_S:
            return
        worst: tuple[Link, int] | None = None
        for lk in self._links:
            n = lk.rx_throttled + lk.rx_dropped
            new = n - self._budget_seen.get(id(lk), 0)
            self._budget_seen[id(lk)] = n
            if new > 0 and (worst is None or new > worst[1]):
                worst = (lk, new)
        if worst is None:
            return
        self._last_budget_report_s = now_s
        lk = worst[0]
        log.warning("link %s over its input budget: %d throttled polls, %d dropped datagrams in all",
                    lk.name, lk.rx_throttled, lk.rx_dropped)
        text = f"Link {lk.name} over its input budget"
        self.broadcast(mavlink2.MAVLink_statustext_message(4, text.encode()[:50]), now_s)  # WARNING

    def close(self) -> None:
        for lk in self._links:
            lk.flush()
            lk.close()
            if self.on_close is not None:
                self.on_close(lk)
        self._links = []
        for s in self.servers:
            s.close()
        self.servers = []
        if self.signing is not None:
            self.signing.close()
