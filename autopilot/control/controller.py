"""Gain-scheduled LQR velocity/attitude controller with integral action and anti-windup.

Inputs each call (400 Hz): the navigation solution (body velocity, Euler angles, body rates),
the velocity reference in NED and the yaw reference. Output: the four blade-pitch commands
(rad). Gains and trims are interpolated in forward speed between the design points of
:func:`autopilot.control.design.design`; :meth:`Controller.redesign` swaps in a new schedule
(online-estimated model) without a transient in the integrators.

The flapping states a1, b1 are not measured; they are propagated from the design model's own
flapping rows (A[9:11], B[9:11]) driven by the measured rates and the commanded pitches -- an
open-loop rotor-state estimate until the rotor-state observer replaces it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from sitl.common.fastpath import PURE_PYTHON_ENV, choose_backend  # noqa: F401 (re-exported)

from .design import GainPoint

try:
    from . import _control_c
except ImportError:  # not built (no compiler at install time): the Python reference runs
    _control_c = None


@dataclass(frozen=True)
class ControlLimits:
    """Blade-pitch limits (rad) of the airframe's servos and integrator bounds."""

    lon_rad: tuple[float, float] = (-0.2, 0.2)
    lat_rad: tuple[float, float] = (-0.2, 0.2)
    col_rad: tuple[float, float] = (-0.1, 0.25)
    ped_rad: tuple[float, float] = (-0.5, 0.5)
    integrator_max: tuple[float, float, float, float] = (8.0, 8.0, 8.0, 2.0)
    #: velocity errors fed to the LQR are clipped to this (m/s): bounds the attitude a large
    #: velocity step asks for; the guidance slews its references at the acceleration limit
    vel_error_max: float = 3.0
    #: bound on the attitude feed-forward (rad)
    attitude_ff_max: float = 0.35

    @classmethod
    def from_actuators(cls, lim) -> ControlLimits:
        """From :class:`sitl.model.options.ActuatorLimits`."""
        return cls(lim.lon_range_rad, lim.lat_range_rad, lim.col_range_rad, lim.ped_range_rad)


