"""MAVLink parameter microservice: a parameter registry and a socket-free protocol core.

Pieces
------
* :class:`ParamDef` - one parameter's metadata (name <= 16 chars, MAV_PARAM_TYPE, default,
  min, max, units, description, reboot_required, read_only, value labels).
* :class:`ParamRegistry` - the vehicle's parameter set: values, validation, lookup by name
  and by index, change listeners.  Index order is deterministic: sorted by name (so it does
  not depend on the order modules register their tables in) and invariant while running,
  as the MAVLink parameter protocol requires.
* :class:`ParamService` - the protocol core.  ``handle(msg, now_s)`` takes a decoded
  pymavlink message, ``tick(now_s)`` runs the paced PARAM_REQUEST_LIST stream and echoes
  changes made by other sources; both return the pymavlink messages to send.  PARAM_VALUE
  and STATUSTEXT have no target fields: the shell sends them on every GCS link (the spec
  says PARAM_VALUE is broadcast).
* :class:`ParamFile` - the imperative shell's persistence: atomic JSON save of the
  *non-default* values only (so a software update that changes a default reaches vehicles
  whose owner never touched that parameter, as ArduPilot's storage does), load on start,
  corrupt-file fallback to defaults with the file kept aside.
* :func:`standard_param_defs` / :func:`standard_registry` - the X-Cell vehicle's parameter
  table (ArduPilot names where the meaning matches, ``XC_*``/``EK_*`` groups for ours).

Value encoding (ArduPilot profile: C-cast)
------------------------------------------
PARAM_VALUE.param_value and PARAM_SET.param_value are 32-bit floats.  ArduPilot sends every
parameter, integers included, as the *numeric* float value (C cast, capability flag
``MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST``); PX4 copies an integer's bytes into the
float (bytewise).  Clients pick the decoding from the HEARTBEAT autopilot field: MAVProxy
decodes bytewise only for ``MAV_AUTOPILOT_PX4`` (otherwise it uses the float as is and sends
``PARAM_SET`` with the plain float), MAVSDK casts for ArduPilot, QGroundControl's ArduPilot
plugin casts.  This vehicle identifies as ``MAV_AUTOPILOT_ARDUPILOTMEGA``, so it uses C-cast
and its AUTOPILOT_VERSION must set ``MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST``.
A float carries integers exactly only up to 2**24; integer parameters are therefore limited
to |value| <= 2**24 at definition time.

PARAM_SET.param_type is treated as advisory (as ArduPilot does): pymavlink and MAVProxy send
REAL32 for every parameter.  The value must fit the *stored* type: finite, integral for
integer types, inside the type's range and inside [min, max].  A tiny non-zero value for an
integer parameter is reported as a probable bytewise-encoded value.

Rejections (unknown name, read-only, NaN/inf, non-integral, out of range) change nothing;
the current value is re-sent in a PARAM_VALUE (so the client's cache and retry logic see the
real value, as the spec requires) and a STATUSTEXT explains why (WARNING for unknown names,
read-only and range errors, ERROR for malformed values).
"""

from __future__ import annotations

import logging
import math
import re
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from autopilot.mavlink import persist
from autopilot.mavlink.wire import (
    MAV,
    StatusTexter,
    addressed_to,
    float32,
    format_float32,
    new_mav,
)

log = logging.getLogger(__name__)

PARAM_TYPE_UINT8 = MAV.MAV_PARAM_TYPE_UINT8
PARAM_TYPE_INT8 = MAV.MAV_PARAM_TYPE_INT8
PARAM_TYPE_UINT16 = MAV.MAV_PARAM_TYPE_UINT16
PARAM_TYPE_INT16 = MAV.MAV_PARAM_TYPE_INT16
PARAM_TYPE_UINT32 = MAV.MAV_PARAM_TYPE_UINT32
PARAM_TYPE_INT32 = MAV.MAV_PARAM_TYPE_INT32
PARAM_TYPE_REAL32 = MAV.MAV_PARAM_TYPE_REAL32

#: (min, max) representable by each integer MAV_PARAM_TYPE.
INT_TYPE_RANGES: dict[int, tuple[int, int]] = {
    PARAM_TYPE_UINT8: (0, 255),
    PARAM_TYPE_INT8: (-128, 127),
    PARAM_TYPE_UINT16: (0, 65535),
    PARAM_TYPE_INT16: (-32768, 32767),
    PARAM_TYPE_UINT32: (0, 2**32 - 1),
    PARAM_TYPE_INT32: (-(2**31), 2**31 - 1),
}
SUPPORTED_TYPES = frozenset(INT_TYPE_RANGES) | {PARAM_TYPE_REAL32}
#: Every MAV_PARAM_TYPE a PARAM_SET may declare (the declaration is advisory).
VALID_WIRE_TYPES = frozenset(range(1, 11))
#: Largest integer magnitude a float32 carries exactly (C-cast encoding limit).
C_CAST_INT_LIMIT = 2**24

_NAME_RE = re.compile(r"^[A-Z][A-Z0-9_]{0,15}$")

SEVERITY_ERROR = MAV.MAV_SEVERITY_ERROR
SEVERITY_WARNING = MAV.MAV_SEVERITY_WARNING
SEVERITY_INFO = MAV.MAV_SEVERITY_INFO

