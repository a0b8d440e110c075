"""Excitation waveforms of the identification experiments (spec §1.7)."""

from __future__ import annotations

import numpy as np


def multistep_3211(t_s: np.ndarray | float, amplitude: float = 4e-4, unit_s: float = 1.0,
                   start_s: float = 0.5) -> np.ndarray:
    """The 3-2-1-1 multistep: +A for 3 units, -A for 2, +A for 1, -A for 1, then 0.

    ``t_s`` in s; ``unit_s`` the unit interval (1 s: the thesis' 7 s signal); ``start_s`` its
    start time. Returns the perturbation (same shape as ``t_s``) to add to the trim."""
    tau = (np.asarray(t_s, dtype=float) - start_s) / unit_s
    out = np.zeros_like(tau)
    out[(tau >= 0) & (tau < 3)] = amplitude
    out[(tau >= 3) & (tau < 5)] = -amplitude
    out[(tau >= 5) & (tau < 6)] = amplitude
    out[(tau >= 6) & (tau < 7)] = -amplitude
    return out


def doublet(t_s: np.ndarray | float, amplitude: float = 4e-4, unit_s: float = 1.0,
            start_s: float = 0.5) -> np.ndarray:
    """+A for one unit, -A for one unit, then 0."""
    tau = (np.asarray(t_s, dtype=float) - start_s) / unit_s
    out = np.zeros_like(tau)
    out[(tau >= 0) & (tau < 1)] = amplitude
    out[(tau >= 1) & (tau < 2)] = -amplitude
    return out
