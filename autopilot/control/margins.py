"""Closed-loop checks of a gain schedule (spec §5.5): eigenvalues, loop-at-a-time margins,
crossover and attitude bandwidth. Pure numpy; no I/O.

The loop analysed at each scheduled speed is the one the autopilot flies
(:mod:`autopilot.control.controller`), linearised:

* plant: the 11-state model ``x' = A x + B delta_p`` (u v w phi theta psi p q r a1 b1; the
  *plant* model may differ from the model the gains were designed on: that is how a design is
  checked against an estimated model);
* actuators (``ActuatorModel``): per channel the airframe's servo, lead-lag
  ``(s/z+1)/(s/p+1)`` times ``wn^2/(s^2+2 zeta wn s+wn^2)`` (sitl/model/actuators.py, XCELL_60
  values), and the one-step computational delay of the lockstep loop (2.5 ms, first-order
  Pade); ``ActuatorModel(servo=False, delay_s=0)`` gives the ideal state-feedback loop;
* controller: ``delta_c = -K [y; a1_hat; b1_hat] - K_i z`` with the measured states
  ``y = (u v w phi theta psi p q r)`` (the navigation solution taken as exact), the
  integrators ``z' = (u v w psi)`` and the controller's open-loop rotor-state estimate
  ``[a1_hat b1_hat]' = A_d[9:11] [y; a1_hat; b1_hat] + B_d[9:11] delta_c`` on its *design*
  model ``A_d, B_d`` (psi column zeroed, as the controller does).

Margins: the loop is broken at one actuator command (lon, lat, col, ped) with the other three
closed; the return ratio ``L(jw) = -(delta_c_j / v_j)`` is evaluated on a log frequency grid.
Gain margin: the smallest |20 log10 |L|| over the crossings of the negative real axis (so a
loop that goes unstable for a gain *decrease* counts too); +inf without a crossing. Phase
margin: the smallest ``180 - |angle L|`` over the gain crossovers ``|L| = 1``; crossover:
the highest such frequency. Attitude bandwidth: the closed-loop response of roll (pitch) to
the attitude reference the controller's feed-forward enters (``e_phi = phi - phi0 - ff``),
``T(jw) = phi / ff``: the lowest frequency above the response's peak at which ``|T|`` falls
below 1/sqrt(2) (-3 dB of the unit reference; the velocity loop makes the response a
band-pass at low frequency, so the lower -3 dB point is not the one that matters).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from .design import DesignModel, GainPoint

CHANNELS = ("lon", "lat", "col", "ped")
#: state indices of the measured states (u v w phi theta psi p q r) and the integrated ones
_MEASURED = 9
_INTEGRATED = (0, 1, 2, 5)
_PHI, _THETA = 3, 4


@dataclass(frozen=True)
class ActuatorModel:
    """Actuator dynamics between the controller's command and the blade pitch."""

    servo: bool = True
    delay_s: float = 0.0025
    wn_cyc_rad_s: float | None = None  # None: the X-Cell table (sitl.model.params.XCELL_60)
    zeta_cyc: float | None = None
    wn_tail_rad_s: float | None = None
    zeta_tail: float | None = None
    lead_zero_rad_s: float | None = None
    lead_pole_rad_s: float | None = None

    def channel_tf(self, channel: int) -> tuple[np.ndarray, np.ndarray]:
        """(numerator, denominator) polynomials in s of channel 0..3 (lon lat col ped)."""
        num, den = np.array([1.0]), np.array([1.0])
        if self.servo:
            from sitl.model.params import XCELL_60 as P

            tail = channel == 3
            wn = (self.wn_tail_rad_s or P.servo_wn_tail) if tail else (self.wn_cyc_rad_s or P.servo_wn_cyc)
            zeta = (self.zeta_tail or P.servo_zeta_tail) if tail else (self.zeta_cyc or P.servo_zeta_cyc)
            z = self.lead_zero_rad_s or P.servo_lead_zero
            p = self.lead_pole_rad_s or P.servo_lead_pole
            num = np.polymul([1.0 / z, 1.0], [wn * wn])
            den = np.polymul([1.0 / p, 1.0], [1.0, 2.0 * zeta * wn, wn * wn])
        if self.delay_s > 0.0:
            num = np.polymul(num, [-self.delay_s / 2.0, 1.0])
            den = np.polymul(den, [self.delay_s / 2.0, 1.0])
        return num, den


