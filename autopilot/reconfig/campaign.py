"""The fault campaign's pure parts: scenarios, their SITL scenario TOML, the flight plan and
the metrics computed from a SITL truth log. No I/O (``xcell-faults`` is the shell).

Flight (every run): take off to ``alt_m``, hover, the fault at ``t_fault_s`` (sim time,
mid-hover), a 100 m leg north at 10 m/s from ``t_leg_s``, the leg back, land. The same seed and
scenario for both modes: the runs are identical until the fault.

Metrics (truth frame NED, origin = the SITL home; the planned path is anchored at the truth
position when the take-off completed):

* ``max_pos_error_m`` / ``rms_pos_error_m``: 3-D distance from the truth position to the
  planned path (hover point, then the two legs' segments) from the fault to the start of the
  landing (no fault: from ``t_fault_s`` all the same, so the numbers compare);
* ``rms_att_error_deg``: RMS of roll and pitch about their 2-s running mean over the same
  span (the oscillatory attitude activity; the steady tilt a leg needs is not an error);
* ``survived``: no ground contact before the landing and a max error within ``tube_m`` (5 m);
* ``t_recover_s``: from the fault to the first moment after which the hover error stays
  below ``recover_m`` until the leg starts (None: never);
* ``t_detect_s``: from the fault to the vehicle's "RFC: fault detected" STATUSTEXT (None: not
  detected; the monitor runs in every mode).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class FlightPlan:
    alt_m: float = 10.0
    t_fault_s: float = 35.0
    t_leg_s: float = 55.0
    leg_m: float = 100.0
    leg_speed_m_s: float = 10.0
    duration_s: float = 120.0  # sim-time budget of one run
    tube_m: float = 5.0
    recover_m: float = 1.0


@dataclass(frozen=True)
class Scenario:
    name: str
    faults: tuple[Mapping, ...] = ()
    turbulence: str = "none"
    description: str = ""
    extra: Mapping = field(default_factory=dict)


def _base() -> list[tuple[str, tuple[Mapping, ...], str]]:
    return [
        ("no_fault", (), "healthy vehicle"),
        ("lon_loe50", ({"kind": "actuator_loe", "channel": "lon", "factor": 0.5},), "lon cyclic 50 % effective"),
        ("lat_loe50", ({"kind": "actuator_loe", "channel": "lat", "factor": 0.5},), "lat cyclic 50 % effective"),
        ("lon_bias", ({"kind": "actuator_bias", "channel": "lon", "bias": 0.1},),
         "lon cyclic servo bias 0.1 (0.02 rad)"),
        ("payload20", ({"kind": "payload", "mass_kg": 1.64, "position_body_m": [0.0, 0.0, 0.0]},),
         "payload +20 % mass (1.64 kg at the c.g.)"),
        ("cg_fwd5cm", ({"kind": "cg_shift", "offset_body_m": [0.05, 0.0, 0.0]},), "c.g. 5 cm forward"),
        ("engine70", ({"kind": "engine_power", "factor": 0.7},), "engine power -30 %"),
        ("tail60", ({"kind": "tail_rotor", "factor": 0.6},), "tail-rotor effectiveness -40 %"),
        # severe faults, where the fixed gains' loops lose their margins (docs/reconfiguration.md)
        ("lon_loe80", ({"kind": "actuator_loe", "channel": "lon", "factor": 0.2},), "lon cyclic 20 % effective"),
        ("lat_loe80", ({"kind": "actuator_loe", "channel": "lat", "factor": 0.2},), "lat cyclic 20 % effective"),
        ("lon_loe70_cg", ({"kind": "actuator_loe", "channel": "lon", "factor": 0.3},
                          {"kind": "cg_shift", "offset_body_m": [0.05, 0.0, 0.0]}),
         "lon cyclic 30 % effective and the c.g. 5 cm forward"),
        ("tail40", ({"kind": "tail_rotor", "factor": 0.4},), "tail-rotor effectiveness -60 %"),
    ]


def scenarios(turbulence: bool = True) -> list[Scenario]:
    """Every campaign scenario: each fault (and no fault) calm, and in light turbulence."""
    out = [Scenario(n, f, "none", d) for n, f, d in _base()]
    if turbulence:
        out += [Scenario(n + "_turb", f, "light", d + ", light turbulence") for n, f, d in _base()]
    return out


def scaled(kind: str, severity: float) -> Scenario:
    """A fault of ``kind`` at ``severity`` 0..1 (0 healthy, 1 the worst of its family), for the
    smallest-fault search."""
    s = min(max(severity, 0.0), 1.0)
    table = {
        "lon_loe": {"kind": "actuator_loe", "channel": "lon", "factor": 1.0 - s},
        "lat_loe": {"kind": "actuator_loe", "channel": "lat", "factor": 1.0 - s},
        "lon_bias": {"kind": "actuator_bias", "channel": "lon", "bias": 0.5 * s},
        "engine": {"kind": "engine_power", "factor": 1.0 - s},
        "tail": {"kind": "tail_rotor", "factor": 1.0 - s},
    }
    if kind not in table:
        raise ValueError(f"unknown fault family {kind!r}; one of {sorted(table)}")
    return Scenario(f"{kind}_{s:.3f}", (table[kind],), "none", f"{kind} severity {s:.3f}")


def _toml_value(v) -> str:
    if isinstance(v, str):
        return '"' + v.replace('"', '\\"') + '"'
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    return repr(float(v)) if isinstance(v, float) else str(v)


def scenario_toml(sc: Scenario, plan: FlightPlan) -> str:
    """The SITL scenario file of one run (sitl/scenario.py format)."""
    lines = ["[scenario]", f"name = {_toml_value(sc.name)}", f"duration = {plan.duration_s + 60.0!r}", ""]
    if sc.turbulence != "none":
        lines += ["[turbulence]", f"level = {_toml_value(sc.turbulence)}", ""]
    for i, f in enumerate(sc.faults):
        lines += ["[[fault]]", f'id = "f{i + 1}"', f"t = {plan.t_fault_s!r}"]
        lines += [f"{k} = {_toml_value(v)}" for k, v in f.items()]
        lines.append("")
    return "\n".join(lines)


def path_segments(anchor_ned: Sequence[float], plan: FlightPlan) -> list[tuple[np.ndarray, np.ndarray]]:
    """The planned path (hover point, out, back) as segments in the truth frame."""
    a = np.array(anchor_ned, float)
    b = a + np.array([plan.leg_m, 0.0, 0.0])
    return [(a, a), (a, b), (b, a)]


def distance_to_path(pos: np.ndarray, segs) -> np.ndarray:
    """Distance (m) of each row of ``pos`` (n x 3) to the nearest segment."""
    best = np.full(len(pos), np.inf)
    for p0, p1 in segs:
        d = p1 - p0
        L2 = float(d @ d)
        s = np.zeros(len(pos)) if L2 == 0.0 else np.clip((pos - p0) @ d / L2, 0.0, 1.0)
        best = np.minimum(best, np.linalg.norm(pos - (p0 + s[:, None] * d), axis=1))
    return best


def _running_mean(x: np.ndarray, n: int) -> np.ndarray:
    if n <= 1 or len(x) < n:
        return np.full_like(x, x.mean() if len(x) else 0.0)
    c = np.cumsum(np.insert(x, 0, 0.0))
    m = (c[n:] - c[:-n]) / n
    pad = n // 2
    return np.concatenate([np.full(pad, m[0]), m, np.full(len(x) - len(m) - pad, m[-1])])


def flight_metrics(truth: np.ndarray, plan: FlightPlan, t_takeoff_done_s: float, t_land_start_s: float,
                   t_detect_msg_s: float | None) -> dict:
    """The campaign metrics of one run (see module docstring) from a truth record array."""
    t = truth["t_s"]
    pos = np.column_stack([truth["x_n"], truth["y_e"], truth["z_d"]])
    i0 = int(np.searchsorted(t, t_takeoff_done_s))
    anchor = pos[min(i0, len(pos) - 1)]
    segs = path_segments(anchor, plan)
    span = (t >= plan.t_fault_s) & (t <= t_land_start_s)
    if not np.any(span):
        return {"survived": False, "max_pos_error_m": None, "rms_pos_error_m": None, "rms_att_error_deg": None,
                "t_recover_s": None, "t_detect_s": None, "note": "no data after the fault"}
    err = distance_to_path(pos[span], segs)
    n = max(1, int(round(2.0 / max(float(np.median(np.diff(t))), 1e-4))))
    att = []
    for k in ("phi", "theta"):
        x = truth[k][span]
        att.append(x - _running_mean(x, n))
    rms_att = math.degrees(float(np.sqrt(np.mean(np.concatenate(att) ** 2))))
    ground = truth["on_ground"] if "on_ground" in truth.dtype.names else np.zeros(len(t))
    crashed = bool(np.any(ground[span] > 0.5)) or bool(np.any(np.abs(truth["phi"][span]) > 1.2)) \
        or bool(np.any(np.abs(truth["theta"][span]) > 1.2))
    hover = (t >= plan.t_fault_s) & (t < plan.t_leg_s)
    t_rec = None
    if np.any(hover):
        e_h = distance_to_path(pos[hover], segs[:1])
        bad = np.nonzero(e_h >= plan.recover_m)[0]
        th = t[hover]
        if not len(bad):
            t_rec = 0.0
        elif bad[-1] < len(th) - 1:
            t_rec = float(th[bad[-1] + 1] - plan.t_fault_s)
    mx = float(err.max())
    return {
        "survived": (not crashed) and mx <= plan.tube_m,
        "crashed": crashed,
        "max_pos_error_m": round(mx, 3),
        "rms_pos_error_m": round(float(np.sqrt(np.mean(err ** 2))), 3),
        "rms_att_error_deg": round(rms_att, 3),
        "t_recover_s": None if t_rec is None else round(t_rec, 2),
        "t_detect_s": None if t_detect_msg_s is None else round(t_detect_msg_s - plan.t_fault_s, 2),
    }
