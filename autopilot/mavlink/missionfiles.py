"""Mission files: QGroundControl ``.plan`` (JSON) and ``QGC WPL 110`` text (``.waypoints``).

Both load into lists of :class:`~autopilot.mavlink.mission.MissionItem` in the numbering the
vehicle uses (ArduPilot profile): the MISSION list has the home slot at seq 0 and the mission
from seq 1; FENCE and RALLY lists start at seq 0.

``.plan``
    ``mission.items`` SimpleItems become items 1..n (``plannedHomePosition`` becomes item 0;
    without it item 0 is a zero placeholder the vehicle replaces by its real home).
    DO_JUMP's param1 in a plan file is the target's ``doJumpId`` and is translated to a seq.
    ComplexItems (survey, corridor scan, structure scan) are rejected with an error naming
    them: QGroundControl must expand them (upload from QGC, or download the mission and save
    it again).  ``geoFence`` polygons and circles become FENCE_POLYGON_VERTEX_* and
    FENCE_CIRCLE_* items (plus ``breachReturn`` as FENCE_RETURN_POINT), ``rallyPoints``
    become NAV_RALLY_POINT items (altitude relative to home).
``QGC WPL 110``
    One item per line: ``seq current frame command p1 p2 p3 p4 x/lat y/lon z/alt
    autocontinue``, tab separated (any whitespace is accepted).  For a mission, line 0 is
    home (MAVProxy and Mission Planner write it so).  The mission type is given or inferred
    from the commands (all fence commands -> FENCE, all rally points -> RALLY).

Errors raise :class:`MissionFileError` carrying the file, the 1-based line and the reason.
With ``validate=True`` (default) the items must also be accepted by this vehicle
(:func:`~autopilot.mavlink.mission.validate_plan`), so a file is refused before an upload
would be.

The ``parse_*``/``format_*`` functions are pure (text in, text out); ``load_*``/``save_*``
do the file I/O (saves are atomic).
"""

from __future__ import annotations

import bisect
import json
import json.decoder
import json.scanner
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from autopilot.mavlink import persist
from autopilot.mavlink.mission import (
    DO_JUMP,
    FENCE,
    FENCE_CIRCLE_COMMANDS,
    FENCE_CIRCLE_EXCLUSION,
    FENCE_CIRCLE_INCLUSION,
    FENCE_POLYGON_COMMANDS,
    FENCE_POLYGON_EXCLUSION,
    FENCE_POLYGON_INCLUSION,
    FENCE_RETURN_POINT,
    FRAME_GLOBAL,
    FRAME_GLOBAL_RELATIVE_ALT,
    MISSION,
    MISSION_TYPE_NAMES,
    NAV_WAYPOINT,
    RALLY,
    RALLY_POINT,
    MissionItem,
    command_name,
    has_location,
    validate_plan,
)
from autopilot.mavlink.wire import MAV, format_float32

WPL_HEADER = "QGC WPL 110"
PLAN_GROUND_STATION = "xcell-sitl"


class MissionFileError(ValueError):
    """A mission file could not be used: ``path``, 1-based ``line`` (None if unknown),
    ``reason``.  ``str(err)`` is ``path:line: reason``."""

    def __init__(self, path: str | os.PathLike[str], line: int | None, reason: str) -> None:
        self.path = str(path)
        self.line = line
        self.reason = reason
        where = f"{self.path}:{line}" if line is not None else self.path
        super().__init__(f"{where}: {reason}")


@dataclass
class MissionPlan:
    """The three lists of a plan, in vehicle numbering (mission seq 0 = home slot)."""

    mission: list[MissionItem] = field(default_factory=list)
    fence: list[MissionItem] = field(default_factory=list)
    rally: list[MissionItem] = field(default_factory=list)

    @property
    def home(self) -> tuple[float, float, float] | None:
        """(lat_deg, lon_deg, alt_amsl_m) of the mission's home slot, if any."""
        if not self.mission:
            return None
        h = self.mission[0]
        return (h.lat_deg, h.lon_deg, h.z)

    def items(self, mission_type: int) -> list[MissionItem]:
        return {MISSION: self.mission, FENCE: self.fence, RALLY: self.rally}[mission_type]


def home_item(lat_deg: float, lon_deg: float, alt_amsl_m: float) -> MissionItem:
    """The seq-0 home slot (NAV_WAYPOINT, MAV_FRAME_GLOBAL, altitude AMSL)."""
    return MissionItem.at(0, NAV_WAYPOINT, lat_deg, lon_deg, alt_amsl_m, frame=FRAME_GLOBAL)


