"""Fixed-step classical Runge-Kutta (RK4) for the model's right-hand side (AMBIG-21)."""

from __future__ import annotations

from collections.abc import Callable, Sequence


def rk4_step(rhs: Callable, x: Sequence[float], cmd: Sequence[float],
             wind_ned: Sequence[float], h: float) -> list[float]:
    """State after one step of ``h`` seconds with ``cmd`` and ``wind_ned`` held."""
    h2 = 0.5 * h
    k1 = rhs(x, cmd, wind_ned)
    k2 = rhs([a + h2 * b for a, b in zip(x, k1)], cmd, wind_ned)
    k3 = rhs([a + h2 * b for a, b in zip(x, k2)], cmd, wind_ned)
    k4 = rhs([a + h * b for a, b in zip(x, k3)], cmd, wind_ned)
    h6 = h / 6.0
    return [a + h6 * (b1 + 2.0 * (b2 + b3) + b4) for a, b1, b2, b3, b4 in zip(x, k1, k2, k3, k4)]
