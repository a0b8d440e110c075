"""Delta Method (DM) and Modified Delta Method (MDM): derivatives from a trained RBF network
(spec §3.1-§3.4).

* MDM (§3.2-3.3): the network is trained on first differences. For input i, every input but
  Delta x_i is set to zero, the network is evaluated and divided sample-wise by Delta x_i
  (samples with |Delta x_i| < ``mask`` dropped): ``r_k = f(0..Delta x_ik..0) / Delta x_ik``.
* DM (§3.1): the network is trained on absolute values; ``r_k = (f(x_k + h e_i) -
  f(x_k - h e_i)) / 2h`` with ``h = h_frac * std(x_i)`` (floored).

Both finish with :func:`clip_stats`: non-finite values dropped, two passes of one-sigma
clipping, mean and the 95 % half-width 1.96 s / sqrt(n) (Appendix B, eq. B.2).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .rbf import RBFNetwork


@dataclass(frozen=True)
class DeltaResult:
    """value: the derivative; ci95: half-width of its 95 % interval (NaN with < 2 samples);
    n_used: samples left after clipping; n_outliers: samples removed by masking/clipping."""

    value: float
    ci95: float
    n_used: int
    n_outliers: int


NO_RESULT = DeltaResult(float("nan"), float("nan"), 0, 0)


def clip_stats(r: np.ndarray, passes: int = 2) -> tuple[float, float, int]:
    """(mean, 1.96 s/sqrt(n), n) of the finite values of ``r`` after ``passes`` rounds of
    removing samples more than one (sample) standard deviation from the mean."""
    r = r[np.isfinite(r)]
    for _ in range(passes):
        if r.size < 3:
            break
        m = r.mean()
        s = r.std(ddof=1)
        keep = np.abs(r - m) <= s
        if keep.sum() < 2:
            break
        r = r[keep]
    n = int(r.size)
    if n == 0:
        return float("nan"), float("nan"), 0
    if n == 1:
        return float(r[0]), float("nan"), 1
    return float(r.mean()), float(1.96 * r.std(ddof=1) / np.sqrt(n)), n


def _eval_one_column(net: RBFNetwork, col: int, values: np.ndarray) -> np.ndarray:
    """Network output at points that are zero except input ``col`` = ``values`` (n)."""
    c = net.centres
    if net.n_neurons == 0:
        return np.full(values.shape[0], net.bias)
    others = np.einsum("jk,jk->j", c, c) - c[:, col] ** 2
    d2 = (values[:, None] - c[None, :, col]) ** 2 + np.maximum(others, 0.0)[None, :]
    return net.bias + net.basis_from_d2(d2) @ net.weights


def mdm(net: RBFNetwork, dx: np.ndarray, mask: float = 1e-5, subtract_f0: bool = False,
        scale: np.ndarray | None = None) -> list[DeltaResult]:
    """MDM estimate for every input column of the differenced window ``dx`` (n x k, physical
    units). ``scale``: the network was trained on ``dx * scale`` (input normalisation); the
    derivative is still per physical unit."""
    n, k = dx.shape
    sc = np.ones(k) if scale is None else scale
    f0 = float(net.predict(np.zeros((1, k)))[0]) if subtract_f0 else 0.0
    out = []
    for i in range(k):
        xi = dx[:, i]
        use = np.abs(xi) >= mask
        if not use.any():
            out.append(DeltaResult(float("nan"), float("nan"), 0, n))
            continue
        f = _eval_one_column(net, i, xi[use] * sc[i]) - f0
        value, ci, m = clip_stats(f / xi[use])
        out.append(DeltaResult(value, ci, m, n - m))
    return out


def dm(net: RBFNetwork, x: np.ndarray, h_frac: float = 0.01, h_floor: float = 1e-9,
       scale: np.ndarray | None = None) -> list[DeltaResult]:
    """DM (central difference) estimate for every input column of the absolute window
    ``x`` (n x k, physical units). ``scale``: the network was trained on ``x * scale``."""
    n, k = x.shape
    sc = np.ones(k) if scale is None else scale
    x = x * sc
    if net.n_neurons == 0:
        return [DeltaResult(0.0, float("nan"), n, 0) for _ in range(k)]
    diff = x[:, None, :] - net.centres[None, :, :]
    d2 = np.einsum("ijk,ijk->ij", diff, diff)
    out = []
    for i in range(k):
        h = max(h_frac * float(np.std(x[:, i])), h_floor)
        base = d2 + h * h
        up = net.basis_from_d2(base + 2.0 * h * diff[:, :, i])
        dn = net.basis_from_d2(base - 2.0 * h * diff[:, :, i])
        r = ((up - dn) @ net.weights) / (2.0 * h) * sc[i]
        value, ci, m = clip_stats(r)
        out.append(DeltaResult(value, ci, m, n - m))
    return out
