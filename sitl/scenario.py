"""Scenario files: the world, the sensors' settings and the faults of one SITL run (TOML).

Every table is optional; every key is checked (unknown keys, wrong types, out-of-range values
and unknown names raise :class:`ScenarioError` naming the file, the table and the key). Units:
seconds, metres, m/s, degrees, kg, rad, rad/s. Times are simulated time since the start of the
run. See ``sitl/scenarios/example.toml`` for a file that uses every section.

``[scenario]``
    ``name`` (str), ``description`` (str), ``duration`` (s > 0; the run length, optional).

``[home]``
    ``lat``, ``lon`` (deg WGS84, required when the table is given), ``alt`` (m MSL, default 0),
    ``heading`` (deg, initial yaw, -360..360, default 0). No table: the SITL's default home.

``[wind]``
    Steady wind. ``speed`` (m/s >= 0), ``direction`` (deg 0..360, the direction the wind blows
    FROM, meteorological convention), ``vertical`` (m/s, positive UP: an updraft). Default calm.

``[turbulence]``
    ``level`` = ``"none"`` | ``"light"`` | ``"moderate"`` | ``"severe"`` | ``"custom"``
    (default none). The environment model maps the named levels to Dryden intensities. Only with
    ``"custom"``: ``sigma_u``, ``sigma_v``, ``sigma_w`` (m/s >= 0, required) and optional length
    scales ``length_u``, ``length_v``, ``length_w`` (m > 0; absent: the model's altitude law).

``[[gust]]`` (any number)
    Discrete gust added to the wind: ``t`` (s >= 0), ``duration`` (s > 0), ``amplitude``
    ``[north, east, down]`` (m/s), ``shape`` = ``"1-cosine"`` (default; a pulse that rises to
    the amplitude at mid-duration and back to zero) or ``"step"`` (constant over the duration).

``[sensors.imu]``, ``[sensors.gps]``, ``[sensors.baro]``, ``[sensors.mag]``
    Free-form overrides of the sensors' settings: key = number, bool, string or an array of
    them. When the caller passes ``sensor_configs`` (sensor name -> config dataclass) the
    sensor names are its keys, every key must be a field of the dataclass and the value must
    fit the field's type; :func:`apply_sensor_overrides` then builds the overridden config.

``[fuel]``
    The glow-engine fuel tank (:mod:`sitl.world.fuel`): ``capacity_ml`` (ml > 0, default 500),
    ``initial_ml`` (ml, 0..capacity_ml, default full), ``bsfc_kg_per_kwh`` (brake-specific fuel
    consumption, kg/kWh > 0, default 1.8), ``density_kg_per_l`` (kg/L > 0, default 0.80). No
    table: the default tank, full.

``[hil_link]``
    Faults of the HIL link between the SITL and its autopilot, applied by the SITL to every
    datagram it sends and receives (:mod:`sitl.linkfaults`; seeded by the run's seed, the same
    datagram always meets the same fate): ``loss`` (probability 0..0.5 that a datagram is
    dropped), ``duplicate`` (0..0.5, sent twice), ``delay_ms`` (0..1000, one-way delay),
    ``reorder`` (bool: each datagram is delayed by a further random 0..``delay_ms``, so
    datagrams overtake each other; needs ``delay_ms`` > 0), ``direction`` = ``"both"``
    (default) | ``"to_autopilot"`` | ``"from_autopilot"``. No table: a perfect link.

``[[fault]]`` (any number)
    Common keys: ``t`` (s >= 0, required in a file), ``kind`` (below), optional ``id`` (unique
    name; default ``fault<N>``, N = 1-based position in the file), optional end: ``duration``
    (s > 0) or ``until`` (absolute s > t), not both; without one the fault stays until cleared.

    Channels: ``lon`` (0, longitudinal cyclic), ``lat`` (1, lateral cyclic), ``col`` (2,
    collective), ``ped`` (3, tail pedal), ``thr`` (4, engine throttle; alias ``throttle``), by
    name or number. Actuator values are in HIL command units: -1..1, throttle 0..1. A ``factor``
    is the REMAINING fraction: 1 = healthy, 0.5 = half effectiveness/power, 0 = total loss.

    =====================  ==================================================================
    kind                   parameters
    =====================  ==================================================================
    actuator_loe           ``channel``, ``factor`` (0..1): loss of effectiveness
    actuator_stuck         ``channel``, ``at`` = value or ``"current"`` (default current)
    actuator_bias          ``channel``, ``bias`` (-1..1, added to the command)
    actuator_rate_limit    ``channel``, ``rate_rad_s`` (> 0, servo slew limit)
    engine_power           ``factor`` (0..1): available engine power
    tail_rotor             ``factor`` (0..1): tail-rotor thrust effectiveness
    payload                ``mass_kg`` (added point mass, negative = released),
                           ``position_body_m`` [x, y, z] (from the nominal c.g., body axes)
    cg_shift               ``offset_body_m`` [x, y, z]
    gps_loss               (none): no GPS fixes
    gyro_bias_jump         ``bias_rad_s`` [x, y, z], added to the gyro bias
    fuel_leak              ``rate_ml_s`` (> 0): the tank leaks; the fuel-flow sensor does not
                           see it (several leaks add up)
    clear                  ``target`` (a fault id, or ``"all"``) or ``target_kind`` (a kind,
                           optionally with ``channel``): ends matching active faults
    =====================  ==================================================================

Faults at run time (:class:`FaultSchedule` ``add``) use the same dataclasses, built from a dict
(:func:`parse_fault_dict`) or a one-line command (:func:`parse_fault_command`):
``fault engine_power factor=0.5 duration=10`` (leading ``fault`` optional; values as in TOML,
bare words are strings; without ``t`` the fault starts at the next step).

The active-faults bitmask (truth log column ``faults_mask``) has one bit per kind, and per
channel for the actuator kinds: :func:`fault_bit_legend`.
"""

