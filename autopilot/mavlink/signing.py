"""MAVLink 2 signing policy of one vehicle: the key, its persistence, what is accepted unsigned.

The cryptography is pymavlink's own (``MAVLink.signing``: ``secret_key``, ``link_id``,
``timestamp``, ``sign_outgoing``, ``allow_unsigned_callback``, its per-stream replay check);
this module decides how it is configured on every :class:`autopilot.mavlink.links.Link`:

* **No key** (the default): nothing is signed, everything is accepted.
* **SETUP_SIGNING** addressed to this system sets the key on every link at once (MAVProxy's
  ``signing setup KEY`` sends sha256(KEY)); an all-zero key with a zero timestamp removes it.
  While a key is set, SETUP_SIGNING is only obeyed when it arrives correctly signed with that
  key (changing or removing the key needs the key). The key and the signing timestamp are
  saved in ``<state dir>/instance-N/signing.json`` with the parameters' atomic writes
  (:mod:`autopilot.mavlink.persist`, a 0600 temp file renamed over the old one).
* **With a key**: every outgoing frame is signed (link id = the link's number), the signing
  timestamp never goes backwards (at least the stored one, at least the wall clock in 10 us
  units since 2015-01-01, as the MAVLink spec asks). Incoming frames are checked by pymavlink:
  a bad signature or an old timestamp (replay; the per-stream table is shared by all links and
  saved with the key, so a frame replayed on another link or after a restart is refused too)
  is rejected, and so is an unsigned frame unless it is one of :data:`ALWAYS_UNSIGNED` or,
  with ``XC_SIGN_TLM_OPEN`` = 1, one of the read-only requests :data:`READ_ONLY_UNSIGNED` —
  so commands, parameter writes, mission writes, mode changes, setpoints are never accepted
  unsigned. ``XC_SIGN_REQUIRE`` = 0 relaxes this to links on which a correctly signed frame
  has arrived. ``XC_SIGN_TLM_OPEN`` = 0 also stops all output to links that have not sent a
  correctly signed frame.
* Rejections are counted per reason (``unsigned``, ``bad_signature``, ``replay``) and reported
  in a STATUSTEXT at most every :data:`REPORT_INTERVAL_S` of sim time.

A forged frame with a future timestamp would, in pymavlink, raise the stream's timestamp before
the signature is compared (and so lock the real sender out); the policy undoes that for every
frame it finds wrongly signed.
"""

from __future__ import annotations

import hashlib
import logging
import struct
import time
import weakref
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from autopilot.mavlink import persist

log = logging.getLogger(__name__)

KEY_FILE_NAME = "signing.json"
KEY_FILE_FORMAT = "xcell-signing"
KEY_FILE_VERSION = 1
KEY_BYTES = 32
#: Unix time of 2015-01-01T00:00:00Z, the origin of MAVLink signing timestamps
SIGNING_EPOCH_UNIX_S = 1420070400
REPORT_INTERVAL_S = 5.0
SAVE_INTERVAL_S = 30.0
MAX_SAVED_STREAMS = 256
INVALID_SIGNATURE = "Invalid signature"  # pymavlink's BAD_DATA reason

M = mavlink2
#: accepted unsigned whatever the parameters (radio modems cannot sign; MAVProxy does the same)
ALWAYS_UNSIGNED = frozenset({M.MAVLINK_MSG_ID_RADIO_STATUS, M.MAVLINK_MSG_ID_RADIO})
#: accepted unsigned with XC_SIGN_TLM_OPEN = 1: requests that read and change nothing on board
#: (streams are per link: REQUEST_DATA_STREAM changes only the requester's own link)
READ_ONLY_UNSIGNED = frozenset({
    M.MAVLINK_MSG_ID_PARAM_REQUEST_LIST, M.MAVLINK_MSG_ID_PARAM_REQUEST_READ,
    M.MAVLINK_MSG_ID_MISSION_REQUEST_LIST, M.MAVLINK_MSG_ID_MISSION_REQUEST_INT,
    M.MAVLINK_MSG_ID_MISSION_REQUEST, M.MAVLINK_MSG_ID_MISSION_ACK,
    M.MAVLINK_MSG_ID_REQUEST_DATA_STREAM,
})

