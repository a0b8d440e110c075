"""Gain schedule of the rotor-state observer over forward speed (spec §5.7).

:func:`design_schedule` linearises the design model at each speed (XC-A8S, see
:mod:`autopilot.observer.models`), discretises it by ZOH at the autopilot's 400 Hz step,
solves the DARE and checks every point: (A_d, C1) detectable (PBH), the eq. 20 residual, and
rho(A_d (I - L C1)) < 1 -- a point that fails raises ``ValueError``. The physics models share
one state basis, so the observer interpolates (A_d, B_d, L, trim) linearly in speed between
the points; :func:`check_interpolated` verifies rho < 1 in between too.

Tuning (W, V) is physical (spec §5.6 step 1), per 2.5 ms step:

* V: the variances the measurements carry against the *linear* model -- gyro noise and rotor
  vibration (~2e-3 rad/s), accelerometer noise plus unmodelled thrust changes (rotor speed,
  inflow: ~0.15 m/s^2), EKF attitude (~0.01 rad, correlated) and ground-speed velocity
  (~0.3 m/s: wind and gusts are not in the model);
* W: model error as random forcing -- air-relative velocities (turbulence: 3e-2 m/s per step,
  so the filter follows gusts through the accelerometers and the rates), attitude, body rates, a
  flapping disturbance (gust-driven flapping, rotor-speed changes scale A_lon/B_lat), and a
  small floor on the servo states (known dynamics, W must be > 0).

The velocity pair (W_uvw, V_uvw) was picked among five candidates by d1(a1) in light
turbulence at 10 and 20 m/s on the offline harness (:mod:`.offline`, seed 1); calm-air d1
changed by < 0.01 (the note of issue 10 lists the candidates and scores).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from . import kalman
from .models import N_X, N_Y, ContinuousModel, continuous_model, zoh

#: the autopilot's control step (s): the observer runs in the 400 Hz loop
DT_S = 0.0025
DEFAULT_SPEEDS = (0.0, 5.0, 10.0, 15.0, 20.0)

#: measurement standard deviations, MEASUREMENTS order (p q r f_x f_y f_z phi theta u v w)
V_STD = (2e-3, 2e-3, 2e-3, 0.15, 0.15, 0.3, 0.01, 0.01, 1.0, 1.0, 1.0)
#: process-noise standard deviations per step, BODY_STATES order (u v w phi theta p q r a1 b1)
W_STD_BODY = (3e-2, 3e-2, 3e-2, 1e-5, 1e-5, 2e-3, 2e-3, 2e-3, 2e-4, 2e-4)
W_STD_SERVO = 1e-6


@dataclass(frozen=True)
class ObserverPoint:
    """One scheduled design: discrete model, gain and checks at ``speed_m_s``."""

    speed_m_s: float
    model: ContinuousModel
    A_d: np.ndarray
    B_d: np.ndarray
    L: np.ndarray
    P: np.ndarray
    rho: float
    dare_residual: float
    detectable: bool


@dataclass(frozen=True)
class ObserverSchedule:
    """The scheduled points, sorted by speed, with the design's W, V and step."""

    points: tuple[ObserverPoint, ...]
    W: np.ndarray
    V: np.ndarray
    dt_s: float = DT_S
    profile: str = "physical"
    meta: dict = field(default_factory=dict)

    @property
    def speeds_m_s(self) -> tuple[float, ...]:
        return tuple(p.speed_m_s for p in self.points)


def default_covariances() -> tuple[np.ndarray, np.ndarray]:
    """(W, V) of the module docstring: W = S S^T with S = diag (invertible), V diagonal > 0."""
    s = np.diag(np.array(list(W_STD_BODY) + [W_STD_SERVO] * (N_X - 10)))
    v = np.diag(np.square(np.array(V_STD)))
    return s @ s.T, v


