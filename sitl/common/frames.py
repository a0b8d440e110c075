"""Rotations between the NED (north-east-down) frame and body axes (x fwd, y stbd, z down).

Euler angles are 3-2-1 (yaw psi, pitch theta, roll phi); quaternions are [w, x, y, z],
scalar first, in the MAVLink convention: q rotates body vectors into NED.
"""

from __future__ import annotations

import math


def euler_to_quaternion(phi_rad: float, theta_rad: float, psi_rad: float) -> tuple[float, float, float, float]:
    """Quaternion [w, x, y, z] (body -> NED, MAVLink/HIL_STATE_QUATERNION order) from 3-2-1 Euler angles."""
    cr, sr = math.cos(0.5 * phi_rad), math.sin(0.5 * phi_rad)
    cp, sp = math.cos(0.5 * theta_rad), math.sin(0.5 * theta_rad)
    cy, sy = math.cos(0.5 * psi_rad), math.sin(0.5 * psi_rad)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


def quaternion_to_euler(q: tuple[float, float, float, float]) -> tuple[float, float, float]:
    """3-2-1 Euler angles (phi, theta, psi) in rad from a quaternion [w, x, y, z] (body -> NED)."""
    w, x, y, z = q
    phi = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    s = max(-1.0, min(1.0, 2.0 * (w * y - z * x)))
    theta = math.asin(s)
    psi = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return phi, theta, psi


def dcm_ned_to_body(phi_rad: float, theta_rad: float, psi_rad: float) -> tuple[tuple[float, ...], ...]:
    """L_BI (spec §4.2): rows map an NED vector to body axes, v_body = L_BI @ v_ned."""
    sf, cf = math.sin(phi_rad), math.cos(phi_rad)
    st, ct = math.sin(theta_rad), math.cos(theta_rad)
    sp, cp = math.sin(psi_rad), math.cos(psi_rad)
    return (
        (ct * cp, ct * sp, -st),
        (sf * st * cp - cf * sp, sf * st * sp + cf * cp, sf * ct),
        (cf * st * cp + sf * sp, cf * st * sp - sf * cp, cf * ct),
    )


def ned_to_body(
    v_ned: tuple[float, float, float], phi_rad: float, theta_rad: float, psi_rad: float
) -> tuple[float, float, float]:
    """Rotate an NED vector into body axes."""
    m = dcm_ned_to_body(phi_rad, theta_rad, psi_rad)
    return tuple(m[i][0] * v_ned[0] + m[i][1] * v_ned[1] + m[i][2] * v_ned[2] for i in range(3))  # type: ignore[return-value]


def body_to_ned(
    v_body: tuple[float, float, float], phi_rad: float, theta_rad: float, psi_rad: float
) -> tuple[float, float, float]:
    """Rotate a body-axis vector into NED (L_BI transposed)."""
    m = dcm_ned_to_body(phi_rad, theta_rad, psi_rad)
    return tuple(m[0][i] * v_body[0] + m[1][i] * v_body[1] + m[2][i] * v_body[2] for i in range(3))  # type: ignore[return-value]
