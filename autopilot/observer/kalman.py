"""Steady-state Kalman gain (spec §2.2 eqs. 19-20) and the checks of spec §6.2: PBH
detectability, DARE residual, spectral radius of the error dynamics. Pure numpy/scipy."""

from __future__ import annotations

import numpy as np
from scipy.linalg import solve_discrete_are


def dare_gain(a_d: np.ndarray, c1: np.ndarray, w: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(L, P): the paper's *filter* gain L = P C1^T (C1 P C1^T + V)^-1 with P the a-priori
    covariance solving P = A P A^T - A P C1^T (C1 P C1^T + V)^-1 C1 P A^T + W.
    (python-control's ``dlqe`` returns the predictor gain A L.)"""
    p = solve_discrete_are(a_d.T, c1.T, w, v)
    p = 0.5 * (p + p.T)
    s = c1 @ p @ c1.T + v
    gain = np.linalg.solve(s.T, (p @ c1.T).T).T
    return gain, p


def dare_residual(a_d: np.ndarray, c1: np.ndarray, w: np.ndarray, v: np.ndarray, p: np.ndarray) -> float:
    """Relative residual of eq. 20: ||rhs - P|| / ||P|| (Frobenius)."""
    apc = a_d @ p @ c1.T
    rhs = a_d @ p @ a_d.T - apc @ np.linalg.solve(c1 @ p @ c1.T + v, apc.T) + w
    return float(np.linalg.norm(rhs - p) / max(np.linalg.norm(p), 1e-300))


def error_dynamics(a_d: np.ndarray, c1: np.ndarray, gain: np.ndarray) -> np.ndarray:
    """F = A (I - L C1): e_{k+1|k} = F e_{k|k-1}."""
    return a_d @ (np.eye(a_d.shape[0]) - gain @ c1)


def spectral_radius(m: np.ndarray) -> float:
    """max |eig(m)|."""
    return float(np.max(np.abs(np.linalg.eigvals(m))))


def pbh_detectable(a_d: np.ndarray, c1: np.ndarray, tol: float = 1e-9) -> bool:
    """PBH test: rank [lambda I - A; C1] = n for every eigenvalue |lambda| >= 1 of A."""
    n = a_d.shape[0]
    for lam in np.linalg.eigvals(a_d):
        if abs(lam) < 1.0:
            continue
        m = np.vstack([lam * np.eye(n) - a_d, c1])
        s = np.linalg.svd(m, compute_uv=False)
        if s[-1] <= tol * max(s[0], 1.0):
            return False
    return True


def observability_conditioning(a_d: np.ndarray, c1: np.ndarray) -> float:
    """sigma_min / sigma_max of the observability matrix [C1; C1 A; ...; C1 A^(n-1)]."""
    n = a_d.shape[0]
    rows = []
    m = c1.copy()
    for _ in range(n):
        rows.append(m)
        m = m @ a_d
    s = np.linalg.svd(np.vstack(rows), compute_uv=False)
    return float(s[-1] / s[0])