from __future__ import annotations

import dataclasses
import math
import os
import tomllib
import types
import typing
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from heapq import heappop, heappush
from typing import Any, ClassVar, NamedTuple

CHANNEL_NAMES = ("lon", "lat", "col", "ped", "thr")
_CHANNEL_ALIASES = {"throttle": 4}
THROTTLE_CHANNEL = 4
TURBULENCE_LEVELS = ("none", "light", "moderate", "severe", "custom")
GUST_SHAPES = ("1-cosine", "step")
DEFAULT_SENSORS = ("imu", "gps", "baro", "mag")


class ScenarioError(ValueError):
    """A scenario file, dict or command is invalid. ``file``, ``table`` and ``key`` say where
    (None when not applicable); ``reason`` says what."""

    def __init__(self, reason: str, *, file: str | None = None, table: str | None = None,
                 key: str | None = None) -> None:
        self.reason = reason
        self.file = file
        self.table = table
        self.key = key
        where = ": ".join(p for p in (
            file, f"[{table}]" if table and not table.startswith(("[", "(")) else table,
            f"key '{key}'" if key else None) if p)
        super().__init__(f"{where}: {reason}" if where else reason)


# --- world -------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Home:
    """Start position and heading: WGS84 deg, MSL m, deg (0 = north, clockwise)."""

    lat_deg: float
    lon_deg: float
    alt_m: float = 0.0
    heading_deg: float = 0.0


@dataclass(frozen=True)
class Wind:
    """Steady wind: speed m/s, direction FROM deg (0 = from north), vertical m/s up."""

    speed_m_s: float = 0.0
    direction_from_deg: float = 0.0
    vertical_up_m_s: float = 0.0

    def ned_m_s(self) -> tuple[float, float, float]:
        """Air velocity in NED (m/s): a wind from the north blows towards the south."""
        d = math.radians(self.direction_from_deg)
        return (-self.speed_m_s * math.cos(d), -self.speed_m_s * math.sin(d),
                -self.vertical_up_m_s)


@dataclass(frozen=True)
class Turbulence:
    """Turbulence level; sigmas (m/s) and length scales (m) only for level 'custom'."""

    level: str = "none"
    sigma_u_m_s: float | None = None
    sigma_v_m_s: float | None = None
    sigma_w_m_s: float | None = None
    length_u_m: float | None = None
    length_v_m: float | None = None
    length_w_m: float | None = None


@dataclass(frozen=True)
class Gust:
    """Discrete gust: start s, duration s, peak air velocity NED m/s, shape."""

    t_s: float
    duration_s: float
    amplitude_ned_m_s: tuple[float, float, float]
    shape: str = "1-cosine"

    def velocity_ned_m_s(self, t_s: float) -> tuple[float, float, float]:
        """Gust air velocity NED (m/s) at sim time ``t_s`` (zero outside the gust)."""
        x = (t_s - self.t_s) / self.duration_s
        if not 0.0 <= x <= 1.0:
            return (0.0, 0.0, 0.0)
        k = 1.0 if self.shape == "step" else 0.5 * (1.0 - math.cos(2.0 * math.pi * x))
        a = self.amplitude_ned_m_s
        return (k * a[0], k * a[1], k * a[2])


@dataclass(frozen=True)
class Fuel:
    """The fuel tank: capacity and initial fuel in ml (initial None: full), BSFC in kg/kWh,
    density in kg/L (defaults: :mod:`sitl.world.fuel`)."""

    capacity_ml: float = 500.0
    initial_ml: float | None = None
    bsfc_kg_per_kwh: float = 1.8
    density_kg_per_l: float = 0.80


HIL_LINK_DIRECTIONS = ("both", "to_autopilot", "from_autopilot")


@dataclass(frozen=True)
class HilLink:
    """HIL link faults (``[hil_link]``): drop and duplicate probabilities, one-way delay (ms),
    reordering, and which direction they apply to. The default is a perfect link."""

    loss: float = 0.0
    duplicate: float = 0.0
    delay_ms: float = 0.0
    reorder: bool = False
    direction: str = "both"

    @property
    def active(self) -> bool:
        return self.loss > 0 or self.duplicate > 0 or self.delay_ms > 0


# --- faults ------------------------------------------------------------------------------------

@dataclass(frozen=True, kw_only=True)
class Fault:
    """Common part of every fault. ``t_s`` None (run time only): at the next step.
    ``duration_s`` / ``until_s``: optional end (relative / absolute), never both."""

    KIND: ClassVar[str] = ""
    id: str = ""
    t_s: float | None = None
    duration_s: float | None = None
    until_s: float | None = None

    @property
    def kind(self) -> str:
        return self.KIND

    @property
    def mask_bit(self) -> int:
        """This fault's bit in the active-faults bitmask (0 for 'clear')."""
        if self.KIND in _ACTUATOR_KINDS:
            bit = _FAULT_BITS[f"{self.KIND}.{CHANNEL_NAMES[self.channel]}"]  # type: ignore
        else:
            bit = _FAULT_BITS.get(self.KIND)  # None for 'clear'
        return 0 if bit is None else 1 << bit

    def end_time_s(self, start_s: float) -> float | None:
        """Sim time the fault ends if it started at ``start_s`` (None: until cleared)."""
        if self.duration_s is not None:
            # to the microsecond: sim time advances in whole microseconds, and 0.1 + 0.05
            # must end at the step stamped 150000 us, not one after it
            return round((start_s + self.duration_s) * 1e6) / 1e6
        return self.until_s


