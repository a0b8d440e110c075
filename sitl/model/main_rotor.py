"""Main rotor: thrust, inflow, torque (spec §5.1-§5.2), tip-path-plane flapping with the
stabiliser bar (§5.3) and hub loads (§5.4). Factories bind constants; the returned closures
take and return plain floats (they run four times per RK4 step)."""

from __future__ import annotations

from math import inf, sqrt

from .inflow import solve_inflow
from .options import ModelOptions
from .params import Derived, XCellParams


def make_main_rotor(p: XCellParams, d: Derived, o: ModelOptions):
    """Closure ``main_rotor(ua, va, wa, omega, rho, theta0)`` -> (T_N, Q_Nm, lambda0, mux, muy,
    muz, V_imr_m_s). Air-relative body velocities in m/s, omega rad/s, rho kg/m^3, collective
    blade pitch theta0 rad. Below ``omega_aero_min`` the rotor carries no load."""
    R = p.R_mr
    A = d.A_disc_mr
    a_sigma_2 = 0.5 * p.a_mr * d.sigma_mr
    two_eta = 2.0 * p.eta_w_mr
    cq0 = p.CD0_mr * d.sigma_mr / 8.0
    omega_min = o.omega_aero_min
    ct_table = p.CT_max_mr
    t_max = d.T_max
    mode = o.ct_max_mode
    lam_cell = [0.03]

    def main_rotor(ua, va, wa, omega, rho, theta0):
        if omega < omega_min:
            return 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
        omr = omega * R
        inv = 1.0 / omr
        mux = ua * inv
        muy = va * inv
        muz = wa * inv
        mu2 = mux * mux + muy * muy
        lam, ct = solve_inflow(theta0, mu2, muz, a_sigma_2, two_eta, lam_cell[0])
        lam_cell[0] = lam
        qdyn = rho * omr * omr * A
        if mode == "table":
            ct_max = ct_table
        elif mode == "weight":
            ct_max = t_max / qdyn
        else:
            ct_max = inf
        if ct > ct_max or ct < -ct_max:
            ct = ct_max if ct > 0.0 else -ct_max
            lam = _inflow_for_ct(ct, mu2, muz, two_eta, lam)
        thrust = ct * qdyn
        cq = ct * (lam - muz) + cq0 * (1.0 + (7.0 / 3.0) * mu2)
        return thrust, cq * qdyn * R, lam, mux, muy, muz, lam * omr

    return main_rotor


def _inflow_for_ct(ct: float, mu2: float, muz: float, two_eta: float, lam: float) -> float:
    """lambda with 2 eta lambda sqrt(mu^2 + (lambda-mu_z)^2) = C_T for a clipped, fixed C_T."""
    for _ in range(50):
        dd = lam - muz
        s = sqrt(max(mu2 + dd * dd, 1e-12))
        slope = two_eta * (s + lam * dd / s)
        if slope <= 1e-9:
            lam += 1e-3
            continue
        step = (two_eta * lam * s - ct) / slope
        lam -= step
        if abs(step) < 1e-14:
            break
    return lam


def make_flapping(p: XCellParams, d: Derived, o: ModelOptions):
    """Closure ``flapping(a1, b1, p_rad_s, q_rad_s, omega, theta0, lam, mux, muy, muz, d_lon,
    d_lat)`` -> (a1_dot, b1_dot) in rad/s: first-order TPP dynamics (2.33)-(2.40)."""
    gamma_16 = p.gamma_fb / 16.0
    inv_tau_nom = 1.0 / d.tau_e_nom
    live = o.tau_e_live_omega
    inv_omega_nom2 = 1.0 / p.omega_nom**2
    a_lon_nom = p.A_lon_nom
    b_lat_nom = p.B_lat_nom
    k_mu = p.K_mu
    s_v = o.s_v
    a_sigma = p.a_mr * d.sigma_mr

    def flapping(a1, b1, p_rate, q_rate, omega, theta0, lam, mux, muy, muz, d_lon, d_lat):
        inv_tau = gamma_16 * omega if live else inv_tau_nom
        scale = omega * omega * inv_omega_nom2
        da1_dmu = 2.0 * k_mu * (4.0 * theta0 / 3.0 - lam)
        mu2 = mux * mux + muy * muy
        mu = sqrt(mu2)
        da1_dmuz = k_mu * 16.0 * mu2 / ((1.0 - 0.5 * mu2) * (8.0 * mu + a_sigma))
        if mux < 0.0:
            da1_dmuz = -da1_dmuz
        a1_dot = -q_rate + inv_tau * (
            -a1 + da1_dmu * mux + da1_dmuz * muz + a_lon_nom * scale * d_lon
        )
        b1_dot = -p_rate + inv_tau * (-b1 - s_v * da1_dmu * muy + b_lat_nom * scale * d_lat)
        return a1_dot, b1_dot

    return flapping
