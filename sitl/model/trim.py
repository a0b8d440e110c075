"""Trim of the X-Cell at a forward speed and climb rate (spec §7).

Unknowns: the blade pitches delta_lon, delta_lat, delta_col, delta_r, the throttle delta_t, and
w, phi, theta, a1, b1; given body u (the thesis' "forward speed"), v, psi = 0, p = q = r = 0,
Omega = Omega_nom. Residuals: u', v', w', p', q', r', a1', b1', z_E' + climb and, where the
rotor speed is a state (physical profile), Omega' = 0 -- ten equations in ten unknowns.

Where Omega is held (thesis profile) the yaw balance only fixes the engine torque and one
lateral quantity is free; the thesis' tables fix b1 (and v), so ``b1`` must be given. By default
it is the thesis' own value, interpolated in speed between its 0, 10 and 20 m/s tables.

A trim that does not converge to a residual below ``tol`` raises :class:`TrimError`.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares

from .faults import NO_FAULTS, PhysicsFaults
from .options import ModelOptions
from .params import XCELL_60, XCellParams
from .state import (
    A1,
    B1,
    N_STATES,
    OMEGA,
    OMEGA_I,
    PHI,
    PSI,
    SERVO0,
    THETA,
    ZD,
    U,
    V,
    W,
)
from .xcell import OUTPUT_NAMES, XCellModel

#: the thesis' trimmed (speed, v, b1) from Tables 3.1-3.3
THESIS_TABLE_V_B1 = ((0.0, 0.0, 0.0013), (10.0, -0.0013, 0.0011), (20.0, -0.1264, 0.0016))


class TrimError(RuntimeError):
    """The trim did not converge (or converged outside the model's valid range)."""


@dataclass(frozen=True)
class TrimResult:
    """A trimmed flight condition. Angles in rad, speeds in m/s, Omega in rad/s."""

    profile: str
    speed_m_s: float
    climb_m_s: float
    state: tuple[float, ...]  # the full 29-state vector (servos at their trimmed positions)
    controls: tuple[float, float, float, float, float]  # delta_lon, lat, col, r, delta_t
    residual: float
    outputs: dict[str, float] = field(default_factory=dict)
    engine_command: float = 1.0  # governor setpoint fraction that holds this trim

    def as_dict(self) -> dict[str, float]:
        """The trim keys of the ``xcell-trim --json`` interface."""
        x = self.state
        keys = ("u", "v", "w", "phi", "theta", "psi", "p", "q", "r")
        d = {k: float(x[i]) for i, k in enumerate(keys)}
        d.update(a1=float(x[A1]), b1=float(x[B1]), omega=float(x[OMEGA]))
        d.update(zip(("delta_lon", "delta_lat", "delta_col", "delta_r", "delta_t"),
                     map(float, self.controls)))
        # solver round-off (|v| < 1e-14) is reported as the exact zero it stands for
        return {k: (0.0 if abs(v) < 1e-14 else v) for k, v in d.items()}


def default_b1(speed_m_s: float) -> tuple[float, float]:
    """(v, b1) of the thesis' trim tables, interpolated linearly in speed (clamped at the ends)."""
    s, v, b = zip(*THESIS_TABLE_V_B1)
    return float(np.interp(speed_m_s, s, v)), float(np.interp(speed_m_s, s, b))


def trim(
    options: ModelOptions,
    speed_m_s: float = 0.0,
    climb_m_s: float = 0.0,
    params: XCellParams = XCELL_60,
    faults: PhysicsFaults = NO_FAULTS,
    altitude_m: float = 50.0,
    v_m_s: float | None = None,
    b1_rad: float | None = None,
    tol: float = 1e-9,
) -> TrimResult:
    """Trim at body forward speed ``speed_m_s`` and climb rate ``climb_m_s`` (up positive).

    ``altitude_m`` sets the density in the ISA profile (the thesis trims at 50 m, rho = 1.2192).
    ``v_m_s``/``b1_rad``: held values (thesis profile: default from its tables; physical
    profile: v = 0 and b1 free unless given).
    """
    if not 0.0 <= speed_m_s <= 30.0:
        raise TrimError(f"trim speed {speed_m_s} m/s outside 0..30 m/s")
    fixed_omega = options.rotor_speed == "fixed"
    tv, tb1 = default_b1(speed_m_s)
    if v_m_s is None:
        v_m_s = tv if fixed_omega else 0.0
    if fixed_omega and b1_rad is None:
        b1_rad = tb1
    # trim model: blade pitches and throttle as direct inputs
    model = XCellModel(params, options.but(governor=False), faults, actuators="direct")
    rhs = model.rhs
    omega = params.omega_nom
    free_b1 = b1_rad is None

    def state_of(z):
        x = [0.0] * N_STATES
        x[U], x[V], x[W] = speed_m_s, v_m_s, z[5]
        x[PHI], x[THETA], x[PSI] = z[6], z[7], 0.0
        x[A1] = z[8]
        x[B1] = z[9] if free_b1 else b1_rad
        x[ZD] = -altitude_m
        x[OMEGA] = omega
        return x

    def residual(z):
        x = state_of(z)
        dx = rhs(x, (z[0], z[1], z[2], z[3], z[4]), (0.0, 0.0, 0.0))
        res = [dx[0], dx[1], dx[2], dx[6], dx[7], dx[8], dx[12], dx[13], dx[ZD] + climb_m_s]
        if not fixed_omega:
            res.append(dx[OMEGA])
        return np.array(res)

    theta0 = -0.02 * speed_m_s
    z0 = [0.0, 0.0, 0.09, 0.1 * -options.s_tr, 0.5 if not fixed_omega else 0.1,
          speed_m_s * np.tan(theta0), 0.05, theta0, 0.0]
    if free_b1:
        z0.append(0.0)
    n_res = 10 if not fixed_omega else 9
    if len(z0) != n_res:
        raise TrimError(
            f"{len(z0)} unknowns for {n_res} equations: with Omega held give b1_rad; "
            "with Omega free leave b1 to the trim")
    sol = least_squares(residual, np.array(z0), method="lm", xtol=1e-15, ftol=1e-15, gtol=1e-15,
                        max_nfev=4000)
    res = float(np.max(np.abs(residual(sol.x))))
    if not np.isfinite(res) or res > tol:
        raise TrimError(
            f"trim did not converge at {speed_m_s} m/s, climb {climb_m_s} m/s "
            f"({options.name} profile): max residual {res:.3g} > {tol:g}")
    z = sol.x
    controls = tuple(float(c) for c in z[:5])
    if not 0.0 <= controls[4] <= 1.0 and not fixed_omega:
        raise TrimError(f"trim needs throttle {controls[4]:.3f} outside 0..1 (not enough power)")
    x = state_of(z)
    out = [0.0] * len(OUTPUT_NAMES)
    rhs(x, controls, (0.0, 0.0, 0.0), out)
    # servos at rest at the trimmed pitches; governor integrator holding delta_t
    for ch in range(4):
        x[SERVO0 + 3 * ch] = controls[ch]
        x[SERVO0 + 3 * ch + 1] = controls[ch]
    if not fixed_omega:
        x[OMEGA_I] = controls[4] / params.K_i_gov
    return TrimResult(
        profile=options.name, speed_m_s=speed_m_s, climb_m_s=climb_m_s,
        state=tuple(float(v) for v in x), controls=controls, residual=res,
        outputs=dict(zip(OUTPUT_NAMES, out)),
    )