@dataclass(frozen=True, kw_only=True)
class ActuatorLoss(Fault):
    KIND: ClassVar[str] = "actuator_loe"
    channel: int
    factor: float


@dataclass(frozen=True, kw_only=True)
class ActuatorStuck(Fault):
    """``at`` None: stuck where the actuator is when the fault starts ('current')."""

    KIND: ClassVar[str] = "actuator_stuck"
    channel: int
    at: float | None = None


@dataclass(frozen=True, kw_only=True)
class ActuatorBias(Fault):
    KIND: ClassVar[str] = "actuator_bias"
    channel: int
    bias: float


@dataclass(frozen=True, kw_only=True)
class ActuatorRateLimit(Fault):
    KIND: ClassVar[str] = "actuator_rate_limit"
    channel: int
    rate_rad_s: float


@dataclass(frozen=True, kw_only=True)
class EnginePowerLoss(Fault):
    KIND: ClassVar[str] = "engine_power"
    factor: float


@dataclass(frozen=True, kw_only=True)
class TailRotorLoss(Fault):
    KIND: ClassVar[str] = "tail_rotor"
    factor: float


@dataclass(frozen=True, kw_only=True)
class PayloadChange(Fault):
    KIND: ClassVar[str] = "payload"
    mass_kg: float
    position_body_m: tuple[float, float, float]


@dataclass(frozen=True, kw_only=True)
class CgShift(Fault):
    KIND: ClassVar[str] = "cg_shift"
    offset_body_m: tuple[float, float, float]


@dataclass(frozen=True, kw_only=True)
class GpsLoss(Fault):
    KIND: ClassVar[str] = "gps_loss"


@dataclass(frozen=True, kw_only=True)
class GyroBiasJump(Fault):
    KIND: ClassVar[str] = "gyro_bias_jump"
    bias_rad_s: tuple[float, float, float]


@dataclass(frozen=True, kw_only=True)
class FuelLeak(Fault):
    """The tank leaks ``rate_ml_s`` (ml/s) upstream of the fuel-flow sensor (it does not see it)."""

    KIND: ClassVar[str] = "fuel_leak"
    rate_ml_s: float


@dataclass(frozen=True, kw_only=True)
class ClearFault(Fault):
    """Ends active faults: the one with id ``target`` (``"all"``: every one), or every one of
    kind ``target_kind`` (on ``channel`` if given)."""

    KIND: ClassVar[str] = "clear"
    target: str | None = None
    target_kind: str | None = None
    channel: int | None = None

    def matches(self, fault: Fault) -> bool:
        if self.target is not None:
            return self.target == "all" or fault.id == self.target
        if self.target_kind != fault.KIND:
            return False
        return self.channel is None or getattr(fault, "channel", None) == self.channel


FAULT_CLASSES: dict[str, type[Fault]] = {c.KIND: c for c in (
    ActuatorLoss, ActuatorStuck, ActuatorBias, ActuatorRateLimit, EnginePowerLoss,
    TailRotorLoss, PayloadChange, CgShift, GpsLoss, GyroBiasJump, FuelLeak, ClearFault)}
FAULT_KINDS = tuple(FAULT_CLASSES)
_ACTUATOR_KINDS = ("actuator_loe", "actuator_stuck", "actuator_bias", "actuator_rate_limit")


def _fault_bits() -> dict[str, int]:
    bits: dict[str, int] = {}
    for kind in _ACTUATOR_KINDS:
        for ch in CHANNEL_NAMES:
            bits[f"{kind}.{ch}"] = len(bits)
    for kind in FAULT_KINDS:
        if kind not in _ACTUATOR_KINDS and kind != "clear":
            bits[kind] = len(bits)
    return bits


_FAULT_BITS = _fault_bits()


def fault_bit_legend() -> dict[str, int]:
    """Bit index of each fault (``kind`` or ``kind.channel``) in the active-faults bitmask."""
    return dict(_FAULT_BITS)


# --- value checking ----------------------------------------------------------------------------

class _Ctx(NamedTuple):
    file: str | None
    table: str

    def error(self, key: str | None, reason: str) -> ScenarioError:
        return ScenarioError(reason, file=self.file, table=self.table, key=key)


def _describe(v: Any) -> str:
    if isinstance(v, bool):
        return f"boolean {str(v).lower()}"
    if isinstance(v, str):
        return f"string {v!r}"
    if isinstance(v, dict):
        return "a table"
    if isinstance(v, list):
        return "an array"
    return f"{type(v).__name__} {v!r}"


def _number(v: Any, ctx: _Ctx, key: str, lo: float | None = None, hi: float | None = None,
            *, lo_open: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, int | float):
        raise ctx.error(key, f"expected a number, got {_describe(v)}")
    x = float(v)
    if not math.isfinite(x):
        raise ctx.error(key, f"must be finite, got {v}")
    if lo is not None and (x < lo or (lo_open and x == lo)):
        raise ctx.error(key, f"must be {'>' if lo_open else '>='} {lo:g}, got {x:g}")
    if hi is not None and x > hi:
        raise ctx.error(key, f"must be <= {hi:g}, got {x:g}")
    return x


def _vec3(v: Any, ctx: _Ctx, key: str) -> tuple[float, float, float]:
    if not isinstance(v, list | tuple) or len(v) != 3:
        raise ctx.error(key, f"expected an array of 3 numbers, got {_describe(v)}"
                        + (f" of length {len(v)}" if isinstance(v, list | tuple) else ""))
    return tuple(_number(x, ctx, key) for x in v)  # type: ignore[return-value]


def _string(v: Any, ctx: _Ctx, key: str) -> str:
    if not isinstance(v, str):
        raise ctx.error(key, f"expected a string, got {_describe(v)}")
    return v


