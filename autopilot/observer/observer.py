"""The rotor-state observer (spec §2.2 eqs. 17-18) running in the 400 Hz control loop.

Per step (``update``): predict with the commands applied over the step that just ended, then
correct with this sample's measurements (a-posteriori estimate, no one-sample lag):

    x_prior = A_d x_post + B_d (delta_prev - delta_trim)
    nu      = y_o - y_trim - C1 x_prior            (D1 = 0)
    x_post  = x_prior + L nu
    a1, b1  = trim + x_post[a1, b1]

The gains are scheduled in ``airspeed_m_s`` (quantised to 0.25 m/s so the interpolation runs
only when the speed moves); when the trim moves, the perturbation state is shifted so the
absolute estimate stays continuous. Per-step work: three small matrix-vector products into
preallocated arrays.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from sitl.common.fastpath import PURE_PYTHON_ENV, choose_backend  # noqa: F401 (re-exported)

from .models import I_A1, I_B1, N_X, N_Y
from .schedule import ObserverSchedule, interpolate

try:
    from . import _observer_c
except ImportError:  # not built (no compiler at install time): the Python reference runs
    _observer_c = None

#: servo position-state indices (lon, lat, col, ped) in the observer state
_SERVO_Z = (10, 13, 16, 19)
_SERVO_Y = (11, 14, 17, 20)


@dataclass
class ObserverEstimate:
    """What :meth:`RotorStateObserver.update` returns (views on the observer's arrays: copy
    them to keep). a1 > 0 aft, b1 > 0 to starboard (rad)."""

    a1_rad: float
    b1_rad: float
    innovation: np.ndarray  # 11, MEASUREMENTS order, y_o - predicted (a-priori)
    state: np.ndarray  # 22, STATES order, perturbation from trim (a-posteriori)
    speed_m_s: float  # the scheduled speed in use
    #: blade pitches (lon lat col ped, rad) the servo model says the rotor has now: the
    #: commands through the servos' lead-lag and second-order dynamics (what the design
    #: model's inputs are; the identification's control regressors)
    blade_pitch_rad: np.ndarray


class RotorStateObserver:
    """Steady-state Kalman observer of a1, b1 (see module docstring)."""

    def __init__(self, schedule: ObserverSchedule, schedule_step_m_s: float = 0.25,
                 backend: str = "auto") -> None:
        """``backend``: ``"c"`` the compiled step (:mod:`autopilot.observer._observer_c`;
        ValueError when not built), ``"python"`` the numpy reference in :meth:`update`,
        ``"auto"`` (default) the compiled step when built and ``XCELL_PURE_PYTHON`` is not
        set. The matrix products sum in another order than numpy's BLAS: agreement to
        rounding (tests/test_observer_fast.py)."""
        backend = choose_backend(backend, _observer_c, "autopilot.observer._observer_c")
        #: the implementation of the step, "c" or "python"
        self.backend = backend
        self._obs_step = _observer_c.obs_step if backend == "c" else None
        self._speeds_of: ObserverSchedule | None = None
        self._at_rest = False  # x and nu are zero and the estimate is trim (reset() is a no-op)
        self._speeds: tuple[float, ...] = ()
        self.schedule = schedule
        self.dt_s = schedule.dt_s
        self._step = schedule_step_m_s
        self._x = np.zeros(N_X)
        self._xp = np.zeros(N_X)
        self._nu = np.zeros(N_Y)
        self._y = np.zeros(N_Y)
        self._du = np.zeros(4)
        self._key = None
        self._select(0.0)
        self.est = ObserverEstimate(float(self._x_trim[I_A1]), float(self._x_trim[I_B1]),
                                    self._nu, self._x, self._speed, np.array(self._d_trim, dtype=float))
        self.steps = 0

    def reset(self) -> None:
        """Back to trim (x = 0): on the ground, after a time jump or invalid input. Called
        every step on the ground: a second reset with nothing in between does nothing."""
        if self._at_rest:
            return
        self._x[:] = 0.0
        self._nu[:] = 0.0
        self._set_estimate()
        self._at_rest = True

    def _select(self, speed: float) -> None:
        sched = self.schedule
        if sched is not self._speeds_of:  # (speeds_m_s builds a tuple: once per schedule)
            self._speeds_of, self._speeds = sched, sched.speeds_m_s
        sp = self._speeds
        key = round(min(max(speed, sp[0]), sp[-1]) / self._step)
        if key == self._key:
            return
        self._at_rest = False  # a new trim moves x and the estimate
        s = key * self._step
        a_d, b_d, c1, gain, x_trim, d_trim, y_trim = interpolate(self.schedule, s)
        if self._key is not None:  # keep the absolute estimate continuous across trims
            dx = self._x_trim - x_trim
            dd = self._d_trim - d_trim
            self._x[:10] += dx
            for ch in range(4):
                self._x[_SERVO_Z[ch]] += dd[ch]
                self._x[_SERVO_Y[ch]] += dd[ch]
        self._key = key
        self._speed = s
        if self._obs_step is not None:  # the compiled step reads contiguous float64 arrays
            a_d, b_d, c1, gain = (np.ascontiguousarray(m, dtype=float) for m in (a_d, b_d, c1, gain))
            y_trim = np.ascontiguousarray(y_trim, dtype=float)
        self._A, self._B, self._C1, self._L = a_d, b_d, c1, gain
        self._x_trim, self._d_trim, self._y_trim = x_trim, d_trim, y_trim
        # the trims as Python floats for _set_estimate (the same doubles, no numpy scalars per step)
        self._trim_f = (float(x_trim[I_A1]), float(x_trim[I_B1])) + tuple(float(v) for v in d_trim[:4])

    def _set_estimate(self) -> None:
        e = self.est
        a1, b1, d0, d1, d2, d3 = self._trim_f
        x = self._x.tolist()
        e.a1_rad = a1 + x[I_A1]
        e.b1_rad = b1 + x[I_B1]
        e.speed_m_s = self._speed
        bp = e.blade_pitch_rad
        bp[0], bp[1], bp[2], bp[3] = x[11] + d0, x[14] + d1, x[17] + d2, x[20] + d3

    def update(self, gyro_body_rad_s: Sequence[float], accel_body_m_s2: Sequence[float],
               delta_cmd_rad: Sequence[float], airspeed_m_s: float, dt_s: float,
               euler_rad: Sequence[float] = (0.0, 0.0, 0.0),
               vel_body_m_s: Sequence[float] | None = None) -> ObserverEstimate:
        """One step. ``gyro_body_rad_s`` (p q r) and ``accel_body_m_s2`` (specific force, body)
        are this sample's (bias-corrected) IMU readings; ``delta_cmd_rad`` the 4 blade-pitch
        commands (lon lat col ped, rad) applied over the step that just ended; ``euler_rad``
        (phi theta [psi]) and ``vel_body_m_s`` (u v w, body) the navigation solution
        (``vel_body_m_s`` None: the scheduled trim velocity, i.e. no velocity information).
        ``dt_s`` must be the design step (2.5 ms); a gap of more than 5 steps, or a
        non-finite input, resets the observer to trim instead of extrapolating."""
        self._select(airspeed_m_s)
        if not (0.0 < dt_s <= 5.0 * self.dt_s):
            self.reset()
            return self.est
        y = self._y
        y[0], y[1], y[2] = gyro_body_rad_s[0], gyro_body_rad_s[1], gyro_body_rad_s[2]
        y[3], y[4], y[5] = accel_body_m_s2[0], accel_body_m_s2[1], accel_body_m_s2[2]
        y[6], y[7] = euler_rad[0], euler_rad[1]
        if vel_body_m_s is None:
            y[8:] = self._y_trim[8:]
        else:
            y[8], y[9], y[10] = vel_body_m_s[0], vel_body_m_s[1], vel_body_m_s[2]
        du = self._du
        _, _, d0, d1, d2, d3 = self._trim_f
        du[0], du[1], du[2], du[3] = (delta_cmd_rad[0] - d0, delta_cmd_rad[1] - d1,
                                      delta_cmd_rad[2] - d2, delta_cmd_rad[3] - d3)
        step = self._obs_step
        if step is not None:
            if not step(self._A, self._B, self._C1, self._L, self._x, self._xp, self._nu, y,
                        self._y_trim, du):  # a non-finite input: nothing written
                self.reset()
                return self.est
            self.steps += 1
            self._at_rest = False
            self._set_estimate()
            return self.est
        if not (math.isfinite(float(y.sum())) and math.isfinite(float(du.sum()))):
            self.reset()
            return self.est
        xp = self._xp
        np.dot(self._A, self._x, out=xp)
        xp += self._B @ du
        y -= self._y_trim
        np.dot(self._C1, xp, out=self._nu)
        np.subtract(y, self._nu, out=self._nu)
        np.dot(self._L, self._nu, out=self._x)
        self._x += xp
        self.steps += 1
        self._at_rest = False
        self._set_estimate()
        return self.est

    def run_batch(self, gyro: np.ndarray, accel: np.ndarray, delta_prev: np.ndarray, speed: np.ndarray,
                  euler: np.ndarray, vel_body: np.ndarray) -> np.ndarray:
        """Step through N samples (arrays N x 3, N x 3, N x 4, N, N x 2|3, N x 3); returns
        (N, 2) estimates a1, b1 (rad). For offline evaluation."""
        out = np.empty((len(speed), 2))
        for k in range(len(speed)):
            e = self.update(gyro[k], accel[k], delta_prev[k], float(speed[k]), self.dt_s, euler[k], vel_body[k])
            out[k, 0], out[k, 1] = e.a1_rad, e.b1_rad
        return out