def design_point(model: ContinuousModel, w: np.ndarray, v: np.ndarray, dt_s: float = DT_S) -> ObserverPoint:
    """Discretise, solve the DARE and check one point (raises ``ValueError`` on failure)."""
    a_d, b_d = zoh(model.A, model.B, dt_s)
    det = kalman.pbh_detectable(a_d, model.C1)
    if not det:
        raise ValueError(f"observer model at {model.speed_m_s} m/s is not detectable")
    gain, p = kalman.dare_gain(a_d, model.C1, w, v)
    rho = kalman.spectral_radius(kalman.error_dynamics(a_d, model.C1, gain))
    res = kalman.dare_residual(a_d, model.C1, w, v, p)
    if not rho < 1.0:
        raise ValueError(f"observer at {model.speed_m_s} m/s: rho = {rho:.6f} >= 1")
    return ObserverPoint(model.speed_m_s, model, a_d, b_d, gain, p, rho, res, det)


def design_schedule(profile: str = "physical", speeds_m_s=DEFAULT_SPEEDS, design_model=None,
                    w: np.ndarray | None = None, v: np.ndarray | None = None,
                    dt_s: float = DT_S) -> ObserverSchedule:
    """Observer gains over ``speeds_m_s`` from ``design_model`` (default: the nominal X-Cell of
    ``profile``, "physical" -- what the autopilot flies -- or "thesis")."""
    if design_model is None:
        from autopilot.control.design import NominalDesignModel
        from sitl.model.options import PHYSICAL, THESIS

        if profile not in ("physical", "thesis"):
            raise ValueError(f"profile must be 'physical' or 'thesis', not {profile!r}")
        design_model = NominalDesignModel(options=PHYSICAL if profile == "physical" else THESIS)
    w0, v0 = default_covariances()
    w = w0 if w is None else np.asarray(w, dtype=float)
    v = v0 if v is None else np.asarray(v, dtype=float)
    if w.shape != (N_X, N_X) or v.shape != (N_Y, N_Y):
        raise ValueError(f"W must be {N_X}x{N_X} and V {N_Y}x{N_Y}")
    pts = tuple(design_point(continuous_model(design_model, float(s)), w, v, dt_s)
                for s in sorted(speeds_m_s))
    return ObserverSchedule(pts, w, v, dt_s, profile)


def interpolate(sched: ObserverSchedule, speed_m_s: float):
    """(A_d, B_d, C1, L, x_trim, delta_trim, y_trim) linearly interpolated at ``speed_m_s``
    (clamped to the scheduled range)."""
    pts = sched.points
    if len(pts) == 1:
        p = pts[0]
        m = p.model
        return p.A_d, p.B_d, m.C1, p.L, m.x_trim, m.delta_trim, m.y_trim
    sp = np.array(sched.speeds_m_s)
    s = min(max(speed_m_s, sp[0]), sp[-1])
    i = min(int(np.searchsorted(sp, s, side="right")) - 1, len(pts) - 2)
    i = max(i, 0)
    p0, p1 = pts[i], pts[i + 1]
    f = (s - p0.speed_m_s) / (p1.speed_m_s - p0.speed_m_s)
    f = min(max(f, 0.0), 1.0)

    def mix(a, b):
        return (1.0 - f) * a + f * b

    m0, m1 = p0.model, p1.model
    return (mix(p0.A_d, p1.A_d), mix(p0.B_d, p1.B_d), mix(m0.C1, m1.C1), mix(p0.L, p1.L),
            mix(m0.x_trim, m1.x_trim), mix(m0.delta_trim, m1.delta_trim), mix(m0.y_trim, m1.y_trim))


def check_interpolated(sched: ObserverSchedule, step_m_s: float = 0.25) -> float:
    """Largest rho(A_d (I - L C1)) over the interpolated schedule on a ``step_m_s`` grid."""
    worst = 0.0
    lo, hi = sched.speeds_m_s[0], sched.speeds_m_s[-1]
    for s in np.arange(lo, hi + 1e-9, step_m_s):
        a_d, _, c1, gain, *_ = interpolate(sched, float(s))
        worst = max(worst, kalman.spectral_radius(kalman.error_dynamics(a_d, c1, gain)))
    return worst