def _choice(v: Any, ctx: _Ctx, key: str, choices: Iterable[str]) -> str:
    s = _string(v, ctx, key)
    choices = tuple(choices)
    if s not in choices:
        raise ctx.error(key, f"unknown value {s!r} (expected one of {', '.join(choices)})")
    return s


def _channel(v: Any, ctx: _Ctx, key: str) -> int:
    if isinstance(v, str):
        name = v.strip().lower()
        if name in CHANNEL_NAMES:
            return CHANNEL_NAMES.index(name)
        if name in _CHANNEL_ALIASES:
            return _CHANNEL_ALIASES[name]
    elif isinstance(v, int) and not isinstance(v, bool) and 0 <= v < len(CHANNEL_NAMES):
        return v
    raise ctx.error(key, f"unknown channel {v!r} (expected one of "
                    f"{', '.join(CHANNEL_NAMES)}, throttle or 0..{len(CHANNEL_NAMES) - 1})")


def _check_keys(table: Mapping[str, Any], ctx: _Ctx, allowed: Iterable[str],
                required: Iterable[str] = ()) -> None:
    allowed = tuple(allowed)
    for k in table:
        if k not in allowed:
            raise ctx.error(k, f"unknown key (allowed: {', '.join(allowed) or 'none'})")
    for k in required:
        if k not in table:
            raise ctx.error(k, "missing required key")


def _table(v: Any, ctx: _Ctx) -> Mapping[str, Any]:
    if not isinstance(v, dict):
        raise ctx.error(None, f"expected a table, got {_describe(v)}")
    return v


# --- faults: parsing ---------------------------------------------------------------------------

_COMMON_FAULT_KEYS = ("t", "kind", "id", "duration", "until")
_FRACTION = {"lo": 0.0, "hi": 1.0}

# kind -> {key: (field name, parser(value, ctx, key) -> value, required)}
_Parser = Callable[[Any, _Ctx, str], Any]
_FAULT_PARAMS: dict[str, dict[str, tuple[str, _Parser, bool]]] = {
    "actuator_loe": {"channel": ("channel", _channel, True),
                     "factor": ("factor", lambda v, c, k: _number(v, c, k, **_FRACTION), True)},
    "actuator_stuck": {"channel": ("channel", _channel, True),
                       "at": ("at", lambda v, c, k: v, False)},  # checked with the channel
    "actuator_bias": {"channel": ("channel", _channel, True),
                      "bias": ("bias", lambda v, c, k: _number(v, c, k, -1.0, 1.0), True)},
    "actuator_rate_limit": {
        "channel": ("channel", _channel, True),
        "rate_rad_s": ("rate_rad_s", lambda v, c, k: _number(v, c, k, 0.0, lo_open=True), True)},
    "engine_power": {"factor": ("factor", lambda v, c, k: _number(v, c, k, **_FRACTION), True)},
    "tail_rotor": {"factor": ("factor", lambda v, c, k: _number(v, c, k, **_FRACTION), True)},
    "payload": {"mass_kg": ("mass_kg", _number, True),
                "position_body_m": ("position_body_m", _vec3, True)},
    "cg_shift": {"offset_body_m": ("offset_body_m", _vec3, True)},
    "gps_loss": {},
    "gyro_bias_jump": {"bias_rad_s": ("bias_rad_s", _vec3, True)},
    "fuel_leak": {"rate_ml_s": ("rate_ml_s",
                                lambda v, c, k: _number(v, c, k, 0.0, lo_open=True), True)},
    "clear": {"target": ("target", _string, False),
              "target_kind": ("target_kind",
                              lambda v, c, k: _choice(v, c, k, FAULT_KINDS[:-1]), False),
              "channel": ("channel", _channel, False)},
}
assert set(_FAULT_PARAMS) == set(FAULT_CLASSES)


def _parse_fault(table: Mapping[str, Any], ctx: _Ctx, *, default_id: str | None,
                 require_t: bool) -> Fault:
    table = _table(table, ctx)
    if "kind" not in table:
        raise ctx.error("kind", "missing required key")
    kind = _choice(table["kind"], ctx, "kind", FAULT_KINDS)
    ctx = _Ctx(ctx.file, f"{ctx.table} (kind {kind})")
    params = _FAULT_PARAMS[kind]
    _check_keys(table, ctx, _COMMON_FAULT_KEYS + tuple(params),
                ("t",) if require_t else ())
    values: dict[str, Any] = {}
    if "id" in table or default_id is not None:
        fid = _string(table.get("id", default_id), ctx, "id")
        if not fid or fid == "all" or any(ch.isspace() for ch in fid):
            raise ctx.error("id", f"bad fault id {fid!r} (non-empty, no spaces, not 'all')")
        values["id"] = fid
    t = values["t_s"] = _number(table["t"], ctx, "t", 0.0) if "t" in table else None
    if "duration" in table and "until" in table:
        raise ctx.error("until", "give 'duration' or 'until', not both")
    if "duration" in table:
        values["duration_s"] = _number(table["duration"], ctx, "duration", 0.0, lo_open=True)
    if "until" in table:
        until = _number(table["until"], ctx, "until", 0.0)
        if t is not None and until <= t:
            raise ctx.error("until", f"must be after t = {t:g} s, got {until:g}")
        values["until_s"] = until
    for key, (field, parse, required) in params.items():
        if key in table:
            values[field] = parse(table[key], ctx, key)
        elif required:
            raise ctx.error(key, "missing required key")
    if kind == "actuator_stuck":
        at = values.get("at", "current")
        if at == "current":
            values["at"] = None
        elif isinstance(at, str):
            raise ctx.error("at", f"expected a number or 'current', got {_describe(at)}")
        else:
            lo = 0.0 if values["channel"] == THROTTLE_CHANNEL else -1.0
            values["at"] = _number(at, ctx, "at", lo, 1.0)
    if kind == "clear":
        if ("duration_s" in values) or ("until_s" in values):
            raise ctx.error("duration" if "duration_s" in values else "until",
                            "a clear has no duration")
        if (values.get("target") is None) == (values.get("target_kind") is None):
            raise ctx.error("target", "give exactly one of 'target' (a fault id or 'all') "
                            "and 'target_kind'")
        if "channel" in values and values.get("target_kind") not in _ACTUATOR_KINDS:
            raise ctx.error("channel", "a channel only goes with an actuator 'target_kind'")
    return FAULT_CLASSES[kind](**values)


