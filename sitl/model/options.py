"""Model options: every item of spec §9.2 is a named flag, collected in two profiles.

``THESIS`` reproduces the thesis' Appendix A (its SIMULINK implementation, as reconstructed by
the spec author); ``PHYSICAL`` is the physically consistent model the SITL flies. The choice
behind each flag is the spec ambiguity it names (§9.4).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Literal

RhoMode = Literal["isa", "fixed"]


@dataclass(frozen=True)
class ActuatorLimits:
    """Engineering limits of the blade-pitch servos (AMBIG-20: not from the source).

    Positions in rad of blade pitch, rates in rad/s. ``*_range`` also defines the HIL channel
    mapping: a command of -1 maps to the low end, +1 to the high end.
    """

    lon_range_rad: tuple[float, float] = (-0.2, 0.2)
    lat_range_rad: tuple[float, float] = (-0.2, 0.2)
    col_range_rad: tuple[float, float] = (-0.1, 0.25)
    ped_range_rad: tuple[float, float] = (-0.5, 0.5)
    #: servo slew limit (S9402 ~0.1 s/60 deg at the horn; ~4 rad/s of blade pitch assumed)
    rate_cyc_rad_s: float = 4.0
    rate_tail_rad_s: float = 8.0

    def ranges(self) -> tuple[tuple[float, float], ...]:
        return (self.lon_range_rad, self.lat_range_rad, self.col_range_rad, self.ped_range_rad)


@dataclass(frozen=True)
class ModelOptions:
    """Flags of spec §9.2 plus implementation choices. See module docstring."""

    name: str = "physical"
    #: air density: ISA at the vehicle altitude, or the fixed value (AMBIG-3)
    rho_mode: RhoMode = "isa"
    rho_fixed: float = 1.2192
    #: sign s_v of the lateral flapping side-velocity term, (2.39), AMBIG-7
    s_v: float = 1.0
    #: fuselage induced velocity: "inflow" = lambda0*Omega*R, "momentum" = sqrt(T/(2 rho A))
    fuselage_vimr: Literal["inflow", "momentum"] = "inflow"
    #: X/Y fuselage: "flat_plate" (2.52)-(2.53); "thesis_switch": +1/2 rho S V_imr u below V_imr
    fuselage_xy: Literal["flat_plate", "thesis_switch"] = "flat_plate"
    #: Z fuselage: "download" (w_a - V_imr), "printed" (w_a + V_imr, AMBIG-8) or "none"
    fuselage_z: Literal["download", "printed", "none"] = "download"
    #: sign of V_imr inside V_inf of the X/Y fuselage terms (+1 printed (2.54), -1 download)
    fuselage_vinf_sign: float = -1.0
    #: wake factor K_lambda (AMBIG-9): "gavrilets" (1.5 when immersed) or "off" (always 0)
    k_lambda: Literal["gavrilets", "off"] = "gavrilets"
    #: sign of the horizontal stabiliser lift (AMBIG-11)
    s_ht: float = -1.0
    #: sign of the tail-rotor thrust (AMBIG-12); -1: delta_r > 0 yaws the nose right
    s_tr: float = -1.0
    #: "dynamic": Omega is a state with engine, governor (2.48); "fixed": Omega = Omega_nom
    rotor_speed: Literal["dynamic", "fixed"] = "dynamic"
    #: governor in the loop: input 5 is the rotor-speed setpoint fraction (0 = engine off);
    #: without it input 5 is the throttle delta_t (0..1) itself
    governor: bool = True
    #: main-rotor C_T limit (AMBIG-5): "table" (CT_max_mr), "weight" (2.5 m g) or "none"
    ct_max_mode: Literal["table", "weight", "none"] = "table"
    #: tau_e from the live Omega or Omega_nom (AMBIG-23)
    tau_e_live_omega: bool = True
    #: blade-pitch offset added to the tail servo output (AMBIG-13), rad
    pedal_offset_rad: float = 0.0
    #: lead-lag on the tail servo too (AMBIG-23)
    tail_lead_lag: bool = True
    #: yaw-rate gyro gains on r, its integral and r_dot (AMBIG-14); all zero = no gyro
    gyro_kp: float = 0.0
    gyro_ki: float = 0.0
    gyro_kd: float = 0.0
    #: rotor speed below which the rotors produce no aerodynamic load (rad/s)
    omega_aero_min: float = 5.0
    #: engine torque = P / max(Omega, fraction * Omega_nom): finite torque (15 N m) at low rpm
    engine_min_omega_fraction: float = 0.8
    #: rotor speed derivative: sign of the body yaw acceleration term in (2.48).
    #: -1: the rotor keeps its inertial speed when the fuselage yaws (our physical choice;
    #: the OCR prints +r_dot but drops minus signs); +1: as printed.
    omega_rdot_sign: float = -1.0
    limits: ActuatorLimits = ActuatorLimits()

    def but(self, **changes) -> ModelOptions:
        """A copy with some flags changed."""
        return replace(self, **changes)


PHYSICAL = ModelOptions()

THESIS = ModelOptions(
    name="thesis",
    rho_mode="fixed",
    s_v=-1.0,
    fuselage_vimr="momentum",
    fuselage_xy="thesis_switch",
    fuselage_z="none",
    fuselage_vinf_sign=1.0,
    k_lambda="off",
    s_ht=1.0,
    s_tr=1.0,
    rotor_speed="fixed",
    governor=False,
    ct_max_mode="table",
    pedal_offset_rad=0.0,
    omega_rdot_sign=1.0,
)

PROFILES = {"physical": PHYSICAL, "thesis": THESIS}


def profile(name: str) -> ModelOptions:
    """The named profile, ``physical`` or ``thesis``."""
    try:
        return PROFILES[name]
    except KeyError:
        raise ValueError(f"unknown model profile {name!r}; choose one of {sorted(PROFILES)}") from None
