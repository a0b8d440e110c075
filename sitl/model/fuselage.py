"""Fuselage drag (spec §5.6, AMBIG-8): the profile picks the thesis or the physical form."""

from __future__ import annotations

from math import sqrt

from .options import ModelOptions
from .params import Derived, XCellParams


def make_fuselage(p: XCellParams, d: Derived, o: ModelOptions):
    """Closure ``fuselage(ua, va, wa, thrust, v_imr, rho)`` -> (X, Y, Z) in N, body axes.

    Physical: flat-plate drag in the flow ``(ua, va, wa - V_imr)`` with the rotor download.
    Thesis (as its SIMULINK behaved): V_imr from momentum theory, the +1/2 rho S V_imr u form
    while a velocity component is below V_imr, and no Z force.
    """
    hx, hy, hz = 0.5 * p.S_fus_x, 0.5 * p.S_fus_y, 0.5 * p.S_fus_z
    momentum = o.fuselage_vimr == "momentum"
    switch = o.fuselage_xy == "thesis_switch"
    z_mode = o.fuselage_z
    vsign = o.fuselage_vinf_sign
    two_a = 2.0 * d.A_disc_mr

    def fuselage(ua, va, wa, thrust, v_imr, rho):
        if momentum:
            v_imr = sqrt(thrust / (two_a * rho)) if thrust > 0.0 else 0.0
        wz = wa + vsign * v_imr
        v_inf = sqrt(ua * ua + va * va + wz * wz)
        if switch and -v_imr < ua < v_imr:
            x = hx * rho * v_imr * ua
        else:
            x = -hx * rho * ua * v_inf
        if switch and -v_imr < va < v_imr:
            y = hy * rho * v_imr * va
        else:
            y = -hy * rho * va * v_inf
        if z_mode == "download":
            wd = wa - v_imr
            z = -hz * rho * wd * sqrt(ua * ua + va * va + wd * wd)
        elif z_mode == "printed":
            wu = wa + v_imr
            z = -hz * rho * wu * sqrt(ua * ua + va * va + wu * wu)
        else:
            z = 0.0
        return x, y, z

    return fuselage
