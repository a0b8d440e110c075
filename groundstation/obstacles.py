"""Obstacles as sets of points (spec §4.3, thesis §6.1.3): polylines and filled planar polygons.

The field treats every obstacle point like a vehicle, so points must be no farther apart than
r_sav/2 for the repulsion to be complete. A *polyline* (e.g. a power line) is sampled along
its segments; a *polygon* (e.g. a wall) is a planar, filled polygon: its boundary and a grid
over its interior, both at the spacing. Coordinates: fleet NED frame, metres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

POLYLINE = "polyline"
POLYGON = "polygon"
#: largest distance (m, relative to the polygon's size) of a vertex from the polygon's plane
_PLANAR_TOL = 1e-6


@dataclass(frozen=True)
class Obstacle:
    """One obstacle: its vertices and the sampled points the field uses (NED m)."""

    kind: str  # POLYLINE | POLYGON
    vertices_ned_m: np.ndarray  # (K, 3)
    points_ned_m: np.ndarray  # (M, 3) sampled at <= spacing_m
    spacing_m: float
    name: str = ""
    line: int = 0  # line of the [[obstacle]] header in the mission file (0: unknown)


def sample_polyline(vertices_ned_m: np.ndarray, spacing_m: float) -> np.ndarray:
    """Points along the polyline, vertices included, consecutive points <= spacing_m apart, (M, 3)."""
    v = np.asarray(vertices_ned_m, dtype=float).reshape(-1, 3)
    if spacing_m <= 0.0:
        raise ValueError("spacing must be > 0")
    out = [v[:1]]
    for a, b in zip(v[:-1], v[1:]):
        length = float(np.linalg.norm(b - a))
        if length == 0.0:
            continue
        k = max(1, math.ceil(length / spacing_m - 1e-12))
        t = np.arange(1, k + 1, dtype=float)[:, None] / k
        out.append(a + t * (b - a))
    return np.vstack(out)


def polygon_plane(vertices_ned_m: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(centroid, unit normal, in-plane unit u, in-plane unit w) of a planar polygon (Newell normal).

    Raises ValueError for fewer than 3 vertices, zero area, or vertices off a common plane.
    """
    v = np.asarray(vertices_ned_m, dtype=float).reshape(-1, 3)
    if v.shape[0] < 3:
        raise ValueError("a polygon needs at least 3 vertices")
    nxt = np.roll(v, -1, axis=0)
    normal = np.array([np.sum((v[:, 1] - nxt[:, 1]) * (v[:, 2] + nxt[:, 2])),
                       np.sum((v[:, 2] - nxt[:, 2]) * (v[:, 0] + nxt[:, 0])),
                       np.sum((v[:, 0] - nxt[:, 0]) * (v[:, 1] + nxt[:, 1]))])
    area2 = float(np.linalg.norm(normal))
    size = float(np.max(np.linalg.norm(v - v.mean(axis=0), axis=1)))
    if area2 <= 1e-9 * max(size, 1.0) ** 2:
        raise ValueError("the polygon has zero area")
    normal /= area2
    c = v.mean(axis=0)
    off_plane = np.abs((v - c) @ normal)
    if float(off_plane.max()) > _PLANAR_TOL * max(size, 1.0) + 1e-9:
        raise ValueError(f"the polygon is not planar (a vertex is {off_plane.max():.3g} m off its plane)")
    edge = nxt - v
    k = int(np.argmax(np.linalg.norm(edge, axis=1)))
    u = edge[k] / np.linalg.norm(edge[k])
    u = u - (u @ normal) * normal
    u /= np.linalg.norm(u)
    w = np.cross(normal, u)
    return c, normal, u, w


def points_in_polygon_2d(xy: np.ndarray, poly_xy: np.ndarray) -> np.ndarray:
    """Even-odd rule: which rows of xy (P, 2) lie inside the polygon poly_xy (K, 2). (P,) bool."""
    x, y = xy[:, 0][:, None], xy[:, 1][:, None]
    x1, y1 = poly_xy[:, 0][None, :], poly_xy[:, 1][None, :]
    x2, y2 = np.roll(poly_xy[:, 0], -1)[None, :], np.roll(poly_xy[:, 1], -1)[None, :]
    crosses = (y1 > y) != (y2 > y)
    with np.errstate(divide="ignore", invalid="ignore"):
        x_at = x1 + (y - y1) * (x2 - x1) / (y2 - y1)
    hits = crosses & (x < x_at)
    return (np.count_nonzero(hits, axis=1) % 2) == 1


def sample_polygon(vertices_ned_m: np.ndarray, spacing_m: float) -> np.ndarray:
    """Points covering the filled planar polygon: its closed boundary plus an interior grid, (M, 3)."""
    v = np.asarray(vertices_ned_m, dtype=float).reshape(-1, 3)
    c, _normal, u, w = polygon_plane(v)
    boundary = sample_polyline(np.vstack([v, v[:1]]), spacing_m)[:-1]
    poly2 = np.column_stack([(v - c) @ u, (v - c) @ w])
    lo, hi = poly2.min(axis=0), poly2.max(axis=0)
    nu = max(1, math.ceil((hi[0] - lo[0]) / spacing_m))
    nw = max(1, math.ceil((hi[1] - lo[1]) / spacing_m))
    gu = lo[0] + (hi[0] - lo[0]) * np.arange(nu + 1) / nu
    gw = lo[1] + (hi[1] - lo[1]) * np.arange(nw + 1) / nw
    grid = np.array(np.meshgrid(gu, gw, indexing="ij")).reshape(2, -1).T
    inner = grid[points_in_polygon_2d(grid, poly2)]
    inner3 = c + inner[:, :1] * u + inner[:, 1:2] * w
    pts = np.vstack([boundary, inner3])
    # drop interior grid points that duplicate boundary points
    keep = np.ones(len(pts), dtype=bool)
    if len(inner3):
        d = np.linalg.norm(inner3[:, None, :] - boundary[None, :, :], axis=2)
        keep[len(boundary):] = d.min(axis=1) > 1e-6
    return pts[keep]