def _coord_to_int(value: float, command: int) -> int:
    """int32 x/y field of a file value: degE7 for commands with a location, else rounded.

    Non-finite or huge values map to the int32 limits so validation reports them as out of
    range instead of failing here.
    """
    if math.isnan(value):
        return 2**31 - 1 if has_location(command) else 0
    scaled = value * 1e7 if has_location(command) else value
    if not math.isfinite(scaled):
        return 2**31 - 1 if scaled > 0 else -(2**31)
    return max(-(2**31), min(2**31 - 1, round(scaled)))


def _check(items: list[MissionItem], mission_type: int, lines: Sequence[int | None],
           path: str) -> None:
    bad = validate_plan(items, mission_type)
    if bad is not None:
        seq, problem = bad
        line = lines[seq] if 0 <= seq < len(lines) else None
        what = f"{MISSION_TYPE_NAMES[mission_type]} item {seq}"
        if 0 <= seq < len(items):
            what += f" ({command_name(items[seq].command)})"
        raise MissionFileError(path, line, f"{what}: {problem.reason}")


# ------------------------------------------------------------------------------------------
# QGC WPL 110
# ------------------------------------------------------------------------------------------

_WPL_FIELDS = ("seq", "current", "frame", "command", "param1", "param2", "param3", "param4",
               "x/latitude", "y/longitude", "z/altitude", "autocontinue")


def _infer_type(commands: set[int]) -> int | None:
    if commands and commands <= (FENCE_POLYGON_COMMANDS | FENCE_CIRCLE_COMMANDS
                                 | {FENCE_RETURN_POINT}):
        return FENCE
    if commands == {RALLY_POINT}:
        return RALLY
    if commands & (FENCE_POLYGON_COMMANDS | FENCE_CIRCLE_COMMANDS | {FENCE_RETURN_POINT,
                                                                     RALLY_POINT}):
        return None
    return MISSION


def parse_wpl(text: str, path: str = "<string>", *, mission_type: int | None = None,
              validate: bool = True) -> list[MissionItem]:
    """Items of a ``QGC WPL 110`` text; ``mission_type`` None infers it from the commands."""
    lines = text.splitlines()
    header_line = None
    for i, raw in enumerate(lines):
        if raw.strip():
            header_line = i
            break
    if header_line is None:
        raise MissionFileError(path, None, "empty file (expected 'QGC WPL 110' header)")
    header = lines[header_line].strip()
    if header != WPL_HEADER:
        if header.startswith("QGC WPL"):
            reason = f"unsupported version {header!r} (only {WPL_HEADER!r})"
        else:
            reason = f"not a waypoint file: header {header[:40]!r}, expected {WPL_HEADER!r}"
        raise MissionFileError(path, header_line + 1, reason)
    rows: list[tuple[int, list[str]]] = []
    for i in range(header_line + 1, len(lines)):
        stripped = lines[i].strip()
        if not stripped or stripped.startswith("#"):
            continue
        rows.append((i + 1, stripped.split()))
    parsed = []
    for lineno, fields in rows:
        if len(fields) != 12:
            raise MissionFileError(path, lineno, f"expected 12 fields, found {len(fields)}")
        values: list[Any] = []
        for name, f in zip(_WPL_FIELDS, fields, strict=True):
            try:
                if name in ("seq", "current", "frame", "command", "autocontinue"):
                    values.append(int(f))
                else:
                    values.append(float(f))
            except ValueError:
                kind = "an integer" if name in ("seq", "current", "frame", "command",
                                                "autocontinue") else "a number"
                raise MissionFileError(path, lineno, f"{name} is not {kind}: {f!r}") from None
        parsed.append((lineno, values))
    for expected, (lineno, values) in enumerate(parsed):
        if values[0] != expected:
            raise MissionFileError(path, lineno,
                                   f"item index {values[0]} out of order, expected {expected}")
    if mission_type is None:
        mission_type = _infer_type({v[3] for _, v in parsed})
        if mission_type is None:
            raise MissionFileError(path, None, "file mixes mission, fence and rally commands")
    items = []
    for _, v in parsed:
        seq, cur, frame, cmd, p1, p2, p3, p4, x, y, z, auto = v
        items.append(MissionItem(seq, frame, cmd, cur, auto, p1, p2, p3, p4,
                                 _coord_to_int(x, cmd), _coord_to_int(y, cmd), z, mission_type))
    if validate:
        _check(items, mission_type, [ln for ln, _ in parsed], path)
    return items


