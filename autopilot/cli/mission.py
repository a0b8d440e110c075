"""``xcell-mission``: upload, download or clear a vehicle's mission, geofence and rally points.

    xcell-mission upload FILE   [--connect URL] [--instance N] [--type T] [--timeout S] ...
    xcell-mission download FILE [--connect URL] [--instance N] [--type T] ...
    xcell-mission clear         [--connect URL] [--instance N] [--type T] ...
    xcell-mission run FILE      [--instance N] [--speedup S] [--seed K] [--scenario FILE]
                                [--connect URL] [--report DIR] [--timeout-sim S]

``run`` starts a SITL vehicle (or uses the one at ``--connect``), uploads FILE, flies it in
AUTO to the end and writes a report (:mod:`autopilot.harness.mission_run`; exit 0 completed,
1 not completed, 2 bad input).

FILE is a QGroundControl ``.plan`` (mission, geofence and rally points) or a ``QGC WPL 110``
waypoint file (one list; MAVProxy and Mission Planner write these), read and written by
:mod:`autopilot.mavlink.missionfiles`.  An upload checks the whole file first (the checks
the vehicle makes, :func:`autopilot.mavlink.mission.validate_plan`), so a bad file is refused
before anything is sent.  A download writes a ``.plan`` when FILE ends in ``.plan``, else a
``QGC WPL 110`` file.

``--type``: ``mission``, ``fence``, ``rally`` or ``all``.  Default: ``all`` for a ``.plan``
(every list of the plan is sent, empty ones included, so the vehicle ends up holding exactly
the plan), the file's own list for a waypoint file (inferred from its commands), ``mission``
for a waypoint download and for ``clear``.  A waypoint file holds one list, so ``all`` needs a
``.plan``.

Talks the MAVLink mission protocol (MISSION_COUNT / MISSION_REQUEST(_INT) / MISSION_ITEM_INT /
MISSION_ACK, MISSION_REQUEST_LIST, MISSION_CLEAR_ALL) with pymavlink, as system 255,
component 190 (MAV_COMP_ID_MISSIONPLANNER), to the vehicle at ``--connect`` (pymavlink URL:
``tcp:HOST:PORT``, ``udpin:HOST:PORT``/``udp:HOST:PORT`` or ``udpout:HOST:PORT``; default
``tcp:127.0.0.1:5760+10N`` for ``--instance N``).  The vehicle is the first autopilot heard
(HEARTBEAT), or ``--target-system``.  It sends no HEARTBEAT of its own: a short-lived tool
that a vehicle took for its ground station would trigger the GCS failsafe when it exits.

Every request is re-sent after ``--retry-interval`` seconds without an answer, at most
``--retries`` times; connecting (and hearing the vehicle) may take up to ``--timeout``
seconds (a vehicle that is still starting is waited for).

Exit status: 0 done; 2 bad arguments or a bad, missing or unwritable file (nothing was
sent); 3 no vehicle, timeout, lost connection, or the vehicle refused (the MISSION_ACK
result and the vehicle's STATUSTEXT are printed); 130 interrupted; 1 an internal error.
Errors are one line on stderr, never a traceback.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from autopilot.mavlink.mission import (
    FENCE,
    MISSION,
    MISSION_TYPE_NAMES,
    RALLY,
    MissionItem,
)
from autopilot.mavlink.missionfiles import (
    MissionFileError,
    MissionPlan,
    parse_plan,
    parse_wpl,
    save_plan,
    save_wpl,
)
from autopilot.mavlink.wire import MAV

PROG = "xcell-mission"
EXIT_OK = 0
EXIT_INTERNAL = 1
EXIT_USAGE = 2
EXIT_VEHICLE = 3
EXIT_INTERRUPTED = 130

SOURCE_SYSTEM = 255
SOURCE_COMPONENT = MAV.MAV_COMP_ID_MISSIONPLANNER
TCP_BASE_PORT = 5760

TYPE_BY_NAME = {"mission": MISSION, "fence": FENCE, "rally": RALLY}
ALL_TYPES = (MISSION, FENCE, RALLY)  # upload/download order (QGroundControl's)
URL_KINDS = ("tcp", "udp", "udpin", "udpout")

ACCEPTED = MAV.MAV_MISSION_ACCEPTED
_GCS_TYPES = frozenset({MAV.MAV_TYPE_GCS, MAV.MAV_TYPE_ONBOARD_CONTROLLER})


class UsageError(Exception):
    """Bad arguments or a bad file: exit status 2."""


class VehicleError(Exception):
    """No vehicle, a timeout, a lost link or a refusal by the vehicle: exit status 3."""


class MissionRejectedError(VehicleError):
    """The vehicle answered with a MISSION_ACK other than ACCEPTED."""

    def __init__(self, text: str, result: int) -> None:
        super().__init__(text)
        self.result = result


def result_name(result: int) -> str:
    """``MAV_MISSION_*`` name of a MAV_MISSION_RESULT value."""
    entry = MAV.enums["MAV_MISSION_RESULT"].get(int(result))
    return entry.name if entry is not None else f"result {int(result)}"


def default_url(instance: int) -> str:
    """The vehicle's TCP server of instance ``N``: ``tcp:127.0.0.1:5760+10N``."""
    return f"tcp:127.0.0.1:{TCP_BASE_PORT + 10 * int(instance)}"


