"""The compiled fast path of the airframe right-hand side (and of the RK4 step).

:mod:`sitl.model._xcell_c` (C, built by ``setup.py`` as an optional extension) is a
transcription of :func:`sitl.model.xcell._build_airframe` and the component closures it
composes, with :class:`sitl.world.ground.GroundContact`'s force built in. The Python code stays
the reference: the same expressions in the same order give the same doubles (tests/
test_model_fast.py proves agreement). This module packs the constants -- exactly as the
component factories compute them -- and decides whether the compiled path applies:

* :func:`c_airframe_unavailable` -> why not (a sentence) or None;
* :func:`build_c_airframe` -> the compiled ``airframe`` callable or None;
* :func:`build_c_step` -> the compiled ``Stepper.step`` for a compiled airframe, or None.

Environment: ``XCELL_PURE_PYTHON=1`` disables the compiled path (read when a model is built).
"""

from __future__ import annotations

import functools
import os
from dataclasses import fields

from sitl.common.fastpath import PURE_PYTHON_ENV, pure_python_forced

from .faults import PhysicsFaults
from .options import ModelOptions
from .params import XCellParams, derived

try:
    from . import _xcell_c
except ImportError as exc:  # not built (no compiler at install time) or a stale build
    _xcell_c = None
    _IMPORT_ERROR = f"the extension sitl.model._xcell_c cannot be imported ({exc})"
else:
    _IMPORT_ERROR = ""



class BackendUnavailableError(RuntimeError):
    """``backend="c"`` was asked for where the compiled airframe does not apply."""


#: ModelOptions fields the compiled airframe implements, and the values of the string options
#: it knows. Fields that only the servos / gyro / rhs use are listed too (they do not change
#: the airframe). A field not listed here -- a flag added later -- makes the builder refuse.
_OPTION_VALUES: dict[str, tuple | None] = {
    "name": None, "rho_mode": ("isa", "fixed"), "rho_fixed": None, "s_v": None,
    "fuselage_vimr": ("inflow", "momentum"), "fuselage_xy": ("flat_plate", "thesis_switch"),
    "fuselage_z": ("download", "printed", "none"), "fuselage_vinf_sign": None,
    "k_lambda": ("gavrilets", "off"), "s_ht": None, "s_tr": None,
    "rotor_speed": ("dynamic", "fixed"), "governor": None,
    "ct_max_mode": ("table", "weight", "none"), "tau_e_live_omega": None,
    "pedal_offset_rad": None, "tail_lead_lag": None, "gyro_kp": None, "gyro_ki": None,
    "gyro_kd": None, "omega_aero_min": None, "engine_min_omega_fraction": None,
    "omega_rdot_sign": None, "limits": None,
}
#: PhysicsFaults fields the compiled airframe implements (actuator faults act on the servos)
_FAULT_FIELDS = frozenset({"actuators", "engine_power_factor", "tail_rotor_factor", "payload_kg",
                           "payload_pos_body_m", "cg_offset_body_m"})
_CONTACT_KEYS = ("points_body_m", "k_n_per_point", "c_n_per_point", "k_t_per_point",
                 "c_t_per_point", "mu", "ground_d_m", "reach_m", "anchors")


def extension_available() -> bool:
    """True if the compiled extension is importable."""
    return _xcell_c is not None


def c_airframe_unavailable(p: XCellParams, o: ModelOptions, faults: PhysicsFaults,
                           contact=None) -> str | None:
    """Why the compiled airframe cannot stand in for the Python one here, or None if it can."""
    if pure_python_forced():
        return f"{PURE_PYTHON_ENV}={os.environ[PURE_PYTHON_ENV]} forces the Python implementation"
    if _xcell_c is None:
        return _IMPORT_ERROR
    if not _layout_matches():
        return ("the built sitl.model._xcell_c does not match sitl/model/fast.py (stale build): "
                "rebuild it with `pip install -e .`")
    for f in fields(o):
        if f.name not in _OPTION_VALUES:
            return f"model option {f.name!r} is not implemented by the compiled airframe"
        allowed = _OPTION_VALUES[f.name]
        if allowed is not None and getattr(o, f.name) not in allowed:
            return f"model option {f.name}={getattr(o, f.name)!r} is not implemented by the compiled airframe"
    for f in fields(faults):
        if f.name not in _FAULT_FIELDS:
            return f"physics fault {f.name!r} is not implemented by the compiled airframe"
    if contact is not None and _contact_tuple(contact) is None:
        return ("the contact callable is not a GroundContact force (no contact_spec()); the compiled "
                "airframe only builds in the skid ground contact")
    return None


