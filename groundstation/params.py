"""Parameters of the ground-station core, with the defaults of the source's Table A.4.

Each dataclass maps one table of the mission file (``groundstation/mission.py`` checks the
keys); the attribute names carry units, the TOML keys are the short names in the comments.

Decisions (the source gives no value, spec §4.6 / §7.3):

* ``k_oa`` defaults to ``k_ca`` (AMBIG-21); ``k_v`` defaults to 0 (AMBIG-22), the tables'
  behaviour. ``k_sav`` defaults to 3 s with ``sav_speed = "closing"`` and ``k_tan`` to 1
  (gs-fix, head-on protection: a symmetric head-on crossing of two SITL X-Cells came within
  0.59 m with the source's k_sav = 0, the field alone starting to repel at r_sav = 11 m while
  they closed at up to 20 m/s); the source is ``k_sav = 0, sav_speed = "own", k_tan = 0``
  (``source_four_step.toml`` sets them). ``f_vl_max`` (AMBIG-20, the optional limit of the VL attraction)
  defaults to 0 = off.
* ``eps`` (the paper's 0 < eps << 1 of (6.8)) is 1e-3 m and enters both terms of the
  repulsion: K/(d + eps) - K/(r_sav + eps), so the term is finite at d = 0 and exactly 0 at
  d = r_sav (continuous), instead of K/(d + eps) - K/r_sav, which is slightly attractive just
  inside the sphere.
* Local minima (spec §4.7): detection on by default (it only reports), escape ``tangent`` on
  by default; ``escape = "none"`` reproduces the source. Besides the source-style criterion
  (|F| small for t), a lack-of-progress criterion (``no_progress_t``, default 10 s) detects traps
  in which real vehicles limit-cycle; ``no_progress_t = 0`` leaves only the |F| criterion.
"""

from __future__ import annotations

from dataclasses import dataclass

ESCAPES: tuple[str, ...] = ("tangent", "none")
YAW_MODES: tuple[str, ...] = ("formation", "travel")
SAV_SPEEDS: tuple[str, ...] = ("own", "closing")


@dataclass(frozen=True)
class FieldParams:
    """[field]: the potential field of spec §4.3-4.4 (Table A.4 defaults)."""

    f_max_m: float = 15.0  # f_max: clamp of the total field (m), ~ the vehicle's stopping distance
    f_min_m: float = 2.0  # f_min: slot-reached radius (m) (AMBIG-25)
    r_sav_m: float = 11.0  # r_sav: safety radius (m), also the formation spacing
    k_vl: float = 1.0  # k_vl: virtual-leader attraction gain (-)
    k_ij: float = 0.1  # k_ij: inter-vehicle (formation-keeping) gain (-)
    k_ca: float = 165.0  # k_ca: collision-avoidance gain (m^2)
    k_oa: float = 165.0  # k_oa: obstacle-avoidance gain (m^2); default = k_ca
    rate_hz: float = 10.0  # rate_hz: field and setpoint rate, sim time (Hz)
    k_v_s: float = 0.0  # k_v: dynamic cap F*_max = f_max + k_v |v| (s) (6.11)
    k_sav_s: float = 3.0  # k_sav: dynamic radius r = r_sav + k_sav |v| (s) P(39); the source: 0 (gs-fix: 3)
    eps_m: float = 1e-3  # eps: regularisation of the 1/d repulsion (m)
    f_vl_max_m: float = 0.0  # f_vl_max: limit of |F_vl| (m); 0 = off (AMBIG-20)
    sav_speed: str = "closing"  # sav_speed: k_sav uses the "own" speed |v_i| (P(39)) or the pair's "closing" speed
    sav_deadband_m_s: float = 0.5  # sav_deadband: closing speeds below this do not grow the radius (m/s)
    k_tan: float = 1.0  # k_tan: right-hand part of a head-on vehicle repulsion, fraction of it (-); 0 = off


#: the source's field exactly (Table A.4 with k_sav = 0, the own-speed radius, no head-on term)
SOURCE_FIELD_PARAMS = FieldParams(k_sav_s=0.0, sav_speed="own", k_tan=0.0)


@dataclass(frozen=True)
class MinimaParams:
    """[minima]: local-minimum detector and escape (spec §4.7 [ASSUMPTION])."""

    detect: bool = True  # detect: report local minima
    escape: str = "tangent"  # escape: "tangent" (perturb along the obstacle) | "none" (the source)
    f_small_m: float = 1.0  # f_small: |F| below this counts as a stalled field (m)
    t_s: float = 5.0  # t: how long the field must stay small while far from the slot (s)
    escape_max_s: float = 30.0  # escape_max: longest escape manoeuvre (s)
    progress_m: float = 0.0  # progress: slot-error decrease that ends an escape (m); 0 -> r_sav / 2
    f_escape_m: float = 0.0  # f_escape: size of the tangential term (m); 0 -> f_max
    # lack-of-progress criterion (gs-fix): real vehicles limit-cycle in a trap, |F| is not small
    no_progress_s: float = 10.0  # no_progress_t: window without slot-error progress before a detection (s); 0 = off
    no_progress_m: float = 2.0  # no_progress: the slot error must drop by more than this within the window (m)
    no_progress_far_m: float = 0.0  # no_progress_far: only farther than this from the slot (m); 0 -> r_sav

    def no_progress_far_for(self, r_sav_m: float) -> float:
        """Slot error above which the lack-of-progress criterion applies (m)."""
        return self.no_progress_far_m if self.no_progress_far_m > 0.0 else r_sav_m

    def progress_for(self, r_sav_m: float) -> float:
        """The slot-error decrease that ends an escape (m)."""
        return self.progress_m if self.progress_m > 0.0 else 0.5 * r_sav_m

    def f_escape_for(self, f_max_m: float) -> float:
        """Magnitude of the tangential escape term (m)."""
        return self.f_escape_m if self.f_escape_m > 0.0 else f_max_m


@dataclass(frozen=True)
class PlannerParams:
    """[planner]: how the field becomes setpoints (velocity feed-forward, yaw)."""

    yaw: str = "formation"  # yaw: "formation" (face the formation heading) | "travel" (face the velocity)
    tau_ff_s: float = 3.0  # tau_ff: the field term of the feed-forward is F / tau_ff (s)
    v_ff_max_m_s: float = 3.0  # v_ff_max: bound of |F / tau_ff| (m/s)
    v_max_m_s: float = 10.0  # v_max: bound of the whole feed-forward velocity (m/s)
    leader_wait_m: float = 0.0  # leader_wait: a moving VL pauses while a slot error exceeds this (m); 0 = off
    travel_yaw_min_m_s: float = 1.0  # travel_yaw_min: below this horizontal speed, "travel" keeps the yaw