def check_url(url: str) -> str:
    """``url`` if it is a network URL this tool supports, else :class:`UsageError`."""
    parts = url.split(":")
    if len(parts) != 3 or parts[0] not in URL_KINDS:
        raise UsageError(f"--connect {url!r}: expected KIND:HOST:PORT with KIND one of "
                         f"{', '.join(URL_KINDS)} (e.g. tcp:127.0.0.1:5760)")
    try:
        port = int(parts[2])
    except ValueError:
        raise UsageError(f"--connect {url!r}: port {parts[2]!r} is not a number") from None
    if not 0 < port < 65536:
        raise UsageError(f"--connect {url!r}: port {port} out of range")
    return url


# ------------------------------------------------------------------------------------------
# Connection
# ------------------------------------------------------------------------------------------


class _LinkClosedError(Exception):
    pass


def _raise_closed(*_args: Any) -> None:
    raise _LinkClosedError("the vehicle closed the connection")


def open_link(url: str, timeout_s: float, target_system: int | None = None) -> tuple[Any, Any]:
    """Connect to ``url`` and wait for a vehicle HEARTBEAT (optionally of ``target_system``),
    both within ``timeout_s`` wall seconds.  Returns (pymavlink connection, heartbeat).

    A refused TCP connection is retried until the deadline (the vehicle may be starting).
    Raises :class:`VehicleError`.
    """
    from pymavlink import mavutil

    deadline = time.monotonic() + timeout_s
    conn = None
    last_error = ""
    while conn is None:
        try:
            conn = mavutil.mavlink_connection(url, source_system=SOURCE_SYSTEM,
                                              source_component=SOURCE_COMPONENT, retries=0,
                                              autoreconnect=False)
        except OSError as exc:
            last_error = exc.strerror or str(exc)
            if not url.startswith("tcp:"):
                raise VehicleError(f"cannot open {url}: {last_error}") from None
            if time.monotonic() >= deadline:
                raise VehicleError(f"no vehicle at {url} within {timeout_s:g} s "
                                   f"({last_error.lower()})") from None
            time.sleep(min(0.2, max(0.0, deadline - time.monotonic())))
    # pymavlink prints and carries on when a TCP peer goes away; make it an error instead
    if hasattr(conn, "handle_eof"):
        conn.handle_eof = _raise_closed
        conn.handle_disconnect = _raise_closed
    try:
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                who = f"vehicle {target_system}" if target_system else "vehicle"
                raise VehicleError(f"connected to {url} but no {who} HEARTBEAT within "
                                   f"{timeout_s:g} s")
            hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=min(left, 0.5))
            if hb is None:
                continue
            if int(hb.type) in _GCS_TYPES or int(hb.autopilot) == MAV.MAV_AUTOPILOT_INVALID:
                continue
            if target_system and hb.get_srcSystem() != target_system:
                continue
            return conn, hb
    except _LinkClosedError as exc:
        conn.close()
        raise VehicleError(f"{url}: {exc}") from None
    except BaseException:
        conn.close()
        raise


