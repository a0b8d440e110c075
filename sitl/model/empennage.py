"""Vertical fin (spec §5.8) and horizontal stabiliser (§5.9)."""

from __future__ import annotations

from math import sqrt

from .options import ModelOptions
from .params import XCellParams


def make_fin(p: XCellParams, o: ModelOptions):
    """Closure ``fin(ua, v_vf, w_tr, rho)`` -> Y_vf (N): side force of the vertical fin with the
    stall limit; ``v_vf`` and ``w_tr`` are the air-relative velocities at the fin (m/s)."""
    half_s = 0.5 * p.S_vf
    cla = p.CL_alpha_vf

    def fin(ua, v_vf, w_tr, rho):
        v_inf = sqrt(ua * ua + w_tr * w_tr)
        y = -half_s * rho * (cla * v_inf + abs(v_vf)) * v_vf
        lim = half_s * rho * (v_inf * v_inf + v_vf * v_vf)
        if y > lim:
            return lim
        if y < -lim:
            return -lim
        return y

    return fin


def make_stabiliser(p: XCellParams, o: ModelOptions):
    """Closure ``stabiliser(ua, w_ht, rho)`` -> Z_ht (N, body z): lift of the horizontal
    stabiliser (2.62) with the stall limit (2.63); ``o.s_ht`` is its sign (AMBIG-11)."""
    half_s = 0.5 * p.S_ht
    cla = p.CL_alpha_ht
    sign = o.s_ht

    def stabiliser(ua, w_ht, rho):
        z = sign * half_s * rho * (cla * abs(ua) * w_ht + abs(w_ht) * w_ht)
        lim = half_s * rho * (ua * ua + w_ht * w_ht)
        if z > lim:
            return lim
        if z < -lim:
            return -lim
        return z

    return stabiliser
