"""Gaussian RBF networks with orthogonal-least-squares centre selection (spec §2.3, §2.4).

The network is MATLAB ``newrb``'s: ``f(x) = w0 + sum_j w_j exp(-(b |x - c_j|)^2)`` with
``b = 0.8326 / spread``; every training sample is a candidate centre; centres are added by OLS
forward selection (Chen, Cowan & Grant 1991) until the training MSE reaches ``goal`` or the
network holds ``max_neurons`` centres.

Numerics. With small, un-normalised inputs (the thesis' choice, kept for fidelity) every
Gaussian is ``1 - O(|x|^2)``: the columns are nearly collinear and a naive design matrix loses
half its digits to rounding. The same model is written here as
``f(x) = w0' + sum_j w_j expm1(-(b |x - c_j|)^2)`` (``w0' = w0 + sum w_j``), whose columns are
computed to full relative precision, and the squared distances are formed from differences,
never from ``|x|^2 + |c|^2 - 2 x.c``. Selection is modified Gram-Schmidt over all remaining
candidates at once (one rank-1 update of the candidate matrix per selected centre, the
error-reduction ratios of every candidate from one matrix-vector product); no Python loop
runs over candidates. Output weights are the least-squares solution on the selected columns.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: MATLAB newrb's width constant: a neuron outputs 0.5 at distance ``spread``
SQRT_LN2 = 0.8326


def squared_distances(x: np.ndarray, c: np.ndarray) -> np.ndarray:
    """``D[i, j] = |x_i - c_j|^2`` from differences (n x m); x (n x k), c (m x k)."""
    diff = x[:, None, :] - c[None, :, :]
    return np.einsum("ijk,ijk->ij", diff, diff)


@dataclass
class RBFNetwork:
    """A trained network: ``centres`` (m x k), ``weights`` (m), ``bias`` (the w0' above),
    ``b`` = 0.8326/spread (1/input units), ``train_mse`` on its training set."""

    centres: np.ndarray
    weights: np.ndarray
    bias: float
    b: float
    train_mse: float

    @property
    def n_neurons(self) -> int:
        return int(self.centres.shape[0])

    def basis_from_d2(self, d2: np.ndarray) -> np.ndarray:
        """``expm1(-(b^2) d2)`` for squared distances to the centres."""
        return np.expm1(-(self.b * self.b) * d2)

    def predict(self, x: np.ndarray) -> np.ndarray:
        """Network output at the rows of ``x`` (n x k)."""
        if self.n_neurons == 0:
            return np.full(x.shape[0], self.bias)
        return self.bias + self.basis_from_d2(squared_distances(x, self.centres)) @ self.weights


def ols_select(psi: np.ndarray, d: np.ndarray, goal: float, max_neurons: int,
               rel_tol: float = 1e-10) -> tuple[list[int], float]:
    """OLS forward selection of columns of ``psi`` (n x m candidates) for target ``d`` (n),
    with a bias column always in the model. Returns (selected column indices, training MSE of
    the orthogonal fit).

    Stops when the MSE <= ``goal``, when ``max_neurons`` columns are selected, or when no
    remaining candidate has an orthogonal component above ``rel_tol`` of its own norm (the
    rest are numerically dependent on the chosen ones)."""
    n, m = psi.shape
    res = d - d.mean()
    cand = psi - psi.mean(axis=0)  # orthogonal to the bias column
    norm0 = np.einsum("ij,ij->j", cand, cand)
    norms = norm0.copy()
    alive = norm0 > 0.0
    selected: list[int] = []
    mse = float(res @ res) / n
    limit = min(max_neurons, m)
    while mse > goal and len(selected) < limit:
        ok = alive & (norms > rel_tol * norm0)
        if not ok.any():
            break
        g = cand.T @ res
        err = np.where(ok, g * g / np.where(ok, norms, 1.0), -1.0)
        j = int(np.argmax(err))
        if err[j] <= 0.0:
            break
        w = cand[:, j] / np.sqrt(norms[j])
        res = res - (w @ res) * w
        proj = w @ cand
        cand -= np.outer(w, proj)
        norms = np.maximum(norms - proj * proj, 0.0)
        alive[j] = False
        selected.append(j)
        mse = float(res @ res) / n
    return selected, mse


def train_rbf(x: np.ndarray, d: np.ndarray, goal: float, spread: float = SQRT_LN2,
              max_neurons: int | None = None, d2: np.ndarray | None = None) -> RBFNetwork:
    """Train a network on inputs ``x`` (n x k) and target ``d`` (n).

    ``d2``: the precomputed ``squared_distances(x, x)`` (shared by the networks of one window).
    ``max_neurons`` defaults to n (``newrb``'s default)."""
    n = x.shape[0]
    b = SQRT_LN2 / spread
    if d2 is None:
        d2 = squared_distances(x, x)
    psi = np.expm1(-(b * b) * d2)
    sel, _ = ols_select(psi, d, goal, n if max_neurons is None else max_neurons)
    if sel:
        a = np.column_stack([np.ones(n), psi[:, sel]])
        scale = np.sqrt(np.einsum("ij,ij->j", a, a))
        scale[scale == 0.0] = 1.0
        coef, *_ = np.linalg.lstsq(a / scale, d, rcond=None)
        coef = coef / scale
        bias, weights = float(coef[0]), coef[1:]
        fit = a @ coef
    else:
        bias, weights = float(d.mean()), np.zeros(0)
        fit = np.full(n, bias)
    mse = float(np.mean((d - fit) ** 2))
    return RBFNetwork(x[sel].copy(), np.asarray(weights, dtype=float), bias, b, mse)
