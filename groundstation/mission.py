"""Formation mission files (TOML): loading and checking every key.

Format (every table and key optional unless marked; the defaults are the source's Table A.4)::

    [mission]
    name = "source four-step"          # free text
    description = "..."                # free text
    vehicles = 3                       # the fleet size the file is written for (checks the slots)
    origin = [42.36, -71.09, 10.0]     # lat_deg, lon_deg, alt_m_msl of the fleet frame (informative)

    [field]
    f_max = 15.0     # m, clamp of the field (~ stopping distance)
    f_min = 2.0      # m, slot-reached radius (AMBIG-25)
    r_sav = 11.0     # m, safety radius and formation spacing
    k_vl = 1.0       # VL attraction gain
    k_ij = 0.1       # inter-vehicle gain
    k_ca = 165.0     # collision-avoidance gain (m^2)
    k_oa = 165.0     # obstacle-avoidance gain (m^2); default: k_ca (AMBIG-21)
    rate_hz = 10.0   # field/setpoint rate (Hz of sim time)
    k_v = 0.0        # s, dynamic cap f_max + k_v |v| (6.11) (AMBIG-22)
    k_sav = 3.0      # s, dynamic radius r_sav + k_sav |v| P(39) (AMBIG-22; the source: 0)
    eps = 0.001      # m, regularisation of the repulsion
    f_vl_max = 0.0   # m, limit of the VL attraction alone; 0 = off (AMBIG-20)
    sav_speed = "closing"  # k_sav grows the radius with the "own" speed (P(39), the source) or the "closing" speed
    sav_deadband = 0.5 # m/s, "closing": closing speeds below this do not grow the radius
    k_tan = 1.0      # -, right-hand part of a head-on vehicle repulsion (fraction of it); 0 = off (the source)

    [minima]         # local-minimum detector and escape (spec §4.7)
    detect = true        # report stalls
    escape = "tangent"   # "tangent" | "none" (the source: no escape)
    f_small = 1.0        # m, |F| below this is a stalled field
    t = 5.0              # s, stall duration before a detection
    escape_max = 30.0    # s, longest escape
    progress = 0.0       # m, slot-error decrease that ends an escape; 0 -> r_sav/2
    f_escape = 0.0       # m, size of the escape term; 0 -> f_max
    no_progress_t = 10.0 # s, also detect when the slot error has not dropped by `no_progress` for this long
                         #    (far from the slot, a repulsion acting); 0 = off (|F| criterion only)
    no_progress = 2.0    # m, slot-error decrease that counts as progress
    no_progress_far = 0.0 # m, the criterion applies only beyond this slot error; 0 -> r_sav

    [planner]
    yaw = "formation"    # "formation": face the formation heading | "travel": face the velocity
    tau_ff = 3.0         # s, feed-forward field term F / tau_ff
    v_ff_max = 3.0       # m/s, bound of F / tau_ff
    v_max = 10.0         # m/s, bound of the whole feed-forward; 0: position setpoints only
    leader_wait = 0.0    # m, a moving leader pauses while a slot error exceeds this; 0 = never
    travel_yaw_min = 1.0 # m/s, "travel" keeps the yaw below this horizontal speed

    [[step]]                      # at least one
    formation = "circle"          # required: circle | triangle | line
    leader = [0.0, 0.0, 15.0]     # north, east, UP (m) from the fleet origin (AMBIG-19); omitted: stay
    heading_deg = 0.0             # direction the formation's front faces; omitted: direction of travel
    leader_speed = 3.0            # m/s; omitted: the leader jumps to the waypoint (the source)
    hold = 0.0                    # s to hold the reached step before the next one
    timeout = 60.0                # s; not reached this long after its start: reported not reached
                                  #    (step_timeout) and the next step starts; omitted: wait for ever

    [[obstacle]]                  # any number
    points = [[40.0, -30.0, 15.0], [40.0, 30.0, 15.0]]   # a polyline (north, east, UP), or
    polygon = [[...], [...], [...]]                      # a filled planar polygon (e.g. a wall)
    spacing = 5.5                 # m, point spacing, <= r_sav/2 (the default)
    name = "power line"

Mission coordinates are north, east, UP (m) from the fleet origin; the core converts them
once, here, to the fleet NED frame (down = -up) and uses NED everywhere else.

Checks (each failure is a ``MissionError(message, line, key)``): TOML syntax; unknown tables
and keys; wrong types (bool is not a number); NaN and infinity; ranges (gains >= 0, f_max,
f_min, r_sav, rate_hz > 0, f_min < f_max, 0 < spacing <= r_sav/2, leader_speed > 0, ...);
unknown formation, escape and yaw names; vectors of the wrong length; degenerate or
non-planar polygons; no step; and, for a known fleet size (``vehicles`` or the
``n_vehicles`` argument), a slot of a step with a known waypoint closer than r_sav/2 to an
obstacle point ("overlap": there the repulsion is at least F_max, a vehicle cannot sit in its
slot). A slot closer than that distance at which the obstacle's repulsion falls to K_vl F_min
is only a warning (``FleetMission.warnings``): the step would not be reached within F_min.
"""

