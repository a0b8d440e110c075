"""Controller design from a design model: scheduled trims and LQR gains (the redesign seam).

A :class:`DesignModel` is anything that gives, at a forward speed, a trim (state and blade
pitches) and the thesis' 11-state linear model (A, B). :class:`NominalDesignModel` takes them
from the X-Cell model's nominal parameters (never the SITL's live truth); the online-estimation
issue swaps in an estimated model through the same two methods and calls :func:`design` again
while flying.

Control law (per scheduled speed V): with the error state
    e = [u-u_ref, v-v_ref, w-w_ref, phi-phi0, theta-theta0, wrap(psi-psi_ref), p, q, r,
         a1-a1_0, b1-b1_0]
and integrators z' = [u-u_ref, v-v_ref, w-w_ref, psi-psi_ref], the blade pitches are
    delta = delta0 - K e - K_i z
with K, K_i from the continuous LQR of the model augmented with z (scipy's CARE solver).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
from scipy.linalg import solve_continuous_are

#: design speeds (m/s, body forward); gains are interpolated linearly between them
DEFAULT_SPEEDS = (0.0, 5.0, 10.0, 15.0, 20.0)


class DesignModel(Protocol):
    """What the controller designer needs from a model of the helicopter."""

    def trim_at(self, speed_m_s: float) -> tuple[np.ndarray, np.ndarray]:
        """(x0: 11 states u v w phi theta psi p q r a1 b1, delta0: 4 blade pitches, rad)."""

    def linear_at(self, speed_m_s: float) -> tuple[np.ndarray, np.ndarray]:
        """(A 11x11, B 11x4) about that trim; B columns delta_lon delta_lat delta_col delta_r."""


class NominalDesignModel:
    """The X-Cell model with its nominal (Table 2.2) parameters, physical profile."""

    def __init__(self, options=None, params=None) -> None:
        from sitl.model.options import PHYSICAL
        from sitl.model.params import XCELL_60

        self.options = options or PHYSICAL
        self.params = params or XCELL_60
        self._cache: dict[float, tuple] = {}

    def _solve(self, speed: float):
        if speed not in self._cache:
            from sitl.model.linearise import linearise_thesis
            from sitl.model.state import LINEAR_STATES
            from sitl.model.trim import trim

            tr = trim(self.options, speed, params=self.params)
            lin = linearise_thesis(tr, self.options, params=self.params)
            x0 = np.array([tr.state[i] for i in LINEAR_STATES])
            self._cache[speed] = (x0, np.array(tr.controls[:4]), lin.A, lin.B[:, :4])
        return self._cache[speed]

    def trim_at(self, speed_m_s: float):
        x0, d0, _, _ = self._solve(speed_m_s)
        return x0, d0

    def linear_at(self, speed_m_s: float):
        _, _, a, b = self._solve(speed_m_s)
        return a, b


@dataclass(frozen=True)
class LqrWeights:
    """Diagonal LQR weights. State order u v w phi theta psi p q r a1 b1; integrators on
    u v w psi; inputs delta_lon delta_lat delta_col delta_r (rad)."""

    q_state: tuple[float, ...] = (0.6, 0.6, 1.0, 8.0, 8.0, 3.0, 0.5, 0.5, 0.5, 0.1, 0.1)
    q_integral: tuple[float, float, float, float] = (0.15, 0.15, 0.3, 0.5)
    r_input: tuple[float, float, float, float] = (3000.0, 3000.0, 600.0, 300.0)


@dataclass(frozen=True)
class GainPoint:
    """Trim and gains at one scheduled speed."""

    speed_m_s: float
    x0: np.ndarray  # 11
    delta0: np.ndarray  # 4
    K: np.ndarray  # 4 x 11
    K_i: np.ndarray  # 4 x 4
    closed_loop_eigs: np.ndarray
    A: np.ndarray  # 11 x 11 design model
    B: np.ndarray  # 11 x 4


def lqr_point(a: np.ndarray, b: np.ndarray, w: LqrWeights) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(K, K_i, closed-loop eigenvalues) of the integral-augmented LQR."""
    n = a.shape[0]
    sel = np.zeros((4, n))
    sel[0, 0] = sel[1, 1] = sel[2, 2] = sel[3, 5] = 1.0
    aa = np.block([[a, np.zeros((n, 4))], [sel, np.zeros((4, 4))]])
    bb = np.vstack([b, np.zeros((4, 4))])
    q = np.diag(list(w.q_state) + list(w.q_integral))
    r = np.diag(w.r_input)
    p = solve_continuous_are(aa, bb, q, r)
    k = np.linalg.solve(r, bb.T @ p)
    eigs = np.linalg.eigvals(aa - bb @ k)
    return k[:, :n], k[:, n:], eigs


def design(model: DesignModel, speeds=DEFAULT_SPEEDS, weights: LqrWeights = LqrWeights()) -> list[GainPoint]:
    """Gain schedule over ``speeds``; raises ``ValueError`` if a design point is not stable."""
    out = []
    for v in speeds:
        x0, d0 = model.trim_at(v)
        a, b = model.linear_at(v)
        k, ki, eigs = lqr_point(a, b, weights)
        if np.max(eigs.real) >= 0.0:
            raise ValueError(f"LQR design at {v} m/s is not stable: max Re {np.max(eigs.real):.3g}")
        out.append(GainPoint(v, x0, d0, k, ki, eigs, a, b))
    return out
