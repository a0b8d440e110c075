"""Local-minimum detector and escape for the potential field (spec §4.7 [ASSUMPTION]).

In front of an obstacle or another vehicle, VL attraction and repulsion can cancel. Points and
lines make saddles (noise carries a vehicle past), a wall makes a stable minimum (the vehicle
is trapped). The source has no remedy; this module adds one:

* **Detector**: vehicle i is *stalled* while |<F_i>| < f_small (<F_i>: the field low-passed
  with a 1 s time constant, so a vehicle that chatters in front of an obstacle, the field
  flipping from tick to tick, counts as stalled), |p_i - p_i0| > F_min and a
  repulsion acts (|F_ca + F_oa| >= f_small: the stall is "between VL attraction and
  repulsion", not the formation-keeping term holding a vehicle back for the others); a stall
  that lasts t seconds is a detected local minimum (event ``minimum_detected``, ``criterion``
  "field"). It fires once per stall (re-armed when the condition clears or an escape ends).
* **Lack of progress** (gs-fix; ``no_progress_t`` s, default 10, 0 = off): real helicopters do
  not sit still in a trap, they limit-cycle between VL attraction and repulsion (wall_trap on
  the SITL fleet: |F| p50 ~6 m, below f_small only 5-8 % of the ticks, so the criterion above
  never holds for t). Vehicle i is also stalled while its slot error is above
  ``no_progress_far`` (default r_sav), a repulsion >= f_small has acted within the last
  ``no_progress_t`` s, and its slot error has not dropped by more than ``no_progress`` (default
  2 m, above the limit cycle's amplitude) below the reference taken when this watch began;
  every such drop moves the reference (and restarts the window). ``no_progress_t`` s without
  one is a detection (``criterion`` "progress"). A vehicle falling behind a moving VL with no
  repulsion, or approaching its slot, never fires; a trapped vehicle whose slot moves away
  does. It detects with ``escape = "none"`` too.
* **Escape** (``escape = "tangent"``): from the detection on, a term of length f_escape (default
  F_max) along a tangent direction is added to the vehicle's field before the clamp. The
  direction is one of *up*, *right* or *left* of the horizontal direction to the slot
  (right/left are re-evaluated every tick, so a vehicle "turns right" around a blocker): the
  one along which the blocking obstacles (those with a point within r_sav + r_sav/2 of the
  vehicle, each polyline/polygon/lost vehicle as a whole) end soonest; ties (within 1 m)
  prefer up, then right. With no blocking obstacle point (vehicles block each other) it is
  *right*: every vehicle turns right, which unlocks symmetric deadlocks (S-H2) like a
  roundabout. Down is never chosen (the ground).
* The escape ends (event ``minimum_escaped``) when the slot error has dropped by ``progress``
  (default r_sav/2) since the detection, or the vehicle is within F_min of its slot, or the
  straight segment to the slot passes no obstacle point and no other vehicle closer than the
  safety radius, or the vehicle has moved along the escape direction r_sav beyond where the
  blocking obstacles end (r_sav + r_sav when vehicles block); or it is abandoned after
  ``escape_max`` s (event ``escape_timeout``), and the next escape of that vehicle then takes
  the second-best direction.
* ``escape = "none"`` reproduces the source (detection only). ``detect = false`` switches
  both off. Not implemented: the alternative "leader re-plan" escape.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from groundstation.params import FieldParams, MinimaParams

_UP = np.array([0.0, 0.0, -1.0])
#: time constant (s) of the low pass of the field the detector looks at
F_AVG_TAU_S = 1.0
_TIE_M = 1.0
_PREFERENCE = ("up", "right", "left")


@dataclass
class _Track:
    stall_since: float | None = None
    armed: bool = True  # a new stall may fire
    escaping: bool = False
    mode: str = ""
    t_start: float = 0.0
    error0: float = 0.0
    p0: np.ndarray | None = None  # position at the detection
    extent_m: float = 0.0  # how far the blocking obstacles reach along the escape direction
    flip: bool = False
    f_avg: np.ndarray | None = None  # low-passed field (m)
    ref_err: float | None = None  # lack of progress: the slot error the next drop is measured from (m)
    t_ref: float = 0.0  # when ref_err was taken (s)
    t_push: float | None = None  # last time a repulsion >= f_small acted (s)
    no_progress: bool = False  # the lack-of-progress watch is on (far, repulsion recently)
    t_last: float | None = None
    detections: int = 0
    escapes: int = 0
    timeouts: int = 0


@dataclass
class MinimaStats:
    """Counts over the run (for summaries)."""

    detections: int = 0
    escapes: int = 0
    timeouts: int = 0
    per_vehicle: dict[int, dict] = field(default_factory=dict)

    def as_dict(self) -> dict:
        """JSON-ready form."""
        return {"detections": self.detections, "escapes": self.escapes, "timeouts": self.timeouts,
                "per_vehicle": {str(k): v for k, v in self.per_vehicle.items()}}


def point_segment_distance_m(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance (m) of every row of points (M, 3) from the segment a-b."""
    ab = b - a
    L2 = float(ab @ ab)
    if L2 == 0.0:
        return np.linalg.norm(points - a, axis=1)
    t = np.clip((points - a) @ ab / L2, 0.0, 1.0)
    return np.linalg.norm(points - (a + t[:, None] * ab), axis=1)