from __future__ import annotations

import math
import re
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from groundstation import formation as fm
from groundstation.field import repulsion_magnitude
from groundstation.leader import Step, resolve_heading
from groundstation.obstacles import POLYGON, POLYLINE, Obstacle, sample_polygon, sample_polyline
from groundstation.params import ESCAPES, SAV_SPEEDS, YAW_MODES, FieldParams, MinimaParams, PlannerParams

# TOML key -> (attribute, kind); kinds: "pos" > 0, "nonneg" >= 0, "bool", "str"
_FIELD_KEYS = {"f_max": ("f_max_m", "pos"), "f_min": ("f_min_m", "pos"), "r_sav": ("r_sav_m", "pos"),
               "k_vl": ("k_vl", "nonneg"), "k_ij": ("k_ij", "nonneg"), "k_ca": ("k_ca", "nonneg"),
               "k_oa": ("k_oa", "nonneg"), "rate_hz": ("rate_hz", "pos"), "k_v": ("k_v_s", "nonneg"),
               "k_sav": ("k_sav_s", "nonneg"), "eps": ("eps_m", "pos"), "f_vl_max": ("f_vl_max_m", "nonneg"),
               "sav_speed": ("sav_speed", "str"), "sav_deadband": ("sav_deadband_m_s", "nonneg"),
               "k_tan": ("k_tan", "nonneg")}
_MINIMA_KEYS = {"detect": ("detect", "bool"), "escape": ("escape", "str"), "f_small": ("f_small_m", "nonneg"),
                "t": ("t_s", "nonneg"), "escape_max": ("escape_max_s", "pos"), "progress": ("progress_m", "nonneg"),
                "f_escape": ("f_escape_m", "nonneg"), "no_progress_t": ("no_progress_s", "nonneg"),
                "no_progress": ("no_progress_m", "nonneg"), "no_progress_far": ("no_progress_far_m", "nonneg")}
_PLANNER_KEYS = {"yaw": ("yaw", "str"), "tau_ff": ("tau_ff_s", "pos"), "v_ff_max": ("v_ff_max_m_s", "nonneg"),
                 "v_max": ("v_max_m_s", "nonneg"), "leader_wait": ("leader_wait_m", "nonneg"),
                 "travel_yaw_min": ("travel_yaw_min_m_s", "nonneg")}
_MISSION_KEYS = ("name", "description", "vehicles", "origin")
_STEP_KEYS = ("formation", "leader", "heading_deg", "leader_speed", "hold", "timeout")
_OBSTACLE_KEYS = ("points", "polygon", "spacing", "name")
_TABLES = ("mission", "field", "minima", "planner", "step", "obstacle")
_MAX_VEHICLES = 1000