# ------------------------------------------------------------------------------------------
# Mission protocol client
# ------------------------------------------------------------------------------------------


class MissionClient:
    """The GCS side of the MAVLink mission protocol over a pymavlink connection.

    ``target`` is the vehicle's (system, component).  Waits are wall time: each request is
    re-sent after ``retry_interval_s`` without an answer, ``retries`` times, then the
    operation fails with :class:`VehicleError`.  ``log`` receives progress lines.
    """

    def __init__(self, conn: Any, target: tuple[int, int], *, retry_interval_s: float = 1.0,
                 retries: int = 5, log: Callable[[str], None] | None = None) -> None:
        self.conn = conn
        self.target_system, self.target_component = int(target[0]), int(target[1])
        self.retry_interval_s = float(retry_interval_s)
        self.retries = int(retries)
        self.log = log or (lambda _text: None)
        self.statustexts: list[str] = []

    # -- receiving ------------------------------------------------------------------------
    def _recv(self, types: Sequence[str], timeout_s: float) -> Any:
        """The next message of ``types`` from the vehicle addressed to us (STATUSTEXTs are
        collected on the way), or None after ``timeout_s``."""
        wanted = set(types)
        end = time.monotonic() + timeout_s
        while True:
            left = end - time.monotonic()
            if left <= 0:
                return None
            try:
                m = self.conn.recv_match(type=[*wanted, "STATUSTEXT"], blocking=True,
                                         timeout=left)
            except _LinkClosedError as exc:
                raise VehicleError(str(exc)) from None
            if m is None:
                return None
            if m.get_srcSystem() != self.target_system:
                continue
            if m.get_type() == "STATUSTEXT":
                self.statustexts.append(str(m.text))
                if "STATUSTEXT" not in wanted:
                    continue
            tsys = getattr(m, "target_system", 0)
            if tsys not in (0, SOURCE_SYSTEM):
                continue
            return m

    def _send(self, msg: Any) -> None:
        try:
            self.conn.mav.send(msg)
        except _LinkClosedError as exc:
            raise VehicleError(str(exc)) from None
        except OSError as exc:
            raise VehicleError(f"send failed: {exc.strerror or exc}") from None

    def _rejected(self, what: str, ack: Any) -> MissionRejectedError:
        result = int(ack.type)
        # the vehicle says why in a STATUSTEXT sent right after its MISSION_ACK
        for _ in range(5):
            if self._recv(("STATUSTEXT",), 0.25) is None:
                break
        text = f"vehicle {self.target_system} refused the {what}: {result_name(result)}"
        if self.statustexts:
            text += f" ({'; '.join(self.statustexts[-3:])})"
        return MissionRejectedError(text, result)

    def _timeout(self, what: str) -> VehicleError:
        tries = self.retries + 1
        return VehicleError(f"timeout: no answer from vehicle {self.target_system} to the "
                            f"{what} after {tries} tries {self.retry_interval_s:g} s apart")

    # -- operations -----------------------------------------------------------------------
    def upload(self, mission_type: int, items: Sequence[MissionItem]) -> None:
        """Send ``items`` as the vehicle's ``mission_type`` list (MISSION_COUNT ..
        MISSION_ACK); raises :class:`VehicleError`."""
        name = MISSION_TYPE_NAMES[mission_type]
        what = f"{name} upload"
        count = len(items)
        mav = self.conn.mav
        ts, tc = self.target_system, self.target_component
        self.statustexts.clear()
        count_msg = mav.mission_count_encode(ts, tc, count, mission_type)
        self._send(count_msg)
        last_sent: Any = count_msg
        last_seq_sent = -1
        misses = 0
        while True:
            m = self._recv(("MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK"),
                           self.retry_interval_s)
            if m is None:
                misses += 1
                if misses > self.retries:
                    raise self._timeout(what)
                self._send(last_sent)  # the COUNT again, or the last item
                continue
            if int(getattr(m, "mission_type", MISSION)) != mission_type:
                continue
            if m.get_type() == "MISSION_ACK":
                if int(m.type) != ACCEPTED:
                    raise self._rejected(what, m)
                if count == 0 or last_seq_sent == count - 1:
                    return
                continue  # an ACCEPTED before the last item: not the end of this upload
            seq = int(m.seq)
            if not 0 <= seq < count:
                self._send(mav.mission_ack_encode(ts, tc, MAV.MAV_MISSION_INVALID_SEQUENCE,
                                                  mission_type))
                raise VehicleError(f"vehicle {ts} asked for {name} item {seq} of {count}")
            if seq > last_seq_sent:
                misses = 0
            item = items[seq]
            last_sent = mav.mission_item_int_encode(
                ts, tc, seq, item.frame, item.command, item.current, item.autocontinue,
                item.param1, item.param2, item.param3, item.param4, item.x, item.y, item.z,
                mission_type)
            self._send(last_sent)
            last_seq_sent = max(last_seq_sent, seq)

    def download(self, mission_type: int) -> list[MissionItem]:
        """The vehicle's ``mission_type`` list (MISSION_REQUEST_LIST, MISSION_REQUEST_INT per
        item, final MISSION_ACK); raises :class:`VehicleError`."""
        name = MISSION_TYPE_NAMES[mission_type]
        mav = self.conn.mav
        ts, tc = self.target_system, self.target_component
        self.statustexts.clear()
        count_reply = self._request(mav.mission_request_list_encode(ts, tc, mission_type),
                                    ("MISSION_COUNT", "MISSION_ACK"), mission_type,
                                    f"{name} download (MISSION_REQUEST_LIST)",
                                    lambda m: True)
        count = int(count_reply.count)
        items: list[MissionItem] = []
        for seq in range(count):
            m = self._request(mav.mission_request_int_encode(ts, tc, seq, mission_type),
                              ("MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_ACK"),
                              mission_type, f"{name} download (item {seq} of {count})",
                              lambda m, s=seq: int(m.seq) == s)
            items.append(MissionItem.from_message(m))
        self._send(mav.mission_ack_encode(ts, tc, ACCEPTED, mission_type))
        return items

    def clear(self, mission_type: int) -> None:
        """MISSION_CLEAR_ALL of ``mission_type`` (MAV_MISSION_TYPE_ALL for every list)."""
        mav = self.conn.mav
        ts, tc = self.target_system, self.target_component
        self.statustexts.clear()
        name = MISSION_TYPE_NAMES.get(mission_type, "all")
        self._request(mav.mission_clear_all_encode(ts, tc, mission_type), ("MISSION_ACK",),
                      mission_type, f"{name} clear", lambda m: True, ack_is_answer=True)

    def _request(self, msg: Any, types: Sequence[str], mission_type: int, what: str,
                 match: Callable[[Any], bool], ack_is_answer: bool = False) -> Any:
        """Send ``msg`` until a matching answer of ``types`` arrives; a MISSION_ACK other
        than ACCEPTED is a refusal."""
        self._send(msg)
        misses = 0
        while True:
            m = self._recv(types, self.retry_interval_s)
            if m is None:
                misses += 1
                if misses > self.retries:
                    raise self._timeout(what)
                self._send(msg)
                continue
            if int(getattr(m, "mission_type", MISSION)) != mission_type:
                continue
            if m.get_type() == "MISSION_ACK":
                if int(m.type) != ACCEPTED:
                    raise self._rejected(what, m)
                if ack_is_answer:
                    return m
                continue
            if match(m):
                return m