@functools.cache
def _layout_matches() -> bool:
    from .faults import NO_FAULTS
    from .options import PHYSICAL
    from .params import XCELL_60

    return set(_xcell_c.CONST_NAMES) == set(pack_constants(XCELL_60, PHYSICAL, NO_FAULTS))


def build_c_airframe(p: XCellParams, o: ModelOptions, faults: PhysicsFaults, contact=None,
                     origin_alt_m: float = 0.0):
    """The compiled ``airframe(x, d_lon, d_lat, d_col, d_ped, engine_cmd, wind_ned, out=None)``
    for this configuration (same signature and results as the Python one), or None where the
    compiled path does not apply (see :func:`c_airframe_unavailable`)."""
    if c_airframe_unavailable(p, o, faults, contact) is not None:
        return None
    consts = pack_constants(p, o, faults, origin_alt_m)
    spec = None if contact is None else _contact_tuple(contact)
    return _xcell_c.Airframe([consts[n] for n in _xcell_c.CONST_NAMES], spec)


def is_c_airframe(airframe) -> bool:
    return _xcell_c is not None and isinstance(airframe, _xcell_c.Airframe)


def build_c_step(airframe, consts, h_s: float, gyro_kp: float, gyro_ki: float, gyro_kd: float,
                 s_tr: float):
    """The compiled ``step(x, cmd, wind, out=None, k1=None)`` (with a ``derivative`` method)
    for a compiled airframe and the servo constants of :func:`sitl.model.simulate._build_step`;
    None if ``airframe`` is not compiled."""
    if not is_c_airframe(airframe):
        return None
    flat = []
    for eff, bias, stuck, lo, hi, dmax, ph, gh, pmr, gmr in consts:
        flat += (eff, bias, stuck, lo, hi, dmax)
        for row in ph:
            flat += row
        flat += gh
        flat += pmr
        flat.append(gmr)
    return _xcell_c.Step(airframe, [float(v) for v in flat], h_s, gyro_kp, gyro_ki, gyro_kd, s_tr)


def _contact_tuple(contact):
    spec_fn = getattr(contact, "contact_spec", None)
    if spec_fn is None:
        return None
    spec = spec_fn()
    if not isinstance(spec, dict) or any(k not in spec for k in _CONTACT_KEYS):
        return None
    if not isinstance(spec["anchors"], list):
        return None
    pts = tuple(tuple(float(c) for c in pt) for pt in spec["points_body_m"])
    if any(len(pt) != 3 for pt in pts) or len(spec["anchors"]) < len(pts):
        return None
    return (pts, *(float(spec[k]) for k in _CONTACT_KEYS[1:-1]), spec["anchors"])


