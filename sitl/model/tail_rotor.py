"""Tail rotor (spec §5.10) and the main-rotor wake factor K_lambda (§5.7)."""

from __future__ import annotations

from .inflow import solve_inflow
from .options import ModelOptions
from .params import Derived, XCellParams


def make_wake_factor(p: XCellParams, d: Derived, o: ModelOptions):
    """Closure ``wake_factor(ua, wa, V_imr)`` -> K_lambda (-), the fraction of the main-rotor
    induced velocity seen by the tail surfaces (2.65)-(2.67); 0 when ``o.k_lambda == "off"``."""
    g_i, g_f = d.g_i, d.g_f
    k_full = p.K_lambda_full
    span = 1.0 / (g_f - g_i)
    off = o.k_lambda == "off"

    def wake_factor(ua, wa, v_imr):
        if off or v_imr <= wa:
            return 0.0
        ratio = ua / (v_imr - wa)
        if ratio <= g_i:
            return 0.0
        if ratio >= g_f:
            return k_full
        return k_full * (ratio - g_i) * span

    return wake_factor


def make_tail_rotor(p: XCellParams, d: Derived, o: ModelOptions, factor: float = 1.0):
    """Closure ``tail_rotor(ua, w_tr, v_tr, omega, rho, theta_tr)`` -> (Y_tr_N, Q_tr_Nm,
    V_itr_m_s). ``w_tr`` and ``v_tr`` are the air-relative velocities at the hub (m/s), omega the
    main-rotor speed; ``factor`` scales thrust and torque (tail-rotor loss fault)."""
    R = p.R_tr
    A = d.A_disc_tr
    n_tr = p.n_tr
    a_sigma_2 = 0.5 * p.a_tr * d.sigma_tr
    two_eta = 2.0 * p.eta_w_tr
    cq0 = p.CD0_tr * d.sigma_tr / 8.0
    ct_max = p.CT_max_tr
    y_gain = o.s_tr * d.f_t * factor
    omega_min = o.omega_aero_min * n_tr
    lam_cell = [0.05]

    def tail_rotor(ua, w_tr, v_tr, omega, rho, theta_tr):
        omega_tr = n_tr * omega
        if omega_tr < omega_min:
            return 0.0, 0.0, 0.0
        omr = omega_tr * R
        inv = 1.0 / omr
        mu2 = (ua * ua + w_tr * w_tr) * inv * inv
        muz = v_tr * inv
        lam, ct = solve_inflow(theta_tr, mu2, muz, a_sigma_2, two_eta, lam_cell[0])
        lam_cell[0] = lam
        if ct > ct_max:
            ct = ct_max
        elif ct < -ct_max:
            ct = -ct_max
        qdyn = rho * omr * omr * A
        cq = ct * (lam - muz) + cq0 * (1.0 + (7.0 / 3.0) * mu2)
        return y_gain * ct * qdyn, factor * cq * qdyn * R, lam * omr

    return tail_rotor