class MissionError(ValueError):
    """A mission file that cannot be flown: message, 1-based line (0: unknown) and key path."""

    def __init__(self, msg: str, line: int = 0, key: str = "", path: str = "") -> None:
        self.msg, self.line, self.key, self.path = msg, int(line), key, path
        where = f"{path or '<mission>'}:{line}" if line else (path or "<mission>")
        super().__init__(f"{where}: {key}: {msg}" if key else f"{where}: {msg}")


@dataclass(frozen=True)
class FleetMission:
    """A checked mission: parameters, steps (fleet NED frame) and obstacles."""

    field: FieldParams
    minima: MinimaParams
    planner: PlannerParams
    steps: tuple[Step, ...]
    obstacles: tuple[Obstacle, ...] = ()
    name: str = ""
    description: str = ""
    vehicles: int | None = None
    origin: tuple[float, float, float] | None = None  # lat_deg, lon_deg, alt_m_msl
    path: str = ""
    warnings: list[str] = field(default_factory=list)

    @property
    def obstacle_points_ned_m(self) -> np.ndarray:
        """All obstacle points, (M, 3) NED m (M may be 0)."""
        if not self.obstacles:
            return np.zeros((0, 3))
        return np.vstack([o.points_ned_m for o in self.obstacles])

    @property
    def obstacle_groups(self) -> np.ndarray:
        """(M,) index of the obstacle each point of ``obstacle_points_ned_m`` belongs to."""
        if not self.obstacles:
            return np.zeros(0, dtype=int)
        return np.concatenate([np.full(len(o.points_ned_m), k, dtype=int) for k, o in enumerate(self.obstacles)])

    def check_slots(self, n_vehicles: int) -> list[str]:
        """Check the slots of every step with a known waypoint for n vehicles (see module doc).

        Raises MissionError on an overlap (slot closer than r_sav/2 to an obstacle point);
        returns the warnings (also appended to ``warnings``).
        """
        if int(n_vehicles) != n_vehicles or not 1 <= n_vehicles <= _MAX_VEHICLES:
            raise MissionError(f"fleet size must be an integer in 1..{_MAX_VEHICLES}, got {n_vehicles!r}",
                               0, "vehicles", self.path)
        pts = self.obstacle_points_ned_m
        if len(pts) == 0:
            return []
        fp = self.field
        hard = 0.5 * fp.r_sav_m
        out: list[str] = []
        position: np.ndarray | None = None
        heading = 0.0
        for k, step in enumerate(self.steps):
            target = position if step.leader_ned_m is None else step.leader_ned_m
            heading = resolve_heading(step, position, target, heading)
            position = target
            if target is None:
                continue
            slots = target + fm.slot_offsets(step.formation, n_vehicles, fp.r_sav_m, heading)
            d = np.linalg.norm(slots[:, None, :] - pts[None, :, :], axis=2)
            i, j = np.unravel_index(int(np.argmin(d)), d.shape)
            if d[i, j] < hard:
                key = f"step[{k}].leader"
                raise MissionError(
                    f"slot {i + 1} of {n_vehicles} ({step.formation}) is {d[i, j]:.2f} m from an obstacle point "
                    f"(closer than r_sav/2 = {hard:.2f} m)", step.line, key, self.path)
            f_oa = repulsion_magnitude(d, fp.k_oa, fp.r_sav_m, fp.eps_m).max(axis=1)
            worst = int(np.argmax(f_oa))
            if f_oa[worst] > fp.k_vl * fp.f_min_m:
                out.append(f"step[{k}] (line {step.line}): slot {worst + 1} of {n_vehicles} is pushed by an obstacle "
                           f"with {f_oa[worst]:.2f} m > k_vl f_min; the step may not be reached")
        self.warnings.extend(w for w in out if w not in self.warnings)
        return out


