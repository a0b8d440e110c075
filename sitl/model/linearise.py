"""Linearisation by central differences at a trim (spec §8.1) and modal analysis (3.5)-(3.10).

* :func:`linearise_thesis` -- the thesis' 11-state model: states u v w phi theta psi p q r a1
  b1, inputs delta_lon delta_lat delta_col delta_r delta_t (blade pitches and throttle applied
  directly, Omega held at its trim value), as in Appendix A.
* :func:`linearise_full` -- all 29 states (rotor speed, governor, gyro, servos) with the five
  commands as inputs.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from .faults import NO_FAULTS, PhysicsFaults
from .options import ModelOptions
from .params import XCELL_60, XCellParams
from .state import LINEAR_STATES, N_STATES, STATE_NAMES
from .trim import TrimResult
from .xcell import XCellModel


@dataclass(frozen=True)
class LinearModel:
    """x_dot = A x + B u about a trim; ``states``/``inputs`` name the rows and columns."""

    A: np.ndarray
    B: np.ndarray
    states: tuple[str, ...]
    inputs: tuple[str, ...]


def jacobians(f: Callable[[np.ndarray, np.ndarray], np.ndarray], x0: Sequence[float],
              u0: Sequence[float], step: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
    """Central-difference Jacobians (df/dx, df/du) of ``f(x, u)``; perturbation ``step`` times
    max(1, |value|)."""
    x0 = np.asarray(x0, dtype=float)
    u0 = np.asarray(u0, dtype=float)
    f0 = np.asarray(f(x0, u0))
    a = np.zeros((f0.size, x0.size))
    b = np.zeros((f0.size, u0.size))
    for j in range(x0.size):
        h = step * max(1.0, abs(x0[j]))
        xp, xm = x0.copy(), x0.copy()
        xp[j] += h
        xm[j] -= h
        a[:, j] = (np.asarray(f(xp, u0)) - np.asarray(f(xm, u0))) / (2.0 * h)
    for j in range(u0.size):
        h = step * max(1.0, abs(u0[j]))
        up, um = u0.copy(), u0.copy()
        up[j] += h
        um[j] -= h
        b[:, j] = (np.asarray(f(x0, up)) - np.asarray(f(x0, um))) / (2.0 * h)
    return a, b


def linearise_thesis(tr: TrimResult, options: ModelOptions, params: XCellParams = XCELL_60,
                     faults: PhysicsFaults = NO_FAULTS, step: float = 1e-6) -> LinearModel:
    """The 11-state, 5-input model of Appendix A at trim ``tr``."""
    model = XCellModel(params, options.but(governor=False), faults, actuators="direct")
    idx = list(LINEAR_STATES)
    base = list(tr.state)

    def f(xs, us):
        x = list(base)
        for k, i in enumerate(idx):
            x[i] = float(xs[k])
        dx = model.rhs(x, [float(v) for v in us], (0.0, 0.0, 0.0))
        return [dx[i] for i in idx]

    a, b = jacobians(f, [base[i] for i in idx], tr.controls, step)
    return LinearModel(a, b, tuple(STATE_NAMES[i] for i in idx),
                       ("delta_lon", "delta_lat", "delta_col", "delta_r", "delta_t"))


def linearise_full(tr: TrimResult, options: ModelOptions, params: XCellParams = XCELL_60,
                   faults: PhysicsFaults = NO_FAULTS, step: float = 1e-6) -> LinearModel:
    """All 29 states, inputs = the 4 servo commands (rad) and the engine command."""
    model = XCellModel(params, options, faults, actuators="servo")
    if options.governor:
        u0 = list(tr.controls[:4]) + [tr.engine_command]
    else:
        u0 = list(tr.controls)

    def f(xs, us):
        return model.rhs([float(v) for v in xs], [float(v) for v in us], (0.0, 0.0, 0.0))

    a, b = jacobians(f, tr.state, u0, step)
    return LinearModel(a, b, STATE_NAMES[:N_STATES],
                       ("lon_cmd", "lat_cmd", "col_cmd", "ped_cmd", "engine_cmd"))


@dataclass(frozen=True)
class Mode:
    """One eigenvalue lambda = re + i im with its modal quantities (thesis (3.7)-(3.10)).

    wn = |lambda| (rad/s), zeta = -re/wn, period = 2 pi / wn (s, the thesis' convention; NaN for
    real modes), t_half_or_double = ln 2 / |re| (s; halving if stable, doubling if unstable).
    """

    re: float
    im: float
    wn: float
    zeta: float
    period_s: float
    t_half_or_double_s: float

    @property
    def stable(self) -> bool:
        return self.re < 0.0

    def as_dict(self) -> dict[str, float]:
        return {"re": self.re, "im": self.im, "zeta": self.zeta, "wn": self.wn}


def modes(a: np.ndarray, zero_tol: float = 1e-9) -> list[Mode]:
    """Modal analysis of A: every eigenvalue, sorted by decreasing |lambda| then imaginary part."""
    ev = np.linalg.eigvals(np.asarray(a, dtype=float))
    out = []
    for lam in sorted(ev, key=lambda z: (-abs(z), -z.imag)):
        re, im = float(lam.real), float(lam.imag)
        if abs(im) < zero_tol:
            im = 0.0
        wn = math.hypot(re, im)
        zeta = -re / wn if wn > zero_tol else math.nan
        period = 2.0 * math.pi / wn if im != 0.0 and wn > zero_tol else math.nan
        t12 = math.log(2.0) / abs(re) if abs(re) > zero_tol else math.inf
        out.append(Mode(re, im, wn, zeta, period, t12))
    return out
