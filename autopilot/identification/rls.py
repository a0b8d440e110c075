"""Equation-error recursive least squares with a forgetting factor (the practitioner's
baseline, issue 10 item 2).

Model per output: ``y_k = theta^T x_k + c + e_k`` on the same 15 regressors as the networks,
absolute values, with a free offset c (the trim). The estimator is exponentially weighted
least squares, ``min sum_j lambda^(k-j) e_j^2``, kept in information form: exponentially
weighted means and centred second moments of (x, y) are updated recursively each sample, and
theta is solved from the centred normal equations of the regressors that are currently
excited (the same input-elimination test as the networks). That is the RLS estimate with
forgetting computed without propagating a covariance matrix, so an unexcited regressor
cannot wind up a covariance (no blow-up) and switching regressors in and out is exact.
Confidence: ``ci95_i = 1.96 sqrt(sigma^2 [C^-1]_ii / n_eff)`` with sigma^2 the weighted
residual variance and ``n_eff = 1/(1-lambda)``.
"""

from __future__ import annotations

import numpy as np


class ForgettingLS:
    """Exponentially weighted least squares for ``n_out`` outputs sharing ``n_in`` regressors."""

    def __init__(self, n_in: int, n_out: int, forgetting: float) -> None:
        if not 0.0 < forgetting < 1.0:
            raise ValueError("forgetting factor must be in (0, 1)")
        self.lam = float(forgetting)
        self.n_in, self.n_out = n_in, n_out
        self.reset()

    def reset(self) -> None:
        self.w = 0.0  # sum of weights
        self.mx = np.zeros(self.n_in)
        self.my = np.zeros(self.n_out)
        self.cxx = np.zeros((self.n_in, self.n_in))
        self.cxy = np.zeros((self.n_in, self.n_out))
        self.cyy = np.zeros(self.n_out)

    def add(self, x: np.ndarray, y: np.ndarray) -> None:
        """One sample (weighted update of means and centred moments, West 1979)."""
        lam = self.lam
        self.w = lam * self.w + 1.0
        a = 1.0 / self.w
        dx = x - self.mx
        dy = y - self.my
        self.mx = self.mx + a * dx
        self.my = self.my + a * dy
        k = (1.0 - a)
        self.cxx = lam * self.cxx + k * np.outer(dx, dx)
        self.cxy = lam * self.cxy + k * np.outer(dx, dy)
        self.cyy = lam * self.cyy + k * dy * dy

    def solve(self, active: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(theta (k x n_out), ci95 (k x n_out), residual variance (n_out)) on the regressors
        ``active`` (indices)."""
        k = active.size
        if k == 0 or self.w < 2.0:
            nan = np.full((k, self.n_out), np.nan)
            return nan, nan, np.full(self.n_out, np.nan)
        c = self.cxx[np.ix_(active, active)]
        s = np.sqrt(np.diag(c))
        s[s <= 0.0] = 1.0
        cn = c / np.outer(s, s)
        rhs = self.cxy[active] / s[:, None]
        inv = np.linalg.pinv(cn, rcond=1e-12)
        theta = (inv @ rhs) / s[:, None]
        # weighted residual sum of squares per output
        rss = self.cyy - np.einsum("io,io->o", theta, self.cxy[active])
        n_eff = self.w
        var = np.maximum(rss, 0.0) / max(n_eff - k - 1.0, 1.0)
        diag = np.diag(inv) / (s * s)
        ci = 1.96 * np.sqrt(np.outer(np.maximum(diag, 0.0), var))
        return theta, ci, var