def load_mission(path: str | Path, n_vehicles: int | None = None) -> FleetMission:
    """Read and check a mission file; with a fleet size (or ``[mission] vehicles``), check its slots."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise MissionError(f"cannot read the mission file: {exc}", 0, "", str(p)) from exc
    return loads_mission(text, str(p), n_vehicles)


def loads_mission(text: str, path: str = "<string>", n_vehicles: int | None = None) -> FleetMission:
    """Parse and check mission text (see ``load_mission``)."""
    try:
        doc = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        m = re.search(r"line (\d+)", str(exc))
        raise MissionError(f"TOML syntax: {exc}", int(m.group(1)) if m else 0, "", path) from exc
    return _Checker(doc, _KeyLines(text), path).mission(n_vehicles)


class _KeyLines:
    """Where each table header and key of a TOML text is (tomllib keeps no positions)."""

    _ARRAY = re.compile(r"^\s*\[\[\s*([A-Za-z0-9_.\-]+)\s*\]\]")
    _TABLE = re.compile(r"^\s*\[\s*([A-Za-z0-9_.\-]+)\s*\]")
    _KEY = re.compile(r"^\s*([A-Za-z0-9_\-]+|\"[^\"]*\"|'[^']*')\s*=")

    def __init__(self, text: str) -> None:
        self.lines: dict[tuple, int] = {}
        counts: dict[str, int] = {}
        table: tuple = ()
        in_string = False  # inside a multi-line string
        depth = 0  # open brackets of a multi-line value
        for n, raw in enumerate(text.splitlines(), start=1):
            toggles = raw.count('"""') + raw.count("'''")
            if in_string or depth > 0:
                if in_string:
                    in_string = toggles % 2 == 0
                else:
                    depth += _bracket_balance(raw)
                continue
            if m := self._ARRAY.match(raw):
                name = m.group(1)
                idx = counts.get(name, 0)
                counts[name] = idx + 1
                table = (name, idx)
                self.lines.setdefault(table, n)
            elif m := self._TABLE.match(raw):
                table = (m.group(1),)
                self.lines.setdefault(table, n)
            elif m := self._KEY.match(raw):
                self.lines.setdefault(table + (m.group(1).strip("\"'"),), n)
                in_string = toggles % 2 == 1
                if not in_string:
                    depth = max(0, _bracket_balance(raw[m.end():]))

    def line(self, *where) -> int:
        """Line of the key (or of its table, or of the table's parent); 0 if not found."""
        w = tuple(where)
        while w:
            if w in self.lines:
                return self.lines[w]
            w = w[:-1]
        return 0


def _bracket_balance(raw: str) -> int:
    """Opened minus closed brackets on a line, outside strings and comments (for multi-line arrays)."""
    bal, quote = 0, ""
    for ch in raw:
        if quote:
            if ch == quote:
                quote = ""
        elif ch in "\"'":
            quote = ch
        elif ch == "#":
            break
        elif ch in "[{":
            bal += 1
        elif ch in "]}":
            bal -= 1
    return bal