Value = int | float


class ParamError(ValueError):
    """Base class of parameter rejections; ``str(err)`` is a short user-facing reason."""

    severity: int = SEVERITY_WARNING


class UnknownParamError(ParamError, KeyError):
    """No parameter of that name (or index)."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0]) if self.args else "unknown parameter"


class ParamRangeError(ParamError):
    """Value outside [min, max] of the parameter."""


class ParamTypeError(ParamError):
    """Value not representable in the parameter's type (NaN, inf, non-integral, overflow)."""

    severity = SEVERITY_ERROR


class ParamReadOnlyError(ParamError):
    """The parameter cannot be set over MAVLink."""


def is_integer_type(param_type: int) -> bool:
    return param_type in INT_TYPE_RANGES


def _fmt(value: float) -> str:
    """Short text of a value as a client would read it back (float32)."""
    return str(value) if isinstance(value, int) else format_float32(value)


@dataclass(frozen=True)
class ParamDef:
    """Metadata of one parameter.

    ``default``, ``min`` and ``max`` are in the parameter's units (ArduPilot units where the
    name is ArduPilot's: cm, cm/s, cdeg ...).  ``values`` optionally labels enumerated values.
    """

    name: str
    param_type: int
    default: Value
    min: Value
    max: Value
    units: str = ""
    description: str = ""
    reboot_required: bool = False
    read_only: bool = False
    values: Mapping[int, str] | None = field(default=None, compare=False)

    def __post_init__(self) -> None:
        if not _NAME_RE.match(self.name):
            raise ValueError(f"parameter name {self.name!r}: 1-16 chars of A-Z, 0-9, _ "
                             "starting with a letter")
        if self.param_type not in SUPPORTED_TYPES:
            raise ValueError(f"{self.name}: unsupported MAV_PARAM_TYPE {self.param_type} "
                             "(use UINT8/INT8/UINT16/INT16/UINT32/INT32/REAL32)")
        if is_integer_type(self.param_type):
            lo_t, hi_t = INT_TYPE_RANGES[self.param_type]
            for label, v in (("default", self.default), ("min", self.min), ("max", self.max)):
                if not float(v).is_integer():
                    raise ValueError(f"{self.name}: {label} {v} is not an integer")
                if not lo_t <= v <= hi_t:
                    raise ValueError(f"{self.name}: {label} {v} outside the type's range")
                if abs(v) > C_CAST_INT_LIMIT:
                    raise ValueError(f"{self.name}: {label} {v} beyond 2**24, not exact as float")
            object.__setattr__(self, "default", int(self.default))
            object.__setattr__(self, "min", int(self.min))
            object.__setattr__(self, "max", int(self.max))
        else:
            for label, v in (("default", self.default), ("min", self.min), ("max", self.max)):
                if not math.isfinite(float(v)):
                    raise ValueError(f"{self.name}: {label} must be finite")
            object.__setattr__(self, "default", float32(float(self.default)))
            object.__setattr__(self, "min", float(self.min))
            object.__setattr__(self, "max", float(self.max))
        if not self.min <= self.max:
            raise ValueError(f"{self.name}: min {self.min} > max {self.max}")
        if not self._in_range(self.default):
            raise ValueError(f"{self.name}: default {self.default} outside [{self.min}, {self.max}]")

    @property
    def is_integer(self) -> bool:
        return is_integer_type(self.param_type)

    def _in_range(self, value: Value) -> bool:
        if self.is_integer:
            return self.min <= value <= self.max
        # compare at wire precision so a client sending float32(max) is accepted
        return float32(self.min) <= float32(value) <= float32(self.max)

    def coerce(self, value: float) -> Value:
        """``value`` converted to the stored type and checked; raises a :class:`ParamError`.

        Integer types need an integral value (C-cast encoding), REAL32 values are rounded to
        single precision.
        """
        try:
            v = float(value)
        except (TypeError, ValueError):
            raise ParamTypeError(f"{self.name}: value {value!r} is not a number") from None
        if math.isnan(v) or math.isinf(v):
            raise ParamTypeError(f"{self.name}: value {_fmt(v)} rejected (not finite)")
        if self.is_integer:
            if not v.is_integer():
                if v != 0.0 and abs(v) < 1e-30:
                    raise ParamTypeError(f"{self.name}: {v:.3g} looks bytewise-encoded; use C-cast")
                raise ParamTypeError(f"{self.name}: {_fmt(v)} is not an integer")
            iv = int(v)
            lo_t, hi_t = INT_TYPE_RANGES[self.param_type]
            if not lo_t <= iv <= hi_t:
                raise ParamTypeError(f"{self.name}: {iv} does not fit its integer type")
            if not self._in_range(iv):
                raise ParamRangeError(
                    f"{self.name}: {iv} out of range {_fmt(self.min)}..{_fmt(self.max)}")
            return iv
        fv = float32(v)
        if math.isinf(fv):
            raise ParamTypeError(f"{self.name}: {_fmt(v)} overflows float32")
        if not self._in_range(fv):
            raise ParamRangeError(
                f"{self.name}: {_fmt(fv)} out of range {_fmt(self.min)}..{_fmt(self.max)}")
        return fv


@dataclass(frozen=True)
class ParamChange:
    """Passed to change listeners after a value changed."""

    name: str
    old: Value
    new: Value
    definition: ParamDef
    source: object = None


