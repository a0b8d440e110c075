"""Physical faults the model knows about (the SITL schedules them; the autopilot must discover them).

All of them change model constants, so a model is rebuilt when they change (cheap, rare).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field


@dataclass(frozen=True)
class ActuatorFault:
    """Fault on one servo channel. ``stuck_rad`` is NaN unless the servo is stuck there."""

    effectiveness: float = 1.0
    bias_rad: float = 0.0
    stuck_rad: float = math.nan
    rate_limit_rad_s: float = math.nan  # NaN: the nominal limit


@dataclass(frozen=True)
class PhysicsFaults:
    """Faults that change the airframe physics.

    ``actuators`` is indexed lon, lat, col, ped. ``payload_kg`` at ``payload_pos_body_m`` (body
    axes from the nominal c.g.) adds mass, shifts the c.g. and adds inertia (point mass);
    ``cg_offset_body_m`` shifts the c.g. without mass change.
    """

    actuators: tuple[ActuatorFault, ActuatorFault, ActuatorFault, ActuatorFault] = field(
        default_factory=lambda: (ActuatorFault(),) * 4
    )
    engine_power_factor: float = 1.0
    tail_rotor_factor: float = 1.0
    payload_kg: float = 0.0
    payload_pos_body_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    cg_offset_body_m: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def mass_properties(self, m: float, Ixx: float, Iyy: float, Izz: float):
        """(mass, (Ixx, Iyy, Izz), cg offset (x, y, z)) after payload and c.g. shift."""
        mp = self.payload_kg
        px, py, pz = self.payload_pos_body_m
        mt = m + mp
        cx = mp * px / mt + self.cg_offset_body_m[0]
        cy = mp * py / mt + self.cg_offset_body_m[1]
        cz = mp * pz / mt + self.cg_offset_body_m[2]
        # parallel axis: airframe about the new c.g. plus the point payload about it
        dx0, dy0, dz0 = -cx, -cy, -cz  # old c.g. relative to new
        dx1, dy1, dz1 = px - cx, py - cy, pz - cz
        Ixx_t = Ixx + m * (dy0 * dy0 + dz0 * dz0) + mp * (dy1 * dy1 + dz1 * dz1)
        Iyy_t = Iyy + m * (dx0 * dx0 + dz0 * dz0) + mp * (dx1 * dx1 + dz1 * dz1)
        Izz_t = Izz + m * (dx0 * dx0 + dy0 * dy0) + mp * (dx1 * dx1 + dy1 * dy1)
        return mt, (Ixx_t, Iyy_t, Izz_t), (cx, cy, cz)


NO_FAULTS = PhysicsFaults()