def format_wpl(items: Sequence[MissionItem]) -> str:
    """``QGC WPL 110`` text of ``items`` (lat/lon with 7 decimals, floats exact as float32)."""
    out = [WPL_HEADER]
    for it in items:
        if it.has_location:
            xs, ys = f"{it.x * 1e-7:.7f}", f"{it.y * 1e-7:.7f}"
        else:
            xs, ys = str(it.x), str(it.y)
        out.append("\t".join([
            str(it.seq), str(it.current), str(it.frame), str(it.command),
            format_float32(it.param1), format_float32(it.param2), format_float32(it.param3),
            format_float32(it.param4), xs, ys, format_float32(it.z), str(it.autocontinue)]))
    return "\n".join(out) + "\n"


def load_wpl(path: str | os.PathLike[str], *, mission_type: int | None = None,
             validate: bool = True) -> list[MissionItem]:
    return parse_wpl(_read_text(path), str(path), mission_type=mission_type, validate=validate)


def save_wpl(path: str | os.PathLike[str], items: Sequence[MissionItem]) -> None:
    persist.atomic_write_text(path, format_wpl(items))


# ------------------------------------------------------------------------------------------
# QGroundControl .plan
# ------------------------------------------------------------------------------------------


class _Obj(dict):
    """A JSON object that remembers the 1-based line it starts on."""

    line: int = 0


def _json_with_lines(text: str, path: str) -> Any:
    starts = [0]
    starts.extend(i + 1 for i, c in enumerate(text) if c == "\n")
    decoder = json.JSONDecoder()

    def parse_object(s_and_end: tuple[str, int], *args: Any) -> tuple[_Obj, int]:
        obj, end = json.decoder.JSONObject(s_and_end, *args)
        d = _Obj(obj)
        d.line = bisect.bisect_right(starts, s_and_end[1] - 1)
        return d, end

    decoder.parse_object = parse_object  # type: ignore[assignment]
    decoder.scan_once = json.scanner.py_make_scanner(decoder)  # type: ignore[assignment]
    try:
        return decoder.decode(text)
    except json.JSONDecodeError as exc:
        raise MissionFileError(path, exc.lineno, f"invalid JSON: {exc.msg} "
                                                 f"(column {exc.colno})") from None


def _line(obj: Any) -> int | None:
    return getattr(obj, "line", None)


def _num(value: Any, path: str, line: int | None, what: str, *, allow_null: bool = False) -> float:
    if value is None and allow_null:
        return math.nan
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise MissionFileError(path, line, f"{what} must be a number, got {value!r}")
    return float(value)


def _get(obj: Any, key: str, kind: type | tuple[type, ...], path: str, where: str) -> Any:
    if not isinstance(obj, dict):
        raise MissionFileError(path, _line(obj), f"{where} must be an object")
    if key not in obj:
        raise MissionFileError(path, _line(obj), f"{where}: missing '{key}'")
    value = obj[key]
    if isinstance(value, bool) and kind in (int, float, (int, float)):
        raise MissionFileError(path, _line(obj), f"{where}.{key} must be a number")
    if not isinstance(value, kind):
        names = kind.__name__ if isinstance(kind, type) else "/".join(k.__name__ for k in kind)
        raise MissionFileError(path, _line(obj), f"{where}.{key} must be {names}, "
                                                 f"got {type(value).__name__}")
    return value


def _latlon(value: Any, path: str, line: int | None, where: str, n: tuple[int, ...] = (2,)
            ) -> list[float]:
    if not isinstance(value, list) or len(value) not in n:
        want = " or ".join(str(k) for k in n)
        raise MissionFileError(path, line, f"{where} must be a list of {want} numbers")
    return [_num(v, path, line, where) for v in value]