def wrap_pi(a: float) -> float:
    """Angle wrapped to [-pi, pi)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


class Controller:
    """Scheduled LQR (see module docstring). ``schedule`` sorted by speed."""

    def __init__(self, schedule: Sequence[GainPoint], limits: ControlLimits = ControlLimits(),
                 schedule_step_m_s: float = 0.25, backend: str = "auto") -> None:
        """``backend``: ``"c"`` the compiled step (:mod:`autopilot.control._control_c`, the
        same doubles; ValueError when not built), ``"python"`` :meth:`update`'s reference
        arithmetic, ``"auto"`` (default) the compiled step when built and
        ``XCELL_PURE_PYTHON`` is not set."""
        backend = choose_backend(backend, _control_c, "autopilot.control._control_c")
        #: the implementation of the step, "c" or "python"
        self.backend = backend
        self._lqr_step = _control_c.lqr_step if backend == "c" else None
        self._limits_src: ControlLimits | None = None
        self._limits_pack: tuple = ()
        self.limits = limits
        self._step = schedule_step_m_s
        self.z = [0.0, 0.0, 0.0, 0.0]
        self.a1_hat = 0.0
        self.b1_hat = 0.0
        self.saturated = [False] * 4
        self.redesign(schedule)

    def redesign(self, schedule: Sequence[GainPoint], bumpless: bool = False) -> float:
        """Use a new gain schedule from now on (integrators and rotor estimates are kept).

        ``bumpless``: re-initialise the integrators so that the command for the last error
        state is unchanged (``K_i' z' = K_i z + (K - K') e + (d0' - d0)``, least squares, within
        the integrator bounds). Returns the command step the swap leaves (rad, largest
        channel): 0 up to rounding unless an integrator bound or a singular ``K_i'`` prevents it."""
        e = getattr(self, "last_e", None)
        old = None
        if bumpless and e is not None and getattr(self, "_K", None) is not None:
            old = (np.array(self._K), np.array(self._Ki), np.array(self._d0), self._last_speed)
        self.schedule = sorted(schedule, key=lambda g: g.speed_m_s)
        self._speeds = np.array([g.speed_m_s for g in self.schedule])
        # the bounds as Python floats: _select runs every step (numpy scalars are slow there)
        self._speed_lo, self._speed_hi = float(self._speeds[0]), float(self._speeds[-1])
        self._cache_key = None
        self._point = None
        self._select(0.0 if old is None else old[3])
        if self.a1_hat == 0.0 and self.b1_hat == 0.0:
            self.a1_hat, self.b1_hat = float(self._x0[9]), float(self._x0[10])
        if old is None:
            return 0.0
        k0, ki0, d00, _ = old
        ev = np.array(e)
        z = np.array(self.z)
        u_old = d00 - k0 @ ev - ki0 @ z
        k1, ki1, d01 = np.array(self._K), np.array(self._Ki), np.array(self._d0)
        z_new = np.linalg.lstsq(ki1, d01 - k1 @ ev - u_old, rcond=1e-9)[0]
        zmax = np.array(self.limits.integrator_max)
        z_new = np.clip(z_new, -zmax, zmax)
        self.z = [float(v) for v in z_new]
        return float(np.max(np.abs(d01 - k1 @ ev - ki1 @ z_new - u_old)))

    def reset(self) -> None:
        """Zero the integrators (e.g. on the ground before take-off)."""
        self.z = [0.0, 0.0, 0.0, 0.0]
        self._select(0.0)
        self.a1_hat, self.b1_hat = float(self._x0[9]), float(self._x0[10])

    def _select(self, speed: float) -> None:
        self._last_speed = speed
        key = round(min(max(speed, self._speed_lo), self._speed_hi) / self._step)
        if key == self._cache_key:
            return
        self._cache_key = key
        s = key * self._step
        i = int(np.searchsorted(self._speeds, s, side="right")) - 1
        i = min(max(i, 0), len(self.schedule) - 2) if len(self.schedule) > 1 else 0
        if len(self.schedule) == 1:
            g0 = g1 = self.schedule[0]
            f = 0.0
        else:
            g0, g1 = self.schedule[i], self.schedule[i + 1]
            f = (s - g0.speed_m_s) / (g1.speed_m_s - g0.speed_m_s)
            f = min(max(f, 0.0), 1.0)
        mix = lambda a, b: (1.0 - f) * a + f * b  # noqa: E731
        self._x0 = mix(g0.x0, g1.x0).tolist()
        self._d0 = mix(g0.delta0, g1.delta0).tolist()
        self._K = mix(g0.K, g1.K).tolist()
        self._Ki = mix(g0.K_i, g1.K_i).tolist()
        # flapping rows of the design model (a1_dot, b1_dot against states and pitches)
        self._flap_a = mix(g0.A[9:11], g1.A[9:11]).tolist()
        self._flap_b = mix(g0.B[9:11], g1.B[9:11]).tolist()
        # the same numbers, flat, for the compiled step
        self._gains_pack = tuple(self._x0 + self._d0 + [v for row in self._K for v in row]
                                 + [v for row in self._Ki for v in row]
                                 + [v for row in self._flap_a for v in row]
                                 + [v for row in self._flap_b for v in row])

    def _limits_packed(self) -> tuple:
        lim = self.limits
        if lim is not self._limits_src:  # set_velocity_error_max replaces the limits
            self._limits_src = lim
            self._limits_pack = tuple(float(v) for v in (
                lim.vel_error_max, lim.attitude_ff_max, *lim.lon_rad, *lim.lat_rad, *lim.col_rad,
                *lim.ped_rad, *lim.integrator_max))
        return self._limits_pack

    def update(self, dt: float, uvw: Sequence[float], euler: Sequence[float], pqr: Sequence[float],
               vel_ref_body: Sequence[float], psi_ref: float, integrate: bool = True,
               schedule_speed: float | None = None,
               attitude_ff: tuple[float, float] = (0.0, 0.0)) -> list[float]:
        """Blade pitches (rad) for the current state; ``vel_ref_body`` is the velocity reference
        rotated into body axes (m/s). ``integrate`` False freezes the integrators.
        ``attitude_ff`` (roll, pitch offsets, rad) is the attitude an acceleration demand needs:
        added to the trim attitude so the loop does not resist the manoeuvre it was asked for."""
        self._select(uvw[0] if schedule_speed is None else schedule_speed)
        step = self._lqr_step
        if step is not None:
            z = self.z
            r = step(self._gains_pack, self._limits_packed(), dt, uvw[0], uvw[1], uvw[2],
                     euler[0], euler[1], euler[2], pqr[0], pqr[1], pqr[2], vel_ref_body[0],
                     vel_ref_body[1], vel_ref_body[2], psi_ref, integrate, attitude_ff[0],
                     attitude_ff[1], z[0], z[1], z[2], z[3], self.a1_hat, self.b1_hat)
            z[0], z[1], z[2], z[3] = r[4], r[5], r[6], r[7]
            self.a1_hat, self.b1_hat = r[8], r[9]
            bits = r[10]
            sat = self.saturated
            sat[0], sat[1], sat[2], sat[3] = bool(bits & 1), bool(bits & 2), bool(bits & 4), bool(bits & 8)
            self.last_e = r[11:]
            return [r[0], r[1], r[2], r[3]]
        x0 = self._x0
        lim_v = self.limits.vel_error_max
        lim_a = self.limits.attitude_ff_max
        eu, ev, ew = (min(lim_v, max(-lim_v, uvw[i] - vel_ref_body[i])) for i in range(3))
        ff_phi = min(lim_a, max(-lim_a, attitude_ff[0]))
        ff_theta = min(lim_a, max(-lim_a, attitude_ff[1]))
        e = (
            eu, ev, ew,
            euler[0] - x0[3] - ff_phi, euler[1] - x0[4] - ff_theta,
            wrap_pi(euler[2] - psi_ref),
            pqr[0], pqr[1], pqr[2], self.a1_hat - x0[9], self.b1_hat - x0[10],
        )
        self.last_e = e  # the error state of this step (bumpless redesign)
        z = self.z
        lim = (self.limits.lon_rad, self.limits.lat_rad, self.limits.col_rad, self.limits.ped_rad)
        out = []
        sat = self.saturated
        for j in range(4):
            kj = self._K[j]
            kij = self._Ki[j]
            d = self._d0[j] - (kj[0] * e[0] + kj[1] * e[1] + kj[2] * e[2] + kj[3] * e[3]
                               + kj[4] * e[4] + kj[5] * e[5] + kj[6] * e[6] + kj[7] * e[7]
                               + kj[8] * e[8] + kj[9] * e[9] + kj[10] * e[10]) \
                - (kij[0] * z[0] + kij[1] * z[1] + kij[2] * z[2] + kij[3] * z[3])
            lo, hi = lim[j]
            sat[j] = d < lo or d > hi
            out.append(lo if d < lo else (hi if d > hi else d))
        if integrate and not any(sat):
            zmax = self.limits.integrator_max
            for k, ek in enumerate((e[0], e[1], e[2], e[5])):
                zk = z[k] + ek * dt
                z[k] = -zmax[k] if zk < -zmax[k] else (zmax[k] if zk > zmax[k] else zk)
        self._propagate_flapping(dt, uvw, euler, pqr, out)
        return out

    def _propagate_flapping(self, dt, uvw, euler, pqr, delta) -> None:
        """Rows a1_dot, b1_dot of the design model about the scheduled trim."""
        x0, d0 = self._x0, self._d0
        dx = (uvw[0] - x0[0], uvw[1] - x0[1], uvw[2] - x0[2], euler[0] - x0[3], euler[1] - x0[4],
              0.0, pqr[0], pqr[1], pqr[2], self.a1_hat - x0[9], self.b1_hat - x0[10])
        dd = (delta[0] - d0[0], delta[1] - d0[1], delta[2] - d0[2], delta[3] - d0[3])
        ra, rb = self._flap_a, self._flap_b
        a0, a1r = ra
        b0, b1r = rb
        da1 = (a0[0] * dx[0] + a0[1] * dx[1] + a0[2] * dx[2] + a0[3] * dx[3] + a0[4] * dx[4]
               + a0[6] * dx[6] + a0[7] * dx[7] + a0[8] * dx[8] + a0[9] * dx[9] + a0[10] * dx[10]
               + b0[0] * dd[0] + b0[1] * dd[1] + b0[2] * dd[2] + b0[3] * dd[3])
        db1 = (a1r[0] * dx[0] + a1r[1] * dx[1] + a1r[2] * dx[2] + a1r[3] * dx[3] + a1r[4] * dx[4]
               + a1r[6] * dx[6] + a1r[7] * dx[7] + a1r[8] * dx[8] + a1r[9] * dx[9]
               + a1r[10] * dx[10]
               + b1r[0] * dd[0] + b1r[1] * dd[1] + b1r[2] * dd[2] + b1r[3] * dd[3])
        self.a1_hat += da1 * dt
        self.b1_hat += db1 * dt
