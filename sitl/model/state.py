"""Index layout of the X-Cell state vector (one source of truth).

The first 17 entries follow the thesis' full nonlinear state order (spec §2.2); the first 9
(plus a1, b1) are the thesis' 11-state linear model. Units and frames:

====  ==========  ======================================================  =========
idx   name        meaning                                                  unit
====  ==========  ======================================================  =========
0-2   u v w       body-axis velocity of the c.g. (x fwd, y stbd, z down)   m/s
3-5   phi theta   Euler angles, 3-2-1 (yaw psi, pitch theta, roll phi),    rad
      psi         NED -> body
6-8   p q r       body-axis angular rates                                  rad/s
9-11  x_n y_e z_d NED position of the c.g. relative to the origin          m
12-13 a1 b1       tip-path-plane flapping: a1>0 aft, b1>0 to starboard     rad
14    omega       main-rotor speed                                         rad/s
15    omega_i     governor integrator state (integral of Omega_c-Omega)    rad
16    r_i         yaw-gyro integrator state (integral of r)                rad
17-28 servos      per channel lon, lat, col, ped: lead-lag state z,        rad,
                  servo position y, servo rate y_dot                        rad/s
====  ==========  ======================================================  =========

Attitude is Euler angles, as in the thesis: exact for the model's equations and the
linearisation, singular at theta = +-90 deg (the kinematics clamp cos(theta) away from 0).
The SITL never flies aerobatics through that point; a crash that passes it is detected by the
ground/rollover logic long before.
"""

from __future__ import annotations

U, V, W = 0, 1, 2
PHI, THETA, PSI = 3, 4, 5
P, Q, R = 6, 7, 8
XN, YE, ZD = 9, 10, 11
A1, B1 = 12, 13
OMEGA, OMEGA_I, R_I = 14, 15, 16

#: servo channel order (also the first four model inputs)
SERVO_CHANNELS = ("lon", "lat", "col", "ped")
SERVO0 = 17
#: per channel: lead-lag state, position, rate
SERVO_STRIDE = 3
N_STATES = SERVO0 + SERVO_STRIDE * len(SERVO_CHANNELS)  # 29

#: names for logs and reports, in index order
STATE_NAMES = (
    "u", "v", "w", "phi", "theta", "psi", "p", "q", "r", "x_n", "y_e", "z_d",
    "a1", "b1", "omega", "omega_i", "r_i",
) + tuple(f"{ch}_{k}" for ch in SERVO_CHANNELS for k in ("z", "pos", "rate"))

#: the thesis' 11-state linear model: u v w phi theta psi p q r a1 b1
LINEAR_STATES = (U, V, W, PHI, THETA, PSI, P, Q, R, A1, B1)
LINEAR_STATE_NAMES = tuple(STATE_NAMES[i] for i in LINEAR_STATES)

#: model inputs, in order. With servos in the loop these are servo commands (rad) and the
#: engine command; with actuators bypassed they are the blade pitches themselves.
INPUT_NAMES = ("delta_lon", "delta_lat", "delta_col", "delta_r", "delta_t")
LON, LAT, COL, PED, THR = 0, 1, 2, 3, 4


def servo_index(channel: int, k: int) -> int:
    """Index of servo state k (0 lead-lag, 1 position, 2 rate) of channel 0..3."""
    return SERVO0 + SERVO_STRIDE * channel + k
