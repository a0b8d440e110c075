"""Linear-model identification data for the tests (spec §3.3 prototype setup): the Appendix A
model, zero-order hold at 50 Hz, one 3211 of 4e-4 rad from t = 1 s, outputs the exact model
derivatives, no noise."""

from __future__ import annotations

import numpy as np
from scipy.linalg import expm

from autopilot.identification.excitation import multistep_3211

#: 15 identification inputs from the 11 linear states (u v w phi theta psi p q r a1 b1)
_STATE_TO_INPUT = [0, 1, 2, 6, 7, 8, 3, 4, 9, 10]
_STATE_TO_OUTPUT = [0, 1, 2, 6, 7, 8, 9, 10]


def linear_run(a: np.ndarray, b: np.ndarray, control: int, n: int = 501, dt_s: float = 0.02,
               start_s: float = 1.0, amplitude: float = 4e-4):
    """(t (n), U (n x 15), Y (n x 8)) of a 3211 on input ``control`` (0 lon .. 4 throttle)."""
    nx, nu = b.shape
    m = np.zeros((nx + nu, nx + nu))
    m[:nx, :nx] = a * dt_s
    m[:nx, nx:] = b * dt_s
    e = expm(m)
    ad, bd = e[:nx, :nx], e[:nx, nx:]
    t = np.arange(n) * dt_s
    du = np.zeros((n, nu))
    du[:, control] = multistep_3211(t, amplitude, 1.0, start_s)
    x = np.zeros(nx)
    us, ys = [], []
    for k in range(n):
        xd = a @ x + b @ du[k]
        us.append(np.r_[x[_STATE_TO_INPUT], du[k]])
        ys.append(xd[_STATE_TO_OUTPUT])
        x = ad @ x + bd @ du[k]
    return t, np.array(us), np.array(ys)
