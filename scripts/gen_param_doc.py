#!/usr/bin/env python3
"""Write ``docs/parameters.md`` from the vehicle's parameter table (STANDARD_PARAM_TABLE).

Every parameter gets its name, MAVLink type, default, range, units and description, and a
status: **wired** (changing it changes what the flight code does today) or not yet.

Which parameters are wired is *measured*, not listed by hand: each parameter is set in turn
to another valid value in a fresh registry, the vehicle's own wiring functions
(``autopilot.vehicle_services.apply_flight_params`` / ``apply_failsafe_params``) are applied,
and the flight-core and failsafe settings they change are recorded.  ``SYSID_THISMAV`` is
wired to the MAVLink identity (read by ``autopilot.mavlink.gcs.GcsServer``).  Everything
else is served to ground stations and persisted, but not read by the flight code yet; the
doc says which later work it is reserved for.

Usage: ``.venv/bin/python scripts/gen_param_doc.py [--output docs/parameters.md] [--check]``
(``--check``: exit 1 if the file is not what this script would write).
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import sys
from collections.abc import Callable
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from autopilot import vehicle_services  # noqa: E402
from autopilot.failsafe import FailsafeParams  # noqa: E402
from autopilot.flight import FlightParams  # noqa: E402
from autopilot.mavlink.params import (  # noqa: E402
    STANDARD_PARAM_TABLE,
    ParamDef,
    defs_from_table,
    standard_registry,
)
from autopilot.mavlink.wire import MAV, format_float32  # noqa: E402
from autopilot.vehicle_services import apply_failsafe_params, apply_flight_params  # noqa: E402

DEFAULT_OUTPUT = ROOT / "docs" / "parameters.md"

#: (name prefixes, heading) in the order the headings appear; first match wins
GROUPS: tuple[tuple[tuple[str, ...], str], ...] = (
    (("SYSID_",), "Identity"),
    (("FS_GCS_",), "GCS failsafe"),
    (("FENCE_",), "Geofence"),
    (("RTL_",), "Return to launch"),
    (("WPNAV_",), "Waypoint navigation"),
    (("LAND_", "PILOT_TKOFF_ALT", "ANGLE_MAX", "ARMING_", "DISARM_"),
     "Take-off, landing, attitude, arming"),
    (("FS_EKF_",), "EKF failsafe"),
    (("BATT_", "FS_BATT_", "XC_FUEL_", "XC_FS_FUEL"), "Avionics battery and fuel"),
    (("XC_CTL_", "XC_LQR_", "XC_RECONF_", "XC_POS_", "XC_VEL_", "XC_ALT_", "XC_VZ_", "XC_YAW",
      "XC_CYC_", "XC_COL_", "XC_PED_"), "Controller"),
    (("XC_GOV_",), "Engine governor"),
    (("EK_RSO_",), "Rotor-state observer"),
    (("EK_",), "Navigation filter"),
    (("XC_ID_",), "Online identification"),
    (("SID_", "XC_SID_"), "System identification (SYSTEMID mode 25)"),
)
OTHER_GROUP = "Other"

#: (name prefixes, status text) of parameters that are not wired; first match wins
RESERVED: tuple[tuple[tuple[str, ...], str], ...] = (
    (("XC_CTL_", "XC_LQR_", "XC_RECONF_", "XC_POS_", "XC_VEL_", "XC_ALT_", "XC_VZ_", "XC_YAW",
      "XC_CYC_", "XC_COL_", "XC_PED_"), "reserved: controller redesign"),
    (("XC_ID_",), "reserved: online identification"),
    (("EK_RSO_",), "reserved: rotor-state observer"),
    (("XC_GOV_",), "reserved: governor tuning"),
    (("EK_",), "reserved: navigation filter tuning"),
    (("BATT_", "FS_BATT_", "XC_FUEL_", "XC_FS_FUEL"), "reserved: battery and fuel failsafes"),
)
NOT_WIRED = "not read by the flight code yet"

#: what the wired parameters do, with the limits of today's implementation (from the code:
#: autopilot/flight.py, autopilot/failsafe.py, autopilot/mavlink/gcs.py, telemetry.py)
NOTES: dict[str, str] = {
    "SYSID_THISMAV": "MAVLink system id of every link; read when the autopilot process "
                     "starts (a MAVLink reboot does not re-read it)",
    "FS_GCS_ENABLE": "1-3 RTL, 4-5 LAND, 2 keeps flying an AUTO mission; only MAV_TYPE_GCS "
                     "heartbeats from SYSID_MYGCS count",
    "FENCE_ENABLE": "also sets the geofence bits of SYS_STATUS",
    "FENCE_TYPE": "bits 1 (max altitude), 2 (circle around home) and 4 (inclusion/exclusion "
                  "polygons and circles of the fence mission) are enforced; 8 (min altitude) is not",
    "FENCE_ACTION": "0 report only, 2 LAND, any other value RTL",
    "FS_EKF_ACTION": "copied to the failsafe settings, but the EKF failsafe always lands "
                     "today",
    "LAND_SPEED": "below 10 m above home; higher up the descent uses WPNAV_SPEED_DN",
    "PILOT_TKOFF_ALT": "used when > 0 (otherwise 10 m)",
    "ANGLE_MAX": "cdeg to rad; bounds the attitude feed-forward of the position control",
    "DISARM_DELAY": "0 disarms right after touchdown (ArduPilot: 0 = never)",
    "XC_GOV_RAMP_S": "the autopilot ramps the governor setpoint over this time after arming",
    "RTL_SPEED": "0 = WPNAV_SPEED",
    "XC_GOV_RPM": "rpm to a fraction of the nominal 167 rad/s",
    "XC_VEL_ERR_MAX": "the controller's velocity-error bound (`ControlLimits.vel_error_max`), "
                      "applied at once",
}

TYPE_NAMES = {v: k.replace("MAV_PARAM_TYPE_", "") for k, v in vars(MAV).items()
              if k.startswith("MAV_PARAM_TYPE_") and isinstance(v, int)}


def group_of(name: str) -> str:
    for prefixes, heading in GROUPS:
        if name.startswith(prefixes):
            return heading
    return OTHER_GROUP


def _probe_values(d: ParamDef) -> list[float]:
    """Valid values other than the default: both ends and the middle of the range (one
    value may happen to map onto the setting's own default)."""
    mid = (d.min + d.max) / 2
    if d.is_integer:
        mid = int(mid)
    return [v for v in dict.fromkeys((d.max, d.min, mid)) if v != d.default]


def _settings_changed(name: str, value: float) -> list[str]:
    """Fields of FlightParams / FailsafeParams that setting ``name`` to ``value`` changes."""
    def fields(apply: Callable, make: Callable, reg) -> dict:
        obj = make()
        apply(reg, obj)
        return dataclasses.asdict(obj)

    base = standard_registry()
    probe = standard_registry()
    probe.set(name, value)
    out = []
    for label, apply, make in (("FlightParams", apply_flight_params, FlightParams),
                               ("FailsafeParams", apply_failsafe_params, FailsafeParams)):
        before, after = fields(apply, make, base), fields(apply, make, probe)
        out += [f"{label}.{k}" for k in before if before[k] != after[k]]
    return out


#: the other ``*_PARAM_MAP`` tables of autopilot/vehicle_services.py: map -> (settings class
#: the values go to, when they take effect); a map not listed here is still reported
MAP_TARGETS: dict[str, tuple[str, str]] = {
    "LQR_PARAM_MAP": ("LqrWeights", "the controller is redesigned when it changes"),
    "NAV_PARAM_MAP": ("NavConfig", "read when the autopilot process starts (restart "
                                   "`xcell-vehicle` to apply a change)"),
}
PROBED_MAPS = ("FLIGHT_PARAM_MAP", "FAILSAFE_PARAM_MAP")


def param_maps() -> dict[str, dict]:
    """Every ``*_PARAM_MAP`` dict of autopilot/vehicle_services.py."""
    return {k: v for k, v in vars(vehicle_services).items()
            if k.endswith("_PARAM_MAP") and isinstance(v, dict)}


def _map_target(map_name: str, value: object) -> str:
    cls, when = MAP_TARGETS.get(map_name, (map_name, "see autopilot/vehicle_services.py"))
    field, extra = (value[0], value[1]) if isinstance(value, tuple) and len(value) == 2 \
        else (value, None)
    text = f"`{cls}.{field}`"
    if isinstance(extra, tuple) and all(isinstance(i, int) for i in extra):
        text = f"`{cls}.{field}[{', '.join(str(i) for i in extra)}]`"
    elif isinstance(extra, float) and extra != 1.0:
        text += f" (x {extra:g})"
    return f"{text}; {when}"


def literal_references(names: set[str]) -> dict[str, list[str]]:
    """Parameter names written as string literals in autopilot/ (the table excluded):
    name -> files."""
    out: dict[str, list[str]] = {}
    table = ROOT / "autopilot" / "mavlink" / "params.py"
    for path in sorted((ROOT / "autopilot").rglob("*.py")):
        if path == table:
            continue
        try:
            tree = ast.parse(path.read_text(encoding="utf-8"))
        except (OSError, SyntaxError):
            continue
        rel = path.relative_to(ROOT).as_posix()
        for node in ast.walk(tree):
            if isinstance(node, ast.Constant) and node.value in names:
                files = out.setdefault(node.value, [])
                if rel not in files:
                    files.append(rel)
    return out


def wiring() -> dict[str, str]:
    """name -> what it is wired to, for the wired parameters (see module doc)."""
    defs = standard_registry().definitions()
    maps = param_maps()
    flight_map = maps.get("FLIGHT_PARAM_MAP", {})
    wired: dict[str, str] = {}
    for d in defs:
        changed: list[str] = []
        for value in _probe_values(d):
            changed += [c for c in _settings_changed(d.name, value) if c not in changed]
        if changed:
            scale = flight_map.get(d.name, (None, 1.0))[1]
            target = ", ".join(f"`{c}`" for c in changed)
            wired[d.name] = target + (f" (x {scale:g})" if scale != 1.0 else "")
    for map_name, table in maps.items():
        if map_name in PROBED_MAPS:
            continue
        for name, value in table.items():
            if name not in wired:
                wired[name] = _map_target(map_name, value)
    wired["SYSID_THISMAV"] = "`GcsServer.system_id`"
    for name, files in literal_references({d.name for d in defs}).items():
        if name not in wired:
            wired[name] = "read in " + ", ".join(f"`{f}`" for f in files)
    return wired


def reserved_for(name: str) -> str:
    for prefixes, text in RESERVED:
        if name.startswith(prefixes):
            return text
    return NOT_WIRED


def status_of(name: str, wired: dict[str, str]) -> str:
    if name in wired:
        text = f"**wired** -> {wired[name]}"
        return text + (f"; {NOTES[name]}" if name in NOTES else "")
    return reserved_for(name)


def _value(d: ParamDef, v: float) -> str:
    return str(int(v)) if d.is_integer else format_float32(float(v))


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def render() -> str:
    defs = defs_from_table(STANDARD_PARAM_TABLE)
    wired = wiring()
    names = {d.name for d in defs}
    mapped = {n for table in param_maps().values() for n in table}
    missing = sorted(mapped - names)
    n_wired = sum(1 for d in defs if d.name in wired)
    later = list(dict.fromkeys(reserved_for(d.name).removeprefix("reserved: ")
                               for d in defs if d.name not in wired
                               and reserved_for(d.name) != NOT_WIRED))
    others = [d.name for d in defs if d.name not in wired and reserved_for(d.name) == NOT_WIRED]
    reserved_text = ""
    if later:
        reserved_text = f": they are reserved for later work ({', '.join(later)})"
    if others:
        reserved_text += (", or" if later else ":") + " not implemented yet (" + \
            ", ".join(f"`{n}`" for n in others) + ")"
    lines = [
        "# Vehicle parameters",
        "",
        "<!-- Generated by scripts/gen_param_doc.py from STANDARD_PARAM_TABLE "
        "(autopilot/mavlink/params.py); do not edit by hand. -->",
        "",
        f"The vehicle serves **{len(defs)} parameters** over the MAVLink parameter protocol "
        "(PARAM_REQUEST_LIST / PARAM_REQUEST_READ / PARAM_SET). ArduPilot names keep "
        "ArduPilot Copter's meaning and units; `XC_*` and `EK_*` are this vehicle's own.",
        "",
        f"**{n_wired} of them are wired to the flight code today**: changing one changes "
        "what the vehicle does. Most take effect at once (the flight core, the failsafes and "
        "the controller re-read their settings after every accepted PARAM_SET); the status "
        "column says when a parameter is read only at start-up.",
        "",
    ]
    if n_wired < len(defs):
        lines += [
            f"The other {len(defs) - n_wired} exist so ground stations can read, set and save "
            "them, and they persist like the wired ones, **but they do not change the "
            f"vehicle's behaviour yet**{reserved_text}.",
            "",
        ]
    lines += [
        "How \"wired\" is decided: for each parameter in turn, a fresh registry gets other "
        "valid values for it and the vehicle's own wiring "
        "(`apply_flight_params` / `apply_failsafe_params` in `autopilot/vehicle_services.py`) "
        "is applied; a parameter is wired when that changes a field of the flight core's "
        "`FlightParams` (`autopilot/flight.py`) or of `FailsafeParams` "
        "(`autopilot/failsafe.py`). The other `*_PARAM_MAP` tables of "
        "`autopilot/vehicle_services.py` and parameter names used in the flight code "
        "(`autopilot/`) count too, as does `SYSID_THISMAV` (the MAVLink system id). The "
        "status column names the settings and, where today's implementation covers only "
        "part of the ArduPilot meaning, says which part.",
        "",
        "Setting parameters: any ground station (QGroundControl's parameter editor, MAVProxy "
        "`param set NAME VALUE`, pymavlink `param_set_send`). Values are C-cast encoded "
        "(integers travel as their float value, as ArduPilot does, so integer parameters are "
        "limited to |value| <= 2^24). A rejected value "
        "(unknown name, out of range, not an integer for an integer type) changes nothing: "
        "the vehicle re-sends the current value and says why in a STATUSTEXT. Accepted "
        "changes are saved at once in `STATE_DIR/instance-N/params.json` (non-default values "
        "only; default `var/state`). `SYSID_THISMAV` defaults to N+1 for instance N.",
        "",
    ]
    if missing:
        lines += [f"Note: mapped in vehicle_services but not in the table: {', '.join(missing)}.",
                  ""]
    groups: dict[str, list[ParamDef]] = {}
    for d in defs:
        groups.setdefault(group_of(d.name), []).append(d)
    lines += ["## Summary", "", "| group | parameters | wired |", "|---|---:|---:|"]
    for heading, members in groups.items():
        lines.append(f"| {heading} | {len(members)} | "
                     f"{sum(1 for d in members if d.name in wired)} |")
    lines.append("")
    for heading, members in groups.items():
        lines += [f"## {heading}", "",
                  "| name | type | default | range | units | description | status |",
                  "|---|---|---:|---|---|---|---|"]
        for d in members:
            desc = d.description.rstrip()
            if desc and not desc.endswith("."):
                desc += "."
            if d.values:
                desc += " Values: " + ", ".join(f"{k} {v}" for k, v in sorted(d.values.items())) + "."
            if d.reboot_required:
                desc += " Needs a restart."
            if d.read_only:
                desc += " Read-only."
            default = "N+1 (instance N)" if d.name == "SYSID_THISMAV" else _value(d, d.default)
            rng = f"{_value(d, d.min)} .. {_value(d, d.max)}"
            lines.append(f"| `{d.name}` | {TYPE_NAMES.get(d.param_type, d.param_type)} | "
                         f"{default} | {rng} | {_cell(d.units) or '-'} | {_cell(desc)} | "
                         f"{_cell(status_of(d.name, wired))} |")
        lines.append("")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--output", default=str(DEFAULT_OUTPUT))
    ap.add_argument("--check", action="store_true",
                    help="exit 1 if OUTPUT differs from what would be written")
    args = ap.parse_args(argv)
    text = render()
    out = Path(args.output)
    if args.check:
        current = out.read_text(encoding="utf-8") if out.exists() else ""
        if current != text:
            print(f"{out} is out of date: run scripts/gen_param_doc.py", file=sys.stderr)
            return 1
        return 0
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text, encoding="utf-8")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
