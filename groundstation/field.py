"""The 3-D local potential ("pseudo-force") field of spec §4.3-4.4, for a whole fleet at once.

Every term is computed for all N vehicles from one snapshot of positions (NED m, fleet frame),
vectorised over the (N, N) vehicle pairs and the (N, M) vehicle-obstacle pairs:

    F_vl   = K_vl (p_i0 - p_i)                                            (6.2-6.3)
    F_ij   = sum_j K_ij ((p_j - p_i) - (p_j0 - p_i0))                    (6.4-6.7, per-pair sum)
    F_ca   = sum_j (K_ca/(|d| + eps) - K_ca/(r_i + eps)) d/|d|,  d = p_i - p_j, |d| < r_i   (6.8)
    F_oa   = sum_k (K_oa/(|d| + eps) - K_oa/(r_i + eps)) d/|d|,  d = p_i - p_k, |d| < r_i
    F*     = F_vl + F_ij + F_ca + F_oa (+ an extra term, e.g. an escape)                   (6.9)
    F      = F* if |F*| < cap_i else cap_i F*/|F*|,  cap_i = F_max + K_v |v_i|   (6.10-6.11)

with r_i = r_sav + K_sav |v_i| (the optional speed-dependent radius, P(39)); the result is
the offset added to the vehicle position, p_i,r = p_i + F_i (6.12).

With ``sav_speed = "closing"`` the radius of each pair is r_sav + K_sav max(0, closing speed -
sav_deadband) instead, the closing speed being -(v_i - v_j) . d/|d| (for an obstacle point
v_j = 0; the deadband, default 0.5 m/s, keeps velocity-estimate noise from pulsing the
repulsion between neighbours that hold their formation): the
sphere grows only toward what the vehicle approaches, so a formation moving as a whole (zero
relative speed) keeps its neighbours at exactly r_sav and its zero field, while two vehicles
closing fast start to repel earlier (the stopping distance grows with speed).

**Head-on term** (gs-fix, ``k_tan``, default 1; 0 = the source): a symmetric head-on pair's
repulsion is exactly along the line between them, so with real vehicle lag they either stall
face to face or run through each other (SITL: 0.59-0.99 m truth). F_ca gets, for every pair
within its radius, the horizontal part

    k_tan |F_pair| max(0, g_i . u_ij) right(u_ij),   u_ij = horizontal unit p_j - p_i,
                                                   g_i = horizontal unit p_i0 - p_i (0 within f_min)

(right(): the direction 90 deg clockwise seen from above, north -> east): a vehicle whose slot
lies beyond another vehicle veers to its right, both of a head-on pair do, so they pass each
other like ships (port to port), the same sense as the roundabout escape in ``minima.py``.
A vehicle in its slot, or moving away from the other, gets none, so formations keep their
zero field. Together with the default closing-speed radius (k_sav = 3 s) it held a SITL
head-on swap 5.2 m apart (k_sav = 2) where the source's field let them pass at 0.99 m.

Decisions:

* eps enters both repulsion terms (continuous at r_i, finite at 0; see ``params.py``).
* Two vehicles (or a vehicle and an obstacle point) at the same position: the repulsion
  direction is deterministic: +north for the higher index against the lower (and -north for
  the lower), straight up for an obstacle point.
* With ``f_vl_max_m > 0`` the VL attraction alone is limited to that length (AMBIG-20).
* The clamp applies to the full sum, including F_oa and the extra term ((6.10)'s omission of
  F_oa is a typo).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from groundstation.params import FieldParams

_TINY_M = 1e-9
_UP_NED = np.array([0.0, 0.0, -1.0])


@dataclass(frozen=True)
class FieldResult:
    """The field of N vehicles, every array in NED metres with one row per vehicle."""

    f_vl: np.ndarray  # (N, 3) virtual-leader attraction
    f_ij: np.ndarray  # (N, 3) inter-vehicle formation keeping
    f_ca: np.ndarray  # (N, 3) collision avoidance (vehicles)
    f_oa: np.ndarray  # (N, 3) obstacle avoidance (obstacle points)
    f_extra: np.ndarray  # (N, 3) extra term added before the clamp (escape), zeros if none
    f_raw: np.ndarray  # (N, 3) the sum before the clamp
    f: np.ndarray  # (N, 3) the clamped total (the offset p_r - p)
    clamped: np.ndarray  # (N,) bool: the clamp acted
    cap_m: np.ndarray  # (N,) the cap used (m)
    r_sav_m: np.ndarray  # (N,) the safety radius from the own speed (m) (the pairs' radii with "closing")


def repulsion_magnitude(d_m: np.ndarray | float, k: float, r_m: np.ndarray | float, eps_m: float) -> np.ndarray:
    """|F| of one repulsive pair at distance d (m): K/(d + eps) - K/(r + eps) inside r, else 0."""
    d = np.asarray(d_m, dtype=float)
    r = np.asarray(r_m, dtype=float)
    mag = k / (d + eps_m) - k / (r + eps_m)
    return np.where(d < r, mag, 0.0)


def clamp(f_ned_m: np.ndarray, cap_m: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
    """(6.10): scale every row of f whose length reaches cap down to cap, direction kept."""
    f = np.atleast_2d(np.asarray(f_ned_m, dtype=float))
    cap = np.broadcast_to(np.asarray(cap_m, dtype=float), (f.shape[0],))
    norm = np.linalg.norm(f, axis=1)
    over = norm >= cap
    scale = np.ones_like(norm)
    np.divide(cap, norm, out=scale, where=over & (norm > 0.0))
    return f * scale[:, None], over & (norm > 0.0)


def compute_field(
    pos_ned_m: np.ndarray,
    slots_ned_m: np.ndarray,
    params: FieldParams,
    obstacles_ned_m: np.ndarray | None = None,
    vel_ned_m_s: np.ndarray | None = None,
    extra_ned_m: np.ndarray | None = None,
) -> FieldResult:
    """The field of every vehicle (§4.3-4.4) from one snapshot.

    pos_ned_m, slots_ned_m: (N, 3) vehicle positions and their slot positions p_i0, NED m.
    obstacles_ned_m: (M, 3) obstacle points, NED m (None or empty: no obstacle).
    vel_ned_m_s: (N, 3) vehicle velocities, used only by k_v and k_sav (None: zero).
    extra_ned_m: (N, 3) a term added to the sum before the clamp (None: zero).
    """
    p = np.asarray(pos_ned_m, dtype=float).reshape(-1, 3)
    s = np.asarray(slots_ned_m, dtype=float).reshape(-1, 3)
    n = p.shape[0]
    if s.shape[0] != n:
        raise ValueError(f"{n} positions but {s.shape[0]} slots")
    v = np.zeros((n, 3)) if vel_ned_m_s is None else np.asarray(vel_ned_m_s, dtype=float).reshape(n, 3)
    speed = np.linalg.norm(v, axis=1)
    r_i = params.r_sav_m + params.k_sav_s * speed
    cap = params.f_max_m + params.k_v_s * speed
    closing = params.k_sav_s > 0.0 and params.sav_speed == "closing"

    err = s - p  # p_i0 - p_i
    f_vl = params.k_vl * err
    if params.f_vl_max_m > 0.0:
        f_vl, _ = clamp(f_vl, params.f_vl_max_m)
    # sum_j ((p_j - p_j0) - (p_i - p_i0)) = sum_j e_j - n e_i with e = p - p0 (the j = i term is 0)
    e = -err
    f_ij = params.k_ij * (e.sum(axis=0)[None, :] - n * e)

    f_ca = np.zeros((n, 3))
    if n > 1:
        d = p[:, None, :] - p[None, :, :]  # d[i, j] = p_i - p_j
        dist = np.linalg.norm(d, axis=2)
        np.fill_diagonal(dist, np.inf)
        r_pair = _closing_radius(d, dist, v[:, None, :] - v[None, :, :], params) if closing else r_i[:, None]
        f_ca = _repulsion_sum(d, dist, params.k_ca, r_pair, params.eps_m, _vehicle_tie_direction(n))
        if params.k_tan > 0.0:
            f_ca = f_ca + _head_on_tangent(d, dist, err, params.k_ca, r_pair, params)

    f_oa = np.zeros((n, 3))
    if obstacles_ned_m is not None and len(obstacles_ned_m):
        q = np.asarray(obstacles_ned_m, dtype=float).reshape(-1, 3)
        d = p[:, None, :] - q[None, :, :]
        dist = np.linalg.norm(d, axis=2)
        r_pair = _closing_radius(d, dist, v[:, None, :], params) if closing else r_i[:, None]
        f_oa = _repulsion_sum(d, dist, params.k_oa, r_pair, params.eps_m, _UP_NED)

    f_extra = np.zeros((n, 3)) if extra_ned_m is None else np.asarray(extra_ned_m, dtype=float).reshape(n, 3)
    f_raw = f_vl + f_ij + f_ca + f_oa + f_extra
    f, clamped = clamp(f_raw, cap)
    return FieldResult(f_vl=f_vl, f_ij=f_ij, f_ca=f_ca, f_oa=f_oa, f_extra=f_extra, f_raw=f_raw, f=f,
                       clamped=clamped, cap_m=cap, r_sav_m=r_i)


def _closing_radius(d: np.ndarray, dist: np.ndarray, v_rel: np.ndarray, params: FieldParams) -> np.ndarray:
    """r_sav + k_sav * max(0, closing speed - deadband) for every pair; d = p_i - p_k, v_rel = v_i - v_k."""
    closing = -np.einsum("ijk,ijk->ij", d, v_rel) / np.maximum(dist, _TINY_M)
    return params.r_sav_m + params.k_sav_s * np.maximum(closing - params.sav_deadband_m_s, 0.0)


def _head_on_tangent(d: np.ndarray, dist: np.ndarray, err: np.ndarray, k: float, r: np.ndarray,
                     params: FieldParams) -> np.ndarray:
    """(N, 3) right-hand (horizontal) part of the vehicle repulsion, see the module doc.

    For every pair within its radius: k_tan * |repulsion| * max(0, cos(angle between the
    horizontal direction to the own slot and to the other vehicle)) along the right of the
    direction to the other vehicle (north -> east). Zero for a vehicle within f_min of its slot.
    """
    inside = dist < r
    if not inside.any():
        return np.zeros((d.shape[0], 3))
    mag = np.where(inside, k / (dist + params.eps_m) - k / (r + params.eps_m), 0.0)
    to_j = -d[..., :2]  # horizontal p_j - p_i
    hn = np.linalg.norm(to_j, axis=2)
    u = np.where(hn[..., None] > _TINY_M, to_j / np.maximum(hn, _TINY_M)[..., None], 0.0)
    goal = err[:, :2]
    gn = np.linalg.norm(goal, axis=1)
    g = np.where((gn > params.f_min_m)[:, None], goal / np.maximum(gn, _TINY_M)[:, None], 0.0)
    w = np.maximum(np.einsum("ik,ijk->ij", g, u), 0.0)
    right = np.stack([-u[..., 1], u[..., 0]], axis=2)
    t2 = params.k_tan * np.einsum("ij,ijk->ik", mag * w, right)
    return np.concatenate([t2, np.zeros((d.shape[0], 1))], axis=1)


def _repulsion_sum(d: np.ndarray, dist: np.ndarray, k: float, r: np.ndarray, eps_m: float,
                   tie_dir: np.ndarray) -> np.ndarray:
    """sum over axis 1 of magnitude(dist) * unit(d), pairs within r (broadcast to dist) only; tie_dir at dist ~ 0."""
    inside = dist < r
    if not inside.any():
        return np.zeros((d.shape[0], 3))
    mag = np.where(inside, k / (dist + eps_m) - k / (r + eps_m), 0.0)
    tie = dist < _TINY_M
    safe = np.where(tie, 1.0, dist)
    unit = np.where(tie[..., None], tie_dir, d / safe[..., None])
    return np.einsum("ij,ijk->ik", mag, unit)


def _vehicle_tie_direction(n: int) -> np.ndarray:
    """(n, n, 3): +north for i > j, -north for i < j (coincident vehicles push apart)."""
    idx = np.arange(n)
    sign = np.sign(idx[:, None] - idx[None, :]).astype(float)
    out = np.zeros((n, n, 3))
    out[..., 0] = sign
    return out