def parse_fault_dict(table: Mapping[str, Any], *, source: str = "<runtime>") -> Fault:
    """A fault from a dict with the keys of a ``[[fault]]`` table. ``t`` is optional (absent:
    at the next step); without ``id`` the fault is unnamed (``id`` "") and
    :meth:`FaultSchedule.add` names it."""
    return _parse_fault(table, _Ctx(source, "fault"), default_id=None, require_t=False)


def _split_command(text: str) -> list[str]:
    tokens, cur, depth, quote = [], [], 0, ""
    for ch in text:
        if quote:
            cur.append(ch)
            if ch == quote:
                quote = ""
        elif ch in "\"'":
            quote = ch
            cur.append(ch)
        elif ch == "[":
            depth += 1
            cur.append(ch)
        elif ch == "]":
            depth -= 1
            cur.append(ch)
        elif ch.isspace() and depth <= 0:
            if cur:
                tokens.append("".join(cur))
                cur = []
        else:
            cur.append(ch)
    if cur:
        tokens.append("".join(cur))
    return tokens


def _command_value(text: str) -> Any:
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text  # a bare word: a string (channel names, 'current', ids)


def parse_fault_command(text: str, *, source: str = "<command>") -> Fault:
    """A fault from a one-line command: ``[fault] KIND key=value ...``, e.g.
    ``fault engine_power factor=0.5 duration=10`` or ``fault clear target=fault3``.
    Values follow TOML (numbers, ``[0.01, 0, 0]``, ``"quoted"``); bare words are strings."""
    tokens = _split_command(text)
    if tokens and tokens[0].lower() == "fault":
        tokens = tokens[1:]
    if not tokens:
        raise ScenarioError("empty fault command", file=source, table="command")
    table: dict[str, Any] = {"kind": tokens[0]}
    ctx = _Ctx(source, f"command {text.strip()!r}")
    for tok in tokens[1:]:
        key, eq, value = tok.partition("=")
        if not eq or not key or not value:
            raise ctx.error(tok, "expected key=value")
        if key in table:
            raise ctx.error(key, "given twice")
        table[key] = _command_value(value)
    try:
        return parse_fault_dict(table, source=source)
    except ScenarioError as e:
        raise ScenarioError(e.reason, file=source, table=ctx.table, key=e.key) from None


# --- scenario ------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Scenario:
    """A parsed scenario (see the module docstring). ``sensors``: sensor name -> overrides."""

    name: str = ""
    description: str = ""
    duration_s: float | None = None
    home: Home | None = None
    wind: Wind = Wind()
    turbulence: Turbulence = Turbulence()
    gusts: tuple[Gust, ...] = ()
    sensors: Mapping[str, Mapping[str, Any]] = dataclasses.field(
        default_factory=lambda: types.MappingProxyType({}))
    faults: tuple[Fault, ...] = ()
    source_path: str | None = None
    source_text: str = ""
    fuel: Fuel = Fuel()
    hil_link: HilLink = HilLink()

    def fault_schedule(self) -> FaultSchedule:
        """A fresh schedule of this scenario's faults."""
        return FaultSchedule(self.faults)

    def wind_ned_m_s(self, t_s: float) -> tuple[float, float, float]:
        """Steady wind plus the discrete gusts at sim time ``t_s`` (no turbulence), NED m/s."""
        n, e, d = self.wind.ned_m_s()
        for g in self.gusts:
            gn, ge, gd = g.velocity_ned_m_s(t_s)
            n, e, d = n + gn, e + ge, d + gd
        return (n, e, d)


_TOP_KEYS = ("scenario", "home", "wind", "turbulence", "gust", "sensors", "fuel", "fault", "hil_link")


def _array_of_tables(v: Any, ctx: _Ctx, name: str) -> list:
    if not isinstance(v, list):
        raise ctx.error(None, f"'{name}' must be an array of tables: write [[{name}]]")
    return v


def _parse_home(t: Mapping[str, Any], ctx: _Ctx) -> Home:
    _check_keys(t, ctx, ("lat", "lon", "alt", "heading"), ("lat", "lon"))
    heading = _number(t.get("heading", 0.0), ctx, "heading", -360.0, 360.0) % 360.0
    return Home(_number(t["lat"], ctx, "lat", -90.0, 90.0),
                _number(t["lon"], ctx, "lon", -180.0, 180.0),
                _number(t.get("alt", 0.0), ctx, "alt"), heading)


def _parse_wind(t: Mapping[str, Any], ctx: _Ctx) -> Wind:
    _check_keys(t, ctx, ("speed", "direction", "vertical"))
    return Wind(_number(t.get("speed", 0.0), ctx, "speed", 0.0),
                _number(t.get("direction", 0.0), ctx, "direction", 0.0, 360.0) % 360.0,
                _number(t.get("vertical", 0.0), ctx, "vertical"))


#: a sanity bound on the tank (ml): no model helicopter carries 20 L
_MAX_TANK_ML = 20000.0