def pack_constants(p: XCellParams, o: ModelOptions, faults: PhysicsFaults,
                   origin_alt_m: float = 0.0) -> dict[str, float]:
    """The compiled airframe's constants by name, computed exactly as the Python factories
    compute them (same expressions, so the same doubles)."""
    from . import engine, inflow, xcell  # xcell imports this module: import at call time

    d = derived(p)
    m, (Ixx, Iyy, Izz), (cx, cy, cz) = faults.mass_properties(p.m, p.I_xx, p.I_yy, p.I_zz)
    k: dict[str, float] = {}
    # rigid body (xcell._build_airframe)
    k["g"] = p.g
    k["inv_m"] = 1.0 / m
    inv_ixx, inv_iyy, inv_izz = 1.0 / Ixx, 1.0 / Iyy, 1.0 / Izz
    k["inv_ixx"], k["inv_iyy"], k["inv_izz"] = inv_ixx, inv_iyy, inv_izz
    k["c_p"] = (Iyy - Izz) * inv_ixx
    k["c_q"] = (Izz - Ixx) * inv_iyy
    k["c_r"] = (Ixx - Iyy) * inv_izz
    k["k_beta"] = p.K_beta
    k["h_mr"] = p.h_mr + cz
    k["l_tr"] = p.l_tr + cx
    k["h_tr"] = p.h_tr + cz
    k["l_ht"] = p.l_ht + cx
    k["cx"], k["cy"] = cx, cy
    k["eps_vf"] = p.eps_vf_tr
    k["ped_offset"] = o.pedal_offset_rad
    k["rho_fixed"] = 1.0 if o.rho_mode == "fixed" else 0.0
    k["rho_const"] = o.rho_fixed
    k["alt0"] = origin_alt_m
    k["isa_rho0"], k["isa_k"], k["isa_exp"] = xcell._RHO0, xcell._ISA_K, xcell._ISA_EXP
    k["lambda_floor"], k["inflow_tol"] = inflow._LAMBDA_FLOOR, inflow._TOL
    # main rotor (main_rotor.make_main_rotor)
    k["mr_R"] = p.R_mr
    k["mr_A"] = d.A_disc_mr
    k["mr_a_sigma_2"] = 0.5 * p.a_mr * d.sigma_mr
    k["mr_two_eta"] = 2.0 * p.eta_w_mr
    k["mr_cq0"] = p.CD0_mr * d.sigma_mr / 8.0
    k["mr_omega_min"] = o.omega_aero_min
    k["mr_ct_table"] = p.CT_max_mr
    k["mr_t_max"] = d.T_max
    k["mr_ct_mode"] = float(("table", "weight", "none").index(o.ct_max_mode))
    k["mr_lam0"] = 0.03
    # flapping (main_rotor.make_flapping)
    k["fl_gamma_16"] = p.gamma_fb / 16.0
    k["fl_inv_tau_nom"] = 1.0 / d.tau_e_nom
    k["fl_live"] = 1.0 if o.tau_e_live_omega else 0.0
    k["fl_inv_omega_nom2"] = 1.0 / p.omega_nom**2
    k["fl_a_lon_nom"] = p.A_lon_nom
    k["fl_b_lat_nom"] = p.B_lat_nom
    k["fl_k_mu"] = p.K_mu
    k["fl_s_v"] = o.s_v
    k["fl_a_sigma"] = p.a_mr * d.sigma_mr
    # wake factor (tail_rotor.make_wake_factor)
    k["wk_g_i"], k["wk_g_f"] = d.g_i, d.g_f
    k["wk_k_full"] = p.K_lambda_full
    k["wk_span"] = 1.0 / (d.g_f - d.g_i)
    k["wk_off"] = 1.0 if o.k_lambda == "off" else 0.0
    # tail rotor (tail_rotor.make_tail_rotor)
    factor = faults.tail_rotor_factor
    k["tr_R"] = p.R_tr
    k["tr_A"] = d.A_disc_tr
    k["tr_n"] = p.n_tr
    k["tr_a_sigma_2"] = 0.5 * p.a_tr * d.sigma_tr
    k["tr_two_eta"] = 2.0 * p.eta_w_tr
    k["tr_cq0"] = p.CD0_tr * d.sigma_tr / 8.0
    k["tr_ct_max"] = p.CT_max_tr
    k["tr_y_gain"] = o.s_tr * d.f_t * factor
    k["tr_omega_min"] = o.omega_aero_min * p.n_tr
    k["tr_factor"] = factor
    k["tr_lam0"] = 0.05
    # fin and stabiliser (empennage)
    k["fin_half_s"], k["fin_cla"] = 0.5 * p.S_vf, p.CL_alpha_vf
    k["ht_half_s"], k["ht_cla"], k["ht_sign"] = 0.5 * p.S_ht, p.CL_alpha_ht, o.s_ht
    # fuselage (fuselage.make_fuselage)
    k["fus_hx"], k["fus_hy"], k["fus_hz"] = 0.5 * p.S_fus_x, 0.5 * p.S_fus_y, 0.5 * p.S_fus_z
    k["fus_momentum"] = 1.0 if o.fuselage_vimr == "momentum" else 0.0
    k["fus_switch"] = 1.0 if o.fuselage_xy == "thesis_switch" else 0.0
    k["fus_z_mode"] = float(("download", "printed", "none").index(o.fuselage_z))
    k["fus_vsign"] = o.fuselage_vinf_sign
    k["fus_two_a"] = 2.0 * d.A_disc_mr
    # governor and engine (engine.make_governor)
    power = faults.engine_power_factor
    k["gov_on"] = 1.0 if o.governor else 0.0
    k["gov_kp"], k["gov_ki"] = p.K_p_gov, p.K_i_gov
    k["gov_omega_nom"] = p.omega_nom
    k["gov_p_idle"] = p.P_idle * power
    k["gov_p_span"] = (p.P_max - p.P_idle) * power
    k["gov_floor"] = o.engine_min_omega_fraction * p.omega_nom
    k["gov_off_command"] = engine.ENGINE_OFF_COMMAND
    # rotor speed (engine.make_rotor_speed)
    k["rs_fixed"] = 1.0 if o.rotor_speed == "fixed" else 0.0
    k["rs_inv_i"] = 1.0 / d.I_rot
    k["rs_n_tr"] = p.n_tr
    k["rs_sign"] = o.omega_rdot_sign
    return {name: float(v) for name, v in k.items()}
