"""Observer design models: the design model's linearisation, servos, measurement rows, ZOH.

Configuration XC-A8S (spec §5.3, chosen and documented here):

* state x (22): the design model's 10 rigid-body/rotor states ``u v w phi theta p q r a1 b1``
  (psi removed: its column is zero) followed by the 12 servo states (lead-lag z, position y,
  rate y_dot for lon, lat, col, ped; the S9402/S9450 model of ``sitl/model/actuators.py``,
  linear part). The servos are known dynamics driven only by the commands, so the observer
  sees the blade pitches the rotor actually gets (~30 ms behind the command) without a delay
  model;
* input u (4): the blade-pitch *commands* the autopilot sends, ``delta_lon delta_lat delta_col
  delta_r`` (rad), as perturbations from the trim pitches;
* measurements y_o (11): gyro ``p q r`` (rad/s), accelerometer specific force ``f_x f_y f_z``
  (m/s^2, body), the navigation filter's attitude ``phi theta`` (rad) and body-axis velocity
  ``u v w`` (m/s, ground speed rotated into body axes: wind acts as a disturbance). The
  accelerometer rows tie the scale of a1, b1 to T/m ~ g (f_x ~ X_u u - g a1, spec §5.3) so the
  estimate does not rest on M_a1 and L_b1 alone (the circularity of spec §5.9);
* performance output z (2): ``a1 b1`` (rad).

All signals are perturbations from the trim at the scheduled speed; the trim is added back.
Pure numpy/scipy; no clocks, no I/O.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

#: the 10 body/rotor states of the observer, in order (the design model's 11 minus psi)
BODY_STATES = ("u", "v", "w", "phi", "theta", "p", "q", "r", "a1", "b1")
#: indices of BODY_STATES in the design model's 11-state order (u v w phi theta psi p q r a1 b1)
DESIGN_INDEX = (0, 1, 2, 3, 4, 6, 7, 8, 9, 10)
SERVO_STATES = tuple(f"{ch}_{k}" for ch in ("lon", "lat", "col", "ped") for k in ("z", "pos", "rate"))
STATES = BODY_STATES + SERVO_STATES
N_X = len(STATES)  # 22
INPUTS = ("delta_lon", "delta_lat", "delta_col", "delta_r")
MEASUREMENTS = ("p", "q", "r", "f_x", "f_y", "f_z", "phi", "theta", "u", "v", "w")
N_Y = len(MEASUREMENTS)
OUTPUTS = ("a1", "b1")
I_A1, I_B1 = 8, 9


@dataclass(frozen=True)
class ContinuousModel:
    """x_dot = A x + B u, y_o = C1 x + D1 u, z = C2 x about a trim (perturbations)."""

    speed_m_s: float
    A: np.ndarray  # 22 x 22
    B: np.ndarray  # 22 x 4
    C1: np.ndarray  # 11 x 22
    D1: np.ndarray  # 11 x 4
    C2: np.ndarray  # 2 x 22
    x_trim: np.ndarray  # 10 body states at trim
    delta_trim: np.ndarray  # 4 blade pitches at trim (rad)
    y_trim: np.ndarray  # 11 measurements at trim (incl. the trim specific force)


def servo_block(params, options) -> tuple[np.ndarray, np.ndarray]:
    """(A_s 12x12, B_s 12x4) of the four linear servo channels (lead-lag + 2nd order; position
    and rate limits are not modelled). Per channel: z' = pole (c - z); o = ratio c + (1-ratio) z;
    y'' = wn^2 (o - y) - 2 zeta wn y'."""
    a = np.zeros((12, 12))
    b = np.zeros((12, 4))
    for ch in range(4):
        tail = ch == 3
        wn = params.servo_wn_tail if tail else params.servo_wn_cyc
        zeta = params.servo_zeta_tail if tail else params.servo_zeta_cyc
        lead = (not tail) or options.tail_lead_lag
        pole = params.servo_lead_pole
        ratio = pole / params.servo_lead_zero if lead else 1.0
        i = 3 * ch
        if lead:
            a[i, i] = -pole
            b[i, ch] = pole
        wn2 = wn * wn
        a[i + 1, i + 2] = 1.0
        a[i + 2, i + 1] = -wn2
        a[i + 2, i + 2] = -2.0 * zeta * wn
        a[i + 2, i] = wn2 * (1.0 - ratio) if lead else 0.0
        b[i + 2, ch] = wn2 * ratio
    return a, b


