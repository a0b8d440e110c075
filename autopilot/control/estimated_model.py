"""A design model from the online estimates (spec §5.6 "Feeding the estimates in").

:class:`EstimatedDesignModel` is a :class:`autopilot.control.design.DesignModel`: at each
scheduled speed its A, B are the nominal linearisation with the *gated* online estimates
written over their entries (each :class:`autopilot.identification.DerivativeSpec` names its
element: ``matrix`` A or B, ``row``, ``col``; B column 4, the throttle, is not part of the
design model and is ignored). Trims stay nominal: the controller's integrators absorb a trim
change.

Only the derivatives of :data:`CONTROL_ENTRIES` are written by default (see there why).

Gate, per derivative and per scheduled speed (:class:`GateConfig`), every table:

1. the estimate is finite, its status is ``valid`` or ``hold`` (``learning``, ``unexcited``,
   ``invalid`` never pass: no persistence of excitation, no estimate);
2. tight confidence: ``ci95 / |value| < ci_rel_max`` (0.05);
3. the network is not saturated: ``n_neurons < table.window`` (a network that used every
   centre has not found the structure);
4. plausible: the same sign as the nominal entry and ``|value / nominal|`` within
   ``ratio_range`` (``ratio_min_by_entry`` lowers the floor for the cyclic effectiveness; a
   sign flip of a control or damping derivative is a broken estimate, not a fault the
   controller can be redesigned for);
5. stable: it stayed within ``stable_rel_tol`` of the previous passing value for
   ``stable_steps`` consecutive tables (25 = 0.5 s at 50 Hz); any failed gate restarts the
   count.

A value that passed all five becomes the entry's *target*; the *applied* entry moves toward
the target at no more than ``rate_rel_per_s`` x |nominal| per second of table time
(rate limit), and stays where it is (the last good value) while no estimate passes.

Scheduling: estimates are attributed to the scheduled speed nearest the flight speed at which
they were taken (within ``speed_window_m_s``); a scheduled speed without its own estimates uses
the *relative* correction (applied / nominal) of the nearest speed that has some, so a fault
seen in hover (say a 50 % loss of cyclic effectiveness) also corrects the forward-flight points
until estimates from there arrive. Pure computation: no clocks, no threads (callers snapshot
with :meth:`EstimatedDesignModel.frozen` before handing it to a worker).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from .design import DEFAULT_SPEEDS, DesignModel

VALID_STATUSES = ("valid", "hold")


@dataclass(frozen=True)
class GateConfig:
    """Thresholds of the estimate gate (see module docstring)."""

    ci_rel_max: float = 0.05
    stable_steps: int = 25
    stable_rel_tol: float = 0.05
    rate_rel_per_s: float = 0.5
    ratio_range: tuple[float, float] = (0.2, 5.0)
    #: lower ratio bounds that differ from ``ratio_range[0]``: a cyclic loss of effectiveness
    #: to 20 % is a fault the redesign must see whole (A_lon, B_lat are identified to a few per
    #: cent by a 3211; the speed and yaw derivatives keep the 0.2 floor)
    ratio_min_by_entry: tuple[tuple[str, float], ...] = (("A_lon", 0.1), ("B_lat", 0.1))
    speed_window_m_s: float = 2.5
    #: entries whose nominal magnitude is below this are never overwritten (no relative scale)
    min_nominal: float = 1e-6


@dataclass(frozen=True)
class EntrySpec:
    """Where a derivative lives in the 11-state model (``matrix`` "A" or "B")."""

    name: str
    matrix: str
    row: int
    col: int


#: the derivatives a fault changes and the redesign may take from the estimates: the rotor's
#: cyclic effectiveness and flapping time constants, the flapping springs, the collective and
#: pedal effectiveness. Not the gravity/kinematic terms (X_th, Y_phi: g, known exactly), not the
#: rotor-force terms (X_a1, Y_b1 = -T/m = -g in trim whatever the mass), not the small speed
#: derivatives (X_u, Y_v, Z_w, L_v, N_r: in an unexcited hover their relative errors are
#: large -- a hover flight gave Y_phi 2.6x and Y_v -91x nominal with "tight" intervals).
CONTROL_ENTRIES = ("A_lon", "B_lat", "A_a1", "B_b1", "M_a1", "L_b1", "Z_col", "N_dr")


def default_entries(names: Iterable[str] = CONTROL_ENTRIES) -> tuple[EntrySpec, ...]:
    """The identification's derivatives among ``names`` that are entries of the 11x11 A /
    11x4 B (``names`` None: all of them)."""
    from autopilot.identification import DERIVATIVES

    want = None if names is None else set(names)
    out = []
    for d in DERIVATIVES:
        if want is not None and d.name not in want:
            continue
        if d.matrix == "A" or (d.matrix == "B" and d.col < 4):
            out.append(EntrySpec(d.name, d.matrix, d.row, d.col))
    return tuple(out)


@dataclass
class _Track:
    """Gate state of one entry at one scheduled speed."""

    candidate: float = math.nan
    count: int = 0
    target: float = math.nan
    applied: float = math.nan  # nan: nominal
    last_t: float = math.nan
    reason: str = "no estimate"


def gate_reason(est, nominal: float, window: int, cfg: GateConfig, name: str = "") -> str | None:
    """Why one estimate fails gates 1-4 (None: it passes). ``est`` has value, ci95,
    n_neurons, status (an :class:`autopilot.identification.Estimate`); ``name`` selects a
    per-entry lower ratio bound (``cfg.ratio_min_by_entry``)."""
    v = getattr(est, "value", math.nan)
    try:
        v = float(v)
        ci = float(getattr(est, "ci95", math.nan))
    except (TypeError, ValueError):
        return "not a number"
    if not math.isfinite(v):
        return "not finite"
    status = getattr(est, "status", "")
    if status not in VALID_STATUSES:
        return f"status {status}"
    if abs(nominal) < cfg.min_nominal:
        return "nominal entry is zero"
    if not math.isfinite(ci) or v == 0.0 or ci / abs(v) >= cfg.ci_rel_max:
        return "confidence too wide"
    if int(getattr(est, "n_neurons", 0)) >= window:
        return "network saturated"
    ratio = v / nominal
    lo, hi = cfg.ratio_range
    lo = dict(cfg.ratio_min_by_entry).get(name, lo)
    if ratio <= 0.0:
        return "sign differs from the nominal"
    if not lo <= ratio <= hi:
        return f"ratio {ratio:.3g} to nominal outside {lo:g}..{hi:g}"
    return None


class EstimatedDesignModel:
    """Nominal design model with gated estimates over its entries (module docstring)."""

    def __init__(self, nominal: DesignModel, speeds: Sequence[float] = DEFAULT_SPEEDS,
                 cfg: GateConfig = GateConfig(), entries: Iterable[EntrySpec] | None = None) -> None:
        self.nominal = nominal
        self.speeds = tuple(float(s) for s in speeds)
        self.cfg = cfg
        self.entries = tuple(entries) if entries is not None else default_entries()
        self._tracks = {(s, e.name): _Track() for s in self.speeds for e in self.entries}
        self._pinned: set[str] = set()  # entries set by pin(): the tables leave them alone
        self.version = 0  # bumped whenever an applied entry changes

    # ------------------------------------------------------------------ inputs
    def _nominal_entry(self, speed: float, e: EntrySpec) -> float:
        a, b = self.nominal.linear_at(speed)
        return float((a if e.matrix == "A" else b)[e.row, e.col])

    def nearest_speed(self, speed_m_s: float) -> float | None:
        """Scheduled speed the estimates taken at ``speed_m_s`` belong to (None: none near)."""
        if not math.isfinite(speed_m_s):
            return None
        s = min(self.speeds, key=lambda x: abs(x - speed_m_s))
        return s if abs(s - speed_m_s) <= self.cfg.speed_window_m_s else None

    def update(self, table: Mapping, speed_m_s: float, t_s: float | None = None) -> list[str]:
        """Feed one :class:`DerivativeTable` taken at flight speed ``speed_m_s``; returns the
        names of the entries whose applied value changed. ``t_s`` defaults to ``table.t_s``."""
        s = self.nearest_speed(speed_m_s)
        if s is None:
            return []
        t = float(getattr(table, "t_s", math.nan) if t_s is None else t_s)
        window = int(getattr(table, "window", 150) or 150)
        cfg = self.cfg
        changed = []
        for e in self.entries:
            if e.name in self._pinned:
                continue
            tr = self._tracks[(s, e.name)]
            nominal = self._nominal_entry(s, e)
            est = table.get(e.name) if hasattr(table, "get") else None
            reason = "no estimate" if est is None else gate_reason(est, nominal, window, cfg, e.name)
            if reason is None:
                v = float(est.value)
                if math.isfinite(tr.candidate) and abs(v - tr.candidate) <= cfg.stable_rel_tol * abs(tr.candidate):
                    tr.count += 1
                else:
                    tr.count = 1
                tr.candidate = v
                if tr.count >= cfg.stable_steps:
                    tr.target = v
                    tr.reason = "accepted"
                else:
                    tr.reason = f"stable for {tr.count}/{cfg.stable_steps}"
            else:
                tr.count = 0
                tr.candidate = math.nan
                tr.reason = reason
            if self._step_toward_target(tr, nominal, t):
                changed.append(e.name)
        if changed:
            self.version += 1
        return changed

    def _step_toward_target(self, tr: _Track, nominal: float, t: float) -> bool:
        """Rate-limited move of the applied value toward the target; True if it moved."""
        dt = t - tr.last_t if math.isfinite(tr.last_t) and math.isfinite(t) else 0.0
        tr.last_t = t if math.isfinite(t) else tr.last_t
        if not math.isfinite(tr.target):
            return False
        cur = nominal if not math.isfinite(tr.applied) else tr.applied
        step = self.cfg.rate_rel_per_s * abs(nominal) * max(dt, 0.0)
        new = cur + max(-step, min(step, tr.target - cur))
        if new == cur:
            return False
        tr.applied = new
        return True

    def pin(self, values: Mapping[str, float]) -> None:
        """Entries measured by another estimator (``values``: name -> ratio to nominal): set
        at every scheduled speed (no gate, no rate limit) and never overwritten by the
        identification's tables from now on (see autopilot/reconfig/effectiveness.py)."""
        for name, r in values.items():
            if not (math.isfinite(r) and any(e.name == name for e in self.entries)):
                continue
            self._pinned.add(name)
            e = next(e for e in self.entries if e.name == name)
            for s in self.speeds:
                tr = self._tracks[(s, name)]
                tr.target = tr.applied = float(r) * self._nominal_entry(s, e)
                tr.reason = "pinned"
        self.version += 1

    def reset(self) -> None:
        """Back to the nominal model everywhere (e.g. after a fault cleared)."""
        for tr in self._tracks.values():
            tr.__init__()
        self._pinned.clear()
        self.version += 1

    def restart_stability(self) -> None:
        """Every candidate must prove itself stable again (after a fault: re-identify from
        post-fault data); applied values are kept."""
        for tr in self._tracks.values():
            tr.count = 0
            tr.candidate = math.nan

    def set_applied(self, speed_m_s: float, values: Mapping[str, float]) -> None:
        """Write entries directly (offline analysis of a saved table; no gate, no rate limit)."""
        s = min(self.speeds, key=lambda x: abs(x - speed_m_s))
        for name, v in values.items():
            if (s, name) in self._tracks and math.isfinite(v):
                tr = self._tracks[(s, name)]
                tr.target = tr.applied = float(v)
                tr.reason = "set"
        self.version += 1

    # ------------------------------------------------------------------ outputs
    def corrections(self, speed_m_s: float) -> dict[str, float]:
        """Applied / nominal of every corrected entry used at scheduled speed ``speed_m_s``
        (its own, else the nearest speed's with any)."""
        own = self._own_ratios(speed_m_s)
        if own:
            return own
        for s in sorted(self.speeds, key=lambda x: abs(x - speed_m_s)):
            r = self._own_ratios(s)
            if r:
                return r
        return {}

    def _own_ratios(self, s: float) -> dict[str, float]:
        out = {}
        for e in self.entries:
            tr = self._tracks.get((s, e.name))
            if tr is not None and math.isfinite(tr.applied):
                out[e.name] = tr.applied / self._nominal_entry(s, e)
        return out

    def status(self, speed_m_s: float) -> dict[str, str]:
        """Gate state per entry at the scheduled speed nearest ``speed_m_s``."""
        s = min(self.speeds, key=lambda x: abs(x - speed_m_s))
        return {e.name: self._tracks[(s, e.name)].reason for e in self.entries}

    def trim_at(self, speed_m_s: float) -> tuple[np.ndarray, np.ndarray]:
        return self.nominal.trim_at(speed_m_s)

    def linear_at(self, speed_m_s: float) -> tuple[np.ndarray, np.ndarray]:
        a, b = self.nominal.linear_at(speed_m_s)
        a, b = np.array(a, float), np.array(b, float)
        ratios = self.corrections(speed_m_s)
        by_name = {e.name: e for e in self.entries}
        for name, r in ratios.items():
            e = by_name[name]
            m = a if e.matrix == "A" else b
            m[e.row, e.col] *= r
        return a, b

    def frozen(self) -> FrozenDesignModel:
        """An immutable copy (A, B, trims at every scheduled speed) for a worker thread."""
        return FrozenDesignModel({s: (*self.trim_at(s), *self.linear_at(s)) for s in self.speeds})

    def max_relative_change(self, reference: FrozenDesignModel) -> float:
        """Largest |relative| change of a corrected entry between ``reference`` and now (the
        redesign trigger)."""
        worst = 0.0
        for s in self.speeds:
            a, b = self.linear_at(s)
            ar, br = reference.linear_at(s)
            for e in self.entries:
                now = (a if e.matrix == "A" else b)[e.row, e.col]
                ref = (ar if e.matrix == "A" else br)[e.row, e.col]
                if abs(ref) > self.cfg.min_nominal:
                    worst = max(worst, abs(now - ref) / abs(ref))
        return worst


