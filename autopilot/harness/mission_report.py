"""Judging a flown mission from the SITL truth log (pure functions) and its plots (PNG, Agg).

Frames: the truth log's ``x_n``, ``y_e``, ``z_d`` are NED metres from the SITL home
(``header["metadata"]["home"]`` = lat_deg, lon_deg, alt_m MSL, heading_deg); mission items are
converted to that frame with :class:`sitl.common.geodesy.LocalFrame`.

Cross-track error of a leg: the horizontal distance of the truth track from the straight
segment between two consecutive *reached* navigation items with a location, from the moment
the second became the current item (MISSION_CURRENT) to its MISSION_ITEM_REACHED (so DO_JUMP
loops are judged leg by leg in the order flown, and a loiter's circles are not a leg). The
turn onto a leg after a waypoint is part of it; a leg after a loiter starts where the vehicle
left the circle (as the autopilot flies it), not at the loiter's centre.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from autopilot.mavlink.mission import MissionItem
from sitl.common.geodesy import LocalFrame


@dataclass(frozen=True)
class LegError:
    """Cross-track figures of one leg from item ``from_seq`` to item ``to_seq`` (m, s)."""

    from_seq: int
    to_seq: int
    t_start_s: float
    t_end_s: float
    max_cross_track_m: float
    rms_cross_track_m: float


def item_ne_m(item: MissionItem, frame: LocalFrame) -> tuple[float, float] | None:
    """North, east (m) of an item with a location in ``frame``; None without one (or 0, 0)."""
    if not item.has_location or (item.x == 0 and item.y == 0):
        return None
    n, e, _ = frame.lla_to_ned(item.lat_deg, item.lon_deg, frame.alt_m)
    return float(n), float(e)


def segment_distance_m(p_ne: np.ndarray, a_ne: Sequence[float], b_ne: Sequence[float]) -> np.ndarray:
    """Horizontal distance (m) of points ``p_ne`` (k x 2) from the segment a-b."""
    a = np.asarray(a_ne, float)
    ab = np.asarray(b_ne, float) - a
    ap = np.asarray(p_ne, float) - a
    L2 = float(ab @ ab)
    s = np.zeros(len(ap)) if L2 < 1e-9 else np.clip(ap @ ab / L2, 0.0, 1.0)
    return np.hypot(*(ap - s[:, None] * ab).T)


LOITER_COMMANDS = frozenset({17, 18, 19})  # NAV_LOITER_UNLIM, _TURNS, _TIME


def leg_errors(truth: np.ndarray, items: Sequence[MissionItem], reached: Sequence[tuple[int, float]],
               frame: LocalFrame, started: Mapping[int, float] | None = None) -> list[LegError]:
    """Cross-track error of every leg flown (see the module docstring). ``reached``: (seq,
    sim time s) of the MISSION_ITEM_REACHED events in order; ``started``: seq -> the sim time
    the item became the current one (MISSION_CURRENT), the start of the leg towards it (else
    the previous item's reach); ``truth``: the truth records. A leg leaving a loiter item
    starts where the vehicle left the circle (its position when the next item became current)."""
    by_seq = {it.seq: it for it in items}
    started = started or {}
    t = truth["t_s"]
    p = np.column_stack([truth["x_n"], truth["y_e"]])
    out: list[LegError] = []
    prev: tuple[int, float, tuple[float, float]] | None = None
    for seq, t_s in reached:
        it = by_seq.get(seq)
        ne = item_ne_m(it, frame) if it is not None else None
        if ne is None:
            continue
        if prev is not None:
            t0 = max(prev[1], started.get(seq, prev[1]))
            if t0 > t_s:  # a DO_JUMP loop: the item was current before the previous reach
                t0 = prev[1]
            sel = (t >= t0) & (t <= t_s)
            origin = prev[2]
            if by_seq[prev[0]].command in LOITER_COMMANDS and sel.any():
                origin = tuple(p[sel][0])  # where it left the circle (the leg starts there)
            if sel.any():
                d = segment_distance_m(p[sel], origin, ne)
                out.append(LegError(prev[0], seq, t0, t_s, float(d.max()), float(np.sqrt(np.mean(d * d)))))
        prev = (seq, t_s, ne)
    return out


def horizontal_speed_m_s(truth: np.ndarray) -> np.ndarray:
    """Ground speed (m/s) at every truth record, from the NED track (central differences)."""
    t = truth["t_s"]
    if len(t) < 2:
        return np.zeros(len(t))
    return np.hypot(np.gradient(truth["x_n"], t), np.gradient(truth["y_e"], t))


def plot_report(out_dir: str, truth: np.ndarray | None, items: Sequence[MissionItem], frame: LocalFrame,
                reached: Sequence[tuple[int, float]], title: str) -> list[str]:
    """``track.png`` (the truth track over the mission items, north up) and
    ``height_speed.png`` (height above home and ground speed over sim time, reached items
    marked). Returns the paths written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    paths = []
    fig, ax = plt.subplots(figsize=(7, 7))
    pts = [(it.seq, item_ne_m(it, frame)) for it in items if it.seq > 0]
    pts = [(s, ne) for s, ne in pts if ne is not None]
    if pts:
        e = [ne[1] for _, ne in pts]
        n = [ne[0] for _, ne in pts]
        ax.plot(e, n, "o--", color="tab:orange", label="mission items (file order)")
        for s, (pn, pe) in pts:
            ax.annotate(str(s), (pe, pn), textcoords="offset points", xytext=(5, 5))
    if truth is not None and len(truth):
        ax.plot(truth["y_e"], truth["x_n"], "-", color="tab:blue", lw=1.2, label="flown (SITL truth)")
        ax.plot(truth["y_e"][0], truth["x_n"][0], "k^", label="start")
    ax.set_xlabel("east of home, m")
    ax.set_ylabel("north of home, m")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="best")
    ax.set_title(title)
    fig.tight_layout()
    paths.append(f"{out_dir}/track.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)

    fig, (a1, a2) = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    if truth is not None and len(truth):
        t = truth["t_s"]
        a1.plot(t, -truth["z_d"], color="tab:blue")
        a2.plot(t, horizontal_speed_m_s(truth), color="tab:green")
    for seq, t_s in reached:
        for a in (a1, a2):
            a.axvline(t_s, color="grey", lw=0.6, ls=":")
        a1.annotate(f"#{seq}", (t_s, 1.0), xycoords=("data", "axes fraction"), fontsize=7,
                    xytext=(2, -10), textcoords="offset points")
    a1.set_ylabel("height above home, m")
    a2.set_ylabel("ground speed, m/s")
    a2.set_xlabel("sim time, s")
    for a in (a1, a2):
        a.grid(True, alpha=0.3)
    a1.set_title(title)
    fig.tight_layout()
    paths.append(f"{out_dir}/height_speed.png")
    fig.savefig(paths[-1], dpi=110)
    plt.close(fig)
    return paths