class _Checker:
    def __init__(self, doc: dict, lines: _KeyLines, path: str) -> None:
        self.doc, self.lines, self.path = doc, lines, path

    def err(self, msg: str, where: tuple, key: str) -> MissionError:
        return MissionError(msg, self.lines.line(*where), key, self.path)

    # -- scalars ---------------------------------------------------------------------------
    def number(self, v, where: tuple, key: str, kind: str = "any") -> float:
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise self.err(f"must be a number, got {type(v).__name__} {v!r}", where, key)
        x = float(v)
        if not math.isfinite(x):
            raise self.err(f"must be finite, got {v!r}", where, key)
        if kind == "pos" and not x > 0.0:
            raise self.err(f"must be > 0, got {x:g}", where, key)
        if kind == "nonneg" and x < 0.0:
            raise self.err(f"must be >= 0, got {x:g}", where, key)
        return x

    def string(self, v, where: tuple, key: str, choices: tuple[str, ...] | None = None) -> str:
        if not isinstance(v, str):
            raise self.err(f"must be a string, got {type(v).__name__} {v!r}", where, key)
        if choices is not None and v not in choices:
            raise self.err(f"unknown value {v!r} (one of: {', '.join(choices)})", where, key)
        return v

    def vec3(self, v, where: tuple, key: str) -> np.ndarray:
        if not isinstance(v, list) or len(v) != 3:
            raise self.err(f"must be [north, east, up] (3 numbers), got {v!r}", where, key)
        return np.array([self.number(x, where, key) for x in v])

    def table(self, name: str) -> dict:
        t = self.doc.get(name, {})
        if not isinstance(t, dict):
            raise self.err("must be a table ([" + name + "])", (name,), name)
        return t

    def known(self, t: dict, allowed, where: tuple, prefix: str) -> None:
        for k in t:
            if k not in allowed:
                raise self.err(f"unknown key (known: {', '.join(allowed)})", where + (k,), f"{prefix}{k}")

    # -- tables ----------------------------------------------------------------------------
    def params(self, name: str, keys: dict, cls):
        t = self.table(name)
        self.known(t, keys, (name,), f"{name}.")
        kw = {}
        for k, v in t.items():
            attr, kind = keys[k]
            where = (name, k)
            if kind == "bool":
                if not isinstance(v, bool):
                    raise self.err(f"must be true or false, got {v!r}", where, f"{name}.{k}")
                kw[attr] = v
            elif kind == "str":
                choices = {"escape": ESCAPES, "yaw": YAW_MODES, "sav_speed": SAV_SPEEDS}[k]
                kw[attr] = self.string(v, where, f"{name}.{k}", choices)
            else:
                kw[attr] = self.number(v, where, f"{name}.{k}", kind)
        return cls(**kw), t

    def mission(self, n_vehicles: int | None) -> FleetMission:
        for k in self.doc:
            if k not in _TABLES:
                raise self.err(f"unknown table or key (known: {', '.join(_TABLES)})", (k,), k)
        fp, ft = self.params("field", _FIELD_KEYS, FieldParams)
        if "k_oa" not in ft and "k_ca" in ft:
            fp = replace(fp, k_oa=fp.k_ca)
        if fp.f_min_m >= fp.f_max_m:
            raise self.err(f"f_min ({fp.f_min_m:g}) must be < f_max ({fp.f_max_m:g})", ("field", "f_min"),
                           "field.f_min")
        mp, _ = self.params("minima", _MINIMA_KEYS, MinimaParams)
        pp, _ = self.params("planner", _PLANNER_KEYS, PlannerParams)
        head = self.table("mission")
        self.known(head, _MISSION_KEYS, ("mission",), "mission.")
        name = self.string(head["name"], ("mission", "name"), "mission.name") if "name" in head else ""
        desc = self.string(head["description"], ("mission", "description"), "mission.description") \
            if "description" in head else ""
        vehicles = None
        if "vehicles" in head:
            v = head["vehicles"]
            if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= _MAX_VEHICLES:
                raise self.err(f"must be an integer in 1..{_MAX_VEHICLES}, got {v!r}", ("mission", "vehicles"),
                               "mission.vehicles")
            vehicles = v
        origin = None
        if "origin" in head:
            o = head["origin"]
            w = ("mission", "origin")
            if not isinstance(o, list) or len(o) != 3:
                raise self.err(f"must be [lat_deg, lon_deg, alt_m_msl], got {o!r}", w, "mission.origin")
            lat, lon, alt = (self.number(x, w, "mission.origin") for x in o)
            if not (-89.0 <= lat <= 89.0 and -180.0 <= lon <= 180.0):
                raise self.err(f"latitude must be in [-89, 89] and longitude in [-180, 180], got {o!r}", w,
                               "mission.origin")
            origin = (lat, lon, alt)
        steps = self.steps(fp)
        obstacles = self.obstacles(fp)
        m = FleetMission(field=fp, minima=mp, planner=pp, steps=steps, obstacles=obstacles, name=name,
                         description=desc, vehicles=vehicles, origin=origin, path=self.path)
        n = n_vehicles if n_vehicles is not None else vehicles
        if n is not None:
            m.check_slots(n)
        return m

    def steps(self, fp: FieldParams) -> tuple[Step, ...]:
        raw = self.doc.get("step")
        if raw is None:
            raise MissionError("a mission needs at least one [[step]]", 0, "step", self.path)
        if not isinstance(raw, list) or not all(isinstance(s, dict) for s in raw) or not raw:
            raise self.err("must be an array of tables ([[step]])", ("step",), "step")
        out = []
        for k, s in enumerate(raw):
            where = ("step", k)
            pre = f"step[{k}]."
            self.known(s, _STEP_KEYS, where, pre)
            if "formation" not in s:
                raise self.err("missing key 'formation'", where, pre + "formation")
            form = self.string(s["formation"], where + ("formation",), pre + "formation", fm.FORMATIONS)
            leader = None
            if "leader" in s:
                neu = self.vec3(s["leader"], where + ("leader",), pre + "leader")
                leader = np.array([neu[0], neu[1], -neu[2]])
            heading = None
            if "heading_deg" in s:
                heading = math.radians(self.number(s["heading_deg"], where + ("heading_deg",), pre + "heading_deg"))
            speed = None
            if "leader_speed" in s:
                speed = self.number(s["leader_speed"], where + ("leader_speed",), pre + "leader_speed", "pos")
            hold = self.number(s["hold"], where + ("hold",), pre + "hold", "nonneg") if "hold" in s else 0.0
            timeout = self.number(s["timeout"], where + ("timeout",), pre + "timeout", "pos") \
                if "timeout" in s else None
            out.append(Step(formation=form, leader_ned_m=leader, heading_rad=heading, leader_speed_m_s=speed,
                            hold_s=hold, timeout_s=timeout, line=self.lines.line(*where)))
        return tuple(out)

    def obstacles(self, fp: FieldParams) -> tuple[Obstacle, ...]:
        raw = self.doc.get("obstacle", [])
        if not isinstance(raw, list) or not all(isinstance(s, dict) for s in raw):
            raise self.err("must be an array of tables ([[obstacle]])", ("obstacle",), "obstacle")
        out = []
        for k, o in enumerate(raw):
            where = ("obstacle", k)
            pre = f"obstacle[{k}]."
            self.known(o, _OBSTACLE_KEYS, where, pre)
            kinds = [key for key in ("points", "polygon") if key in o]
            if len(kinds) != 1:
                raise self.err("needs exactly one of 'points' (a polyline) or 'polygon'", where, pre + "points")
            key = kinds[0]
            verts_raw = o[key]
            kw = where + (key,)
            if not isinstance(verts_raw, list) or not verts_raw:
                raise self.err("must be a list of [north, east, up] points", kw, pre + key)
            verts = np.array([self.vec3(v, kw, pre + key) for v in verts_raw])
            verts[:, 2] *= -1.0
            half = 0.5 * fp.r_sav_m
            spacing = half
            if "spacing" in o:
                spacing = self.number(o["spacing"], where + ("spacing",), pre + "spacing", "pos")
                if spacing > half + 1e-12:
                    raise self.err(f"must be <= r_sav/2 = {half:g} m for complete detection, got {spacing:g}",
                                   where + ("spacing",), pre + "spacing")
            name = self.string(o["name"], where + ("name",), pre + "name") if "name" in o else ""
            if key == "polygon":
                if len(verts) < 3:
                    raise self.err("a polygon needs at least 3 points", kw, pre + key)
                try:
                    pts = sample_polygon(verts, spacing)
                except ValueError as exc:
                    raise self.err(str(exc), kw, pre + key) from exc
                kind = POLYGON
            else:
                pts = sample_polyline(verts, spacing)
                kind = POLYLINE
            if len(pts) > 200_000:
                raise self.err(f"samples to {len(pts)} points (more than 200000); use a coarser obstacle", kw,
                               pre + key)
            out.append(Obstacle(kind=kind, vertices_ned_m=verts, points_ned_m=pts, spacing_m=spacing, name=name,
                                line=self.lines.line(*where)))
        return tuple(out)