Listener = Callable[[ParamChange], None]


class ParamRegistry:
    """The vehicle's parameters: definitions, current values, listeners.

    Controllers must not look values up per 400 Hz step: read what they need at set-up and
    refresh it from a change listener (``add_listener(cb, prefix="XC_GOV_")``).
    """

    def __init__(self, definitions: Iterable[ParamDef]) -> None:
        defs = sorted(definitions, key=lambda d: d.name)
        names = [d.name for d in defs]
        dupes = sorted({n for n in names if names.count(n) > 1})
        if dupes:
            raise ValueError(f"duplicate parameter names: {', '.join(dupes)}")
        if len(defs) > 65535:
            raise ValueError("the parameter protocol indexes at most 65535 parameters")
        self._defs: tuple[ParamDef, ...] = tuple(defs)
        self._index: dict[str, int] = {d.name: i for i, d in enumerate(defs)}
        self._values: list[Value] = [d.default for d in defs]
        self._listeners: list[tuple[str, Listener]] = []

    # -- lookup ---------------------------------------------------------------------------
    def __len__(self) -> int:
        return len(self._defs)

    def __contains__(self, name: object) -> bool:
        return name in self._index

    def names(self) -> tuple[str, ...]:
        """Parameter names in index order."""
        return tuple(d.name for d in self._defs)

    def definitions(self) -> tuple[ParamDef, ...]:
        return self._defs

    def definition(self, name: str) -> ParamDef:
        try:
            return self._defs[self._index[name]]
        except KeyError:
            raise UnknownParamError(f"unknown parameter {name}") from None

    def index_of(self, name: str) -> int:
        try:
            return self._index[name]
        except KeyError:
            raise UnknownParamError(f"unknown parameter {name}") from None

    def by_index(self, index: int) -> ParamDef:
        if not 0 <= index < len(self._defs):
            raise UnknownParamError(f"param index {index} out of range 0..{len(self._defs) - 1}")
        return self._defs[index]

    def get(self, name: str) -> Value:
        return self._values[self.index_of(name)]

    def value_at(self, index: int) -> Value:
        self.by_index(index)
        return self._values[index]

    def as_dict(self) -> dict[str, Value]:
        return {d.name: self._values[i] for i, d in enumerate(self._defs)}

    def non_default_values(self) -> dict[str, Value]:
        return {d.name: self._values[i] for i, d in enumerate(self._defs)
                if self._values[i] != d.default}

    # -- change ---------------------------------------------------------------------------
    def set(self, name: str, value: float, *, source: object = None, notify: bool = True) -> Value:
        """Validate and store ``value``; returns the stored value. Raises :class:`ParamError`.

        Listeners run only when the stored value actually changed.
        """
        i = self.index_of(name)
        d = self._defs[i]
        new = d.coerce(value)
        old = self._values[i]
        if new == old and type(new) is type(old):
            return old
        self._values[i] = new
        if notify:
            self._notify(ParamChange(name, old, new, d, source))
        return new

    def reset_to_defaults(self, *, source: object = None) -> None:
        for d in self._defs:
            self.set(d.name, d.default, source=source)

    def add_listener(self, callback: Listener, prefix: str = "") -> Callable[[], None]:
        """Call ``callback(change)`` after every change of a parameter whose name starts with
        ``prefix``.  Returns a function that removes the listener."""
        entry = (prefix, callback)
        self._listeners.append(entry)

        def remove() -> None:
            if entry in self._listeners:
                self._listeners.remove(entry)

        return remove

    def _notify(self, change: ParamChange) -> None:
        for prefix, cb in list(self._listeners):
            if change.name.startswith(prefix):
                try:
                    cb(change)
                except Exception:  # a faulty listener must not break the protocol
                    log.exception("parameter listener %r failed for %s", cb, change.name)


# ------------------------------------------------------------------------------------------
# Protocol core
# ------------------------------------------------------------------------------------------