def _parse_fuel(t: Mapping[str, Any], ctx: _Ctx) -> Fuel:
    _check_keys(t, ctx, ("capacity_ml", "initial_ml", "bsfc_kg_per_kwh", "density_kg_per_l"))
    cap = _number(t.get("capacity_ml", 500.0), ctx, "capacity_ml", 0.0, _MAX_TANK_ML,
                  lo_open=True)
    initial = None
    if "initial_ml" in t:
        initial = _number(t["initial_ml"], ctx, "initial_ml", 0.0)
        if initial > cap:
            raise ctx.error("initial_ml", f"must be <= capacity_ml ({cap:g} ml), "
                                          f"got {initial:g}")
    return Fuel(cap, initial,
                _number(t.get("bsfc_kg_per_kwh", 1.8), ctx, "bsfc_kg_per_kwh", 0.0, 10.0,
                        lo_open=True),
                _number(t.get("density_kg_per_l", 0.80), ctx, "density_kg_per_l", 0.0, 2.0,
                        lo_open=True))


def _parse_hil_link(t: Mapping[str, Any], ctx: _Ctx) -> HilLink:
    _check_keys(t, ctx, ("loss", "duplicate", "delay_ms", "reorder", "direction"))
    reorder = t.get("reorder", False)
    if not isinstance(reorder, bool):
        raise ctx.error("reorder", f"expected true or false, got {_describe(reorder)}")
    delay = _number(t.get("delay_ms", 0.0), ctx, "delay_ms", 0.0, 1000.0)
    if reorder and delay == 0.0:
        raise ctx.error("reorder", "needs delay_ms > 0 (the reordering is a random extra delay "
                                   "of up to delay_ms)")
    return HilLink(_number(t.get("loss", 0.0), ctx, "loss", 0.0, 0.5),
                   _number(t.get("duplicate", 0.0), ctx, "duplicate", 0.0, 0.5),
                   delay, reorder,
                   _choice(t.get("direction", "both"), ctx, "direction", HIL_LINK_DIRECTIONS))


def _parse_turbulence(t: Mapping[str, Any], ctx: _Ctx) -> Turbulence:
    level = _choice(t.get("level", "none"), ctx, "level", TURBULENCE_LEVELS)
    sig = ("sigma_u", "sigma_v", "sigma_w")
    lens = ("length_u", "length_v", "length_w")
    if level != "custom":
        for k in t:
            if k in sig + lens:
                raise ctx.error(k, f"sigmas and lengths only go with level = 'custom' "
                                f"(level is {level!r})")
        _check_keys(t, ctx, ("level",))
        return Turbulence(level)
    _check_keys(t, ctx, ("level",) + sig + lens, sig)
    s = [_number(t[k], ctx, k, 0.0) for k in sig]
    ln = [_number(t[k], ctx, k, 0.0, lo_open=True) if k in t else None for k in lens]
    return Turbulence(level, *s, *ln)


def _parse_gust(t: Any, ctx: _Ctx) -> Gust:
    t = _table(t, ctx)
    _check_keys(t, ctx, ("t", "duration", "amplitude", "shape"), ("t", "duration", "amplitude"))
    return Gust(_number(t["t"], ctx, "t", 0.0),
                _number(t["duration"], ctx, "duration", 0.0, lo_open=True),
                _vec3(t["amplitude"], ctx, "amplitude"),
                _choice(t.get("shape", "1-cosine"), ctx, "shape", GUST_SHAPES))


def _field_types(cls: type) -> dict[str, Any]:
    try:
        hints = typing.get_type_hints(cls)
    except Exception:  # unresolved forward references: check names only
        hints = {}
    return {f.name: hints.get(f.name, Any) for f in dataclasses.fields(cls)}


def _fits(value: Any, tp: Any) -> bool:
    """Whether a TOML value can set a field annotated ``tp`` (lenient for unknown types)."""
    if tp is Any:
        return True
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        return any(_fits(value, a) for a in typing.get_args(tp))
    if tp is type(None):
        return False
    if tp is bool:
        return isinstance(value, bool)
    if tp is float:
        return isinstance(value, int | float) and not isinstance(value, bool)
    if tp is int:
        return isinstance(value, int) and not isinstance(value, bool)
    if tp is str:
        return isinstance(value, str)
    if origin in (tuple, list) or tp in (tuple, list):
        if not isinstance(value, list):
            return False
        args = typing.get_args(tp)
        if not args:
            return True
        if origin is tuple and not (len(args) == 2 and args[1] is Ellipsis):
            return len(args) == len(value) and all(_fits(v, a) for v, a in zip(value, args))
        return all(_fits(v, args[0]) for v in value)
    return True


def _parse_sensors(t: Mapping[str, Any], ctx: _Ctx,
                   configs: Mapping[str, type] | None) -> Mapping[str, Mapping[str, Any]]:
    names = tuple(configs) if configs is not None else DEFAULT_SENSORS
    out: dict[str, Mapping[str, Any]] = {}
    for name, table in t.items():
        sctx = _Ctx(ctx.file, f"sensors.{name}")
        if name not in names:
            raise ctx.error(name, f"unknown sensor (expected one of {', '.join(names)})")
        table = _table(table, sctx)
        fields = _field_types(configs[name]) if configs is not None else None
        for k, v in table.items():
            if isinstance(v, dict) or (isinstance(v, list) and any(
                    isinstance(x, dict | list) for x in v)):
                raise sctx.error(k, "expected a number, bool, string or a flat array of them")
            if fields is not None:
                if k not in fields:
                    raise sctx.error(k, f"not a setting of {configs[name].__name__} "
                                     f"(settings: {', '.join(fields)})")
                if not _fits(v, fields[k]):
                    raise sctx.error(k, f"{_describe(v)} does not fit {fields[k]}")
        out[name] = types.MappingProxyType(dict(table))
    return types.MappingProxyType(out)


