"""Engine, governor and rotor-speed dynamics (spec §5.5, (2.48)-(2.51), AMBIG-10)."""

from __future__ import annotations

from .options import ModelOptions
from .params import Derived, XCellParams

#: engine command at or below this is "engine off" when the governor is in the loop
ENGINE_OFF_COMMAND = 0.02


def make_governor(p: XCellParams, o: ModelOptions, power_factor: float = 1.0):
    """Closure ``governor(omega, omega_i, command)`` -> (delta_t, omega_i_dot, Q_e_Nm).

    With ``o.governor`` the command is the rotor-speed setpoint as a fraction of Omega_nom
    (0 = engine off, 1 = nominal); a PI governor with Table 2.2 gains sets the throttle
    delta_t in [0, 1] and stops integrating while saturated (anti-windup). Without it the
    command is delta_t. Engine power P = P_idle + (P_max - P_idle) delta_t, scaled by
    ``power_factor`` (power-loss fault); torque Q_e = P / max(Omega, floor).
    """
    kp, ki = p.K_p_gov, p.K_i_gov
    omega_nom = p.omega_nom
    p_idle = p.P_idle * power_factor
    p_span = (p.P_max - p.P_idle) * power_factor
    floor = o.engine_min_omega_fraction * omega_nom
    gov = o.governor

    def governor(omega, omega_i, command):
        if gov:
            if command <= ENGINE_OFF_COMMAND:
                return 0.0, -omega_i, 0.0
            err = command * omega_nom - omega
            raw = kp * err + ki * omega_i
            if raw > 1.0:
                dt = 1.0
                wi_dot = 0.0 if err > 0.0 else err
            elif raw < 0.0:
                dt = 0.0
                wi_dot = 0.0 if err < 0.0 else err
            else:
                dt = raw
                wi_dot = err
        else:
            dt = 0.0 if command < 0.0 else (1.0 if command > 1.0 else command)
            wi_dot = 0.0
        power = p_idle + p_span * dt
        return dt, wi_dot, power / (omega if omega > floor else floor)

    return governor


def make_rotor_speed(p: XCellParams, d: Derived, o: ModelOptions):
    """Closure ``rotor_speed(omega, r_dot, Q_e, Q_mr, Q_tr)`` -> Omega_dot (rad/s^2), (2.48).

    ``o.rotor_speed == "fixed"`` holds Omega (thesis). The rotor cannot spin backwards.
    """
    if o.rotor_speed == "fixed":
        return lambda omega, r_dot, q_e, q_mr, q_tr: 0.0
    inv_i = 1.0 / d.I_rot
    n_tr = p.n_tr
    s = o.omega_rdot_sign

    def rotor_speed(omega, r_dot, q_e, q_mr, q_tr):
        od = s * r_dot + (q_e - q_mr - n_tr * q_tr) * inv_i
        if omega <= 0.0 and od < 0.0:
            return 0.0
        return od

    return rotor_speed