_SIG_TS = struct.Struct("<IH")


# -- pure helpers -----------------------------------------------------------------------------
def wall_timestamp(unix_s: float) -> int:
    """MAVLink signing timestamp (10 us units since 2015-01-01 UTC) of Unix time ``unix_s``."""
    return max(0, int((unix_s - SIGNING_EPOCH_UNIX_S) * 100_000))


def passphrase_key(passphrase: str) -> bytes:
    """The 32-byte key MAVProxy derives from a passphrase (``signing setup PASSPHRASE``)."""
    return hashlib.sha256(passphrase.encode("utf-8")).digest()


@dataclass(frozen=True)
class FrameInfo:
    """Header and signature fields of one raw MAVLink frame (``signed`` False: no block)."""

    msg_id: int
    src_system: int
    src_component: int
    signed: bool
    link_id: int = 0
    timestamp: int = 0


def frame_info(frame: bytes | bytearray) -> FrameInfo | None:
    """Parse the header (and signature block) of a raw frame; None if it is not MAVLink 2."""
    if len(frame) < 12 or frame[0] != 0xFD:
        return None
    msg_id = frame[7] | (frame[8] << 8) | (frame[9] << 16)
    signed = bool(frame[2] & 0x01) and len(frame) >= 10 + frame[1] + 2 + 13
    if not signed:
        return FrameInfo(msg_id, frame[5], frame[6], False)
    tlow, thigh = _SIG_TS.unpack(bytes(frame[-12:-6]))
    return FrameInfo(msg_id, frame[5], frame[6], True, frame[-13], tlow + (thigh << 32))


def signature_matches(key: bytes, frame: bytes | bytearray) -> bool:
    """True when the 6-byte signature of ``frame`` is sha256(key + frame[:-6])[:6]."""
    return hashlib.sha256(bytes(key) + bytes(frame[:-6])).digest()[:6] == bytes(frame[-6:])


def message_name(msg_id: int) -> str:
    cls = mavlink2.mavlink_map.get(msg_id)
    return cls.msgname if cls is not None else f"id {msg_id}"


# -- persistence ------------------------------------------------------------------------------
@dataclass
class SigningState:
    """What ``signing.json`` holds: the key (None: signing off), the last timestamp, the
    per-stream replay table ``(link id, system, component) -> timestamp``."""

    key: bytes | None = None
    timestamp: int = 0
    streams: dict[tuple[int, int, int], int] = field(default_factory=dict)


def save_state(path: str | Path, state: SigningState) -> None:
    """Write ``state`` to ``path`` atomically (temp file, fsync, rename, dir fsync)."""
    newest = sorted(state.streams.items(), key=lambda kv: kv[1])[-MAX_SAVED_STREAMS:]
    persist.atomic_write_json(path, {
        "format": KEY_FILE_FORMAT, "version": KEY_FILE_VERSION,
        "secret_key_hex": state.key.hex() if state.key is not None else None,
        "timestamp": int(state.timestamp),
        "streams": [[lk, s, c, int(ts)] for (lk, s, c), ts in newest]})


def load_state(path: str | Path) -> tuple[SigningState, str]:
    """(state, status) from ``path``; status "ok", "missing" or "corrupt" (the file is moved
    aside as ``signing.json.corrupt-N`` and signing starts off, with a warning)."""
    res = persist.read_json_or_quarantine(path, "signing key file")
    if res.status != "ok":
        return SigningState(), res.status
    problem, state = _parse_state(res.data)
    if problem is not None:
        persist.report_corrupt(path, "signing key file", problem)
        return SigningState(), "corrupt"
    return state, "ok"


