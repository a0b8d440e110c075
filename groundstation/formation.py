"""Formation geometry: slot offsets o_i from the virtual leader (VL), spec §4.5 (6.13)-(6.23).

All offsets are in the fleet NED frame, metres (x north, y east, z down), as arrays of shape
(N, 3); row k is slot i = k + 1. Every formation is horizontal (z = 0) and built on the safety
radius r_sav, so neighbours sit exactly r_sav apart and the field is zero at the equilibrium.

* circle (6.14)-(6.16): o_i = r [cos(2 pi i/N), sin(2 pi i/N), 0], r = r_sav / (2 sin(pi/N));
  the VL is the centre. N = 1: the single slot is the VL.
* triangle (6.17)-(6.22) with the corrected m(i) = i - j(l(i) - 1) - 1 (AMBIG-23): vehicle 1
  at the VL (the apex), rows of an equilateral lattice of side r_sav extending in -y.
* line (6.23): o_i = r_sav [i - (N+1)/2, 0, 0]; the VL is the centre of gravity.
* orientation (6.13): p^_i = R(psi_f) (p_i - p_cm) + p_cm, a rotation about the down axis
  through the slots' centroid p_cm. For the circle and the line p_cm is the VL; for the
  triangle it is not, so rotating the triangle moves its slots relative to the VL.

Decisions:

* Only the yaw psi_f of the formation orientation Theta_f is supported (formations stay
  horizontal); psi_f is a NED yaw, clockwise from north seen from above.
* The mission's ``heading_deg`` is the direction the formation's *front* faces (AMBIG-24):
  the line's axis points along it (slot N in front), the circle's slot N sits on it, and the
  triangle's apex (vehicle 1) points along it. The source's un-rotated triangle has its apex
  toward +y (east), so the triangle is rotated by psi_f = heading - 90 deg;
  circle and line by psi_f = heading. ``source_offsets`` returns the un-rotated forms as
  printed (what the §7.2 tests check).
* Slots are assigned by vehicle id: slot i goes to the i-th smallest MAVLink system id.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np

FORMATIONS: tuple[str, ...] = ("circle", "triangle", "line")

#: psi_f - heading for each formation (rad): the rotation that brings the front onto the heading
_FRONT_YAW_RAD = {"circle": 0.0, "line": 0.0, "triangle": -math.pi / 2.0}


def circle_radius_m(n: int, r_sav_m: float) -> float:
    """Radius of the circle formation (6.16) for n vehicles: r_sav / (2 sin(pi/n)); 0 for n = 1."""
    _check_n(n)
    if n == 1:
        return 0.0
    return r_sav_m / (2.0 * math.sin(math.pi / n))


def circle_offsets(n: int, r_sav_m: float) -> np.ndarray:
    """Circle slot offsets (6.14), NED m, shape (n, 3): slot i at angle 2 pi i / n from north."""
    r = circle_radius_m(n, r_sav_m)
    i = np.arange(1, n + 1, dtype=float)
    a = 2.0 * math.pi * i / n
    return np.column_stack([r * np.cos(a), r * np.sin(a), np.zeros(n)])


def triangle_row_source(i: int) -> int:
    """Row l(i) of vehicle i (1-based) by the printed formula (6.17): ceil(-0.5 + sqrt(0.25 + 2 i))."""
    return int(math.ceil(-0.5 + math.sqrt(0.25 + 2.0 * i)))


def triangle_row(i: int) -> int:
    """Row l(i) of vehicle i (1-based), in integers: the smallest k with k (k + 1) / 2 >= i."""
    if i < 1:
        raise ValueError(f"vehicle index must be >= 1, got {i}")
    k = max(1, int(math.isqrt(2 * i)) - 1)
    while k * (k + 1) // 2 < i:
        k += 1
    while k > 1 and (k - 1) * k // 2 >= i:
        k -= 1
    return k


def triangle_position_in_row(i: int) -> int:
    """m(i) = i - j(l(i) - 1) - 1 (the corrected (6.19), AMBIG-23), with j(k) = k (k + 1) / 2."""
    row = triangle_row(i)
    return i - (row - 1) * row // 2 - 1


def triangle_offsets(n: int, r_sav_m: float) -> np.ndarray:
    """Triangle slot offsets (6.22), NED m, shape (n, 3), un-rotated (apex at the VL, rows in -y)."""
    _check_n(n)
    out = np.zeros((n, 3))
    for k in range(n):
        i = k + 1
        row = triangle_row(i)
        m = triangle_position_in_row(i)
        out[k, 0] = r_sav_m * (-(row - 1) / 2.0 + m)
        out[k, 1] = -r_sav_m * math.sqrt(0.75) * (row - 1)
    return out


def line_offsets(n: int, r_sav_m: float) -> np.ndarray:
    """Line slot offsets (6.23), NED m, shape (n, 3): r_sav (i - (n + 1)/2) along north."""
    _check_n(n)
    i = np.arange(1, n + 1, dtype=float)
    return np.column_stack([r_sav_m * (i - (n + 1) / 2.0), np.zeros(n), np.zeros(n)])


def source_offsets(name: str, n: int, r_sav_m: float) -> np.ndarray:
    """The un-rotated offsets of formation ``name`` as printed in the source, NED m, (n, 3)."""
    if name == "circle":
        return circle_offsets(n, r_sav_m)
    if name == "triangle":
        return triangle_offsets(n, r_sav_m)
    if name == "line":
        return line_offsets(n, r_sav_m)
    raise ValueError(f"unknown formation {name!r} (known: {', '.join(FORMATIONS)})")


def yaw_matrix(psi_rad: float) -> np.ndarray:
    """Rotation about the NED down axis by yaw psi (clockwise from north seen from above), 3x3."""
    c, s = math.cos(psi_rad), math.sin(psi_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def rotate_about_centroid(offsets_ned_m: np.ndarray, psi_rad: float) -> np.ndarray:
    """(6.13): rotate slot offsets by yaw psi about their centroid (not about the VL), NED m."""
    o = np.asarray(offsets_ned_m, dtype=float)
    cm = o.mean(axis=0)
    return (o - cm) @ yaw_matrix(psi_rad).T + cm


def formation_yaw_rad(name: str, heading_rad: float) -> float:
    """The rotation psi_f of (6.13) that makes formation ``name`` face ``heading_rad`` (see decisions)."""
    if name not in _FRONT_YAW_RAD:
        raise ValueError(f"unknown formation {name!r} (known: {', '.join(FORMATIONS)})")
    return heading_rad + _FRONT_YAW_RAD[name]


def slot_offsets(name: str, n: int, r_sav_m: float, heading_rad: float = 0.0) -> np.ndarray:
    """Slot offsets of formation ``name`` for n vehicles, facing ``heading_rad``, NED m, (n, 3)."""
    return rotate_about_centroid(source_offsets(name, n, r_sav_m), formation_yaw_rad(name, heading_rad))


def assign_slots(sysids: Iterable[int]) -> dict[int, int]:
    """Slot index (0-based row of the offsets) of every vehicle: by ascending system id."""
    ids = sorted(set(int(s) for s in sysids))
    return {sid: k for k, sid in enumerate(ids)}


def _check_n(n: int) -> None:
    if int(n) != n or n < 1:
        raise ValueError(f"a formation needs n >= 1 vehicles, got {n}")
