"""Reference derivatives from the design model's linearisation (spec §1.4).

The design model is the project's nonlinear X-Cell model (``sitl.model``) used as a *design
model*: it is trimmed and linearised here exactly as the thesis did for Appendix A (the
``thesis`` profile reproduces Appendix A; the ``physical`` profile is what the autopilot
flies with). Nothing here reads the SITL's live state.

Conditions: "hover" (0 m/s), "fwd10" (10 m/s), "fwd20" (20 m/s) or any speed 0..30 m/s.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np

from .signals import DERIVATIVES

CONDITION_SPEEDS_M_S = {"hover": 0.0, "fwd10": 10.0, "fwd20": 20.0}


def condition_speed(condition: str) -> float:
    """Forward speed (m/s) of a named flight condition."""
    try:
        return CONDITION_SPEEDS_M_S[condition]
    except KeyError:
        raise ValueError(f"unknown condition {condition!r}; choose one of {sorted(CONDITION_SPEEDS_M_S)}") from None


@lru_cache(maxsize=32)
def linear_model(model_profile: str, speed_m_s: float) -> tuple[np.ndarray, np.ndarray]:
    """(A 11x11, B 11x5) of the thesis' linear model at the trim of ``speed_m_s`` (states u v w
    phi theta psi p q r a1 b1; inputs delta_lon delta_lat delta_col delta_ped delta_t)."""
    from sitl.model.linearise import linearise_thesis
    from sitl.model.options import profile
    from sitl.model.trim import trim

    opts = profile(model_profile)
    lin = linearise_thesis(trim(opts, float(speed_m_s)), opts)
    a, b = np.array(lin.A), np.array(lin.B)
    a.setflags(write=False)
    b.setflags(write=False)
    return a, b


def derivatives_from_matrices(a: np.ndarray, b: np.ndarray) -> dict[str, float]:
    """The DERIVATIVES picked out of (A, B) in the thesis' 11-state layout."""
    return {d.name: float((a if d.matrix == "A" else b)[d.row, d.col]) for d in DERIVATIVES}


def reference_derivatives(model_profile: str, speed_m_s: float) -> dict[str, float]:
    """Every derivative of :data:`DERIVATIVES` from the linearisation of ``model_profile``
    ("thesis" or "physical") trimmed at ``speed_m_s`` (0..30 m/s). Units: those of each
    DerivativeSpec (SI, rad)."""
    a, b = linear_model(model_profile, round(float(speed_m_s), 6))
    return derivatives_from_matrices(a, b)