class ParamService:
    """Parameter protocol core for one vehicle component.

    ``handle(msg, now_s)`` accepts any decoded message (others are ignored, returning []);
    ``tick(now_s)`` must be called regularly (every loop step is fine).  Times are sim
    seconds.  The PARAM_REQUEST_LIST stream is paced at ``stream_rate_hz`` parameters per
    second of the time passed to ``tick`` with at least one and at most ``max_burst``
    parameters per tick: 150 parameters take 0.1 s at the default 1500/s, and 0.3 s even if
    tick runs at only 10 Hz.  A new PARAM_REQUEST_LIST restarts the stream from index 0.
    Single reads and sets are answered immediately, also while a stream runs.
    """

    HANDLED_TYPES = frozenset({"PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET"})

    def __init__(self, registry: ParamRegistry, *, system_id: int = 1, component_id: int = 1,
                 mav: Any = None, stream_rate_hz: float = 1500.0, max_burst: int = 40) -> None:
        if stream_rate_hz <= 0 or max_burst < 1:
            raise ValueError("stream_rate_hz must be > 0 and max_burst >= 1")
        self.registry = registry
        self.system_id = system_id
        self.component_id = component_id
        self.mav = mav if mav is not None else new_mav(system_id, component_id)
        self.stream_rate_hz = float(stream_rate_hz)
        self.max_burst = int(max_burst)
        self._stream_next: int | None = None
        self._stream_last_s = 0.0
        self._stream_credit = 0.0
        self._pending_echo: dict[str, None] = {}
        self._say = StatusTexter(self.mav)
        self._remove_listener = registry.add_listener(self._on_change)

    def close(self) -> None:
        """Detach from the registry (stop echoing changes)."""
        self._remove_listener()

    @property
    def streaming(self) -> bool:
        """True while a PARAM_REQUEST_LIST stream is in progress."""
        return self._stream_next is not None

    # -- messages -------------------------------------------------------------------------
    def param_value_message(self, index: int) -> Any:
        """PARAM_VALUE for the parameter at ``index`` (C-cast encoding)."""
        d = self.registry.by_index(index)
        value = self.registry.value_at(index)
        return self.mav.param_value_encode(d.name.encode("ascii"), float(value), d.param_type,
                                           len(self.registry), index)

    def _value_by_name(self, name: str) -> Any:
        return self.param_value_message(self.registry.index_of(name))

    # -- entry points ---------------------------------------------------------------------
    def handle(self, msg: Any, now_s: float) -> list[Any]:
        mtype = msg.get_type()
        if mtype not in self.HANDLED_TYPES:
            return []
        if not addressed_to(msg, self.system_id, self.component_id):
            return []
        if mtype == "PARAM_REQUEST_LIST":
            self._stream_next = 0
            self._stream_last_s = float(now_s)
            self._stream_credit = 0.0
            return []
        if mtype == "PARAM_REQUEST_READ":
            return self._handle_read(msg)
        return self._handle_set(msg)

    def tick(self, now_s: float) -> list[Any]:
        out: list[Any] = []
        if self._pending_echo:
            for name in list(self._pending_echo):
                if name in self.registry:
                    out.append(self._value_by_name(name))
            self._pending_echo.clear()
        if self._stream_next is None:
            return out
        dt = float(now_s) - self._stream_last_s
        self._stream_last_s = float(now_s)
        if dt > 0.0:
            self._stream_credit = min(self._stream_credit + dt * self.stream_rate_hz,
                                      float(self.max_burst))
        n = max(1, min(self.max_burst, int(self._stream_credit)))
        self._stream_credit = max(0.0, self._stream_credit - n)
        count = len(self.registry)
        i = self._stream_next
        end = min(count, i + n)
        for k in range(i, end):
            out.append(self.param_value_message(k))
        self._stream_next = None if end >= count else end
        return out

    # -- handlers -------------------------------------------------------------------------
    def _handle_read(self, msg: Any) -> list[Any]:
        index = int(msg.param_index)
        if index >= 0:
            if index >= len(self.registry):
                return self._say(SEVERITY_INFO,
                                 f"param index {index} out of range (count {len(self.registry)})")
            return [self.param_value_message(index)]
        name = str(msg.param_id)
        if name not in self.registry:
            return self._say(SEVERITY_INFO, f"unknown parameter {name}")
        return [self._value_by_name(name)]

    def _handle_set(self, msg: Any) -> list[Any]:
        name = str(msg.param_id)
        if name not in self.registry:
            log.warning("PARAM_SET for unknown parameter %r", name)
            return self._say(SEVERITY_WARNING, f"PARAM_SET: unknown parameter {name}")
        d = self.registry.definition(name)
        try:
            if d.read_only:
                raise ParamReadOnlyError(f"{name} is read-only")
            if int(msg.param_type) not in VALID_WIRE_TYPES:
                raise ParamTypeError(f"{name}: invalid param_type {int(msg.param_type)}")
            old = self.registry.get(name)
            new = self.registry.set(name, float(msg.param_value), source=self)
        except ParamError as err:
            log.warning("PARAM_SET rejected: %s", err)
            return [self._value_by_name(name), *self._say(err.severity, str(err))]
        out = [self._value_by_name(name)]
        if d.reboot_required and new != old:
            out.extend(self._say(SEVERITY_INFO, f"{name} set; reboot to apply"))
        return out

    def _on_change(self, change: ParamChange) -> None:
        if change.source is not self:
            self._pending_echo[change.name] = None


# ------------------------------------------------------------------------------------------
# Persistence (imperative shell)
# ------------------------------------------------------------------------------------------

PARAM_FILE_FORMAT = "xcell-params"
PARAM_FILE_VERSION = 1
SOURCE_FILE = "file"


@dataclass
class ParamLoadReport:
    """What :meth:`ParamFile.load_into` did."""

    applied: dict[str, Value] = field(default_factory=dict)
    skipped: dict[str, str] = field(default_factory=dict)  # name -> reason
    corrupt: bool = False
    moved_to: Path | None = None


