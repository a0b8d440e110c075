"""Guidance: position and leg targets to velocity and yaw references (pure functions).

* :func:`sqrt_speed` -- the speed that stops exactly at a target with deceleration a and a
  linear (gain kp) region near it, capped at v_max (ArduPilot-style "sqrt controller").
* :class:`LegGuidance` -- follow the straight line from a leg's start to its target: along-track
  speed from :func:`sqrt_speed`, cross-track correction, climb/descent limits, and a command
  slewed at the acceleration limit so a leg never asks for a velocity step.
* :func:`yaw_toward` -- heading reference that turns at a limited rate.

Frames: NED metres and m/s; yaw in rad from north, clockwise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


def sqrt_speed(distance_m: float, v_max: float, accel: float, kp: float) -> float:
    """Speed (m/s, >= 0) at ``distance_m`` from a stop point."""
    if distance_m <= 0.0:
        return 0.0
    linear_limit = accel / (kp * kp)
    if distance_m <= linear_limit:
        v = kp * distance_m
    else:
        v = math.sqrt(2.0 * accel * (distance_m - 0.5 * linear_limit))
    return min(v, v_max)


def wrap_pi(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def yaw_toward(current_ref: float, desired: float, max_rate: float, dt: float) -> float:
    """Move the yaw reference toward ``desired`` by at most ``max_rate * dt`` (rad)."""
    err = wrap_pi(desired - current_ref)
    step = max_rate * dt
    if err > step:
        err = step
    elif err < -step:
        err = -step
    return wrap_pi(current_ref + err)


@dataclass
class GuidanceLimits:
    """Speeds in m/s, acceleration in m/s^2 (ArduPilot WPNAV_* equivalents, SI units)."""

    speed: float = 10.0
    speed_up: float = 2.5
    speed_down: float = 1.5
    accel: float = 2.5
    accel_z: float = 1.5
    kp_xy: float = 1.0
    kp_z: float = 1.0
    k_cross: float = 0.8


class LegGuidance:
    """Velocity reference along the line ``start`` -> ``target`` (see module docstring)."""

    def __init__(self, limits: GuidanceLimits | None = None) -> None:
        self.limits = limits or GuidanceLimits()
        self.start = (0.0, 0.0, 0.0)
        self.target = (0.0, 0.0, 0.0)
        self.v_cmd = [0.0, 0.0, 0.0]
        self.cross_track_m = 0.0
        self.distance_m = 0.0

    def set_leg(self, start_ned, target_ned, current_vel_ned=None) -> None:
        self.start = tuple(start_ned)
        self.target = tuple(target_ned)
        if current_vel_ned is not None:
            self.v_cmd = list(current_vel_ned)

    def hold(self, point_ned, current_vel_ned=None) -> None:
        """Hold ``point_ned``: a leg of zero length."""
        self.set_leg(point_ned, point_ned, current_vel_ned)

    def update(self, pos_ned, dt: float, speed_override: float | None = None) -> tuple[float, float, float]:
        """Velocity reference (NED, m/s) at ``pos_ned``."""
        lim = self.limits
        v_max = lim.speed if speed_override is None else speed_override
        sn, se, sd = self.start
        tn, te, td = self.target
        ln, le = tn - sn, te - se
        leg = math.hypot(ln, le)
        pn, pe, pd = pos_ned
        if leg > 0.5:
            un, ue = ln / leg, le / leg
            along = (pn - sn) * un + (pe - se) * ue
            remaining = leg - along
            cross = -(pn - sn) * ue + (pe - se) * un  # positive right of track
            v_along = sqrt_speed(remaining, v_max, lim.accel, lim.kp_xy) if remaining > 0 else \
                -sqrt_speed(-remaining, v_max, lim.accel, lim.kp_xy)
            v_cross = -lim.k_cross * cross
            vc_lim = max(2.0, 0.5 * v_max)
            v_cross = max(-vc_lim, min(vc_lim, v_cross))
            vn = v_along * un - v_cross * ue
            ve = v_along * ue + v_cross * un
            self.cross_track_m = cross
        else:
            dn, de = tn - pn, te - pe
            d = math.hypot(dn, de)
            s = sqrt_speed(d, v_max, lim.accel, lim.kp_xy)
            vn, ve = (s * dn / d, s * de / d) if d > 1e-6 else (0.0, 0.0)
            self.cross_track_m = 0.0
        dz = td - pd
        vd = sqrt_speed(abs(dz), lim.speed_down if dz > 0 else lim.speed_up, lim.accel_z, lim.kp_z)
        vd = vd if dz > 0 else -vd
        self.distance_m = math.sqrt((tn - pn) ** 2 + (te - pe) ** 2 + dz * dz)
        # slew the command at the acceleration limits
        c = self.v_cmd
        dh = lim.accel * dt
        dv_n, dv_e = vn - c[0], ve - c[1]
        mag = math.hypot(dv_n, dv_e)
        if mag > dh:
            dv_n, dv_e = dv_n * dh / mag, dv_e * dh / mag
        dvz = vd - c[2]
        dzl = lim.accel_z * dt
        dvz = max(-dzl, min(dzl, dvz))
        self.v_cmd = [c[0] + dv_n, c[1] + dv_e, c[2] + dvz]
        return tuple(self.v_cmd)