IDEAL_ACTUATORS = ActuatorModel(servo=False, delay_s=0.0)


@dataclass(frozen=True)
class Criteria:
    """Pass/fail thresholds of spec §5.5 (MIL-F-9490 margins, Level 1 crossover and
    bandwidth). ``crossover_channels``: the loops the crossover limit applies to (the attitude
    loops: the limit is about cyclic control activity)."""

    pm_min_deg: float = 45.0
    gm_min_db: float = 6.0
    crossover_max_rad_s: float = 10.0
    att_bw_min_rad_s: float = 2.0
    max_real_eig: float = 0.0
    crossover_channels: tuple[str, ...] = ("lon", "lat")


@dataclass(frozen=True)
class LoopMargin:
    """Margins of the loop broken at one actuator."""

    channel: str
    gm_db: float  # +inf: no phase crossover
    gm_freq_rad_s: float  # nan without one
    pm_deg: float  # +inf: no gain crossover
    crossover_rad_s: float  # highest gain crossover (nan without one)


@dataclass(frozen=True)
class PointResult:
    """Checks at one scheduled speed."""

    speed_m_s: float
    eigs: np.ndarray
    max_real_eig: float
    loops: tuple[LoopMargin, ...]
    att_bw_roll_rad_s: float
    att_bw_pitch_rad_s: float
    reasons: tuple[str, ...]

    @property
    def ok(self) -> bool:
        return not self.reasons

    def to_dict(self) -> dict:
        def num(v: float):
            return None if not math.isfinite(v) else round(float(v), 4)

        return {
            "speed_m_s": self.speed_m_s, "ok": self.ok, "reasons": list(self.reasons),
            "max_real_eig": num(self.max_real_eig),
            "eigs": [[round(float(e.real), 4), round(float(e.imag), 4)] for e in self.eigs],
            "loops": {m.channel: {"gm_db": num(m.gm_db), "gm_freq_rad_s": num(m.gm_freq_rad_s),
                                  "pm_deg": num(m.pm_deg), "crossover_rad_s": num(m.crossover_rad_s)}
                      for m in self.loops},
            "att_bw_roll_rad_s": num(self.att_bw_roll_rad_s),
            "att_bw_pitch_rad_s": num(self.att_bw_pitch_rad_s),
        }


@dataclass(frozen=True)
class CheckResult:
    """Result of :func:`check_design` over a schedule."""

    ok: bool
    reasons: tuple[str, ...]
    points: tuple[PointResult, ...] = field(default=())

    def to_dict(self) -> dict:
        return {"ok": self.ok, "reasons": list(self.reasons), "points": [p.to_dict() for p in self.points]}