# ------------------------------------------------------------------------------------------
# Files
# ------------------------------------------------------------------------------------------


def _is_plan_path(path: str) -> bool:
    return Path(path).suffix.lower() == ".plan"


def read_plan_file(path: str, type_name: str | None) -> tuple[MissionPlan, tuple[int, ...]]:
    """The lists of ``path`` to upload and their types (see the module doc for ``--type``).
    Raises :class:`UsageError`."""
    try:
        with open(path, encoding="utf-8") as fh:
            text = fh.read()
    except FileNotFoundError:
        raise UsageError(f"{path}: file not found") from None
    except IsADirectoryError:
        raise UsageError(f"{path}: is a directory") from None
    except UnicodeDecodeError as exc:
        raise UsageError(f"{path}: not a text file ({exc.reason})") from None
    except OSError as exc:
        raise UsageError(f"{path}: {exc.strerror or exc}") from None
    try:
        if text.lstrip().startswith("{"):
            plan = parse_plan(text, path)
            if type_name in (None, "all"):
                return plan, ALL_TYPES
            return plan, (TYPE_BY_NAME[type_name],)
        if type_name == "all":
            raise UsageError(f"{path}: a QGC WPL file holds one list; --type all needs a "
                             ".plan file")
        forced = TYPE_BY_NAME[type_name] if type_name else None
        items = parse_wpl(text, path, mission_type=forced)
    except MissionFileError as exc:
        raise UsageError(str(exc)) from None
    mtype = items[0].mission_type if items else (forced if forced is not None else MISSION)
    plan = MissionPlan()
    plan.items(mtype).extend(items)
    return plan, (mtype,)


