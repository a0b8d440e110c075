"""Signals and derivatives of the online identification (spec §1.2-§1.4), one source of truth.

Inputs (15, spec §1.2 / Appendix C order), body axes, SI units:

==========  =====================================================  =====
u v w       body-axis velocity of the c.g.                          m/s
p q r       body-axis angular rates                                 rad/s
phi theta   roll and pitch Euler angles (3-2-1)                     rad
a1 b1       tip-path-plane flapping (a1 > 0 aft, b1 > 0 starboard)  rad
delta_lon   longitudinal cyclic blade pitch                         rad
delta_lat   lateral cyclic blade pitch                              rad
delta_col   collective blade pitch                                  rad
delta_ped   tail-rotor (pedal) blade pitch                          rad
delta_t     throttle (0..1)                                         --
==========  =====================================================  =====

The controls are the applied blade pitches the design model's linearisation uses (Appendix A
inputs). Outputs (8): the time derivatives u_dot v_dot w_dot (m/s^2, the thesis' a_x a_y a_z),
p_dot q_dot r_dot (rad/s^2), a1_dot b1_dot (rad/s); one RBF network per output.
"""

from __future__ import annotations

from dataclasses import dataclass

INPUT_NAMES: tuple[str, ...] = (
    "u", "v", "w", "p", "q", "r", "phi", "theta", "a1", "b1",
    "delta_lon", "delta_lat", "delta_col", "delta_ped", "delta_t",
)
OUTPUT_NAMES: tuple[str, ...] = ("u_dot", "v_dot", "w_dot", "p_dot", "q_dot", "r_dot", "a1_dot", "b1_dot")
CONTROL_NAMES: tuple[str, ...] = INPUT_NAMES[10:]

INPUT_INDEX = {n: i for i, n in enumerate(INPUT_NAMES)}
OUTPUT_INDEX = {n: i for i, n in enumerate(OUTPUT_NAMES)}

#: row of each output in the thesis' 11-state model (u v w phi theta psi p q r a1 b1)
LINEAR_STATE_NAMES: tuple[str, ...] = ("u", "v", "w", "phi", "theta", "psi", "p", "q", "r", "a1", "b1")
LINEAR_INPUT_NAMES: tuple[str, ...] = ("delta_lon", "delta_lat", "delta_col", "delta_ped", "delta_t")
OUTPUT_ROW = {"u_dot": 0, "v_dot": 1, "w_dot": 2, "p_dot": 6, "q_dot": 7, "r_dot": 8, "a1_dot": 9, "b1_dot": 10}

#: plausibility bounds per input (|value| above is a saturated / broken sensor sample)
INPUT_LIMITS: tuple[float, ...] = (60.0, 60.0, 60.0, 20.0, 20.0, 20.0, 3.2, 1.6, 0.6, 0.6,
                                   1.0, 1.0, 1.0, 1.0, 1.5)
#: per-input floor of the std used to normalise a window (input normalisation never amplifies
#: a barely excited input above what this much variation would give): m/s, rad/s, rad, rad, rad, -
INPUT_STD_FLOORS: tuple[float, ...] = (1e-3, 1e-3, 1e-3, 1e-3, 1e-3, 1e-3, 1e-4, 1e-4, 1e-5, 1e-5,
                                       1e-5, 1e-5, 1e-5, 1e-5, 1e-5)
#: plausibility bounds per output
OUTPUT_LIMITS: tuple[float, ...] = (200.0, 200.0, 200.0, 500.0, 500.0, 500.0, 50.0, 50.0)


@dataclass(frozen=True)
class DerivativeSpec:
    """One stability or control derivative d(output)/d(regressor) of spec §1.4.

    ``matrix``/``row``/``col``: its element in the thesis' 11-state A (states u v w phi theta psi
    p q r a1 b1) or B (inputs delta_lon delta_lat delta_col delta_ped delta_t), 0-based.
    ``excitation``: the control whose 3211 excites it (spec §1.7); ``conditions``: the flight
    conditions whose tables report it.
    """

    name: str
    mavlink: str
    output: str
    regressor: str
    excitation: str
    units: str
    matrix: str
    row: int
    col: int
    description: str
    conditions: tuple[str, ...] = ("hover", "fwd10", "fwd20")


def _d(name, mav, out, reg, exc, units, matrix, col, desc, conditions=("hover", "fwd10", "fwd20")):
    return DerivativeSpec(name, mav, out, reg, exc, units, matrix, OUTPUT_ROW[out], col, desc, conditions)


DERIVATIVES: tuple[DerivativeSpec, ...] = (
    _d("X_u", "Xu", "u_dot", "u", "delta_lon", "1/s", "A", 0, "speed damping"),
    _d("X_th", "Xth", "u_dot", "theta", "delta_lon", "m/s^2/rad", "A", 4, "gravity/pitch"),
    _d("X_a1", "Xa1", "u_dot", "a1", "delta_lon", "m/s^2/rad", "A", 9, "rotor force"),
    _d("Y_v", "Yv", "v_dot", "v", "delta_lat", "1/s", "A", 1, "speed damping"),
    _d("Y_phi", "Yphi", "v_dot", "phi", "delta_lat", "m/s^2/rad", "A", 3, "gravity/roll"),
    _d("Y_b1", "Yb1", "v_dot", "b1", "delta_lat", "m/s^2/rad", "A", 10, "rotor force"),
    _d("Z_w", "Zw", "w_dot", "w", "delta_col", "1/s", "A", 2, "heave damping"),
    _d("Z_col", "Zcol", "w_dot", "delta_col", "delta_col", "m/s^2/rad", "B", 2, "collective sensitivity"),
    _d("L_v", "Lv", "p_dot", "v", "delta_lat", "rad/(m s)", "A", 1, "roll speed derivative"),
    _d("L_b1", "Lb1", "p_dot", "b1", "delta_lat", "1/s^2", "A", 10, "roll flapping spring"),
    _d("M_a1", "Ma1", "q_dot", "a1", "delta_lon", "1/s^2", "A", 9, "pitch flapping spring"),
    _d("M_col", "Mcol", "q_dot", "delta_col", "delta_col", "1/s^2", "B", 2, "collective-to-pitch",
       ("fwd20",)),
    _d("N_r", "Nr", "r_dot", "r", "delta_ped", "1/s", "A", 8, "yaw damping"),
    _d("N_dr", "Ndr", "r_dot", "delta_ped", "delta_ped", "1/s^2", "B", 3, "pedal sensitivity"),
    _d("N_t", "Nt", "r_dot", "delta_t", "delta_t", "rad/s^2", "B", 4, "throttle/torque yaw"),
    _d("A_a1", "Aa1", "a1_dot", "a1", "delta_lon", "1/s", "A", 9, "-1/tau_e, longitudinal"),
    _d("A_lon", "Alon", "a1_dot", "delta_lon", "delta_lon", "1/s", "B", 0, "lon cyclic-to-flap"),
    _d("B_b1", "Bb1", "b1_dot", "b1", "delta_lat", "1/s", "A", 10, "-1/tau_e, lateral"),
    _d("B_lat", "Blat", "b1_dot", "delta_lat", "delta_lat", "1/s", "B", 1, "lat cyclic-to-flap"),
)
DERIVATIVE_BY_NAME = {d.name: d for d in DERIVATIVES}
