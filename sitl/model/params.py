"""The X-Cell 60 parameter table: one source of truth, with units and where each value comes from.

Values are Table 2.2 of the thesis ("Parameters of MIT Instrumented X-Cell.60 Helicopter",
spec ``xcell-model.md`` §3.1) plus the constants the text states (§3.2). Every field carries its
unit and source in ``dataclasses.field(metadata=...)``; :func:`parameter_table` lists them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace


def _p(value: float, unit: str, source: str, meaning: str):
    return field(default=value, metadata={"unit": unit, "source": source, "meaning": meaning})


T22 = "Table 2.2"


@dataclass(frozen=True)
class XCellParams:
    """Physical parameters of the MIT instrumented X-Cell 60 (SI units, radians)."""

    A_lon_nom: float = _p(4.2, "rad/rad", T22, "longitudinal cyclic to flap gain at nominal rpm")
    B_lat_nom: float = _p(4.2, "rad/rad", T22, "lateral cyclic to flap gain at nominal rpm")
    a_mr: float = _p(5.5, "1/rad", T22, "main rotor blade lift-curve slope")
    a_tr: float = _p(5.0, "1/rad", T22, "tail rotor blade lift-curve slope")
    CL_alpha_vf: float = _p(2.0, "1/rad", T22, "vertical fin lift-curve slope")
    CL_alpha_ht: float = _p(3.0, "1/rad", T22, "horizontal stabiliser lift-curve slope")
    CD0_mr: float = _p(0.024, "-", T22, "main rotor blade profile drag coefficient")
    CT_max_mr: float = _p(0.0055, "-", T22, "main rotor maximum thrust coefficient")
    c_mr: float = _p(0.058, "m", T22, "main rotor blade chord")
    CD0_tr: float = _p(0.024, "-", T22, "tail rotor blade profile drag coefficient")
    CT_max_tr: float = _p(0.05, "-", T22, "tail rotor maximum thrust coefficient")
    c_tr: float = _p(0.029, "m", T22, "tail rotor blade chord")
    delta_r_trim: float = _p(0.1, "rad", T22, "tail rotor pitch trim offset (AMBIG-13)")
    eps_vf_tr: float = _p(0.2, "-", T22, "fraction of fin area exposed to tail-rotor induced velocity")
    f_s_p: float = _p(12.5, "Hz", T22, "avionics suspension natural frequency, roll")
    f_s_q: float = _p(9.0, "Hz", T22, "avionics suspension natural frequency, pitch")
    f_s_r: float = _p(9.6, "Hz", T22, "avionics suspension natural frequency, yaw")
    gamma_fb: float = _p(0.8, "-", T22, "stabiliser (fly-bar) Lock number")
    h_mr: float = _p(0.235, "m", T22, "main rotor hub height above c.g.")
    h_tr: float = _p(0.08, "m", T22, "tail rotor hub height above c.g.")
    I_beta_mr: float = _p(0.038, "kg m^2", T22, "main rotor blade flapping inertia")
    I_xx: float = _p(0.18, "kg m^2", T22, "roll moment of inertia")
    I_yy: float = _p(0.34, "kg m^2", T22, "pitch moment of inertia")
    I_zz: float = _p(0.28, "kg m^2", T22, "yaw moment of inertia")
    K_beta: float = _p(54.0, "N m/rad", T22, "hub torsional stiffness")
    K_i_gov: float = _p(0.02, "1/rad", T22, "governor integral gain")
    K_p_gov: float = _p(0.01, "s/rad", T22, "governor proportional gain")
    K_mu: float = _p(0.2, "-", T22, "stabiliser-bar scaling of flap response to speed")
    l_ht: float = _p(0.71, "m", T22, "horizontal stabiliser location behind c.g.")
    l_tr: float = _p(0.91, "m", T22, "tail rotor hub location behind c.g.")
    m: float = _p(8.2, "kg", T22, "helicopter mass")
    n_es: float = _p(9.0, "-", T22, "gear ratio engine shaft to main rotor")
    n_tr: float = _p(4.66, "-", T22, "gear ratio tail rotor to main rotor")
    omega_nom: float = _p(167.0, "rad/s", T22, "nominal main rotor speed")
    P_idle: float = _p(0.0, "W", T22, "engine idle power")
    P_max: float = _p(2000.0, "W", T22, "engine maximum power")
    R_mr: float = _p(0.775, "m", T22, "main rotor radius")
    R_tr: float = _p(0.13, "m", T22, "tail rotor radius")
    S_fus_x: float = _p(0.1, "m^2", T22, "frontal fuselage drag area")
    S_fus_y: float = _p(0.22, "m^2", T22, "side fuselage drag area")
    S_fus_z: float = _p(0.15, "m^2", T22, "vertical fuselage drag area")
    S_ht: float = _p(0.01, "m^2", T22, "horizontal stabiliser area")
    S_vf: float = _p(0.012, "m^2", T22, "effective vertical fin area")
    zeta_s: float = _p(0.05, "-", T22, "suspension damping ratio")
    # constants stated in the text (spec §3.2)
    I_rot_factor: float = _p(2.5, "-", "(2.51)", "I_rot = I_rot_factor * I_beta_mr")
    T_max_weight_factor: float = _p(2.5, "-", "§2.4.1", "T_max = factor * m g (AMBIG-5)")
    g: float = _p(9.81, "m/s^2", "Appendix A A(1,5)", "gravitational acceleration")
    eta_w_mr: float = _p(0.9, "-", "SEED-002 (AMBIG-4)", "main rotor non-ideal wake coefficient")
    eta_w_tr: float = _p(0.9, "-", "SEED-002 (AMBIG-4)", "tail rotor non-ideal wake coefficient")
    K_lambda_full: float = _p(1.5, "-", "Gavrilets via SEED-002 (AMBIG-9)", "wake factor, tail fully immersed")
    servo_wn_cyc: float = _p(33.0, "rad/s", "§2.4.7 (S9402)", "cyclic/collective servo natural frequency")
    servo_zeta_cyc: float = _p(0.5, "-", "§2.4.7 (S9402)", "cyclic/collective servo damping")
    servo_wn_tail: float = _p(44.0, "rad/s", "§2.4.7 (S9450)", "tail servo natural frequency")
    servo_zeta_tail: float = _p(0.6, "-", "§2.4.7 (S9450)", "tail servo damping")
    servo_lead_zero: float = _p(104.0, "rad/s", "(2.76)", "servo lead-lag zero")
    servo_lead_pole: float = _p(33.0, "rad/s", "(2.76)", "servo lead-lag pole")


@dataclass(frozen=True)
class Derived:
    """Constants derived from :class:`XCellParams` (spec §3.4), computed once."""

    sigma_mr: float
    sigma_tr: float
    A_disc_mr: float
    A_disc_tr: float
    f_t: float
    g_i: float
    g_f: float
    I_rot: float
    tau_e_nom: float
    T_max: float


def derived(p: XCellParams) -> Derived:
    """Derived constants of spec §3.4 (solidities, disc areas, fin blockage, wake limits...)."""
    return Derived(
        sigma_mr=2.0 * p.c_mr / (math.pi * p.R_mr),
        sigma_tr=2.0 * p.c_tr / (math.pi * p.R_tr),
        A_disc_mr=math.pi * p.R_mr**2,
        A_disc_tr=math.pi * p.R_tr**2,
        f_t=1.0 - 3.0 * p.S_vf / (4.0 * math.pi * p.R_tr**2),
        g_i=(p.l_tr - p.R_mr - p.R_tr) / p.h_tr,
        g_f=(p.l_tr - p.R_mr + p.R_tr) / p.h_tr,
        I_rot=p.I_rot_factor * p.I_beta_mr,
        tau_e_nom=16.0 / (p.gamma_fb * p.omega_nom),
        T_max=p.T_max_weight_factor * p.m * p.g,
    )


def parameter_table(p: XCellParams | None = None) -> list[dict]:
    """Rows ``{name, value, unit, source, meaning}`` of the parameter table, in field order."""
    p = p or XCellParams()
    return [
        {"name": f.name, "value": getattr(p, f.name), **f.metadata}
        for f in fields(XCellParams)
    ]


def with_overrides(p: XCellParams, **changes: float) -> XCellParams:
    """A copy of ``p`` with some values changed; unknown names raise ``TypeError``."""
    return replace(p, **changes)


XCELL_60 = XCellParams()