def tangent_direction(mode: str, pos_ned_m: np.ndarray, slot_ned_m: np.ndarray, push_ned_m: np.ndarray) -> np.ndarray:
    """Unit vector of escape ``mode`` (up | right | left) for a vehicle at pos heading to slot.

    right/left are horizontal, perpendicular to the horizontal direction to the slot (or, when
    the slot is straight above/below, to minus the horizontal repulsion ``push``; else north).
    """
    if mode == "up":
        return _UP.copy()
    g = np.array([slot_ned_m[0] - pos_ned_m[0], slot_ned_m[1] - pos_ned_m[1]])
    if np.hypot(*g) < 1e-6:
        g = -np.asarray(push_ned_m[:2], dtype=float)
    if np.hypot(*g) < 1e-6:
        g = np.array([1.0, 0.0])
    g = g / np.hypot(*g)
    right = np.array([-g[1], g[0], 0.0])
    return right if mode == "right" else -right


class MinimaMonitor:
    """Per-vehicle stall tracking and escape state (pure: time and states are passed in)."""

    def __init__(self, params: MinimaParams, field_params: FieldParams) -> None:
        self.p = params
        self.fp = field_params
        self.tracks: dict[int, _Track] = {}
        self.stats = MinimaStats()

    def escaping(self, sysid: int) -> bool:
        """The vehicle is in an escape manoeuvre."""
        t = self.tracks.get(sysid)
        return bool(t and t.escaping)

    def in_minimum(self, sysid: int) -> bool:
        """The vehicle sits in a detected local minimum (stall not cleared yet) or escapes from one."""
        t = self.tracks.get(sysid)
        return bool(t and (t.escaping or (not t.armed and (t.stall_since is not None or t.no_progress))))

    def escape_terms(self, sysids: list[int], pos_ned_m: np.ndarray, slots_ned_m: np.ndarray) -> np.ndarray | None:
        """(N, 3) escape terms (NED m) to add to the field of the vehicles ``sysids``; None if none escapes."""
        if not any(self.escaping(s) for s in sysids):
            return None
        out = np.zeros((len(sysids), 3))
        f_esc = self.p.f_escape_for(self.fp.f_max_m)
        for k, s in enumerate(sysids):
            tr = self.tracks.get(s)
            if tr and tr.escaping:
                out[k] = f_esc * tangent_direction(tr.mode, pos_ned_m[k], slots_ned_m[k], np.zeros(3))
        return out

    def forget(self, sysid: int) -> None:
        """Drop a vehicle's stall/escape state (it was lost)."""
        tr = self.tracks.get(sysid)
        if tr:
            tr.stall_since, tr.armed, tr.escaping = None, True, False
            tr.ref_err, tr.t_push, tr.no_progress = None, None, False

    def update(self, t_s: float, sysids: list[int], pos_ned_m: np.ndarray, slots_ned_m: np.ndarray,
               field_ned_m: np.ndarray, push_ned_m: np.ndarray, obstacle_points_ned_m: np.ndarray,
               obstacle_groups: np.ndarray) -> list[dict]:
        """Advance the detector and escapes by one tick; returns the events.

        field_ned_m: (N, 3) the clamped field *without* escape terms; push_ned_m: (N, 3) the
        repulsion F_ca + F_oa; obstacle points (M, 3) with their group index (M,).
        """
        if not self.p.detect:
            return []
        events: list[dict] = []
        err = np.linalg.norm(slots_ned_m - pos_ned_m, axis=1)
        push_mag = np.linalg.norm(push_ned_m, axis=1)
        f_min, r_sav = self.fp.f_min_m, self.fp.r_sav_m
        for k, s in enumerate(sysids):
            tr = self.tracks.get(s)
            if tr is None:
                tr = self.tracks[s] = _Track()
                self._record(s, tr)
            if tr.escaping:
                tr.f_avg, tr.t_last = None, None
                tr.ref_err, tr.t_push, tr.no_progress = None, None, False
                ev = self._check_escape_end(t_s, k, s, tr, err, pos_ned_m, slots_ned_m, obstacle_points_ned_m)
                if ev:
                    events.append(ev)
                continue
            f_avg = self._low_pass(tr, t_s, field_ned_m[k])
            f_avg_mag = math.sqrt(float(f_avg @ f_avg))
            stalled = f_avg_mag < self.p.f_small_m and err[k] > f_min and push_mag[k] >= self.p.f_small_m
            stuck = self._no_progress(tr, t_s, float(err[k]), float(push_mag[k]), r_sav)
            if not stalled:
                tr.stall_since = None
            elif tr.stall_since is None:
                tr.stall_since = t_s
            if not stalled and not tr.no_progress:
                tr.armed = True
                continue
            by_field = stalled and t_s - tr.stall_since >= self.p.t_s - 1e-9
            if tr.armed and (by_field or stuck):
                tr.armed = False
                tr.detections += 1
                self.stats.detections += 1
                ev = {"type": "minimum_detected", "t_s": t_s, "sysid": s, "pos_ned_m": pos_ned_m[k].tolist(),
                      "slot_error_m": float(err[k]), "field_m": f_avg_mag, "escape": "none",
                      "criterion": "field" if by_field else "progress"}
                if self.p.escape == "tangent":
                    tr.mode, tr.extent_m = self._choose_mode(pos_ned_m[k], slots_ned_m[k], push_ned_m[k],
                                                             obstacle_points_ned_m, obstacle_groups, r_sav, tr.flip)
                    tr.escaping, tr.t_start, tr.error0 = True, t_s, float(err[k])
                    tr.p0 = pos_ned_m[k].copy()
                    ev["escape"] = tr.mode
                events.append(ev)
            self._record(s, tr)
        return events

    def _check_escape_end(self, t_s, k, s, tr: _Track, err, pos, slots, obs) -> dict | None:
        r_sav = self.fp.r_sav_m
        reason = ""
        if err[k] <= self.fp.f_min_m:
            reason = "slot reached"
        elif tr.error0 - err[k] >= self.p.progress_for(r_sav):
            reason = "progress"
        elif tr.p0 is not None and float((pos[k] - tr.p0) @ tangent_direction(tr.mode, pos[k], slots[k], np.zeros(3))) \
                >= tr.extent_m + r_sav:
            reason = "edge passed"
        else:
            blockers = [np.delete(pos, k, axis=0)]
            if len(obs):
                blockers.append(obs)
            pts = np.vstack(blockers)
            if len(pts) == 0 or float(point_segment_distance_m(pts, pos[k], slots[k]).min()) >= r_sav:
                reason = "path clear"
        ev = None
        if reason:
            tr.escapes += 1
            self.stats.escapes += 1
            ev = {"type": "minimum_escaped", "t_s": t_s, "sysid": s, "reason": reason, "mode": tr.mode,
                  "duration_s": t_s - tr.t_start, "slot_error_m": float(err[k])}
            tr.flip = False
        elif t_s - tr.t_start >= self.p.escape_max_s - 1e-9:
            tr.timeouts += 1
            self.stats.timeouts += 1
            ev = {"type": "escape_timeout", "t_s": t_s, "sysid": s, "mode": tr.mode, "slot_error_m": float(err[k])}
            tr.flip = not tr.flip
        if ev:
            tr.escaping, tr.stall_since, tr.armed = False, None, True
        self._record(s, tr)
        return ev

    def _no_progress(self, tr: _Track, t_s: float, err_m: float, push_m: float, r_sav_m: float) -> bool:
        """Advance the lack-of-progress watch of one vehicle; True when it has lasted no_progress_t s."""
        window = self.p.no_progress_s
        if window <= 0.0:
            return False
        if push_m >= self.p.f_small_m:
            tr.t_push = t_s
        active = err_m > self.p.no_progress_far_for(r_sav_m) and tr.t_push is not None \
            and t_s - tr.t_push <= window + 1e-9
        if not active:
            tr.no_progress, tr.ref_err = False, None
            return False
        if not tr.no_progress or tr.ref_err is None or err_m < tr.ref_err - self.p.no_progress_m:
            tr.ref_err, tr.t_ref = err_m, t_s
        tr.no_progress = True
        return t_s - tr.t_ref >= window - 1e-9

    @staticmethod
    def _low_pass(tr: _Track, t_s: float, f: np.ndarray) -> np.ndarray:
        """First-order low pass (time constant F_AVG_TAU_S) of the field of one vehicle."""
        if tr.f_avg is None or tr.t_last is None:
            tr.f_avg = np.asarray(f, dtype=float).copy()
        else:
            a = min(1.0, max(0.0, t_s - tr.t_last) / F_AVG_TAU_S)
            tr.f_avg = tr.f_avg + a * (f - tr.f_avg)
        tr.t_last = t_s
        return tr.f_avg

    def _record(self, s: int, tr: _Track) -> None:
        self.stats.per_vehicle[s] = {"detections": tr.detections, "escapes": tr.escapes, "timeouts": tr.timeouts}

    @staticmethod
    def _choose_mode(pos, slot, push, obs, groups, r_sav, flip: bool) -> tuple[str, float]:
        """(escape mode, extent of the blocking obstacles along it from pos, m)."""
        reach = 1.5 * r_sav
        near = np.linalg.norm(obs - pos, axis=1) < reach if len(obs) else np.zeros(0, dtype=bool)
        if not near.any():
            ranked = ["right", "left", "up"]
            return (ranked[1] if flip else ranked[0]), r_sav
        pts = obs[np.isin(groups, np.unique(groups[near]))]
        extents = {}
        for mode in _PREFERENCE:
            t = tangent_direction(mode, pos, slot, push)
            extents[mode] = float(((pts - pos) @ t).max())
        best = min(extents.values())
        ties = [m for m in _PREFERENCE if extents[m] <= best + _TIE_M]
        rest = sorted((m for m in _PREFERENCE if m not in ties), key=lambda m: extents[m])
        ranked = ties + rest
        mode = ranked[1] if flip else ranked[0]
        return mode, max(extents[mode], 0.0)