class ParamFile:
    """Per-instance parameter file (JSON, non-default values only, atomic writes).

    Format: ``{"format": "xcell-params", "version": 1, "values": {"NAME": value, ...}}``.
    Unknown names (a parameter removed by an update) and invalid values are skipped with a
    warning, keeping the rest.  A file that is not valid JSON or not of this format is moved
    aside to ``<name>.corrupt-N`` and all parameters stay at their defaults.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)

    def save(self, registry: ParamRegistry) -> None:
        """Write the non-default values atomically."""
        persist.atomic_write_json(self.path, {"format": PARAM_FILE_FORMAT,
                                              "version": PARAM_FILE_VERSION,
                                              "values": registry.non_default_values()})

    def load_into(self, registry: ParamRegistry) -> ParamLoadReport:
        """Apply the file's values to ``registry`` (listeners are not called)."""
        report = ParamLoadReport()
        res = persist.read_json_or_quarantine(self.path, "parameter file")
        if res.status == "ok":
            problem = _check_param_file(res.data)
            if problem:
                res = persist.report_corrupt(self.path, "parameter file", problem)
        if res.status != "ok":
            report.corrupt = res.status == "corrupt"
            report.moved_to = res.moved_to
            return report
        data = res.data
        for name, raw in data["values"].items():
            if name not in registry:
                report.skipped[name] = "unknown parameter"
                log.warning("parameter file %s: unknown parameter %s ignored", self.path, name)
                continue
            try:
                report.applied[name] = registry.set(name, raw, source=SOURCE_FILE, notify=False)
            except ParamError as err:
                report.skipped[name] = str(err)
                log.warning("parameter file %s: %s; default kept", self.path, err)
        return report

    def attach(self, registry: ParamRegistry,
               on_error: Callable[[str], None] | None = None) -> Callable[[], None]:
        """Save after every change (parameter sets are rare); returns the detach function.
        A save that fails (disk full, state directory gone) keeps the value in memory, logs an
        error and calls ``on_error(text)`` so the ground station is told it was not saved."""
        def save(_change) -> None:
            try:
                self.save(registry)
            except OSError as exc:
                text = f"Param save failed: {exc.strerror or exc}"
                log.error("%s (%s)", text, self.path)
                if on_error is not None:
                    on_error(text)
        return registry.add_listener(save)


def _check_param_file(data: Any) -> str | None:
    if not isinstance(data, dict):
        return "top level is not an object"
    if data.get("format") != PARAM_FILE_FORMAT:
        return f"format is {data.get('format')!r}, expected {PARAM_FILE_FORMAT!r}"
    if data.get("version") != PARAM_FILE_VERSION:
        return f"unsupported version {data.get('version')!r}"
    values = data.get("values")
    if not isinstance(values, dict):
        return "'values' is not an object"
    for name, v in values.items():
        if not isinstance(v, int | float) or isinstance(v, bool):
            return f"value of {name} is not a number"
    return None


# ------------------------------------------------------------------------------------------
# The X-Cell parameter table
# ------------------------------------------------------------------------------------------

U8, I8, U16, I16, I32, F = (PARAM_TYPE_UINT8, PARAM_TYPE_INT8, PARAM_TYPE_UINT16,
                            PARAM_TYPE_INT16, PARAM_TYPE_INT32, PARAM_TYPE_REAL32)