def specific_force_rows(a10: np.ndarray, b10: np.ndarray, x_trim: np.ndarray, g: float):
    """(C 3x10, D 3x4) of the body specific-force perturbation (spec §5.3, XC-A): the u v w
    rows of the continuous model plus the kinematic terms, about a trim with p = q = r = 0."""
    u0, v0, w0, phi0, th0 = x_trim[:5]
    c = a10[0:3].copy()
    d = b10[0:3].copy()
    ip, iq, ir, iphi, ith = 5, 6, 7, 3, 4
    c[0, iq] += w0
    c[0, ir] -= v0
    c[0, ith] += g * np.cos(th0)
    c[1, ip] -= w0
    c[1, ir] += u0
    c[1, iphi] -= g * np.cos(th0) * np.cos(phi0)
    c[1, ith] += g * np.sin(th0) * np.sin(phi0)
    c[2, ip] += v0
    c[2, iq] -= u0
    c[2, iphi] += g * np.cos(th0) * np.sin(phi0)
    c[2, ith] += g * np.sin(th0) * np.cos(phi0)
    return c, d


def continuous_model(design_model, speed_m_s: float) -> ContinuousModel:
    """The XC-A8S model at one speed from a design model (``trim_at``/``linear_at``, see
    :class:`autopilot.control.design.DesignModel`; ``params``/``options`` attributes give the
    servos and g, the nominal X-Cell ones when absent)."""
    from sitl.model.options import PHYSICAL
    from sitl.model.params import XCELL_60

    params = getattr(design_model, "params", XCELL_60)
    options = getattr(design_model, "options", PHYSICAL)
    x0_11, d0 = design_model.trim_at(speed_m_s)
    a11, b11 = design_model.linear_at(speed_m_s)
    idx = list(DESIGN_INDEX)
    a10 = np.asarray(a11)[np.ix_(idx, idx)]
    b10 = np.asarray(b11)[idx, :4]
    x_trim = np.asarray(x0_11, dtype=float)[idx]
    a_s, b_s = servo_block(params, options)
    # the servo positions (y, index 3 ch + 1) are the blade pitches the body model takes
    c_pos = np.zeros((4, 12))
    for ch in range(4):
        c_pos[ch, 3 * ch + 1] = 1.0
    a = np.zeros((N_X, N_X))
    a[:10, :10] = a10
    a[:10, 10:] = b10 @ c_pos
    a[10:, 10:] = a_s
    b = np.zeros((N_X, 4))
    b[10:] = b_s
    cf, df = specific_force_rows(a10, b10, x_trim, params.g)
    c1 = np.zeros((N_Y, N_X))
    c1[0, 5] = c1[1, 6] = c1[2, 7] = 1.0  # p q r
    c1[3:6, :10] = cf
    c1[3:6, 10:] = df @ c_pos
    c1[6, 3] = c1[7, 4] = 1.0  # phi theta
    c1[8, 0] = c1[9, 1] = c1[10, 2] = 1.0  # u v w
    d1 = np.zeros((N_Y, 4))
    c2 = np.zeros((2, N_X))
    c2[0, I_A1] = c2[1, I_B1] = 1.0
    g = params.g
    u0, v0, w0, phi0, th0 = x_trim[:5]
    f_trim = (g * np.sin(th0), -g * np.cos(th0) * np.sin(phi0), -g * np.cos(th0) * np.cos(phi0))
    y_trim = np.array([0.0, 0.0, 0.0, *f_trim, phi0, th0, u0, v0, w0])
    return ContinuousModel(float(speed_m_s), a, b, c1, d1, c2, x_trim, np.asarray(d0, dtype=float)[:4], y_trim)


def zoh(a: np.ndarray, b: np.ndarray, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Zero-order-hold discretisation (A_d, B_d) by the block matrix exponential."""
    n, m = b.shape
    blk = np.zeros((n + m, n + m))
    blk[:n, :n] = a
    blk[:n, n:] = b
    e = expm(blk * dt_s)
    return e[:n, :n], e[:n, n:]