def parse_plan(text: str, path: str = "<string>", *, validate: bool = True) -> MissionPlan:
    """The three lists of a QGroundControl plan (JSON text)."""
    doc = _json_with_lines(text, path)
    if not isinstance(doc, dict):
        raise MissionFileError(path, 1, "top level must be a JSON object")
    if doc.get("fileType") != "Plan":
        raise MissionFileError(path, _line(doc), f"fileType is {doc.get('fileType')!r}, "
                                                 "expected 'Plan'")
    if doc.get("version") != 1:
        raise MissionFileError(path, _line(doc), f"unsupported plan version "
                                                 f"{doc.get('version')!r} (expected 1)")
    plan = MissionPlan()
    mission_lines: list[int | None] = []
    mission = doc.get("mission")
    if mission is not None:
        plan.mission, mission_lines = _parse_mission(mission, path)
    fence_lines: list[int | None] = []
    if doc.get("geoFence") is not None:
        plan.fence, fence_lines = _parse_fence(doc["geoFence"], path)
    rally_lines: list[int | None] = []
    if doc.get("rallyPoints") is not None:
        plan.rally, rally_lines = _parse_rally(doc["rallyPoints"], path)
    if validate:
        _check(plan.mission, MISSION, mission_lines, path)
        _check(plan.fence, FENCE, fence_lines, path)
        _check(plan.rally, RALLY, rally_lines, path)
    return plan


def _parse_mission(mission: Any, path: str) -> tuple[list[MissionItem], list[int | None]]:
    if not isinstance(mission, dict):
        raise MissionFileError(path, None, "'mission' must be an object")
    if not mission:
        return [], []
    version = mission.get("version")
    if version != 2:
        raise MissionFileError(path, _line(mission), f"mission version {version!r} not "
                                                     "supported (expected 2)")
    raw_items = _get(mission, "items", list, path, "mission")
    home = mission.get("plannedHomePosition")
    if home is None:
        items = [home_item(0.0, 0.0, 0.0)]
    else:
        lat, lon, alt = _latlon(home, path, _line(mission), "mission.plannedHomePosition", (3,))
        items = [home_item(lat, lon, alt)]
    lines: list[int | None] = [_line(mission)]
    jump_ids: dict[int, int] = {}
    pending_jumps: list[tuple[int, int, int | None]] = []  # (seq, doJumpId target, line)
    for k, raw in enumerate(raw_items):
        where = f"mission.items[{k}]"
        line = _line(raw)
        if not isinstance(raw, dict):
            raise MissionFileError(path, line, f"{where} must be an object")
        kind = raw.get("type")
        if kind == "ComplexItem":
            ctype = raw.get("complexItemType", "?")
            raise MissionFileError(
                path, line, f"{where}: ComplexItem '{ctype}' is not supported; let "
                "QGroundControl expand it (upload from QGC, or download and save the plan)")
        if kind != "SimpleItem":
            raise MissionFileError(path, line, f"{where}: unknown item type {kind!r}")
        command = _get(raw, "command", int, path, where)
        frame = _get(raw, "frame", int, path, where)
        params = _get(raw, "params", list, path, where)
        if len(params) != 7:
            raise MissionFileError(path, line, f"{where}.params must have 7 entries, "
                                               f"found {len(params)}")
        p = [_num(v, path, line, f"{where}.params[{i}]", allow_null=True)
             for i, v in enumerate(params)]
        auto = raw.get("autoContinue", True)
        if not isinstance(auto, bool):
            raise MissionFileError(path, line, f"{where}.autoContinue must be true/false")
        seq = len(items)
        jump_id = raw.get("doJumpId")
        if jump_id is not None:
            if isinstance(jump_id, bool) or not isinstance(jump_id, int):
                raise MissionFileError(path, line, f"{where}.doJumpId must be an integer")
            jump_ids[jump_id] = seq
        if command == DO_JUMP:
            if not (math.isfinite(p[0]) and p[0].is_integer()):
                raise MissionFileError(path, line, f"{where}: DO_JUMP target {p[0]} invalid")
            pending_jumps.append((seq, int(p[0]), line))
        x, y = p[4], p[5]
        if has_location(command) and not (math.isfinite(x) and math.isfinite(y)):
            raise MissionFileError(path, line, f"{where}: latitude/longitude missing")
        items.append(MissionItem(seq, frame, command, 0, 1 if auto else 0, p[0], p[1], p[2],
                                 p[3], _coord_to_int(x, command), _coord_to_int(y, command),
                                 p[6], MISSION))
        lines.append(line)
    for seq, target_id, line in pending_jumps:
        if target_id not in jump_ids:
            raise MissionFileError(path, line, f"DO_JUMP at item {seq}: no item with "
                                               f"doJumpId {target_id}")
        items[seq] = items[seq].with_changes(param1=float(jump_ids[target_id]))
    return items, lines