# name, type, default, min, max, units, description[, extra keyword arguments]
# ArduPilot names keep ArduPilot's meaning and units (Copter 4.x); the lead extends this table.
STANDARD_PARAM_TABLE: tuple[tuple, ...] = (
    # --- identity / GCS failsafe -----------------------------------------------------------
    ("SYSID_THISMAV", I16, 1, 1, 255, "", "MAVLink system id of this vehicle",
     {"reboot_required": True}),
    ("SYSID_MYGCS", I16, 255, 1, 255, "", "MAVLink system id of the ground station whose "
     "HEARTBEATs (MAV_TYPE_GCS) keep the GCS failsafe from triggering; heartbeats from other "
     "system ids (e.g. MAVSDK's default 245) do not count. Takes effect at once"),
    ("FS_GCS_ENABLE", I8, 0, 0, 5, "", "GCS failsafe action",
     {"values": {0: "Disabled", 1: "RTL", 2: "RTL or continue mission in AUTO",
                 3: "SmartRTL or RTL (RTL here)", 4: "SmartRTL or Land (Land here)",
                 5: "Land"}}),
    ("FS_GCS_TIMEOUT", F, 5.0, 2.0, 120.0, "s", "GCS heartbeat loss time before the GCS "
     "failsafe acts"),
    # --- geofence --------------------------------------------------------------------------
    ("FENCE_ENABLE", I8, 0, 0, 1, "", "Geofence enable", {"values": {0: "Off", 1: "On"}}),
    ("FENCE_TYPE", I8, 7, 0, 15, "", "Enabled fence types (bitmask): 1 max altitude, "
     "2 circle around home, 4 inclusion/exclusion polygons and circles from the fence "
     "mission (stay inside every inclusion zone and outside every exclusion zone), "
     "8 min altitude"),
    ("FENCE_ACTION", I8, 1, 0, 5, "", "Fence breach action",
     {"values": {0: "Report only", 1: "RTL or Land", 2: "Always Land",
                 3: "SmartRTL or RTL or Land", 4: "Brake or Land", 5: "SmartRTL or Land"}}),
    ("FENCE_ALT_MAX", F, 100.0, 10.0, 1000.0, "m", "Maximum altitude above home"),
    ("FENCE_RADIUS", F, 300.0, 30.0, 10000.0, "m", "Circular fence radius around home"),
    # --- return to launch ------------------------------------------------------------------
    ("RTL_ALT", I32, 1500, 200, 300000, "cm", "RTL return altitude above home "
     "(0 = current altitude)"),
    ("RTL_SPEED", I16, 0, 0, 2000, "cm/s", "RTL horizontal speed (0 = WPNAV_SPEED)"),
    # --- waypoint navigation ---------------------------------------------------------------
    ("WPNAV_SPEED", F, 500.0, 20.0, 2000.0, "cm/s", "Horizontal speed between waypoints"),
    ("WPNAV_SPEED_UP", F, 250.0, 10.0, 1000.0, "cm/s", "Climb speed in AUTO/GUIDED/RTL"),
    ("WPNAV_SPEED_DN", F, 150.0, 10.0, 500.0, "cm/s", "Descent speed in AUTO/GUIDED/RTL"),
    ("WPNAV_RADIUS", F, 200.0, 5.0, 1000.0, "cm", "Waypoint acceptance radius"),
    ("WPNAV_ACCEL", F, 250.0, 50.0, 500.0, "cm/s/s", "Horizontal acceleration limit in "
     "waypoint navigation"),
    # --- takeoff / landing / attitude ------------------------------------------------------
    ("LAND_SPEED", I16, 50, 30, 200, "cm/s", "Final descent speed when landing"),
    ("PILOT_TKOFF_ALT", F, 0.0, 0.0, 1000.0, "cm", "Takeoff altitude for takeoff commands "
     "without altitude"),
    ("ANGLE_MAX", I16, 3000, 1000, 8000, "cdeg", "Maximum lean angle in all modes"),
    ("ARMING_CHECK", I32, 1, 0, 1, "", "Pre-arm checks: 1 all (filter healthy, 3D fix, on the "
     "ground, rotor stopped, fuel above BATT_LOW_MAH), 0 none"),
    ("DISARM_DELAY", I8, 10, 0, 127, "s", "Auto-disarm delay after landing (0 = off)"),
    # --- EKF failsafe ----------------------------------------------------------------------
    ("FS_EKF_ACTION", I8, 1, 1, 3, "", "Navigation filter failsafe action",
     {"values": {1: "Land", 2: "AltHold", 3: "Land even in STABILIZE"}}),
    ("FS_EKF_THRESH", F, 0.8, 0.0, 1.0, "", "0 disables the navigation-filter failsafe; above 0 "
     "it acts when the filter reports unhealthy (innovation gates, timeouts)"),
    # --- fuel: ArduPilot's battery monitor in its fuel-flow meaning (1 mAh = 1 ml) ----------
    ("BATT_CAPACITY", I32, 500, 10, 20000, "ml", "Fuel tank capacity (fuel-flow monitor: "
     "mAh = ml); the gauge assumes a full tank at start and subtracts the metered flow"),
    ("BATT_LOW_MAH", F, 100.0, 0.0, 20000.0, "ml", "Fuel remaining that triggers the low-fuel "
     "failsafe and refuses arming (0 = off; ArduPilot defaults to 0, on here for a glow "
     "helicopter)"),
    ("BATT_CRT_MAH", F, 50.0, 0.0, 20000.0, "ml", "Fuel remaining that triggers the critical-"
     "fuel failsafe (0 = off; ArduPilot defaults to 0, on here for a glow helicopter)"),
    ("BATT_FS_LOW_ACT", I8, 2, 0, 2, "", "Low-fuel failsafe action (ArduPilot defaults to 0, "
     "RTL here for a glow helicopter)", {"values": {0: "Warn only", 1: "Land", 2: "RTL"}}),
    ("BATT_FS_CRT_ACT", I8, 1, 0, 2, "", "Critical-fuel failsafe action (ArduPilot defaults "
     "to 0, Land here for a glow helicopter)", {"values": {0: "Warn only", 1: "Land",
                                                           2: "RTL"}}),
    # --- controller: LQR weights of the design (changing one redesigns the gains in flight) -
    ("XC_LQR_Q_UV", F, 1.0, 0.0, 1000.0, "s^2/m^2", "LQR weight on horizontal body-velocity error"),
    ("XC_LQR_Q_W", F, 4.0, 0.0, 1000.0, "s^2/m^2", "LQR weight on vertical body-velocity error"),
    ("XC_LQR_Q_TILT", F, 8.0, 0.0, 10000.0, "1/rad^2", "LQR weight on roll and pitch error"),
    ("XC_LQR_Q_YAW", F, 30.0, 0.0, 10000.0, "1/rad^2", "LQR weight on heading error"),
    ("XC_LQR_Q_PQ", F, 0.5, 0.0, 10000.0, "s^2/rad^2", "LQR weight on roll and pitch rate"),
    ("XC_LQR_Q_R", F, 5.0, 0.0, 10000.0, "s^2/rad^2", "LQR weight on yaw rate"),
    ("XC_LQR_Q_FLAP", F, 0.1, 0.0, 1000.0, "1/rad^2", "LQR weight on rotor flapping a1, b1"),
    ("XC_LQR_QI_UV", F, 0.3, 0.0, 1000.0, "1/m^2", "LQR weight on the horizontal velocity "
     "integrators"),
    ("XC_LQR_QI_W", F, 1.0, 0.0, 1000.0, "1/m^2", "LQR weight on the vertical velocity "
     "integrator"),
    ("XC_LQR_QI_YAW", F, 2.0, 0.0, 1000.0, "1/(rad^2 s^2)", "LQR weight on the heading "
     "integrator"),
    ("XC_LQR_R_CYC", F, 3000.0, 1.0, 1e6, "1/rad^2", "LQR weight on cyclic pitch"),
    ("XC_LQR_R_COL", F, 1000.0, 1.0, 1e6, "1/rad^2", "LQR weight on collective pitch"),
    ("XC_LQR_R_PED", F, 500.0, 1.0, 1e6, "1/rad^2", "LQR weight on tail-rotor pitch"),
    ("XC_VEL_ERR_MAX", F, 3.0, 0.5, 10.0, "m/s", "Velocity error the controller acts on "
     "(bounds the attitude a velocity step asks for)"),
    ("XC_YAWRATE_MAX", F, 45.0, 5.0, 180.0, "deg/s", "Maximum commanded yaw rate"),
    # --- rotor speed (the airframe's governor holds it; the autopilot sets and ramps it) ----
    ("XC_GOV_RPM", F, 1595.0, 1300.0, 1750.0, "rpm", "Main-rotor speed setpoint sent to the "
     "governor (1595 rpm = 167 rad/s, nominal)"),
    ("XC_GOV_RAMP_S", F, 8.0, 2.0, 60.0, "s", "Rotor run-up time from arming to the setpoint"),
    # --- navigation filter (applied at start and after a reboot) ----------------------------
    ("EK_GPS_P_NSE", F, 0.5, 0.05, 10.0, "m", "GPS horizontal position noise (1 sigma)",
     {"reboot_required": True}),
    ("EK_GPS_V_NSE", F, 0.1, 0.02, 5.0, "m/s", "GPS velocity noise (1 sigma)",
     {"reboot_required": True}),
    ("EK_GPS_DELAY", I16, 100, 0, 250, "ms", "GPS measurement delay",
     {"reboot_required": True}),
    ("EK_BARO_NSE", F, 0.3, 0.05, 10.0, "m", "Barometric altitude noise (1 sigma)",
     {"reboot_required": True}),
    ("EK_MAG_NSE", F, 0.005, 0.0005, 0.5, "Gauss", "Magnetometer noise (1 sigma)",
     {"reboot_required": True}),
    ("EK_GYR_NSE", F, 0.005, 0.0001, 0.5, "rad/s", "Gyro noise (1 sigma per sample)",
     {"reboot_required": True}),
    ("EK_MAG_DEC", F, 0.0, -180.0, 180.0, "deg", "Magnetic declination at home",
     {"reboot_required": True}),
    # --- SYSTEMID (mode 25) excitation: ArduPilot's names (autopilot/sysid.py) ---------------
    ("SID_AXIS", I8, 1, 1, 5, "", "Control axis SYSTEMID excites",
     {"values": {1: "Longitudinal cyclic", 2: "Lateral cyclic", 3: "Collective", 4: "Pedal",
                 5: "Throttle (governor setpoint)"}}),
    ("SID_MAGNITUDE", F, 0.01, 0.0, 0.3, "rad", "Excitation amplitude in blade pitch (axis 5: "
     "fraction of the rotor-speed setpoint); SYSTEMID refuses 0 and more than 0.1 (pedal 0.3)"),
    ("SID_T_FADE_IN", F, 1.0, 0.0, 20.0, "s", "Fade-in time (3211/doublet: settling wait before "
     "the waveform)"),
    ("SID_T_REC", F, 5.0, 0.0, 255.0, "s", "Recording time at full amplitude (the 3211 needs "
     "7 SID_T_UNIT, the doublet 2)"),
    ("SID_T_FADE_OUT", F, 1.0, 0.0, 20.0, "s", "Fade-out time"),
    ("SID_F_START_HZ", F, 0.5, 0.01, 100.0, "Hz", "Chirp start frequency"),
    ("SID_F_STOP_HZ", F, 5.0, 0.01, 100.0, "Hz", "Chirp stop frequency"),
    ("SID_WAVEFORM", I8, 0, 0, 2, "", "Excitation waveform",
     {"values": {0: "3211", 1: "Doublet", 2: "Chirp"}}),
    ("SID_T_UNIT", F, 0.3, 0.01, 10.0, "s", "Unit interval of the 3211 and the doublet"),
    ("XC_SID_OPENLOOP", I8, 0, 0, 1, "", "Feedback on the excited axis during SYSTEMID: 0 the "
     "waveform is added to the live controller output (closed loop, default), 1 the "
     "controller's output on that axis is frozen at its fade-in average for the recording (open "
     "loop, as the thesis flew; a hovering X-Cell drifts and pitches without it)",
     {"values": {0: "Closed loop", 1: "Open loop on the excited axis"}}),
    # --- online identification (autopilot/identification_live.py) -----------------------------
    ("XC_ID_ENABLE", I8, 1, 0, 1, "", "Online identification of the stability and control "
     "derivatives while flying (published as NAMED_VALUE_FLOAT, Zenoh and a CSV beside the "
     ".tlog)", {"values": {0: "Off", 1: "On"}}),
    ("XC_ID_METHOD", I8, 2, 0, 2, "", "Online identification method (default RLS: the RBF/OLS "
     "methods cost ~75 ms per update today, see the note of issue 10)",
     {"values": {0: "Delta method", 1: "Modified delta method", 2: "Recursive least squares"}}),
    ("XC_ID_WINDOW", I16, 150, 50, 150, "", "Moving window of the online identification, 50 Hz "
     "samples (50, 100 or 150)"),
    # --- reconfigurable control (autopilot/reconfig/) ----------------------------------------
    ("XC_RFC_MODE", I8, 0, 0, 2, "", "Reconfigurable control: 0 fixed gains, 1 LQR redesign on "
     "the online-estimated model (checked before each swap, bumpless), 2 NN-RFC (not available: "
     "refused, the current mode stays); changeable in flight",
     {"values": {0: "Fixed gains", 1: "LQR redesign", 2: "NN-RFC"}}),
    ("XC_RFC_THRESH", F, 0.1, 0.01, 1.0, "", "Relative change of an estimated model entry that "
     "triggers an LQR redesign in XC_RFC_MODE 1 (after a detected fault: a fifth of it)"),
    ("XC_RFC_EXCITE", I8, 1, 0, 2, "", "Automatic excitation for the redesign (closed-loop 3211 "
     "of XC_RFC_EXC_MAG on one axis at a time, only in a steady hover, stopped at once by a "
     "manoeuvre, a mode change or 0.35 rad of tilt): 0 off, 1 after a detected fault on the axes "
     "it points to or a hover position error above 1.5 m (in XC_RFC_MODE 1 only), 2 also every "
     "XC_RFC_EXC_PER s of hover on both cyclic axes (any mode: a cyclic loss of effectiveness is "
     "then detected from the estimates). With it on, the redesign takes the cyclic "
     "effectiveness from the excitation, not from the identification's tables",
     {"values": {0: "Off", 1: "After a fault", 2: "After a fault and periodically"}}),
    ("XC_RFC_EXC_MAG", F, 0.005, 0.002, 0.05, "rad", "Magnitude of the automatic 3211 (blade "
     "pitch; 0.2 s units: a 1.4 s multistep)"),
    ("XC_RFC_EXC_PER", F, 20.0, 5.0, 600.0, "s", "Period of the automatic excitation with "
     "XC_RFC_EXCITE 2 (sim time in a steady hover)"),
    ("XC_RFC_RNORM", F, 1.0, 0.0, 1.0, "", "Effectiveness normalisation of the redesign: the "
     "cyclic input weights R_lon, R_lat are scaled by (estimated / nominal A_lon, B_lat)^(2 x "
     "this); 1 restores the nominal closed loop after a loss of effectiveness, 0 re-solves with "
     "the same weights (gains rise only partly)"),
    # --- MAVLink 2 signing (autopilot/mavlink/signing.py; the key is set by SETUP_SIGNING) ----
    ("XC_SIGN_REQUIRE", I8, 1, 0, 1, "", "With a signing key set: 1 every link rejects unsigned "
     "and wrongly signed messages (ArduPilot's behaviour on its telemetry ports; we have no USB "
     "port to exempt), 0 only links on which a correctly signed message has arrived do (links "
     "of unsigned ground stations stay open). No effect without a key. Takes effect at once",
     {"values": {0: "Links that have signed", 1: "Every link"}}),
    ("XC_SIGN_TLM_OPEN", I8, 1, 0, 1, "", "With a signing key set: 1 telemetry still flows to "
     "links that have sent nothing correctly signed and they may read parameters and missions "
     "unsigned (ArduPilot: telemetry downlink unaffected), 0 such links get nothing and only "
     "RADIO_STATUS is accepted unsigned. Takes effect at once",
     {"values": {0: "Signed links only", 1: "Read-only open"}}),
    # --- MAVLink link input budget (autopilot/mavlink/links.py) --------------------------------
    ("XC_GCS_RX_BPS", I32, 32768, 0, 10000000, "B/s", "Input budget of every TCP and UDP "
     "MAVLink link, bytes per wall second (bucket of 8192 B): a flooding or babbling peer is "
     "read at this rate (TCP: the rest waits, flow control; UDP: the excess is discarded and "
     "counted), so it cannot take the CPU of the 400 Hz loop; 0 disables the budget. "
     "Takes effect at once"),
)


def defs_from_table(table: Iterable[tuple]) -> list[ParamDef]:
    """ParamDefs from rows ``(name, type, default, min, max, units, description[, kwargs])``."""
    out = []
    for row in table:
        name, ptype, default, lo, hi, units, desc, *rest = row
        kwargs = rest[0] if rest else {}
        out.append(ParamDef(name, ptype, default, lo, hi, units, desc, **kwargs))
    return out


def standard_param_defs(system_id: int = 1) -> list[ParamDef]:
    """The X-Cell parameter set; ``SYSID_THISMAV`` defaults to ``system_id`` (instance N+1)."""
    defs = defs_from_table(STANDARD_PARAM_TABLE)
    for i, d in enumerate(defs):
        if d.name == "SYSID_THISMAV":
            defs[i] = ParamDef(d.name, d.param_type, system_id, d.min, d.max, d.units,
                               d.description, reboot_required=True)
    return defs


def standard_registry(system_id: int = 1, extra: Iterable[ParamDef] = ()) -> ParamRegistry:
    """A registry with :func:`standard_param_defs` plus ``extra`` definitions."""
    return ParamRegistry([*standard_param_defs(system_id), *extra])