def _is_int(v: Any) -> bool:
    return isinstance(v, int) and not isinstance(v, bool)


def _wants_float(tp: Any, current: Any) -> bool:
    if tp is float or isinstance(current, float):
        return True
    return typing.get_origin(tp) in (typing.Union, types.UnionType) and float in typing.get_args(
        tp) and int not in typing.get_args(tp)


def _convert(v: Any, tp: Any, current: Any) -> Any:
    """A TOML value as the field wants it: int -> float for float fields, array -> tuple."""
    if isinstance(v, list):
        origin = typing.get_origin(tp)
        if origin is tuple or tp is tuple or isinstance(current, tuple):
            args = typing.get_args(tp)
            elem_float = (float in args) or (
                isinstance(current, tuple) and any(isinstance(x, float) for x in current))
            return tuple(float(x) if elem_float and _is_int(x) else x for x in v)
        return v
    if _is_int(v) and _wants_float(tp, current):
        return float(v)
    return v


def apply_sensor_overrides(config: Any, overrides: Mapping[str, Any]) -> Any:
    """A copy of the dataclass instance ``config`` with ``overrides`` applied (ints become
    floats for float fields, arrays become tuples for tuple fields). Raises ScenarioError for a
    key that is not a field."""
    fields = _field_types(type(config))
    changes = {}
    for k, v in overrides.items():
        if k not in fields:
            raise ScenarioError(f"not a setting of {type(config).__name__}",
                                table=type(config).__name__, key=k)
        changes[k] = _convert(v, fields[k], getattr(config, k))
    return dataclasses.replace(config, **changes)


def parse_scenario(text: str, *, path: str | os.PathLike | None = None,
                   sensor_configs: Mapping[str, type] | None = None) -> Scenario:
    """Parse scenario TOML text (``path`` only names it in errors and in the result)."""
    fname = os.fspath(path) if path is not None else "<scenario>"
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ScenarioError(f"TOML syntax error: {e}", file=fname) from None
    top = _Ctx(fname, "(top level)")
    _check_keys(doc, top, _TOP_KEYS)
    for k in ("scenario", "home", "wind", "turbulence", "sensors", "fuel", "hil_link"):
        if k in doc and not isinstance(doc[k], dict):
            raise top.error(k, f"expected a table [{k}], got {_describe(doc[k])}")

    meta = doc.get("scenario", {})
    mctx = _Ctx(fname, "scenario")
    _check_keys(meta, mctx, ("name", "description", "duration"))
    name = _string(meta.get("name", ""), mctx, "name")
    description = _string(meta.get("description", ""), mctx, "description")
    duration = (_number(meta["duration"], mctx, "duration", 0.0, lo_open=True)
                if "duration" in meta else None)

    home = _parse_home(doc["home"], _Ctx(fname, "home")) if "home" in doc else None
    wind = _parse_wind(doc.get("wind", {}), _Ctx(fname, "wind"))
    turb = _parse_turbulence(doc.get("turbulence", {}), _Ctx(fname, "turbulence"))
    gusts = tuple(
        _parse_gust(g, _Ctx(fname, f"[[gust]] #{i + 1}"))
        for i, g in enumerate(_array_of_tables(doc.get("gust", []), top, "gust")))
    sensors = _parse_sensors(doc.get("sensors", {}), _Ctx(fname, "sensors"), sensor_configs)
    fuel = _parse_fuel(doc.get("fuel", {}), _Ctx(fname, "fuel"))
    hil_link = _parse_hil_link(doc.get("hil_link", {}), _Ctx(fname, "hil_link"))

    faults: list[Fault] = []
    by_id: dict[str, Fault] = {}
    for i, ft in enumerate(_array_of_tables(doc.get("fault", []), top, "fault")):
        ctx = _Ctx(fname, f"[[fault]] #{i + 1}")
        f = _parse_fault(ft, ctx, default_id=f"fault{i + 1}", require_t=True)
        ctx = _Ctx(fname, f"{ctx.table} (kind {f.kind})")
        if f.id in by_id:
            raise ctx.error("id", f"duplicate fault id {f.id!r}")
        if isinstance(f, ClearFault) and f.target not in (None, "all"):
            target = by_id.get(f.target)
            if target is None:
                raise ctx.error("target", f"no fault with id {f.target!r} before this entry")
            if target.t_s is not None and f.t_s is not None and f.t_s <= target.t_s:
                raise ctx.error("t", f"the clear (t = {f.t_s:g}) must come after the start of "
                                f"{f.target!r} (t = {target.t_s:g})")
        by_id[f.id] = f
        faults.append(f)
    return Scenario(name, description, duration, home, wind, turb, gusts, sensors,
                    tuple(faults), fname if path is not None else None, text, fuel,
                    hil_link=hil_link)


