"""Uniform-inflow rotor thrust: solve lambda_0 and C_T together (spec §5.1, (2.22)-(2.23)).

The residual is g(lambda) = 2 eta_w lambda sqrt(mu^2 + (lambda - mu_z)^2) - C_T(lambda), with
C_T(lambda) = (a sigma / 2) [theta_0 (1/3 + mu^2/2) + (mu_z - lambda)/2]. A warm-started
Newton iteration converges in 2-3 steps from the previous solution; where Newton's slope
vanishes or it fails to settle (vortex-ring region, AMBIG-24) a bisection on a bracket that
always holds a root takes over. Lambda = mu^2 + (lambda - mu_z)^2 is kept >= 1e-12.
"""

from __future__ import annotations

from math import sqrt

_LAMBDA_FLOOR = 1e-12
#: Newton step below which the iteration stops; quadratic convergence leaves ~1e-15
_TOL = 1e-8


def solve_inflow(
    theta0: float, mu2: float, muz: float, a_sigma_2: float, two_eta: float, lam: float
) -> tuple[float, float]:
    """(lambda_0, C_T) for blade pitch ``theta0`` (rad), advance ratio squared ``mu2``, normal
    inflow ratio ``muz`` (positive for air coming up through the disc, i.e. descent), the rotor's
    a*sigma/2 and 2*eta_w, starting from the guess ``lam``. C_T is not yet clipped."""
    ct0 = a_sigma_2 * (theta0 * (1.0 / 3.0 + 0.5 * mu2) + 0.5 * muz)
    k = 0.5 * a_sigma_2
    for _ in range(12):
        d = lam - muz
        big = mu2 + d * d
        if big < _LAMBDA_FLOOR:
            big = _LAMBDA_FLOOR
        s = sqrt(big)
        slope = two_eta * (s + lam * d / s) + k
        if slope <= 1e-9:
            break
        step = (two_eta * lam * s - ct0 + k * lam) / slope
        lam -= step
        if -_TOL < step < _TOL:
            return lam, ct0 - k * lam
    lam = _bisect(ct0, k, mu2, muz, two_eta)
    return lam, ct0 - k * lam


def _bisect(ct0: float, k: float, mu2: float, muz: float, two_eta: float) -> float:
    """Root of g on [-b, b]; g(-b) < 0 < g(b) for b = 2 + 2|mu_z| + 4|C_T0| (g ~ lambda|lambda|)."""
    b = 2.0 + 2.0 * abs(muz) + 4.0 * abs(ct0)
    lo, hi = -b, b
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        d = mid - muz
        g = two_eta * mid * sqrt(max(mu2 + d * d, _LAMBDA_FLOOR)) - ct0 + k * mid
        if g > 0.0:
            hi = mid
        else:
            lo = mid
        if hi - lo < 1e-15:
            break
    return 0.5 * (lo + hi)