def _parse_fence(fence: Any, path: str) -> tuple[list[MissionItem], list[int | None]]:
    if not isinstance(fence, dict):
        raise MissionFileError(path, None, "'geoFence' must be an object")
    if not fence:
        return [], []
    if fence.get("version") != 2:
        raise MissionFileError(path, _line(fence), f"geoFence version {fence.get('version')!r}"
                                                   " not supported (expected 2)")
    items: list[MissionItem] = []
    lines: list[int | None] = []
    for k, poly in enumerate(fence.get("polygons", [])):
        where = f"geoFence.polygons[{k}]"
        inclusion = _get(poly, "inclusion", bool, path, where)
        vertices = _get(poly, "polygon", list, path, where)
        if len(vertices) < 3:
            raise MissionFileError(path, _line(poly), f"{where}: a polygon needs at least 3 "
                                                      f"vertices, found {len(vertices)}")
        cmd = FENCE_POLYGON_INCLUSION if inclusion else FENCE_POLYGON_EXCLUSION
        for j, v in enumerate(vertices):
            lat, lon = _latlon(v, path, _line(poly), f"{where}.polygon[{j}]")
            items.append(MissionItem.at(len(items), cmd, lat, lon, 0.0, frame=FRAME_GLOBAL,
                                        param1=float(len(vertices)), mission_type=FENCE))
            lines.append(_line(poly))
    for k, circ in enumerate(fence.get("circles", [])):
        where = f"geoFence.circles[{k}]"
        inclusion = _get(circ, "inclusion", bool, path, where)
        c = _get(circ, "circle", dict, path, where)
        lat, lon = _latlon(_get(c, "center", list, path, where + ".circle"), path, _line(c),
                           where + ".circle.center")
        radius = _num(_get(c, "radius", (int, float), path, where + ".circle"), path,
                      _line(c), where + ".circle.radius")
        cmd = FENCE_CIRCLE_INCLUSION if inclusion else FENCE_CIRCLE_EXCLUSION
        items.append(MissionItem.at(len(items), cmd, lat, lon, 0.0, frame=FRAME_GLOBAL,
                                    param1=radius, mission_type=FENCE))
        lines.append(_line(circ))
    ret = fence.get("breachReturn")
    if ret is not None:
        vals = _latlon(ret, path, _line(fence), "geoFence.breachReturn", (2, 3))
        alt = vals[2] if len(vals) == 3 else 0.0
        items.append(MissionItem.at(len(items), FENCE_RETURN_POINT, vals[0], vals[1], alt,
                                    frame=FRAME_GLOBAL_RELATIVE_ALT, mission_type=FENCE))
        lines.append(_line(fence))
    return items, lines


def _parse_rally(rally: Any, path: str) -> tuple[list[MissionItem], list[int | None]]:
    if not isinstance(rally, dict):
        raise MissionFileError(path, None, "'rallyPoints' must be an object")
    if not rally:
        return [], []
    if rally.get("version") != 2:
        raise MissionFileError(path, _line(rally), f"rallyPoints version "
                                                   f"{rally.get('version')!r} not supported "
                                                   "(expected 2)")
    items: list[MissionItem] = []
    for k, pt in enumerate(_get(rally, "points", list, path, "rallyPoints")):
        lat, lon, alt = _latlon(pt, path, _line(rally), f"rallyPoints.points[{k}]", (3,))
        items.append(MissionItem.at(k, RALLY_POINT, lat, lon, alt,
                                    frame=FRAME_GLOBAL_RELATIVE_ALT, mission_type=RALLY))
    return items, [_line(rally)] * len(items)


def _plan_params(it: MissionItem) -> list[float | int | None]:
    """The 7 plan params: float32 params/z in shortest form, lat/lon as exact degE7/1e7."""
    def f32(v: float) -> float | int | None:
        return None if math.isnan(v) else _json_float(v)

    if it.has_location:
        p5: float | int = round(it.x * 1e-7, 7)
        p6: float | int = round(it.y * 1e-7, 7)
    else:
        p5, p6 = it.x, it.y
    return [f32(it.param1), f32(it.param2), f32(it.param3), f32(it.param4), p5, p6, f32(it.z)]


def _json_float(v: float) -> float | int:
    """Shortest JSON number that reads back as the same float32 (integers without .0)."""
    f = float(format_float32(v))
    return int(f) if f.is_integer() and abs(f) < 1e15 else f