def download_types(path: str, type_name: str | None) -> tuple[int, ...]:
    if _is_plan_path(path):
        return ALL_TYPES if type_name in (None, "all") else (TYPE_BY_NAME[type_name],)
    if type_name == "all":
        raise UsageError(f"{path}: a QGC WPL file holds one list; use a .plan file for "
                         "--type all")
    return (TYPE_BY_NAME[type_name or "mission"],)


def write_plan_file(path: str, plan: MissionPlan, mission_type: int) -> None:
    """Save ``plan`` (a ``.plan``) or its ``mission_type`` list (QGC WPL 110)."""
    try:
        if _is_plan_path(path):
            save_plan(path, plan)
        else:
            save_wpl(path, plan.items(mission_type))
    except OSError as exc:
        raise UsageError(f"{path}: cannot write: {exc.strerror or exc}") from None


def describe(mission_type: int, items: Sequence[MissionItem]) -> str:
    n = len(items)
    if mission_type == MISSION and n == 1:
        return "1 item (home only)"
    if mission_type == MISSION and n:
        return f"{n} items (home + {n - 1})"
    return f"{n} item" + ("" if n == 1 else "s")


# ------------------------------------------------------------------------------------------
# Command line
# ------------------------------------------------------------------------------------------


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # no SystemExit from main(): a UsageError
        raise UsageError(message)


def build_parser() -> argparse.ArgumentParser:
    ap = _Parser(prog=PROG, description="Upload, download or clear a vehicle's mission, "
                 "geofence and rally points (.plan or QGC WPL 110 files).",
                 formatter_class=argparse.RawDescriptionHelpFormatter,
                 epilog="exit status: 0 done, 2 bad arguments or file, 3 no vehicle / timeout / "
                        "refused by the vehicle")
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--connect", metavar="URL",
                        help="pymavlink URL of the vehicle (default tcp:127.0.0.1:5760+10N)")
    common.add_argument("--instance", "-I", type=int, default=0, metavar="N",
                        help="vehicle instance for the default URL (default 0)")
    common.add_argument("--type", choices=("mission", "fence", "rally", "all"),
                        help="which list(s); default: see the description")
    common.add_argument("--target-system", type=int, metavar="SYSID",
                        help="talk to this system id (default: the first vehicle heard)")
    common.add_argument("--timeout", type=float, default=10.0, metavar="S",
                        help="seconds to connect and hear the vehicle (default 10)")
    common.add_argument("--retries", type=int, default=5,
                        help="re-sends of an unanswered request (default 5)")
    common.add_argument("--retry-interval", type=float, default=1.0, metavar="S",
                        help="seconds to wait for an answer before re-sending (default 1)")
    common.add_argument("--quiet", "-q", action="store_true", help="print errors only")
    sub = ap.add_subparsers(dest="command", metavar="{upload,download,clear,run}")
    sub.required = True
    for name, text in (("upload", "send FILE (.plan or QGC WPL 110) to the vehicle"),
                       ("download", "save the vehicle's lists to FILE (.plan or QGC WPL 110)")):
        p = sub.add_parser(name, parents=[common], help=text, description=text)
        p.add_argument("file", metavar="FILE")
    sub.add_parser("clear", parents=[common], help="clear the vehicle's list(s) "
                   "(default: the mission)", description="clear the vehicle's list(s) "
                   "(--type, default mission)")
    from autopilot.harness.mission_run import add_parser as add_run_parser

    add_run_parser(sub, [])
    return ap