def load_scenario(path: str | os.PathLike, *,
                  sensor_configs: Mapping[str, type] | None = None) -> Scenario:
    """Read and parse a scenario file (errors, including unreadable files, as ScenarioError)."""
    try:
        with open(path, "rb") as f:
            raw = f.read()
        text = raw.decode("utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise ScenarioError(f"cannot read: {e}", file=os.fspath(path)) from None
    return parse_scenario(text, path=path, sensor_configs=sensor_configs)


# --- schedule ----------------------------------------------------------------------------------

class FaultEvent(NamedTuple):
    """A fault starting or ending. ``t_s``: its sim time (for a run-time fault without time,
    the ``t_now`` of the step that started it); ``cleared_by``: the clear that ended it."""

    t_s: float
    action: str  # "start" | "end"
    fault: Fault
    cleared_by: ClearFault | None = None


_END, _CLEAR, _START = 0, 1, 2


class FaultSchedule:
    """Which faults start and end in each step.

    :meth:`advance` ``(t_prev, t_now)`` returns the events with times in ``(t_prev, t_now]``
    (the first call: everything up to ``t_now``, so faults at t = 0 start at the first step),
    in a deterministic order: by time; at equal times ends (expiry, then clears) before
    starts; then by definition order (file order, then run-time order). Each call must
    continue from the previous one (``t_prev`` = the previous ``t_now``).

    Compare times exactly: compute the step time as ``time_usec / 1e6`` (correctly rounded),
    and a fault at ``t = 12.3456`` starts in the step whose interval contains it.
    """

    def __init__(self, faults: Iterable[Fault] = ()) -> None:
        self._heap: list[tuple[float, int, int, Fault]] = []
        self._seq = 0
        self._active: dict[str, Fault] = {}
        self._ids: set[str] = set()
        self._n_runtime = 0
        self._t_last: float | None = None
        for f in faults:
            self._push_new(f)

    def _push_new(self, f: Fault) -> None:
        if f.id in self._ids:
            raise ScenarioError(f"duplicate fault id {f.id!r}", table="fault", key="id")
        self._ids.add(f.id)
        t = -math.inf if f.t_s is None else f.t_s
        heappush(self._heap, (t, _CLEAR if isinstance(f, ClearFault) else _START, self._seq, f))
        self._seq += 1

    def add(self, fault: Fault | Mapping[str, Any] | str) -> Fault:
        """Add a fault at run time (a Fault, a dict as :func:`parse_fault_dict`, or a command
        as :func:`parse_fault_command`). Without ``t`` it starts at the next :meth:`advance`.
        One without ``id`` is named ``cmd<N>``. Returns the fault as scheduled."""
        if isinstance(fault, str):
            fault = parse_fault_command(fault)
        elif not isinstance(fault, Fault):
            fault = parse_fault_dict(fault)
        if not fault.id:
            self._n_runtime += 1
            while f"cmd{self._n_runtime}" in self._ids:
                self._n_runtime += 1
            fault = dataclasses.replace(fault, id=f"cmd{self._n_runtime}")
        now = self._t_last
        if now is not None:
            if fault.t_s is not None and fault.t_s <= now:
                raise ScenarioError(f"t = {fault.t_s:g} s is not after the current sim time "
                                    f"{now:g} s (omit t for 'now')", table=fault.id, key="t")
            if fault.until_s is not None and fault.until_s <= now:
                raise ScenarioError(f"until = {fault.until_s:g} s is not after the current "
                                    f"sim time {now:g} s", table=fault.id, key="until")
        if isinstance(fault, ClearFault) and fault.target not in (None, "all") and (
                fault.target not in self._ids):
            raise ScenarioError(f"no fault with id {fault.target!r}", table=fault.id,
                                key="target")
        self._push_new(fault)
        return fault

    def advance(self, t_prev_s: float | None, t_now_s: float) -> list[FaultEvent]:
        """Events in ``(t_prev_s, t_now_s]``; see the class docstring."""
        if self._t_last is not None and t_prev_s != self._t_last:
            raise ValueError(f"advance({t_prev_s}, {t_now_s}) does not continue from "
                             f"t = {self._t_last}")
        if t_prev_s is not None and t_now_s < t_prev_s:
            raise ValueError(f"time goes backwards: {t_prev_s} -> {t_now_s}")
        self._t_last = t_now_s
        heap = self._heap
        active = self._active
        events: list[FaultEvent] = []
        while heap and heap[0][0] <= t_now_s:
            t, klass, _, f = heappop(heap)
            if klass == _END:
                if active.get(f.id) is f:
                    del active[f.id]
                    events.append(FaultEvent(t, "end", f))
            elif klass == _CLEAR:
                te = t_now_s if t == -math.inf else t
                for fid in [k for k, a in active.items() if f.matches(a)]:
                    events.append(FaultEvent(te, "end", active.pop(fid), f))
            else:
                ts = t_now_s if t == -math.inf else t
                active[f.id] = f
                events.append(FaultEvent(ts, "start", f))
                end = f.end_time_s(ts)
                if end is not None:
                    heappush(heap, (end, _END, self._seq, f))
                    self._seq += 1
        return events

    def active(self) -> tuple[Fault, ...]:
        """Active faults, in the order they started."""
        return tuple(self._active.values())

    def active_mask(self) -> int:
        """Bitmask of the active faults (:func:`fault_bit_legend`)."""
        m = 0
        for f in self._active.values():
            m |= f.mask_bit
        return m

    def is_active(self, fault_id: str) -> bool:
        return fault_id in self._active

    @property
    def pending(self) -> int:
        """Events still to come (starts, clears and scheduled ends)."""
        return len(self._heap)


__all__ = [
    "CHANNEL_NAMES", "FAULT_CLASSES", "FAULT_KINDS", "TURBULENCE_LEVELS", "ActuatorBias",
    "ActuatorLoss", "ActuatorRateLimit", "ActuatorStuck", "CgShift", "ClearFault",
    "EnginePowerLoss", "Fault", "FaultEvent", "FaultSchedule", "Fuel", "FuelLeak", "GpsLoss",
    "Gust",
    "GyroBiasJump", "Home", "PayloadChange", "Scenario", "ScenarioError", "TailRotorLoss",
    "Turbulence", "Wind", "apply_sensor_overrides", "fault_bit_legend", "load_scenario",
    "parse_fault_command", "parse_fault_dict", "parse_scenario",
]