class FrozenDesignModel:
    """A DesignModel from stored matrices: speed -> (x0, delta0, A, B); the nearest stored
    speed answers."""

    def __init__(self, points: Mapping[float, tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]) -> None:
        self._points = {float(k): tuple(np.array(x, float) for x in v) for k, v in points.items()}

    def _at(self, speed: float):
        return self._points[min(self._points, key=lambda s: abs(s - speed))]

    def trim_at(self, speed_m_s: float):
        x0, d0, _, _ = self._at(speed_m_s)
        return x0.copy(), d0.copy()

    def linear_at(self, speed_m_s: float):
        _, _, a, b = self._at(speed_m_s)
        return a.copy(), b.copy()


def table_from_json(obj: Mapping) -> tuple[dict, float | None]:
    """Estimates from the ID_PROTOCOL §3 JSON (``DerivativeTable.to_json_dict``, optionally
    with ``speed_m_s``, or the Zenoh ``estimates`` payload with ``condition_speed_m_s``):
    (name -> Estimate, speed or None). Raises ValueError if malformed."""
    from autopilot.identification import Estimate

    if not isinstance(obj, Mapping) or not isinstance(obj.get("derivatives"), Mapping):
        raise ValueError("estimates JSON needs a 'derivatives' object")
    out = {}
    for name, d in obj["derivatives"].items():
        if not isinstance(d, Mapping):
            raise ValueError(f"derivative {name!r} is not an object")
        val = d.get("value")
        ci = d.get("ci95")
        try:
            out[str(name)] = Estimate(math.nan if val is None else float(val),
                                      math.nan if ci is None else float(ci),
                                      int(d.get("n_neurons", 0) or 0), str(d.get("status", "")),
                                      int(d.get("n_used", 0) or 0))
        except (TypeError, ValueError) as exc:
            raise ValueError(f"derivative {name!r}: {exc}") from None
    speed = obj.get("speed_m_s", obj.get("condition_speed_m_s"))  # the latter: the Zenoh payload
    return out, (float(speed) if isinstance(speed, int | float) else None)