def _check_args(args: argparse.Namespace) -> str:
    if not 0 <= args.instance <= 200:
        raise UsageError("--instance must be 0..200")
    for name in ("timeout", "retry_interval"):
        v = getattr(args, name)
        if not (math.isfinite(v) and v > 0):
            raise UsageError(f"--{name.replace('_', '-')} must be > 0")
    if args.retries < 0:
        raise UsageError("--retries must be >= 0")
    if args.target_system is not None and not 1 <= args.target_system <= 255:
        raise UsageError("--target-system must be 1..255")
    return check_url(args.connect) if args.connect else default_url(args.instance)


def run(args: argparse.Namespace, out: Callable[[str], None]) -> int:
    url = _check_args(args)
    plan: MissionPlan | None = None
    if args.command == "upload":
        plan, types = read_plan_file(args.file, args.type)
    elif args.command == "download":
        types = download_types(args.file, args.type)
        parent = Path(args.file).resolve().parent
        if not parent.is_dir():
            raise UsageError(f"{args.file}: directory {parent} does not exist")
    else:
        types = (MAV.MAV_MISSION_TYPE_ALL,) if args.type == "all" else \
            (TYPE_BY_NAME[args.type or "mission"],)
    conn, hb = open_link(url, args.timeout, args.target_system)
    try:
        sysid = hb.get_srcSystem()
        client = MissionClient(conn, (sysid, hb.get_srcComponent()),
                               retry_interval_s=args.retry_interval, retries=args.retries)
        if args.command == "upload":
            assert plan is not None
            for t in types:
                items = plan.items(t)
                client.upload(t, items)
                out(f"{MISSION_TYPE_NAMES[t]}: uploaded {describe(t, items)} to vehicle {sysid}")
        elif args.command == "download":
            got = MissionPlan()
            for t in types:
                got.items(t).extend(client.download(t))
                out(f"{MISSION_TYPE_NAMES[t]}: downloaded {describe(t, got.items(t))} "
                    f"from vehicle {sysid}")
            write_plan_file(args.file, got, types[0])
            out(f"saved {args.file}")
        else:
            for t in types:
                client.clear(t)
                out(f"{MISSION_TYPE_NAMES.get(t, 'all lists')}: cleared on vehicle {sysid}")
    finally:
        conn.close()
    return EXIT_OK


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``xcell-mission``; returns the exit status (module doc)."""
    def err(text: str) -> None:
        print(f"{PROG}: {text}", file=sys.stderr, flush=True)

    try:
        ap = build_parser()
        try:
            args = ap.parse_args(argv)
        except SystemExit as exc:  # --help
            return int(exc.code or 0) if isinstance(exc.code, int) else EXIT_USAGE
        quiet = args.quiet
        if args.command == "run":
            from autopilot.harness.mission_run import main_run

            return main_run(args)

        def out(text: str) -> None:
            if not quiet:
                print(text, flush=True)

        return run(args, out)
    except UsageError as exc:
        err(str(exc))
        return EXIT_USAGE
    except VehicleError as exc:
        err(str(exc))
        return EXIT_VEHICLE
    except KeyboardInterrupt:
        err("interrupted")
        return EXIT_INTERRUPTED
    except Exception as exc:  # never a traceback
        err(f"internal error: {type(exc).__name__}: {exc}")
        return EXIT_INTERNAL


if __name__ == "__main__":
    sys.exit(main())