@dataclass(frozen=True)
class LoopSystem:
    """The loop opened at every actuator command: ``X' = A X + B v``, ``delta_c = C X``
    (``v``: the four actuator inputs). State order: plant 11, controller 6 (z, a1_hat,
    b1_hat), actuators."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray

    def closed(self) -> np.ndarray:
        return self.A + self.B @ self.C


def _tf2ss(num: np.ndarray, den: np.ndarray):
    from scipy.signal import tf2ss

    if len(den) == 1:
        return np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.array([[num[-1] / den[0]]])
    return tf2ss(num, den)


def loop_system(g: GainPoint, a_plant: np.ndarray | None = None, b_plant: np.ndarray | None = None,
                actuators: ActuatorModel = ActuatorModel()) -> LoopSystem:
    """The linear loop at one design point (see module docstring); the plant defaults to the
    design model of ``g``."""
    a = g.A if a_plant is None else np.asarray(a_plant, float)
    b = g.B if b_plant is None else np.asarray(b_plant, float)
    n, m = 11, 4
    kx, kf, ki = g.K[:, :_MEASURED], g.K[:, _MEASURED:], g.K_i
    ac = np.zeros((6, 6))
    bc = np.zeros((6, _MEASURED))
    bu = np.zeros((6, m))
    for k, i in enumerate(_INTEGRATED):
        bc[k, i] = 1.0
    af = np.array(g.A[9:11], float)
    af[:, 5] = 0.0  # the controller's rotor estimate ignores heading (dx[5] = 0)
    bc[4:6] = af[:, :_MEASURED]
    ac[4:6, 4:6] = af[:, 9:11]
    bu[4:6] = g.B[9:11]
    cc = np.hstack([-ki, -kf])
    dc = -kx
    acts = [_tf2ss(*actuators.channel_tf(j)) for j in range(m)]
    na = sum(x[0].shape[0] for x in acts)
    big = n + 6 + na
    A = np.zeros((big, big))
    B = np.zeros((big, m))
    C = np.zeros((m, big))
    A[:n, :n] = a
    A[n:n + 6, n:n + 6] = ac + bu @ cc
    A[n:n + 6, :_MEASURED] = bc + bu @ dc
    C[:, n:n + 6] = cc
    C[:, :_MEASURED] = dc
    off = n + 6
    for j, (aa, ba, ca, da) in enumerate(acts):
        k = aa.shape[0]
        sl = slice(off, off + k)
        A[sl, sl] = aa
        B[sl, j] = ba[:, 0]
        A[:n, sl] += np.outer(b[:, j], ca[0])
        B[:n, j] += b[:, j] * da[0, 0]
        off += k
    return LoopSystem(A, B, C)


def default_frequencies() -> np.ndarray:
    """Log grid 0.01..300 rad/s used by the checks."""
    return np.logspace(-2.0, math.log10(300.0), 600)


def _freq_response(a: np.ndarray, b: np.ndarray, c: np.ndarray, w: np.ndarray) -> np.ndarray:
    """``c (jwI - a)^-1 b`` for each w (vectors b, c): complex array of len(w)."""
    n = a.shape[0]
    mats = 1j * w[:, None, None] * np.eye(n)[None] - a[None]
    x = np.linalg.solve(mats, np.broadcast_to(b, (len(w), n))[..., None])[..., 0]
    return x @ c


def loop_margin(sys_: LoopSystem, channel: int, w: np.ndarray | None = None) -> LoopMargin:
    """Margins of the loop broken at actuator ``channel`` (others closed)."""
    w = default_frequencies() if w is None else w
    others = [i for i in range(sys_.B.shape[1]) if i != channel]
    aj = sys_.A + sys_.B[:, others] @ sys_.C[others, :]
    L = -_freq_response(aj, sys_.B[:, channel], sys_.C[channel], w)
    mag = np.abs(L)
    gm, gm_w = math.inf, math.nan
    im = L.imag
    for i in np.nonzero(np.sign(im[:-1]) != np.sign(im[1:]))[0]:
        f = im[i] / (im[i] - im[i + 1]) if im[i] != im[i + 1] else 0.0
        re = L.real[i] + f * (L.real[i + 1] - L.real[i])
        if re >= 0.0:
            continue
        g_db = abs(20.0 * math.log10(max(-re, 1e-300)))
        if g_db < gm:
            gm, gm_w = g_db, float(w[i] * (w[i + 1] / w[i]) ** f)
    pm, wc = math.inf, math.nan
    lm = np.log(np.maximum(mag, 1e-300))
    for i in np.nonzero(np.sign(lm[:-1]) != np.sign(lm[1:]))[0]:
        f = lm[i] / (lm[i] - lm[i + 1])
        li = L[i] + f * (L[i + 1] - L[i])
        p = 180.0 - abs(math.degrees(math.atan2(li.imag, li.real)))
        pm = min(pm, p)
        wi = float(w[i] * (w[i + 1] / w[i]) ** f)
        wc = wi if math.isnan(wc) else max(wc, wi)
    return LoopMargin(CHANNELS[channel], gm, gm_w, pm, wc)


def attitude_bandwidth(sys_: LoopSystem, g: GainPoint, axis: int, w: np.ndarray | None = None) -> float:
    """-3 dB bandwidth (rad/s) of the closed-loop attitude response to the attitude reference
    (``axis`` 3 roll, 4 pitch); nan if it never falls below -3 dB on the grid."""
    w = default_frequencies() if w is None else w
    b_ff = sys_.B @ g.K[:, axis]  # e_att = att - att0 - ff: delta_c += K[:, axis] ff
    c = np.zeros(sys_.A.shape[0])
    c[axis] = 1.0
    mag = np.abs(_freq_response(sys_.closed(), b_ff, c, w))
    peak = int(np.argmax(mag))
    below = np.nonzero(mag[peak:] < 1.0 / math.sqrt(2.0))[0]
    if not len(below):
        return math.nan
    i = peak + int(below[0])
    if i == 0:
        return float(w[0])
    f = (mag[i - 1] - 1 / math.sqrt(2)) / (mag[i - 1] - mag[i])
    return float(w[i - 1] * (w[i] / w[i - 1]) ** f)


def check_point(g: GainPoint, a_plant: np.ndarray | None = None, b_plant: np.ndarray | None = None,
                criteria: Criteria = Criteria(), actuators: ActuatorModel = ActuatorModel(),
                w: np.ndarray | None = None) -> PointResult:
    """All §5.5 checks at one design point (plant defaults to the design model)."""
    reasons: list[str] = []
    v = g.speed_m_s
    if not (np.all(np.isfinite(g.K)) and np.all(np.isfinite(g.K_i))):
        return PointResult(v, np.array([]), math.nan, (), math.nan, math.nan,
                           (f"{v:g} m/s: gains not finite",))
    if a_plant is not None and not (np.all(np.isfinite(a_plant)) and np.all(np.isfinite(b_plant))):
        return PointResult(v, np.array([]), math.nan, (), math.nan, math.nan,
                           (f"{v:g} m/s: plant model not finite",))
    sys_ = loop_system(g, a_plant, b_plant, actuators)
    eigs = np.linalg.eigvals(sys_.closed())
    max_re = float(np.max(eigs.real))
    if not max_re < criteria.max_real_eig:
        i = int(np.argmax(eigs.real))
        reasons.append(f"{v:g} m/s: closed loop unstable (eigenvalue {eigs[i].real:.3g}"
                       f"{eigs[i].imag:+.3g}j)")
    loops = tuple(loop_margin(sys_, j, w) for j in range(4))
    for m in loops:
        if m.pm_deg < criteria.pm_min_deg:
            reasons.append(f"{v:g} m/s {m.channel}: phase margin {m.pm_deg:.1f} deg < {criteria.pm_min_deg:g}")
        if m.gm_db < criteria.gm_min_db:
            reasons.append(f"{v:g} m/s {m.channel}: gain margin {m.gm_db:.1f} dB < {criteria.gm_min_db:g}"
                           f" (at {m.gm_freq_rad_s:.1f} rad/s)")
        if m.channel in criteria.crossover_channels and m.crossover_rad_s > criteria.crossover_max_rad_s:
            reasons.append(f"{v:g} m/s {m.channel}: crossover {m.crossover_rad_s:.1f} rad/s > "
                           f"{criteria.crossover_max_rad_s:g}")
    bw_roll = attitude_bandwidth(sys_, g, _PHI, w)
    bw_pitch = attitude_bandwidth(sys_, g, _THETA, w)
    for name, bw in (("roll", bw_roll), ("pitch", bw_pitch)):
        if not bw >= criteria.att_bw_min_rad_s:
            reasons.append(f"{v:g} m/s: {name} attitude bandwidth {bw:.2f} rad/s < {criteria.att_bw_min_rad_s:g}")
    return PointResult(v, eigs, max_re, loops, bw_roll, bw_pitch, tuple(reasons))


#: how much worse than the flying controller (where that one misses §5.5) a candidate may be
RELAX_PM_DEG = 5.0
RELAX_GM_DB = 1.0
RELAX_FRAC = 0.1


def relaxed_to(criteria: Criteria, base: PointResult | None) -> Criteria:
    """``criteria`` with each margin / bandwidth threshold lowered (crossover raised) to what
    ``base`` achieves, where it is worse, less RELAX_PM_DEG / RELAX_GM_DB / RELAX_FRAC: "not
    materially worse than the controller flying now" when that one does not meet §5.5 itself.
    Stability is never relaxed."""
    if base is None or not base.loops:
        return criteria
    from dataclasses import replace

    pm = min([criteria.pm_min_deg] + [m.pm_deg for m in base.loops])
    gm = min([criteria.gm_min_db] + [m.gm_db for m in base.loops])
    wc = max([criteria.crossover_max_rad_s] + [m.crossover_rad_s for m in base.loops
                                               if m.channel in criteria.crossover_channels
                                               and math.isfinite(m.crossover_rad_s)])
    bw = min([criteria.att_bw_min_rad_s] + [x for x in (base.att_bw_roll_rad_s, base.att_bw_pitch_rad_s)
                                            if math.isfinite(x)])
    # slack (RELAX_*): a redesign for a changed model may trade a few degrees of phase margin
    # on one loop; what it may not do is go unstable or lose more than that
    return replace(criteria, pm_min_deg=pm - RELAX_PM_DEG, gm_min_db=gm - RELAX_GM_DB,
                   crossover_max_rad_s=wc * (1.0 + RELAX_FRAC), att_bw_min_rad_s=bw * (1.0 - RELAX_FRAC))


def check_design(schedule: Sequence[GainPoint], plant: DesignModel | None = None,
                 criteria: Criteria = Criteria(), actuators: ActuatorModel = ActuatorModel(),
                 baseline: CheckResult | None = None, healthy: CheckResult | None = None) -> CheckResult:
    """§5.5 checks of every point of ``schedule`` against ``plant`` (default: each point's own
    design model). ``ok`` False with the reasons if any check fails or the plant cannot be
    evaluated. ``baseline`` (the check of the controller flying now, on the same plant): the
    thresholds at each speed are relaxed to what it achieves (:func:`relaxed_to`).
    ``healthy`` (the nominal design on the nominal model: the loop the healthy vehicle flies):
    a point that fails against ``baseline`` passes if it is no worse than that one -- a redesign
    that restores the healthy loop after a fault is never refused because the faulted vehicle's
    fixed gains happen to have more gain margin at the speed where the nominal design is
    marginal (20 m/s lon: GM 2.2 dB)."""
    points, reasons = [], []
    base_at = {p.speed_m_s: p for p in baseline.points} if baseline is not None else {}
    healthy_at = {p.speed_m_s: p for p in healthy.points} if healthy is not None else {}
    for g in schedule:
        try:
            a, b = (None, None) if plant is None else plant.linear_at(g.speed_m_s)
            crit = relaxed_to(criteria, base_at.get(g.speed_m_s))
            pr = check_point(g, a, b, crit, actuators)
            ref = healthy_at.get(g.speed_m_s)
            if not pr.ok and ref is not None and pr.max_real_eig < criteria.max_real_eig:
                alt = check_point(g, a, b, relaxed_to(criteria, ref), actuators)
                pr = alt if alt.ok else pr
        except (ValueError, np.linalg.LinAlgError) as exc:
            pr = PointResult(g.speed_m_s, np.array([]), math.nan, (), math.nan, math.nan,
                             (f"{g.speed_m_s:g} m/s: check failed: {exc}",))
        points.append(pr)
        reasons.extend(pr.reasons)
    if not points:
        reasons.append("empty schedule")
    return CheckResult(not reasons, tuple(reasons), tuple(points))