def plan_to_dict(plan: MissionPlan) -> dict[str, Any]:
    """The QGroundControl plan JSON object of ``plan`` (mission seq 0 = planned home)."""
    mission_items = []
    for it in plan.mission[1:]:
        mission_items.append({
            "autoContinue": bool(it.autocontinue), "command": it.command,
            "doJumpId": it.seq, "frame": it.frame, "params": _plan_params(it),
            "type": "SimpleItem"})
    mission: dict[str, Any] = {
        "cruiseSpeed": 15, "firmwareType": MAV.MAV_AUTOPILOT_ARDUPILOTMEGA,
        "globalPlanAltitudeMode": 1, "hoverSpeed": 5, "items": mission_items,
        "vehicleType": MAV.MAV_TYPE_HELICOPTER, "version": 2}
    home = plan.home
    if home is not None:
        mission["plannedHomePosition"] = [round(home[0], 7), round(home[1], 7),
                                          _json_float(home[2])]
    polygons, circles = [], []
    breach = None
    i = 0
    fence = plan.fence
    while i < len(fence):
        it = fence[i]
        if it.command in FENCE_POLYGON_COMMANDS:
            n = int(it.param1)
            group = fence[i:i + n]
            polygons.append({"inclusion": it.command == FENCE_POLYGON_INCLUSION,
                             "polygon": [[round(g.lat_deg, 7), round(g.lon_deg, 7)]
                                         for g in group], "version": 1})
            i += max(n, 1)
            continue
        if it.command in FENCE_CIRCLE_COMMANDS:
            circles.append({"circle": {"center": [round(it.lat_deg, 7), round(it.lon_deg, 7)],
                                       "radius": _json_float(it.param1)},
                            "inclusion": it.command == FENCE_CIRCLE_INCLUSION, "version": 1})
        elif it.command == FENCE_RETURN_POINT:
            breach = [round(it.lat_deg, 7), round(it.lon_deg, 7), _json_float(it.z)]
        i += 1
    geofence: dict[str, Any] = {"circles": circles, "polygons": polygons, "version": 2}
    if breach is not None:
        geofence["breachReturn"] = breach
    rally = {"points": [[round(r.lat_deg, 7), round(r.lon_deg, 7), _json_float(r.z)]
                        for r in plan.rally], "version": 2}
    return {"fileType": "Plan", "geoFence": geofence, "groundStation": PLAN_GROUND_STATION,
            "mission": mission, "rallyPoints": rally, "version": 1}


def format_plan(plan: MissionPlan) -> str:
    return json.dumps(plan_to_dict(plan), indent=4, allow_nan=False) + "\n"


def load_plan(path: str | os.PathLike[str], *, validate: bool = True) -> MissionPlan:
    return parse_plan(_read_text(path), str(path), validate=validate)


def save_plan(path: str | os.PathLike[str], plan: MissionPlan) -> None:
    persist.atomic_write_text(path, format_plan(plan))


# ------------------------------------------------------------------------------------------
# Either format
# ------------------------------------------------------------------------------------------


def _read_text(path: str | os.PathLike[str]) -> str:
    try:
        with open(path, encoding="utf-8") as fh:
            return fh.read()
    except FileNotFoundError:
        raise MissionFileError(path, None, "file not found") from None
    except UnicodeDecodeError as exc:
        raise MissionFileError(path, None, f"not a text file ({exc.reason})") from None
    except OSError as exc:
        raise MissionFileError(path, None, exc.strerror or str(exc)) from None


def load_mission_file(path: str | os.PathLike[str], *, validate: bool = True) -> MissionPlan:
    """A ``.plan`` or ``QGC WPL`` file (detected from the content) as a :class:`MissionPlan`.

    A waypoint file fills the list of its (inferred) mission type.
    """
    text = _read_text(path)
    if text.lstrip().startswith("{"):
        return parse_plan(text, str(path), validate=validate)
    items = parse_wpl(text, str(path), validate=validate)
    plan = MissionPlan()
    if items:
        plan.items(items[0].mission_type).extend(items)
    return plan


def save_mission_file(path: str | os.PathLike[str], plan: MissionPlan) -> None:
    """Save by extension: ``.plan`` -> QGC plan; otherwise ``QGC WPL 110`` of the mission."""
    if Path(path).suffix.lower() == ".plan":
        save_plan(path, plan)
    else:
        save_wpl(path, plan.mission)