def _parse_state(data: Any) -> tuple[str | None, SigningState]:
    if not isinstance(data, dict) or data.get("format") != KEY_FILE_FORMAT:
        return "not an xcell-signing file", SigningState()
    if data.get("version") != KEY_FILE_VERSION:
        return f"unsupported version {data.get('version')!r}", SigningState()
    key_hex = data.get("secret_key_hex")
    key = None
    if key_hex is not None:
        try:
            key = bytes.fromhex(key_hex)
        except (TypeError, ValueError):
            return "secret_key_hex is not hex", SigningState()
        if len(key) != KEY_BYTES:
            return f"key of {len(key)} bytes (need {KEY_BYTES})", SigningState()
    ts = data.get("timestamp", 0)
    if not isinstance(ts, int) or isinstance(ts, bool) or ts < 0:
        return "timestamp is not a non-negative integer", SigningState()
    streams = {}
    for row in data.get("streams", []):
        if (not isinstance(row, list) or len(row) != 4
                or not all(isinstance(v, int) and not isinstance(v, bool) for v in row)):
            return f"bad stream entry {row!r}", SigningState()
        streams[(row[0], row[1], row[2])] = row[3]
    return None, SigningState(key, ts, streams)


# -- the policy -------------------------------------------------------------------------------
class SigningPolicy:
    """Signing of every link of one vehicle (see the module docstring).

    ``path``: the key file; ``params``: an object with ``get(name)`` and ``in`` (the
    ParamRegistry; None: both parameters at their defaults); ``clock``: wall seconds (Unix),
    only used to keep the signing timestamp near real time.
    """

    def __init__(self, path: str | Path | None, system_id: int, params: Any = None,
                 clock: Callable[[], float] = time.time) -> None:
        self.path = Path(path) if path is not None else None
        self.system_id = int(system_id)
        self.params = params
        self.clock = clock
        state, self.load_status = load_state(self.path) if self.path is not None \
            else (SigningState(), "missing")
        self.key: bytes | None = state.key
        self._timestamp = max(state.timestamp, wall_timestamp(clock()))
        #: shared replay table of every link's parser: (link id, sys, comp) -> last timestamp
        self.streams: dict[tuple[int, int, int], int] = dict(state.streams)
        self._good_ts: dict[tuple[int, int, int], int] = dict(state.streams)
        self._links: weakref.WeakSet = weakref.WeakSet()
        self._next_link_id = 0
        self._badsig_seen: dict[int, int] = {}
        self.rejected = {"unsigned": 0, "bad_signature": 0, "replay": 0}
        self.setups_accepted = 0
        self.setups_refused = 0
        self._pending: dict[tuple[str, str, str], int] = {}
        self._texts: list[tuple[int, str]] = []
        self._last_report_s: float | None = None
        self._last_save_s: float | None = None
        self._saved_ts = state.timestamp
        if self.load_status == "corrupt":
            self._texts.append((M.MAV_SEVERITY_WARNING, "Signing key file corrupt: signing off"))

    # -- parameters -----------------------------------------------------------------------
    def _param(self, name: str, default: int) -> int:
        p = self.params
        try:
            return int(p.get(name)) if p is not None and name in p else default
        except Exception:  # noqa: BLE001 - a broken registry must not open or lock the links
            return default

    @property
    def require_all(self) -> bool:
        return self._param("XC_SIGN_REQUIRE", 1) != 0

    @property
    def telemetry_open(self) -> bool:
        return self._param("XC_SIGN_TLM_OPEN", 1) != 0

    @property
    def active(self) -> bool:
        """True while a key is set."""
        return self.key is not None

    # -- links ----------------------------------------------------------------------------
    def attach(self, link: Any) -> None:
        """Configure ``link`` (a Link: ``parser``, ``encoder``) for the current key."""
        if link not in self._links:
            self._links.add(link)
            link.signing_link_id = self._next_link_id & 0xFF
            self._next_link_id += 1
        self.configure_parser(link)
        enc = link.encoder.signing
        enc.link_id = link.signing_link_id
        enc.secret_key = self.key
        enc.sign_outgoing = self.key is not None
        enc.timestamp = max(enc.timestamp, self.timestamp())

    def configure_parser(self, link: Any) -> None:
        """(Re)configure ``link.parser`` (also after the link replaced a broken parser)."""
        sig = link.parser.signing
        sig.secret_key = self.key
        sig.stream_timestamps = self.streams
        sig.timestamp = max(sig.timestamp, self._timestamp)
        sig.sign_outgoing = False
        if self.key is None:
            sig.allow_unsigned_callback = None
        else:
            ref = weakref.ref(link)
            sig.allow_unsigned_callback = lambda mav, msg_id: self._allow(ref(), mav, msg_id)
        self._badsig_seen[id(link)] = sig.badsig_count

    def detach(self, link: Any) -> None:
        self._links.discard(link)
        self._badsig_seen.pop(id(link), None)

    def link_signed(self, link: Any) -> bool:
        """True once a correctly signed frame has arrived on ``link`` (with the current key)."""
        return self.key is not None and link.parser.signing.goodsig_count > 0

    def link_enforced(self, link: Any) -> bool:
        return self.key is not None and (self.require_all or self.link_signed(link))

    def _allow(self, link: Any, mav: Any, msg_id: int) -> bool:
        """pymavlink's allow_unsigned_callback: also called for frames whose signature failed
        (the parser's badsig count just went up) — those are never accepted."""
        sig = mav.signing
        seen = self._badsig_seen.get(id(link), 0) if link is not None else 0
        if sig.badsig_count != seen:
            self._badsig_seen[id(link)] = sig.badsig_count
            return False
        if msg_id in ALWAYS_UNSIGNED:
            return True
        if link is not None and not self.link_enforced(link):
            return True
        return self.telemetry_open and msg_id in READ_ONLY_UNSIGNED

    def may_send(self, link: Any) -> bool:
        """False when ``link`` is an unsigned listener and XC_SIGN_TLM_OPEN = 0."""
        if self.key is None or self.telemetry_open:
            return True
        return self.link_signed(link) or not self.link_enforced(link)

    # -- incoming -------------------------------------------------------------------------
    def screen(self, link: Any, msg: Any, now_s: float) -> bool:
        """Look at an accepted message before anyone handles it. Returns True when it was
        consumed (SETUP_SIGNING)."""
        if self.key is not None and msg.get_signed():
            info = frame_info(msg.get_msgbuf())
            if info is not None and info.signed:
                self._good_ts[(info.link_id, info.src_system, info.src_component)] = info.timestamp
        if msg.get_type() != "SETUP_SIGNING":
            return False
        self._setup(link, msg, now_s)
        return True

    def reject(self, link: Any, bad: Any, now_s: float) -> str:
        """Account for a frame pymavlink refused with "Invalid signature"; returns the reason
        ("unsigned", "bad_signature" or "replay")."""
        frame = bytes(getattr(bad, "data", b"") or b"")
        info = frame_info(frame)
        if info is None or not info.signed:
            reason = "unsigned"
        elif self.key is not None and signature_matches(self.key, frame):
            reason = "replay"
        else:
            reason = "bad_signature"
            if info is not None:  # undo pymavlink's timestamp update from a forged frame
                key = (info.link_id, info.src_system, info.src_component)
                good = self._good_ts.get(key)
                if good is None:
                    self.streams.pop(key, None)
                else:
                    self.streams[key] = good
        self.rejected[reason] += 1
        name = message_name(info.msg_id) if info is not None else "frame"
        k = (reason, name, link.name)
        self._pending[k] = self._pending.get(k, 0) + 1
        return reason

    def _setup(self, link: Any, msg: Any, now_s: float) -> None:
        if int(getattr(msg, "target_system", -1)) != self.system_id:
            return
        key = bytes(bytearray(msg.secret_key))
        ts = int(msg.initial_timestamp)
        if self.key is not None and not msg.get_signed():
            self.setups_refused += 1  # only reachable on a relaxed link (XC_SIGN_REQUIRE 0)
            self._texts.append((M.MAV_SEVERITY_WARNING, "Signing: unsigned SETUP_SIGNING refused"))
            return
        if len(key) != KEY_BYTES or (not any(key) and ts != 0):
            self.setups_refused += 1
            self._texts.append((M.MAV_SEVERITY_WARNING, "Signing: invalid SETUP_SIGNING refused"))
            return
        self.setups_accepted += 1
        self._timestamp = max(self.timestamp(), ts)
        new_key = key if any(key) else None
        if new_key != self.key:
            self.streams.clear()
            self._good_ts.clear()
        self.key = new_key
        for lk in list(self._links):
            lk.parser.signing.goodsig_count = 0
            self.attach(lk)
        self._save()
        self._texts.append((M.MAV_SEVERITY_NOTICE,
                            "Signing key set" if new_key is not None else "Signing disabled"))
        log.info("signing %s via %s", "key set" if new_key else "disabled", link.name)

    # -- time, persistence, reports ---------------------------------------------------------
    def timestamp(self) -> int:
        """The signing timestamp now: never below any link's or the wall clock."""
        ts = max(self._timestamp, wall_timestamp(self.clock()))
        for lk in list(self._links):
            ts = max(ts, lk.encoder.signing.timestamp, lk.parser.signing.timestamp)
        self._timestamp = ts
        return ts

    def tick(self, now_s: float) -> list[tuple[int, str]]:
        """Keep outgoing timestamps at least at the wall clock, save the timestamp every
        :data:`SAVE_INTERVAL_S` of sim time, and return the STATUSTEXTs due (severity, text)."""
        if self.key is not None:
            wall = wall_timestamp(self.clock())
            for lk in list(self._links):
                enc = lk.encoder.signing
                if enc.timestamp < wall:
                    enc.timestamp = wall
            last = self._last_save_s
            if last is None or now_s < last or now_s - last >= SAVE_INTERVAL_S:
                self._last_save_s = now_s
                if self.timestamp() > self._saved_ts:
                    self._save()
        texts, self._texts = self._texts, []
        last = self._last_report_s
        if self._pending and (last is None or now_s < last or now_s - last >= REPORT_INTERVAL_S):
            self._last_report_s = now_s
            (reason, name, link_name), n = max(self._pending.items(), key=lambda kv: kv[1])
            total = sum(self._pending.values())
            self._pending.clear()
            what = {"unsigned": "unsigned", "bad_signature": "bad sig", "replay": "replayed"}[reason]
            texts.append((M.MAV_SEVERITY_WARNING, f"Signing: {total} rejected, {what} {name}"[:50]))
            log.warning("signing: %d frames rejected since the last report (most: %d %s %s on %s)",
                        total, n, reason, name, link_name)
        return texts

    def _save(self) -> None:
        if self.path is None:
            return
        ts = self.timestamp()
        try:
            save_state(self.path, SigningState(self.key, ts, self.streams))
            self._saved_ts = ts
        except OSError as exc:
            log.error("cannot save the signing key file %s: %s", self.path, exc)
            self._texts.append((M.MAV_SEVERITY_ERROR, "Signing: cannot save key file"))

    def close(self) -> None:
        """Save the latest timestamp (a clean stop)."""
        if self.key is not None or self._saved_ts:
            self._save()

    def counters(self) -> dict[str, int]:
        return {**{f"sign_rejected_{k}": v for k, v in self.rejected.items()},
                "sign_setups_accepted": self.setups_accepted,
                "sign_setups_refused": self.setups_refused}


def attach_to_gcs(gcs: Any, state_dir: str | Path) -> SigningPolicy:
    """Give the links of ``gcs`` (a GcsServer) the signing policy of the key file in
    ``state_dir`` (the instance's directory) with the GCS's parameter registry."""
    policy = SigningPolicy(Path(state_dir) / KEY_FILE_NAME, gcs.system_id, gcs.params.registry)
    gcs.links.set_signing(policy)
    return policy
