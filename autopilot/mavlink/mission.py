"""MAVLink mission microservice (mission, geofence, rally): data model, store, protocol core.

Pieces
------
* :class:`MissionItem` - frozen plain data, the fields of MISSION_ITEM_INT.  ``x``/``y`` are
  the int32 fields: latitude/longitude in degE7 for commands with a location, raw integers
  otherwise.  Float fields (param1-4, z) are held at float32 precision (what the wire
  carries), NaN normalised, so items read back from a vehicle compare equal to the ones sent.
* :func:`validate_item` / :func:`validate_plan` - what this vehicle accepts, as
  MAV_MISSION_RESULT codes with a reason.
* :class:`MissionStore` - the committed mission, fence and rally lists, home, current item,
  change listeners.  The AUTO mode reads it; only a completed, validated upload replaces a
  list (``commit`` is all-or-nothing).
* :class:`MissionService` - the protocol core: ``handle(msg, now_s)`` and ``tick(now_s)``
  return the pymavlink messages to send.  Replies to a request are addressed to the
  requester (target_system/target_component = the sender of the request), so the shell can
  route them to the link the requester was heard on.  MISSION_CURRENT and STATUSTEXT are
  broadcast.
* :class:`MissionStorage` - imperative shell: one JSON file per mission type, atomic writes,
  restore on start, corrupt files moved aside.

Protocol choices (ArduPilot profile, checked against ArduPilot, MAVProxy, QGC and MAVSDK)
---------------------------------------------------------------------------------------
* **Home at seq 0** of MAV_MISSION_TYPE_MISSION, as ArduPilot: QGroundControl's ArduPilot
  plugin uploads its planned home as item 0 and shows item 0 of a download as home;
  MAVProxy's ``wp load`` uploads line 0 of a ``QGC WPL 110`` file as item 0 and ``wp list``
  shows it as home; MAVSDK's mission_raw inserts the .plan home at 0 for ArduPilot.  The
  uploaded item 0 is stored (any command accepted, not validated, not executed); a
  download returns the vehicle's current home (``MissionStore.set_home``) at seq 0, or the
  stored item 0 while no home is known.  The mission executes from seq 1; DO_JUMP targets
  are seq numbers in this numbering.  A cleared mission reports count 1 (home) once home is
  known, 0 before.  FENCE and RALLY lists have no home slot and start at seq 0.
* **Upload requests**: ArduPilot requests items with the legacy MISSION_REQUEST and accepts
  MISSION_ITEM or MISSION_ITEM_INT in reply; MAVProxy's ``wp`` module answers *only*
  MISSION_REQUEST during an upload (it ignores MISSION_REQUEST_INT) and replies with
  MISSION_ITEM_INT; QGC and MAVSDK answer both (MAVSDK NACKs MISSION_REQUEST with
  MAV_MISSION_UNSUPPORTED unless the vehicle is ArduPilot).  So the first request for an
  item uses ``upload_request`` ("legacy" by default), retries alternate between the two
  request messages, the kind that got the last reply becomes the default, and a
  MAV_MISSION_UNSUPPORTED NACK of a legacy request switches to MISSION_REQUEST_INT at once.
  Replies of both kinds are accepted.
* **Download**: MISSION_REQUEST_INT is answered with MISSION_ITEM_INT; the legacy
  MISSION_REQUEST is answered with MISSION_ITEM (float degrees), as ArduPilot does (set
  ``legacy_request_reply="item_int"`` for the MAVLink spec's newer advice).  MAVProxy
  downloads with MISSION_REQUEST_INT by default and accepts either reply.
* **Coordinates**: MISSION_ITEM_INT x/y are taken as degE7 for commands with a location
  whatever the frame (GLOBAL or GLOBAL_INT), as ArduPilot and QGC do; the frame is stored
  as received.  Terrain and local frames are refused (MAV_MISSION_UNSUPPORTED_FRAME); for
  commands without a location the frame is not checked (clients send 0, 2 or 3).
* **Errors**: a wrong-sequence item ahead of the expected one, an unsupported command, bad
  frame, out-of-range coordinate or parameter, a count over the limit, a client NACK or a
  timeout ends the upload with the MISSION_ACK result (and a STATUSTEXT saying why); the
  staging buffer is dropped and the stored list is untouched.  A duplicate of an item
  already received (a retry race) is dropped silently, as the spec asks.
* **Timeouts**: a request unanswered for ``retry_interval_s`` is re-sent, ``max_retries``
  times, then the upload is cancelled with MAV_MISSION_OPERATION_CANCELLED (ArduPilot waits
  8 s).  Times are whatever clock the caller passes (sim seconds).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any, NamedTuple

from autopilot.mavlink import persist
from autopilot.mavlink.wire import (
    MAV,
    StatusTexter,
    addressed_to,
    float32,
    new_mav,
    source_of,
)

log = logging.getLogger(__name__)

MISSION = MAV.MAV_MISSION_TYPE_MISSION
FENCE = MAV.MAV_MISSION_TYPE_FENCE
RALLY = MAV.MAV_MISSION_TYPE_RALLY
ALL_TYPES = MAV.MAV_MISSION_TYPE_ALL
MISSION_TYPES = (MISSION, FENCE, RALLY)
MISSION_TYPE_NAMES = {MISSION: "mission", FENCE: "fence", RALLY: "rally"}

# MAV_MISSION_RESULT
ACCEPTED = MAV.MAV_MISSION_ACCEPTED
ERROR = MAV.MAV_MISSION_ERROR
UNSUPPORTED_FRAME = MAV.MAV_MISSION_UNSUPPORTED_FRAME
UNSUPPORTED = MAV.MAV_MISSION_UNSUPPORTED
NO_SPACE = MAV.MAV_MISSION_NO_SPACE
INVALID = MAV.MAV_MISSION_INVALID
INVALID_PARAM1 = MAV.MAV_MISSION_INVALID_PARAM1
INVALID_PARAM2 = MAV.MAV_MISSION_INVALID_PARAM2
INVALID_PARAM3 = MAV.MAV_MISSION_INVALID_PARAM3
INVALID_PARAM4 = MAV.MAV_MISSION_INVALID_PARAM4
INVALID_PARAM5_X = MAV.MAV_MISSION_INVALID_PARAM5_X
INVALID_PARAM6_Y = MAV.MAV_MISSION_INVALID_PARAM6_Y
INVALID_PARAM7 = MAV.MAV_MISSION_INVALID_PARAM7
INVALID_SEQUENCE = MAV.MAV_MISSION_INVALID_SEQUENCE
DENIED = MAV.MAV_MISSION_DENIED
OPERATION_CANCELLED = MAV.MAV_MISSION_OPERATION_CANCELLED

# frames
FRAME_GLOBAL = MAV.MAV_FRAME_GLOBAL
FRAME_MISSION = MAV.MAV_FRAME_MISSION
FRAME_GLOBAL_RELATIVE_ALT = MAV.MAV_FRAME_GLOBAL_RELATIVE_ALT
FRAME_GLOBAL_INT = MAV.MAV_FRAME_GLOBAL_INT
FRAME_GLOBAL_RELATIVE_ALT_INT = MAV.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
#: Frames accepted for commands with a location (no terrain database, no local frames).
LOCATION_FRAMES = frozenset({FRAME_GLOBAL, FRAME_GLOBAL_RELATIVE_ALT, FRAME_GLOBAL_INT,
                             FRAME_GLOBAL_RELATIVE_ALT_INT})
RELATIVE_ALT_FRAMES = frozenset({FRAME_GLOBAL_RELATIVE_ALT, FRAME_GLOBAL_RELATIVE_ALT_INT})

# commands
NAV_WAYPOINT = MAV.MAV_CMD_NAV_WAYPOINT
NAV_LOITER_UNLIM = MAV.MAV_CMD_NAV_LOITER_UNLIM
NAV_LOITER_TURNS = MAV.MAV_CMD_NAV_LOITER_TURNS
NAV_LOITER_TIME = MAV.MAV_CMD_NAV_LOITER_TIME
NAV_RETURN_TO_LAUNCH = MAV.MAV_CMD_NAV_RETURN_TO_LAUNCH
NAV_LAND = MAV.MAV_CMD_NAV_LAND
NAV_TAKEOFF = MAV.MAV_CMD_NAV_TAKEOFF
DO_CHANGE_SPEED = MAV.MAV_CMD_DO_CHANGE_SPEED
DO_JUMP = MAV.MAV_CMD_DO_JUMP
DO_SET_HOME = MAV.MAV_CMD_DO_SET_HOME
CONDITION_DELAY = MAV.MAV_CMD_CONDITION_DELAY
CONDITION_YAW = MAV.MAV_CMD_CONDITION_YAW
FENCE_RETURN_POINT = MAV.MAV_CMD_NAV_FENCE_RETURN_POINT
FENCE_POLYGON_INCLUSION = MAV.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
FENCE_POLYGON_EXCLUSION = MAV.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION
FENCE_CIRCLE_INCLUSION = MAV.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION
FENCE_CIRCLE_EXCLUSION = MAV.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION
RALLY_POINT = MAV.MAV_CMD_NAV_RALLY_POINT

#: command -> (mission type it belongs to, has a location in x/y/z)
SUPPORTED_COMMANDS: dict[int, tuple[int, bool]] = {
    NAV_WAYPOINT: (MISSION, True),
    NAV_TAKEOFF: (MISSION, True),
    NAV_LAND: (MISSION, True),
    NAV_RETURN_TO_LAUNCH: (MISSION, False),
    NAV_LOITER_TIME: (MISSION, True),
    NAV_LOITER_TURNS: (MISSION, True),
    NAV_LOITER_UNLIM: (MISSION, True),
    DO_CHANGE_SPEED: (MISSION, False),
    DO_JUMP: (MISSION, False),
    DO_SET_HOME: (MISSION, True),
    CONDITION_DELAY: (MISSION, False),
    CONDITION_YAW: (MISSION, False),
    FENCE_POLYGON_INCLUSION: (FENCE, True),
    FENCE_POLYGON_EXCLUSION: (FENCE, True),
    FENCE_CIRCLE_INCLUSION: (FENCE, True),
    FENCE_CIRCLE_EXCLUSION: (FENCE, True),
    FENCE_RETURN_POINT: (FENCE, True),
    RALLY_POINT: (RALLY, True),
}
FENCE_POLYGON_COMMANDS = frozenset({FENCE_POLYGON_INCLUSION, FENCE_POLYGON_EXCLUSION})
FENCE_CIRCLE_COMMANDS = frozenset({FENCE_CIRCLE_INCLUSION, FENCE_CIRCLE_EXCLUSION})

#: Default maximum list lengths (MISSION includes the home slot).
DEFAULT_MAX_ITEMS: dict[int, int] = {MISSION: 1000, FENCE: 250, RALLY: 50}

MISSION_STATE_NO_MISSION = MAV.MISSION_STATE_NO_MISSION
MISSION_STATE_NOT_STARTED = MAV.MISSION_STATE_NOT_STARTED
UINT16_MAX = 65535

_INT32_MIN, _INT32_MAX = -(2**31), 2**31 - 1
_MAX_ABS_ALT_M = 50000.0
_FLOAT_FIELDS = ("param1", "param2", "param3", "param4", "z")
_INT_FIELDS = ("seq", "frame", "command", "current", "autocontinue", "x", "y", "mission_type")


def has_location(command: int) -> bool:
    """True when ``command`` carries a latitude/longitude in x/y (MAV_CMD metadata)."""
    spec = SUPPORTED_COMMANDS.get(command)
    if spec is not None:
        return spec[1]
    entry = MAV.enums["MAV_CMD"].get(command)
    return bool(getattr(entry, "has_location", False)) if entry is not None else False


def command_name(command: int) -> str:
    entry = MAV.enums["MAV_CMD"].get(command)
    return entry.name.replace("MAV_CMD_", "") if entry is not None else str(command)


def _norm_float(value: Any) -> float:
    v = float(value)
    return math.nan if math.isnan(v) else float32(v)


@dataclass(frozen=True)
class MissionItem:
    """One mission, fence or rally item: the fields of MISSION_ITEM_INT.

    ``x``/``y``: latitude/longitude * 1e7 for commands with a location (``has_location``),
    otherwise raw int32 param5/param6.  ``z``: altitude in m (frame says relative to home or
    AMSL) or param7.  Floats are stored at float32 precision, NaN as ``math.nan``.
    """

    seq: int
    frame: int
    command: int
    current: int = 0
    autocontinue: int = 1
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x: int = 0
    y: int = 0
    z: float = 0.0
    mission_type: int = MISSION

    def __post_init__(self) -> None:
        for name in _FLOAT_FIELDS:
            object.__setattr__(self, name, _norm_float(getattr(self, name)))
        for name in _INT_FIELDS:
            object.__setattr__(self, name, int(getattr(self, name)))

    # -- convenience ----------------------------------------------------------------------
    @classmethod
    def at(cls, seq: int, command: int, lat_deg: float, lon_deg: float, alt_m: float, *,
           frame: int = FRAME_GLOBAL_RELATIVE_ALT_INT, param1: float = 0.0,
           param2: float = 0.0, param3: float = 0.0, param4: float = 0.0,
           mission_type: int = MISSION, autocontinue: int = 1) -> MissionItem:
        """An item at a global position (degrees, altitude in m in ``frame``)."""
        return cls(seq, frame, command, 0, autocontinue, param1, param2, param3, param4,
                   round(lat_deg * 1e7), round(lon_deg * 1e7), alt_m, mission_type)

    @property
    def has_location(self) -> bool:
        return has_location(self.command)

    @property
    def lat_deg(self) -> float:
        return self.x * 1e-7

    @property
    def lon_deg(self) -> float:
        return self.y * 1e-7

    @property
    def alt_m(self) -> float:
        return self.z

    @property
    def is_relative_alt(self) -> bool:
        """Altitude is relative to home (else AMSL)."""
        return self.frame in RELATIVE_ALT_FRAMES

    def params(self) -> tuple[float, float, float, float]:
        return (self.param1, self.param2, self.param3, self.param4)

    def with_changes(self, **changes: Any) -> MissionItem:
        return replace(self, **changes)

    # -- MAVLink --------------------------------------------------------------------------
    @classmethod
    def from_message(cls, msg: Any) -> MissionItem:
        """From a decoded MISSION_ITEM_INT or (legacy, float degrees) MISSION_ITEM."""
        mission_type = int(getattr(msg, "mission_type", MISSION))
        if msg.get_type() == "MISSION_ITEM_INT":
            x, y = int(msg.x), int(msg.y)
        else:
            scale = 1e7 if has_location(int(msg.command)) else 1.0
            x = _float_to_int32(msg.x, scale)
            y = _float_to_int32(msg.y, scale)
        return cls(int(msg.seq), int(msg.frame), int(msg.command), int(msg.current),
                   int(msg.autocontinue), msg.param1, msg.param2, msg.param3, msg.param4,
                   x, y, msg.z, mission_type)

    def to_item_int(self, mav: Any, target_system: int, target_component: int,
                    current: int | None = None) -> Any:
        """MISSION_ITEM_INT addressed to ``target_system``/``target_component``."""
        return mav.mission_item_int_encode(
            target_system, target_component, self.seq, self.frame, self.command,
            self.current if current is None else current, self.autocontinue,
            self.param1, self.param2, self.param3, self.param4, self.x, self.y, self.z,
            self.mission_type)

    def to_item_float(self, mav: Any, target_system: int, target_component: int,
                      current: int | None = None) -> Any:
        """Legacy MISSION_ITEM (x/y as float degrees for commands with a location)."""
        scale = 1e-7 if self.has_location else 1.0
        return mav.mission_item_encode(
            target_system, target_component, self.seq, self.frame, self.command,
            self.current if current is None else current, self.autocontinue,
            self.param1, self.param2, self.param3, self.param4, self.x * scale,
            self.y * scale, self.z, self.mission_type)

    # -- JSON -----------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """JSON-safe dict (NaN as null)."""
        d = asdict(self)
        for name in _FLOAT_FIELDS:
            if math.isnan(d[name]):
                d[name] = None
        return d

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> MissionItem:
        kwargs = {}
        for name in _INT_FIELDS:
            v = d[name]
            if isinstance(v, bool) or not isinstance(v, int):
                raise ValueError(f"{name} must be an integer, got {v!r}")
            kwargs[name] = v
        for name in _FLOAT_FIELDS:
            v = d.get(name, 0.0)
            if v is None:
                v = math.nan
            if isinstance(v, bool) or not isinstance(v, int | float):
                raise ValueError(f"{name} must be a number or null, got {v!r}")
            kwargs[name] = v
        return cls(**kwargs)


def _float_to_int32(value: float, scale: float) -> int:
    v = float(value)
    if not math.isfinite(v):
        return 0
    return max(_INT32_MIN, min(_INT32_MAX, round(v * scale)))


# ------------------------------------------------------------------------------------------
# Validation
# ------------------------------------------------------------------------------------------


class Problem(NamedTuple):
    """Why an item or a plan is refused: a MAV_MISSION_RESULT and a short reason."""

    result: int
    reason: str


def _finite(v: float) -> bool:
    return math.isfinite(v)


def _in(v: float, lo: float, hi: float) -> bool:
    return math.isfinite(v) and lo <= v <= hi


def _is_int(v: float) -> bool:
    return math.isfinite(v) and float(v).is_integer()


def validate_item(item: MissionItem, mission_type: int | None = None) -> Problem | None:
    """Check one item of a ``mission_type`` list (default: the item's own); None when OK.

    Seq 0 of a MISSION list is the home slot and is not checked here (see module doc).
    """
    mtype = item.mission_type if mission_type is None else mission_type
    cmd = item.command
    spec = SUPPORTED_COMMANDS.get(cmd)
    if spec is None or spec[0] != mtype:
        return Problem(UNSUPPORTED, f"unsupported {MISSION_TYPE_NAMES.get(mtype, mtype)} "
                                    f"command {command_name(cmd)}")
    located = spec[1]
    if located:
        if item.frame not in LOCATION_FRAMES:
            return Problem(UNSUPPORTED_FRAME, f"frame {item.frame} not supported for "
                                              f"{command_name(cmd)}")
        if not -900_000_000 <= item.x <= 900_000_000:
            return Problem(INVALID_PARAM5_X, f"latitude {item.x * 1e-7:.7f} out of range")
        if not -1_800_000_000 <= item.y <= 1_800_000_000:
            return Problem(INVALID_PARAM6_Y, f"longitude {item.y * 1e-7:.7f} out of range")
        if not (_finite(item.z) and abs(item.z) <= _MAX_ABS_ALT_M):
            return Problem(INVALID_PARAM7, f"altitude {item.z} invalid")
    elif not (_INT32_MIN <= item.x <= _INT32_MAX and _INT32_MIN <= item.y <= _INT32_MAX):
        return Problem(INVALID_PARAM5_X, "param5/param6 outside int32")
    p1, p2, p3, p4 = item.params()
    if cmd == NAV_WAYPOINT:
        if not _in(p1, 0.0, 65535.0):
            return Problem(INVALID_PARAM1, f"hold time {p1} s invalid")
        if not _in(p2, 0.0, 10000.0):
            return Problem(INVALID_PARAM2, f"acceptance radius {p2} m invalid")
    elif cmd == NAV_LOITER_TIME:
        if not _in(p1, 0.0, 86400.0):
            return Problem(INVALID_PARAM1, f"loiter time {p1} s invalid")
    elif cmd == NAV_LOITER_TURNS:
        if not _in(p1, 0.0, 255.0) or p1 == 0.0:
            return Problem(INVALID_PARAM1, f"loiter turns {p1} invalid")
        if not (math.isnan(p3) or _in(p3, -10000.0, 10000.0)):
            return Problem(INVALID_PARAM3, f"loiter radius {p3} m invalid")
    elif cmd == DO_CHANGE_SPEED:
        if not (_is_int(p1) and 0 <= p1 <= 3):
            return Problem(INVALID_PARAM1, f"speed type {p1} invalid")
        if not (_in(p2, 0.0, 50.0) or p2 in (-1.0, -2.0)):
            return Problem(INVALID_PARAM2, f"speed {p2} m/s invalid")
    elif cmd == DO_JUMP:
        if not (_is_int(p1) and p1 >= 1):
            return Problem(INVALID_PARAM1, f"jump target {p1} invalid")
        if not (_is_int(p2) and -1 <= p2 <= 32767):
            return Problem(INVALID_PARAM2, f"jump repeat count {p2} invalid")
    elif cmd == DO_SET_HOME:
        if p1 not in (0.0, 1.0):
            return Problem(INVALID_PARAM1, f"use-current flag {p1} must be 0 or 1")
    elif cmd == CONDITION_DELAY:
        if not _in(p1, 0.0, 86400.0):
            return Problem(INVALID_PARAM1, f"delay {p1} s invalid")
    elif cmd == CONDITION_YAW:
        if not _in(p1, 0.0, 360.0):
            return Problem(INVALID_PARAM1, f"yaw angle {p1} deg invalid")
        if not _in(p2, 0.0, 360.0):
            return Problem(INVALID_PARAM2, f"yaw rate {p2} deg/s invalid")
        if p3 not in (-1.0, 0.0, 1.0):
            return Problem(INVALID_PARAM3, f"yaw direction {p3} must be -1, 0 or 1")
        if p4 not in (0.0, 1.0):
            return Problem(INVALID_PARAM4, f"relative flag {p4} must be 0 or 1")
    elif cmd in FENCE_POLYGON_COMMANDS:
        if not (_is_int(p1) and 3 <= p1 <= 255):
            return Problem(INVALID_PARAM1, f"polygon vertex count {p1} invalid")
    elif cmd in FENCE_CIRCLE_COMMANDS and not _in(p1, 0.1, 1.0e6):
        return Problem(INVALID_PARAM1, f"circle radius {p1} m invalid")
    return None


def validate_plan(items: Sequence[MissionItem], mission_type: int) -> tuple[int, Problem] | None:
    """Check a complete list; returns (seq, problem) of the first problem, None when OK."""
    first = 1 if mission_type == MISSION else 0
    for i, item in enumerate(items):
        if item.seq != i:
            return i, Problem(INVALID_SEQUENCE, f"item {i} has seq {item.seq}")
        if item.mission_type != mission_type:
            return i, Problem(INVALID, f"item {i} is of mission type {item.mission_type}")
        if i < first:
            continue
        problem = validate_item(item, mission_type)
        if problem is not None:
            return i, problem
    n = len(items)
    if mission_type == MISSION:
        for item in items[1:]:
            if item.command == DO_JUMP:
                target = int(item.param1)
                if not 1 <= target < n or target == item.seq:
                    return item.seq, Problem(INVALID_PARAM1,
                                             f"DO_JUMP at {item.seq} targets {target}")
    elif mission_type == FENCE:
        returns = 0
        i = 0
        while i < n:
            item = items[i]
            if item.command in FENCE_POLYGON_COMMANDS:
                k = int(item.param1)
                group = items[i:i + k]
                if len(group) != k or any(g.command != item.command or g.param1 != item.param1
                                          for g in group):
                    return i, Problem(INVALID_PARAM1,
                                      f"polygon at {i} needs {k} consecutive vertices")
                i += k
                continue
            if item.command == FENCE_RETURN_POINT:
                returns += 1
                if returns > 1:
                    return i, Problem(INVALID, "more than one fence return point")
            i += 1
    return None


class MissionRejectedError(ValueError):
    """Raised by :meth:`MissionStore.commit` for an invalid list."""

    def __init__(self, seq: int, problem: Problem) -> None:
        super().__init__(f"item {seq}: {problem.reason}")
        self.seq = seq
        self.result = problem.result
        self.reason = problem.reason


# ------------------------------------------------------------------------------------------
# Store
# ------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class MissionChange:
    """Passed to store listeners after a list was committed or cleared."""

    mission_type: int
    items: tuple[MissionItem, ...]
    source: object = None


class MissionStore:
    """The committed mission/fence/rally lists, home, current item and mission state.

    Plain in-memory state; the AUTO mode reads ``items(MISSION)`` (seq 0 = home slot,
    executes from seq 1, see ``executable_items``) and updates ``current_seq``,
    ``mission_state`` and ``mission_mode`` as it flies.
    """

    def __init__(self, max_items: Mapping[int, int] | None = None) -> None:
        self.max_items: dict[int, int] = dict(DEFAULT_MAX_ITEMS)
        if max_items:
            self.max_items.update(max_items)
        self._lists: dict[int, tuple[MissionItem, ...]] = {t: () for t in MISSION_TYPES}
        self._home: MissionItem | None = None
        self.current_seq = 0
        self._mission_state: int | None = None
        self.mission_mode = 0
        self._listeners: list[Callable[[MissionChange], None]] = []

    # -- reading --------------------------------------------------------------------------
    def items(self, mission_type: int) -> tuple[MissionItem, ...]:
        """The committed list as uploaded (MISSION: item 0 is the uploaded home slot)."""
        return self._lists[mission_type]

    def executable_items(self) -> tuple[MissionItem, ...]:
        """MISSION items from seq 1 (the home slot excluded), seq numbers unchanged."""
        return self._lists[MISSION][1:]

    def count(self, mission_type: int) -> int:
        """The count a download reports (MISSION includes the home slot)."""
        n = len(self._lists[mission_type])
        if mission_type == MISSION and n == 0 and self._home is not None:
            return 1
        return n

    def item_for_download(self, mission_type: int, seq: int) -> MissionItem:
        """Item ``seq`` as sent to a GCS: seq 0 of MISSION is the current home when known,
        and ``current`` marks ``current_seq``.  Raises IndexError out of range."""
        if not 0 <= seq < self.count(mission_type):
            raise IndexError(seq)
        if mission_type == MISSION and seq == 0 and self._home is not None:
            item = self._home
        else:
            item = self._lists[mission_type][seq]
        cur = 1 if (mission_type == MISSION and seq == self.current_seq) else 0
        return item if item.current == cur else replace(item, current=cur)

    @property
    def home(self) -> MissionItem | None:
        """Home as a MISSION seq-0 item (NAV_WAYPOINT, MAV_FRAME_GLOBAL, z AMSL), or None."""
        return self._home

    def set_home(self, lat_deg: float, lon_deg: float, alt_amsl_m: float) -> None:
        """Set the home reported at seq 0 (call when home is set: arming, DO_SET_HOME)."""
        self._home = MissionItem.at(0, NAV_WAYPOINT, lat_deg, lon_deg, alt_amsl_m,
                                    frame=FRAME_GLOBAL)

    def clear_home(self) -> None:
        self._home = None

    @property
    def mission_state(self) -> int:
        """MISSION_STATE: set by the AUTO mode; defaults to NO_MISSION / NOT_STARTED."""
        if self._mission_state is not None:
            return self._mission_state
        return MISSION_STATE_NOT_STARTED if self.executable_items() else MISSION_STATE_NO_MISSION

    @mission_state.setter
    def mission_state(self, value: int | None) -> None:
        self._mission_state = value

    def current_range(self) -> tuple[int, int]:
        """(first, last) valid current item of the mission; (0, -1) when there is none."""
        n = len(self._lists[MISSION])
        return (1, n - 1) if n > 1 else (0, -1)

    def set_current(self, seq: int) -> bool:
        """Make ``seq`` the current mission item (0 means "restart": becomes 1)."""
        first, last = self.current_range()
        if seq == 0 and last >= 1:
            seq = 1
        if not first <= seq <= last or last < 1:
            return False
        self.current_seq = seq
        return True

    # -- writing --------------------------------------------------------------------------
    def commit(self, mission_type: int, items: Iterable[MissionItem], *, source: object = None,
               notify: bool = True) -> None:
        """Replace a list atomically after validating all of it; raises MissionRejectedError."""
        if mission_type not in MISSION_TYPES:
            raise MissionRejectedError(0, Problem(UNSUPPORTED, f"mission type {mission_type}"))
        new = tuple(items)
        if len(new) > self.max_items[mission_type]:
            raise MissionRejectedError(0, Problem(NO_SPACE, f"{len(new)} items, at most "
                                                       f"{self.max_items[mission_type]}"))
        bad = validate_plan(new, mission_type)
        if bad is not None:
            raise MissionRejectedError(*bad)
        self._lists[mission_type] = new
        if mission_type == MISSION:
            first, last = self.current_range()
            if not first <= self.current_seq <= last:
                self.current_seq = first
            if not new[1:]:
                self._mission_state = None
        if notify:
            self._notify(MissionChange(mission_type, new, source))

    def clear(self, mission_type: int, *, source: object = None) -> None:
        self.commit(mission_type, (), source=source)

    def add_listener(self, callback: Callable[[MissionChange], None]) -> Callable[[], None]:
        """Call ``callback(change)`` after each commit/clear; returns the remover."""
        self._listeners.append(callback)

        def remove() -> None:
            if callback in self._listeners:
                self._listeners.remove(callback)

        return remove

    def _notify(self, change: MissionChange) -> None:
        for cb in list(self._listeners):
            try:
                cb(change)
            except Exception:
                log.exception("mission listener %r failed", cb)


# ------------------------------------------------------------------------------------------
# Protocol core
# ------------------------------------------------------------------------------------------


@dataclass
class _Upload:
    mission_type: int
    peer: tuple[int, int]
    first_seq: int
    last_seq: int
    base: tuple[MissionItem, ...]  # partial writes: the list being patched
    next_seq: int
    last_request_s: float
    use_int: bool
    retries: int = 0
    last_sent_int: bool = False

    def __post_init__(self) -> None:
        self.received: list[MissionItem] = []


class MissionService:
    """Mission protocol core for one vehicle component (all three mission types).

    ``handle(msg, now_s)`` takes any decoded message (others return []); call
    ``tick(now_s)`` regularly for upload retries/timeouts.  See the module doc for the
    protocol choices and their reasons.
    """

    HANDLED_TYPES = frozenset({
        "MISSION_COUNT", "MISSION_ITEM", "MISSION_ITEM_INT", "MISSION_REQUEST_LIST",
        "MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK", "MISSION_CLEAR_ALL",
        "MISSION_SET_CURRENT", "MISSION_WRITE_PARTIAL_LIST"})

    def __init__(self, store: MissionStore, *, system_id: int = 1, component_id: int = 1,
                 mav: Any = None, upload_request: str = "legacy",
                 legacy_request_reply: str = "item", retry_interval_s: float = 1.0,
                 max_retries: int = 5) -> None:
        if upload_request not in ("legacy", "int"):
            raise ValueError("upload_request must be 'legacy' or 'int'")
        if legacy_request_reply not in ("item", "item_int"):
            raise ValueError("legacy_request_reply must be 'item' or 'item_int'")
        self.store = store
        self.system_id = system_id
        self.component_id = component_id
        self.mav = mav if mav is not None else new_mav(system_id, component_id)
        self.upload_request_int = upload_request == "int"
        self.legacy_reply_int = legacy_request_reply == "item_int"
        self.retry_interval_s = float(retry_interval_s)
        self.max_retries = int(max_retries)
        self._uploads: dict[int, _Upload] = {}
        self._say = StatusTexter(self.mav)

    # -- public helpers for the lead ------------------------------------------------------
    def uploading(self, mission_type: int) -> bool:
        return mission_type in self._uploads

    def mission_current_message(self) -> Any:
        """MISSION_CURRENT (stream it at >= 1 Hz; also sent whenever the current item is set)."""
        n_exec = len(self.store.executable_items())
        total = n_exec if n_exec else UINT16_MAX
        return self.mav.mission_current_encode(self.store.current_seq, total,
                                               self.store.mission_state, self.store.mission_mode)

    def item_reached_message(self, seq: int) -> Any:
        return self.mav.mission_item_reached_encode(seq)

    def set_current(self, seq: int) -> tuple[bool, list[Any]]:
        """For MISSION_SET_CURRENT and MAV_CMD_DO_SET_MISSION_CURRENT: (ok, messages)."""
        if self.store.set_current(int(seq)):
            return True, [self.mission_current_message()]
        first, last = self.store.current_range()
        text = (f"set current: no mission item {seq} (valid {first}..{last})" if last >= 1
                else "set current: no mission")
        return False, self._say(MAV.MAV_SEVERITY_WARNING, text)

    # -- entry points ---------------------------------------------------------------------
    def handle(self, msg: Any, now_s: float) -> list[Any]:
        mtype = msg.get_type()
        if mtype not in self.HANDLED_TYPES:
            return []
        if not addressed_to(msg, self.system_id, self.component_id):
            return []
        now_s = float(now_s)
        if mtype in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            return self._on_item(msg, now_s)
        if mtype == "MISSION_COUNT":
            return self._on_count(msg, now_s)
        if mtype in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            return self._on_request(msg, int_reply=(mtype == "MISSION_REQUEST_INT"
                                                    or self.legacy_reply_int))
        if mtype == "MISSION_REQUEST_LIST":
            return self._on_request_list(msg)
        if mtype == "MISSION_ACK":
            return self._on_ack(msg, now_s)
        if mtype == "MISSION_CLEAR_ALL":
            return self._on_clear(msg)
        if mtype == "MISSION_WRITE_PARTIAL_LIST":
            return self._on_partial(msg, now_s)
        return self.set_current(int(msg.seq))[1]  # MISSION_SET_CURRENT

    def tick(self, now_s: float) -> list[Any]:
        out: list[Any] = []
        now_s = float(now_s)
        for mission_type, up in list(self._uploads.items()):
            if now_s - up.last_request_s < self.retry_interval_s:
                continue
            if up.retries >= self.max_retries:
                del self._uploads[mission_type]
                name = MISSION_TYPE_NAMES[mission_type]
                log.warning("%s upload from %s timed out at item %d", name, up.peer, up.next_seq)
                out.append(self._ack(up.peer, OPERATION_CANCELLED, mission_type))
                out.extend(self._say(MAV.MAV_SEVERITY_WARNING,
                                     f"{name} upload timed out at item {up.next_seq}"))
                continue
            up.retries += 1
            # alternate the request message on retries (see module doc)
            out.append(self._request(up, now_s, use_int=up.use_int ^ bool(up.retries % 2)))
        return out

    # -- helpers --------------------------------------------------------------------------
    def _ack(self, peer: tuple[int, int], result: int, mission_type: int) -> Any:
        return self.mav.mission_ack_encode(peer[0], peer[1], result, mission_type)

    def _request(self, up: _Upload, now_s: float, *, use_int: bool | None = None) -> Any:
        as_int = up.use_int if use_int is None else use_int
        up.last_request_s = now_s
        up.last_sent_int = as_int
        encode = self.mav.mission_request_int_encode if as_int else self.mav.mission_request_encode
        return encode(up.peer[0], up.peer[1], up.next_seq, up.mission_type)

    def _reject(self, up: _Upload, result: int, reason: str) -> list[Any]:
        self._uploads.pop(up.mission_type, None)
        name = MISSION_TYPE_NAMES[up.mission_type]
        log.warning("%s upload from %s rejected: %s", name, up.peer, reason)
        return [self._ack(up.peer, result, up.mission_type),
                *self._say(MAV.MAV_SEVERITY_WARNING, f"{name} upload rejected: {reason}")]

    def _unsupported_type(self, mission_type: int) -> bool:
        return mission_type not in MISSION_TYPES

    # -- handlers -------------------------------------------------------------------------
    def _start_upload(self, peer: tuple[int, int], mission_type: int, first: int, last: int,
                      base: tuple[MissionItem, ...], now_s: float) -> list[Any]:
        up = _Upload(mission_type, peer, first, last, base, first, now_s,
                     self.upload_request_int)
        self._uploads[mission_type] = up
        return [self._request(up, now_s)]

    def _other_peer_uploading(self, mission_type: int, peer: tuple[int, int]) -> bool:
        up = self._uploads.get(mission_type)
        return up is not None and up.peer != peer

    def _on_count(self, msg: Any, now_s: float) -> list[Any]:
        peer = source_of(msg)
        mission_type = int(getattr(msg, "mission_type", MISSION))
        if self._unsupported_type(mission_type):
            return [self._ack(peer, UNSUPPORTED, mission_type)]
        if self._other_peer_uploading(mission_type, peer):
            return [self._ack(peer, DENIED, mission_type)]
        self._uploads.pop(mission_type, None)  # the same peer restarts its upload
        count = int(msg.count)
        limit = self.store.max_items[mission_type]
        name = MISSION_TYPE_NAMES[mission_type]
        if count > limit:
            return [self._ack(peer, NO_SPACE, mission_type),
                    *self._say(MAV.MAV_SEVERITY_WARNING,
                               f"{name}: only {limit} items are supported")]
        if count == 0:
            self.store.clear(mission_type, source=self)
            return [self._ack(peer, ACCEPTED, mission_type)]
        return self._start_upload(peer, mission_type, 0, count - 1, (), now_s)

    def _on_partial(self, msg: Any, now_s: float) -> list[Any]:
        peer = source_of(msg)
        mission_type = int(getattr(msg, "mission_type", MISSION))
        if self._unsupported_type(mission_type):
            return [self._ack(peer, UNSUPPORTED, mission_type)]
        if self._other_peer_uploading(mission_type, peer):
            return [self._ack(peer, DENIED, mission_type)]
        self._uploads.pop(mission_type, None)
        base = self.store.items(mission_type)
        start, end = int(msg.start_index), int(msg.end_index)
        if end == -1:  # "to the end of the list"
            end = max(start, len(base) - 1)
        if not (0 <= start <= end and start <= len(base)
                and end < self.store.max_items[mission_type]):
            return [self._ack(peer, ERROR, mission_type)]
        return self._start_upload(peer, mission_type, start, end, base, now_s)

    def _on_item(self, msg: Any, now_s: float) -> list[Any]:
        peer = source_of(msg)
        mission_type = int(getattr(msg, "mission_type", MISSION))
        up = self._uploads.get(mission_type)
        if up is None:
            return []  # stray or late duplicate after completion
        if peer != up.peer:
            return [self._ack(peer, DENIED, mission_type)]
        seq = int(msg.seq)
        if seq < up.next_seq:
            return []  # duplicate of an item already stored (retry race)
        if seq > up.next_seq:
            return self._reject(up, INVALID_SEQUENCE,
                                f"got item {seq}, expected {up.next_seq}")
        up.use_int = up.last_sent_int  # the client answers this kind of request
        try:
            item = MissionItem.from_message(msg)
        except (TypeError, ValueError, OverflowError) as exc:
            return self._reject(up, INVALID, f"item {seq}: {exc}")
        if not (mission_type == MISSION and seq == 0):
            problem = validate_item(item, mission_type)
            if problem is not None:
                return self._reject(up, problem.result, f"item {seq}: {problem.reason}")
        up.received.append(item)
        up.next_seq += 1
        up.retries = 0
        if up.next_seq <= up.last_seq:
            return [self._request(up, now_s)]
        # complete: assemble, validate the whole list, commit
        del self._uploads[mission_type]
        if up.base or up.first_seq > 0:
            merged = list(up.base)
            for it in up.received:
                if it.seq < len(merged):
                    merged[it.seq] = it
                else:
                    merged.append(it)
            new_list = merged
        else:
            new_list = up.received
        try:
            self.store.commit(mission_type, new_list, source=self)
        except MissionRejectedError as err:
            return self._reject(up, err.result, str(err))
        log.info("%s upload from %s accepted: %d items", MISSION_TYPE_NAMES[mission_type],
                 peer, len(new_list))
        return [self._ack(peer, ACCEPTED, mission_type)]

    def _on_request_list(self, msg: Any) -> list[Any]:
        peer = source_of(msg)
        mission_type = int(getattr(msg, "mission_type", MISSION))
        if self._unsupported_type(mission_type):
            return [self._ack(peer, UNSUPPORTED, mission_type)]
        if mission_type in self._uploads:
            return [self._ack(peer, DENIED, mission_type)]
        return [self.mav.mission_count_encode(peer[0], peer[1], self.store.count(mission_type),
                                              mission_type)]

    def _on_request(self, msg: Any, *, int_reply: bool) -> list[Any]:
        peer = source_of(msg)
        mission_type = int(getattr(msg, "mission_type", MISSION))
        if self._unsupported_type(mission_type):
            return [self._ack(peer, UNSUPPORTED, mission_type)]
        if mission_type in self._uploads:
            return [self._ack(peer, DENIED, mission_type)]
        seq = int(msg.seq)
        try:
            item = self.store.item_for_download(mission_type, seq)
        except IndexError:
            return [self._ack(peer, INVALID_SEQUENCE, mission_type)]
        if int_reply:
            return [item.to_item_int(self.mav, peer[0], peer[1])]
        return [item.to_item_float(self.mav, peer[0], peer[1])]

    def _on_ack(self, msg: Any, now_s: float) -> list[Any]:
        peer = source_of(msg)
        mission_type = int(getattr(msg, "mission_type", MISSION))
        up = self._uploads.get(mission_type)
        if up is None or up.peer != peer:
            return []  # end of a download, or not ours
        result = int(msg.type)
        if result == ACCEPTED:
            return []
        if result == UNSUPPORTED and not up.last_sent_int:
            up.use_int = True  # MAVSDK-style "use MISSION_REQUEST_INT" NACK
            return [self._request(up, now_s)]
        del self._uploads[mission_type]
        log.warning("%s upload cancelled by %s (result %d)", MISSION_TYPE_NAMES[mission_type],
                    peer, result)
        return []

    def _on_clear(self, msg: Any) -> list[Any]:
        peer = source_of(msg)
        mission_type = int(getattr(msg, "mission_type", MISSION))
        if mission_type == ALL_TYPES:
            types: tuple[int, ...] = MISSION_TYPES
        elif self._unsupported_type(mission_type):
            return [self._ack(peer, UNSUPPORTED, mission_type)]
        else:
            types = (mission_type,)
        if any(self._other_peer_uploading(t, peer) for t in types):
            return [self._ack(peer, DENIED, mission_type)]
        for t in types:
            self._uploads.pop(t, None)  # the uploader itself clears: abandon its upload
            self.store.clear(t, source=self)
        return [self._ack(peer, ACCEPTED, mission_type)]


# ------------------------------------------------------------------------------------------
# Persistence (imperative shell)
# ------------------------------------------------------------------------------------------

MISSION_FILE_FORMAT = "xcell-mission"
MISSION_FILE_VERSION = 1


class MissionStorage:
    """One JSON file per mission type in ``directory`` (``mission.json``, ``fence.json``,
    ``rally.json``), written atomically after each commit, restored by ``load_into``.

    A file that is unreadable or fails validation is moved aside (``.corrupt-N``) and that
    list starts empty; the other lists are unaffected.
    """

    def __init__(self, directory: str | Path) -> None:
        self.directory = Path(directory)

    def path(self, mission_type: int) -> Path:
        return self.directory / f"{MISSION_TYPE_NAMES[mission_type]}.json"

    def save(self, store: MissionStore, mission_type: int) -> None:
        persist.atomic_write_json(self.path(mission_type), {
            "format": MISSION_FILE_FORMAT, "version": MISSION_FILE_VERSION,
            "mission_type": mission_type,
            "items": [it.to_dict() for it in store.items(mission_type)]})

    def load_into(self, store: MissionStore) -> dict[int, persist.ReadResult]:
        """Restore every list; returns the read outcome per mission type."""
        results = {}
        for t in MISSION_TYPES:
            path = self.path(t)
            what = f"{MISSION_TYPE_NAMES[t]} file"
            res = persist.read_json_or_quarantine(path, what)
            if res.status == "ok":
                try:
                    items = _items_from_file(res.data, t)
                    store.commit(t, items, source=self, notify=False)
                except (ValueError, KeyError, TypeError) as exc:
                    res = persist.report_corrupt(path, what, str(exc))
            results[t] = res
        return results

    def attach(self, store: MissionStore,
               on_error: Callable[[str], None] | None = None) -> Callable[[], None]:
        """Save the changed list after every commit; returns the detach function. A save that
        fails keeps the list in memory, logs an error and calls ``on_error(text)``."""
        def save(change) -> None:
            try:
                self.save(store, change.mission_type)
            except OSError as exc:
                text = f"Mission save failed: {exc.strerror or exc}"
                log.error("%s (%s)", text, self.path(change.mission_type))
                if on_error is not None:
                    on_error(text)
        return store.add_listener(save)


def _items_from_file(data: Any, mission_type: int) -> list[MissionItem]:
    if not isinstance(data, dict) or data.get("format") != MISSION_FILE_FORMAT:
        raise ValueError("not an xcell-mission file")
    if data.get("version") != MISSION_FILE_VERSION:
        raise ValueError(f"unsupported version {data.get('version')!r}")
    if data.get("mission_type") != mission_type:
        raise ValueError(f"holds mission type {data.get('mission_type')!r}")
    raw = data.get("items")
    if not isinstance(raw, list):
        raise ValueError("'items' is not a list")
    return [MissionItem.from_dict(d) for d in raw]
