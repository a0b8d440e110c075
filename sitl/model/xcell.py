"""The X-Cell 60 nonlinear model: components composed into one right-hand side (spec §9.1).

Two entry points share one airframe:

* ``XCellModel.airframe(x, d_lon, d_lat, d_col, d_ped, engine_cmd, wind_ned, out=None)``: the
  derivative of the first 17 states (airframe, flapping, rotor speed, governor, gyro integral)
  for given blade pitches (rad). This is the hot path; :mod:`sitl.model.simulate` steps it with
  RK4 while the linear servos are stepped exactly.
* ``XCellModel.rhs(x, cmd, wind_ned, out=None)``: the full continuous right-hand side of all 29
  states. With servos (default) ``cmd`` holds the four servo commands (rad of blade pitch: lon,
  lat, col, ped) and the engine command; with ``actuators="direct"`` they are the blade pitches
  themselves (the thesis' linear model) and the servo states stay still. Used by trim,
  linearisation and tests.

``backend`` picks the implementation of ``airframe``: ``"python"`` (the reference below),
``"c"`` (the compiled transcription in :mod:`sitl.model.fast`; raises where it does not apply)
or ``"auto"`` (compiled when available and applicable, else Python; ``XCELL_PURE_PYTHON=1``
forces Python). Both give the same results (tests/test_model_fast.py).

``wind_ned`` is the air velocity over the ground (NED, m/s). ``out`` (a list of
``len(OUTPUT_NAMES)``) receives loads and diagnostics. An optional
``contact(x, sphi, cphi, stheta, ctheta, spsi, cpsi)`` callable adds external (ground) forces
and moments about the c.g., body axes: (X, Y, Z, L, M, N) in N and N m.

Order in ``airframe``: atmosphere and air-relative velocity -> main rotor (inflow, thrust,
torque) -> flapping -> hub loads -> wake factor -> tail rotor -> fin -> stabiliser ->
fuselage -> governor and engine torque -> rigid body (Newton-Euler, kinematics, navigation)
-> rotor speed.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from math import cos, sin
from typing import Literal

from .actuators import direct_positions, make_servo_bank
from .empennage import make_fin, make_stabiliser
from .engine import make_governor, make_rotor_speed
from .fast import BackendUnavailableError, build_c_airframe, c_airframe_unavailable
from .faults import NO_FAULTS, PhysicsFaults
from .fuselage import make_fuselage
from .main_rotor import make_flapping, make_main_rotor
from .options import PHYSICAL, ModelOptions
from .params import XCELL_60, XCellParams, derived
from .state import N_STATES, SERVO0
from .tail_rotor import make_tail_rotor, make_wake_factor

OUTPUT_NAMES = (
    "T_mr", "Q_mr", "Q_tr", "Q_e", "lambda0", "V_imr", "V_itr", "Y_tr", "K_lambda", "delta_t",
    "X", "Y", "Z", "L", "M", "N", "delta_lon", "delta_lat", "delta_col", "delta_r", "rho",
    "f_x", "f_y", "f_z", "Z_ht", "Y_vf", "X_fus", "Y_fus", "Z_fus",
)
"""Diagnostics written into ``out``: loads in N and N m (body, about the c.g., including any
contact load), torques in N m, blade pitches in rad, rho in kg/m^3, specific force
f = (all non-gravity forces)/m in m/s^2 (body) -- what an accelerometer at the c.g. reads."""

N_OUTPUTS = len(OUTPUT_NAMES)
N_AIRFRAME = SERVO0  # 17 states integrated by RK4

# ISA troposphere density (the full atmosphere with pressure lives in sitl.environment)
_RHO0, _ISA_K, _ISA_EXP = 1.225, 0.0065 / 288.15, 9.80665 / (287.05287 * 0.0065) - 1.0

Contact = Callable[..., tuple[float, float, float, float, float, float]]
Backend = Literal["auto", "c", "python"]


class XCellModel:
    """One configured X-Cell: parameters, profile flags, physical faults, actuator mode.

    ``backend`` (``"auto"``, ``"c"`` or ``"python"``): implementation of :attr:`airframe` (see
    the module docstring); :attr:`backend` is the one in use (``"c"`` or ``"python"``).
    """

    def __init__(
        self,
        params: XCellParams = XCELL_60,
        options: ModelOptions = PHYSICAL,
        faults: PhysicsFaults = NO_FAULTS,
        actuators: Literal["servo", "direct"] = "servo",
        contact: Contact | None = None,
        origin_alt_m: float = 0.0,
        backend: Backend = "auto",
    ) -> None:
        self.params = params
        self.options = options
        self.faults = faults
        self.actuators = actuators
        self.contact = contact
        self.origin_alt_m = origin_alt_m
        self.n_states = N_STATES
        self.mass_kg, self.inertia_kg_m2, self.cg_offset_m = faults.mass_properties(
            params.m, params.I_xx, params.I_yy, params.I_zz)
        if backend not in ("auto", "c", "python"):
            raise ValueError(f"backend must be 'auto', 'c' or 'python', not {backend!r}")
        self.backend_requested = backend
        airframe = None
        if backend != "python":
            airframe = build_c_airframe(params, options, faults, contact, origin_alt_m)
            if airframe is None and backend == "c":
                why = c_airframe_unavailable(params, options, faults, contact)
                raise BackendUnavailableError(f"backend='c' is not available: {why}")
        self.backend = "python" if airframe is None else "c"
        if airframe is None:
            airframe = _build_airframe(params, options, faults, contact, origin_alt_m)
        self.airframe = airframe
        self.rhs = _build_rhs(self.airframe, params, options, faults, actuators)

    def rebuilt(self, **changes) -> XCellModel:
        """A new model with some constructor arguments changed (e.g. ``faults=...``)."""
        kw = dict(params=self.params, options=self.options, faults=self.faults,
                  actuators=self.actuators, contact=self.contact, origin_alt_m=self.origin_alt_m,
                  backend=self.backend_requested)
        kw.update(changes)
        return XCellModel(**kw)

    def outputs(self, x: Sequence[float], cmd: Sequence[float],
                wind_ned: Sequence[float] = (0.0, 0.0, 0.0)) -> dict[str, float]:
        """Loads and diagnostics at (x, cmd) as a name -> value dict (not for hot loops)."""
        out = [0.0] * N_OUTPUTS
        self.rhs(x, cmd, wind_ned, out)
        return dict(zip(OUTPUT_NAMES, out))


def _build_rhs(airframe, p, o, faults, actuators):
    """Full continuous right-hand side over all 29 states (see module docstring)."""
    servo_zeros = [0.0] * (N_STATES - N_AIRFRAME)
    if actuators == "direct":
        positions = direct_positions(faults.actuators)

        def rhs_direct(x, cmd, wind, out=None):
            d_lon, d_lat, d_col, d_ped = positions(cmd)
            return airframe(x, d_lon, d_lat, d_col, d_ped, cmd[4], wind, out) + servo_zeros

        return rhs_direct

    positions, derivatives = make_servo_bank(p, o, faults.actuators)
    gyro_gains = (o.gyro_kp, o.gyro_ki, o.gyro_kd)
    gyro = any(k != 0.0 for k in gyro_gains)
    s_tr = o.s_tr

    def rhs_servo(x, cmd, wind, out=None):
        d_lon, d_lat, d_col, d_ped = positions(x)
        dx = airframe(x, d_lon, d_lat, d_col, d_ped, cmd[4], wind, out) + servo_zeros
        ped = cmd[3]
        if gyro:
            ped += s_tr * (gyro_gains[0] * x[8] + gyro_gains[1] * x[16] + gyro_gains[2] * dx[8])
        derivatives(x, (cmd[0], cmd[1], cmd[2], ped), dx)
        return dx

    return rhs_servo


def _build_airframe(p, o, faults, contact, origin_alt_m):
    d = derived(p)
    m, (Ixx, Iyy, Izz), (cx, cy, cz) = faults.mass_properties(p.m, p.I_xx, p.I_yy, p.I_zz)
    main_rotor = make_main_rotor(p, d, o)
    flapping = make_flapping(p, d, o)
    wake_factor = make_wake_factor(p, d, o)
    tail_rotor = make_tail_rotor(p, d, o, faults.tail_rotor_factor)
    fin = make_fin(p, o)
    stabiliser = make_stabiliser(p, o)
    fuselage = make_fuselage(p, d, o)
    governor = make_governor(p, o, faults.engine_power_factor)
    rotor_speed = make_rotor_speed(p, d, o)

    g = p.g
    inv_m = 1.0 / m
    inv_ixx, inv_iyy, inv_izz = 1.0 / Ixx, 1.0 / Iyy, 1.0 / Izz
    c_p, c_q, c_r = (Iyy - Izz) * inv_ixx, (Izz - Ixx) * inv_iyy, (Ixx - Iyy) * inv_izz
    k_beta = p.K_beta
    # moment arms about the (possibly shifted) c.g.
    h_mr = p.h_mr + cz
    l_tr = p.l_tr + cx
    h_tr = p.h_tr + cz
    l_ht = p.l_ht + cx
    eps_vf = p.eps_vf_tr
    ped_offset = o.pedal_offset_rad
    rho_fixed = o.rho_mode == "fixed"
    rho_const = o.rho_fixed
    alt0 = origin_alt_m

    def airframe(x, d_lon, d_lat, d_col, d_ped, engine_cmd, wind, out=None):
        u, v, w, phi, theta, psi, pr, qr, rr, _xn, _ye, zd, a1, b1, omega, omega_i, _ri = x[:17]
        sf, cf = sin(phi), cos(phi)
        st, ct = sin(theta), cos(theta)
        sp, cp = sin(psi), cos(psi)
        if -1e-6 < ct < 1e-6:
            ct = 1e-6 if ct >= 0.0 else -1e-6
        # L_BI (NED -> body), spec §4.2
        l11, l12, l13 = ct * cp, ct * sp, -st
        l21, l22, l23 = sf * st * cp - cf * sp, sf * st * sp + cf * cp, sf * ct
        l31, l32, l33 = cf * st * cp + sf * sp, cf * st * sp - sf * cp, cf * ct
        wn, we, wd = wind
        ua = u - (l11 * wn + l12 * we + l13 * wd)
        va = v - (l21 * wn + l22 * we + l23 * wd)
        wa = w - (l31 * wn + l32 * we + l33 * wd)
        if rho_fixed:
            rho = rho_const
        else:
            h = alt0 - zd
            rho = _RHO0 * (1.0 - _ISA_K * h) ** _ISA_EXP if h < 11000.0 else 0.3639

        thrust, q_mr, lam, mux, muy, muz, v_imr = main_rotor(ua, va, wa, omega, rho, d_col)
        a1_dot, b1_dot = flapping(a1, b1, pr, qr, omega, d_col, lam, mux, muy, muz, d_lon, d_lat)
        kt = k_beta + thrust * h_mr
        k_lam = wake_factor(ua, wa, v_imr)
        w_tr = wa + l_tr * qr - k_lam * v_imr
        y_tr, q_tr, v_itr = tail_rotor(ua, w_tr, va - l_tr * rr + h_tr * pr, omega, rho,
                                       d_ped + ped_offset)
        y_vf = fin(ua, va - eps_vf * v_itr - l_tr * rr, w_tr, rho)
        z_ht = stabiliser(ua, wa + l_ht * qr - k_lam * v_imr, rho)
        x_fus, y_fus, z_fus = fuselage(ua, va, wa, thrust, v_imr, rho)
        delta_t, omega_i_dot, q_e = governor(omega, omega_i, engine_cmd)

        fx = -thrust * a1 + x_fus
        fy = thrust * b1 + y_fus + y_tr + y_vf
        fz = -thrust + z_fus + z_ht
        mx = kt * b1 + cy * thrust + (y_vf + y_tr) * h_tr
        my = kt * a1 - cx * thrust + z_ht * l_ht
        mz = -(y_vf + y_tr) * l_tr - q_e - cx * thrust * b1 - cy * thrust * a1
        if contact is not None:
            cfx, cfy, cfz, cmx, cmy, cmz = contact(x, sf, cf, st, ct, sp, cp)
            fx += cfx
            fy += cfy
            fz += cfz
            mx += cmx
            my += cmy
            mz += cmz

        qs_rc = qr * sf + rr * cf
        r_dot = c_r * pr * qr + mz * inv_izz
        if out is not None:
            out[:] = (
                thrust, q_mr, q_tr, q_e, lam, v_imr, v_itr, y_tr, k_lam, delta_t,
                fx, fy, fz, mx, my, mz, d_lon, d_lat, d_col, d_ped, rho,
                fx * inv_m, fy * inv_m, fz * inv_m, z_ht, y_vf, x_fus, y_fus, z_fus,
            )
        return [
            v * rr - qr * w - g * st + fx * inv_m,
            w * pr - u * rr + g * sf * ct + fy * inv_m,
            u * qr - v * pr + g * cf * ct + fz * inv_m,
            pr + qs_rc * st / ct,
            qr * cf - rr * sf,
            qs_rc / ct,
            c_p * qr * rr + mx * inv_ixx,
            c_q * pr * rr + my * inv_iyy,
            r_dot,
            l11 * u + l21 * v + l31 * w,
            l12 * u + l22 * v + l32 * w,
            l13 * u + l23 * v + l33 * w,
            a1_dot,
            b1_dot,
            rotor_speed(omega, r_dot, q_e, q_mr, q_tr),
            omega_i_dot,
            rr,
        ]

    return airframe
