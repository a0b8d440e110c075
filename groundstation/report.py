"""Fleet-run report: ``summary.json`` and PNG plots (matplotlib, headless Agg).

Inputs: the loop's :class:`groundstation.process.FleetRecord` (what the ground station saw and
planned, fleet frame) and the SITLs' truth logs (what really flew; ``sitl.truthlog``), each
converted from its SITL's home frame to the fleet frame (flat earth via lat/lon/alt, the same
map as :class:`sitl.common.geodesy.LocalFrame`). Separations and obstacle clearances in the
summary come from the truth logs, never from telemetry.

Files written to the report directory:

* ``summary.json`` - ``min_separation_m`` (truth, all pairs, whole flight), ``min_separation_pair``,
  ``min_obstacle_distance_m`` (truth, to every sampled obstacle point; null without obstacles),
  ``steps`` (``index``, ``formation``, ``reached``, ``t_started_s``, ``t_reached_s``,
  ``max_slot_error_m`` over the vehicles at the tick the step was reached, ``timed_out`` when the
  step's ``timeout`` abandoned it), ``local_minima``
  (``detections``, ``escapes``, ``escape_timeouts``, the events),
  ``vehicles_lost`` (one entry per loss, in time order: ``sysid``, ``t_s`` sim time declared lost,
  ``reason``, ``rejoined_t_s`` sim time it was taken back into the fleet clock or null, and
  ``in_slot_t_s`` the first mission tick after that with its slot error <= f_min, or null),
  ``origin`` (lat, lon, alt of the fleet frame),
  ``transport``, ``speedup``, ``wall_s``, ``sim_s``, ``result``, ``r_sav_m``, ``f_min_m``;
* ``top_view.png`` - trajectories (truth), slots of each step, leader path, obstacle points;
* ``separation.png`` - distance of every pair over time with the r_sav and 0.5 r_sav lines;
* ``slot_error.png`` - slot error of each vehicle over time, F_min line, step changes;
* ``field.png`` - field magnitude per vehicle with the clamp flags;
* ``fleet_log.json`` - the record itself.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Mapping
from typing import Any

import numpy as np

from sitl.common.geodesy import LocalFrame
from sitl.truthlog import load_truth

# --- truth --------------------------------------------------------------------------------------


def truth_track_fleet(path: str, fleet_frame: LocalFrame) -> tuple[np.ndarray, np.ndarray]:
    """(t_s, positions N x 3 in the fleet frame NED, m) from one SITL truth log."""
    header, rec = load_truth(path)
    home = (header.get("metadata") or {}).get("home")
    if not home or len(home) < 3:
        raise ValueError(f"{path}: truth log has no home in its metadata")
    h = LocalFrame(float(home[0]), float(home[1]), float(home[2]))
    lat = h.lat_deg + rec["x_n"] / h.m_per_deg_lat
    lon = h.lon_deg + rec["y_e"] / h.m_per_deg_lon
    alt = h.alt_m - rec["z_d"]
    dlon = (lon - fleet_frame.lon_deg + 180.0) % 360.0 - 180.0
    pos = np.column_stack([(lat - fleet_frame.lat_deg) * fleet_frame.m_per_deg_lat,
                           dlon * fleet_frame.m_per_deg_lon, fleet_frame.alt_m - alt])
    return np.asarray(rec["t_s"], float), pos


def resample(tracks: Mapping[int, tuple[np.ndarray, np.ndarray]], dt_s: float = 0.05
             ) -> tuple[np.ndarray, dict[int, np.ndarray]]:
    """All tracks on one time grid over the span they share (linear interpolation)."""
    tracks = {s: tp for s, tp in tracks.items() if len(tp[0])}  # empty logs (a vehicle that never flew) add nothing
    if not tracks:
        return np.zeros(0), {}
    t0 = max(float(t[0]) for t, _ in tracks.values())
    t1 = max(float(t[-1]) for t, _ in tracks.values())
    grid = np.arange(t0, t1 + 1e-9, dt_s)
    out = {}
    for s, (t, p) in tracks.items():
        # a lost vehicle's log ends early: hold nothing beyond its end (NaN)
        q = np.column_stack([np.interp(grid, t, p[:, k], left=np.nan, right=np.nan) for k in range(3)])
        out[s] = q
    return grid, out


def pair_separations(grid_pos: Mapping[int, np.ndarray]) -> dict[tuple[int, int], np.ndarray]:
    """Distance of every pair (a < b) on the common grid (NaN where one is missing)."""
    ids = sorted(grid_pos)
    return {(a, b): np.linalg.norm(grid_pos[a] - grid_pos[b], axis=1)
            for i, a in enumerate(ids) for b in ids[i + 1:]}


def min_obstacle_distance(grid_pos: Mapping[int, np.ndarray], points_ned_m: np.ndarray) -> float | None:
    """Closest approach of any vehicle to any obstacle point (m); None without points."""
    pts = np.asarray(points_ned_m, float).reshape(-1, 3)
    if len(pts) == 0:
        return None
    best = math.inf
    for p in grid_pos.values():
        p = p[~np.isnan(p).any(axis=1)]
        if len(p) == 0:
            continue
        for k in range(0, len(p), 2000):
            d = np.linalg.norm(p[k:k + 2000, None, :] - pts[None, :, :], axis=2)
            best = min(best, float(d.min()))
    return best


# --- summary ------------------------------------------------------------------------------------


def steps_summary(record: Any, formations: list[str]) -> list[dict]:
    """Per mission step: reached, t_reached_s (the tick the next step began or the mission
    finished), max_slot_error_m over the vehicles at the step's last tick."""
    idx = list(record.step_index)
    t = list(record.mission_t_s)
    n = len(formations)
    done = bool(record.mission_complete)
    out = []
    for k in range(n):
        ticks = [i for i, s in enumerate(idx) if s == k]
        reached, t_reached, err = False, None, None
        if ticks:
            last = ticks[-1]
            errs = [v for v in record.slot_error_m[last].values() if math.isfinite(v)]
            err = max(errs) if errs else None
            if last + 1 < len(idx) and idx[last + 1] > k:
                reached, t_reached = True, t[last + 1]
            elif k == n - 1 and done:
                reached, t_reached = True, t[last]
        out.append({"index": k, "formation": formations[k], "reached": reached,
                    "t_reached_s": t_reached, "max_slot_error_m": err})
    return out


def _is_minimum_event(ev: dict) -> str | None:
    kind = str(ev.get("type", ev.get("kind", ""))).lower()
    if "minim" not in kind:
        return None
    if "escape" in kind:
        return "escape"
    if "detect" in kind:
        return "detection"
    return None


def planner_steps(planner_summary: dict, formations: list[str]) -> list[dict]:
    """``steps`` from the planner's own step records (reached / t_reached_s / the max slot
    error at the tick the step was reached); steps never started are not reached."""
    recs = {int(r["index"]): r for r in planner_summary.get("steps", [])}
    out = []
    for k, name in enumerate(formations):
        r = recs.get(k, {})
        out.append({"index": k, "formation": name, "reached": bool(r.get("reached", False)),
                    "t_started_s": r.get("t_started_s"), "t_reached_s": r.get("t_reached_s"),
                    "max_slot_error_m": r.get("max_slot_error_at_reach_m"),
                    "timed_out": bool(r.get("timed_out", False))})
    return out


def loss_episodes(record: Any, f_min_m: float) -> list[dict]:
    """``vehicles_lost`` of the summary (module docstring) from the record's events."""
    out: list[dict] = []
    open_: dict[int, dict] = {}
    for ev in record.events:
        kind, sid = ev.get("type"), ev.get("sysid")
        if kind == "vehicle_lost" and sid is not None:
            open_[sid] = {"sysid": sid, "t_s": ev.get("t_s"), "reason": ev.get("reason", ""),
                          "rejoined_t_s": None, "in_slot_t_s": None}
            out.append(open_[sid])
        elif kind == "vehicle_rejoined" and sid in open_:
            open_.pop(sid)["rejoined_t_s"] = ev.get("t_s")
    seen = {e["sysid"] for e in out}
    out += [{"sysid": s, "t_s": t, "reason": "", "rejoined_t_s": None, "in_slot_t_s": None}
            for s, t in sorted(record.lost.items()) if s not in seen]
    for e in out:
        if e["rejoined_t_s"] is None:
            continue
        for t, errs in zip(record.mission_t_s, record.slot_error_m):
            err = errs.get(e["sysid"])
            if t >= e["rejoined_t_s"] - 1e-9 and err is not None and err <= f_min_m:
                e["in_slot_t_s"] = round(float(t), 3)
                break
    return sorted(out, key=lambda e: (e["t_s"] if e["t_s"] is not None else math.inf, e["sysid"]))


def build_summary(record: Any, *, formations: list[str], tracks: Mapping[int, tuple[np.ndarray, np.ndarray]],
                  obstacle_points_ned_m: np.ndarray, origin: tuple[float, float, float], transport: str,
                  speedup: float | None, wall_s: float, r_sav_m: float, f_min_m: float,
                  planner_summary: dict | None = None) -> dict:
    """The ``summary.json`` object (module docstring). With ``planner_summary``
    (``Planner.summary()``) the steps come from the planner's records, else from the record."""
    grid, pos = resample(tracks)
    seps = pair_separations(pos)
    min_sep, pair = math.inf, None
    for ab, d in seps.items():
        if np.isfinite(d).any():
            m = float(np.nanmin(d))
            if m < min_sep:
                min_sep, pair = m, ab
    minima = [ev for ev in record.events if _is_minimum_event(ev)]
    lost = loss_episodes(record, f_min_m)
    sim_s = float(record.t_s[-1]) if record.t_s else 0.0
    return {
        "result": record.result,
        "vehicles": list(record.sysids),
        "min_separation_m": None if pair is None else round(min_sep, 3),
        "min_separation_pair": None if pair is None else list(pair),
        "min_obstacle_distance_m": (lambda d: None if d is None else round(d, 3))(
            min_obstacle_distance(pos, obstacle_points_ned_m)),
        "steps": planner_steps(planner_summary, formations) if planner_summary else steps_summary(record, formations),
        "local_minima": {"detections": sum(1 for e in minima if _is_minimum_event(e) == "detection"),
                         "escapes": sum(1 for e in minima if _is_minimum_event(e) == "escape"),
                         "escape_timeouts": sum(1 for e in record.events if e.get("type") == "escape_timeout"),
                         "events": minima},
        "vehicles_lost": lost,
        "origin": {"lat_deg": origin[0], "lon_deg": origin[1], "alt_m": origin[2]},
        "transport": transport,
        "speedup": speedup,
        "wall_s": round(wall_s, 2),
        "sim_s": round(sim_s, 3),
        "phase_t_s": record.phase_t_s,
        "r_sav_m": r_sav_m,
        "f_min_m": f_min_m,
    }


def comparable(summary: dict) -> dict:
    """The summary without what depends on the wall clock or the run's settings (for the
    same-result-at-any-speed-up check)."""
    return {k: v for k, v in summary.items() if k not in ("wall_s", "speedup", "transport", "truth_logs")}


# --- plots --------------------------------------------------------------------------------------

def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _colors(ids: list[int]) -> dict[int, Any]:
    plt = _plt()
    cmap = plt.get_cmap("tab10")
    return {s: cmap(i % 10) for i, s in enumerate(sorted(ids))}


def _steps_bounds(record: Any) -> list[tuple[float, int]]:
    out, prev = [], None
    for t, k in zip(record.mission_t_s, record.step_index):
        if k != prev:
            out.append((t, k))
            prev = k
    return out


def _draw_top(ax: Any, record: Any, tracks: Mapping[int, tuple[np.ndarray, np.ndarray]], obs: np.ndarray,
              r_sav_m: float, col: dict, window: tuple[float, float] | None, steps: list[int]) -> None:
    plt = _plt()
    if len(obs):
        ax.scatter(obs[:, 1], obs[:, 0], marker="x", color="0.35", s=25, label="obstacle points", zorder=2)
    if record.leader_ned_m:
        lead = np.asarray(record.leader_ned_m)
        tm = np.asarray(record.mission_t_s)
        sel = np.ones(len(tm), bool) if window is None else (tm >= window[0]) & (tm < window[1])
        ax.plot(lead[sel, 1], lead[sel, 0], color="k", ls="--", lw=1.2, label="virtual leader", zorder=3)
    shown = []
    for s, (t, p) in sorted(tracks.items()):
        sel = np.ones(len(t), bool) if window is None else (t >= window[0]) & (t < window[1])
        if not sel.any():
            continue
        q = p[sel]
        shown.append(q)
        ax.plot(q[:, 1], q[:, 0], color=col[s], lw=1.4, label=f"vehicle {s} (truth)", zorder=4)
        ax.plot(q[0, 1], q[0, 0], "o", color=col[s], ms=6, zorder=5)
        ax.plot(q[-1, 1], q[-1, 0], "s", color=col[s], ms=6, zorder=5)
        if s in record.lost and (window is None or t[sel][-1] >= t[-1]):
            ax.plot(q[-1, 1], q[-1, 0], "X", color="r", ms=11, zorder=7)
            ax.annotate(f"{s} LOST at {record.lost[s]:.1f} s", (q[-1, 1], q[-1, 0]), textcoords="offset points",
                        xytext=(8, -12), color="r", fontsize=9)
    idx = record.step_index
    for k in steps:
        last = max(i for i, v in enumerate(idx) if v == k)
        for s, p in record.slots_ned_m[last].items():
            c = col.get(int(s), "0.5")
            ax.add_patch(plt.Circle((p[1], p[0]), r_sav_m / 2, fill=False, color=c, lw=0.6, alpha=0.5))
            ax.plot(p[1], p[0], marker="+", color=c, ms=10, mew=1.5, zorder=6)
        lp = record.leader_ned_m[last]
        ax.annotate(f"step {k + 1}", (lp[1], lp[0]), textcoords="offset points", xytext=(6, 6 + 10 * (k % 2)),
                    fontsize=9)
    ax.set_xlabel("east of the fleet origin (m)")
    ax.set_ylabel("north of the fleet origin (m)")
    if window is not None and shown:
        q = np.vstack(shown)
        lo, hi = q[:, :2].min(axis=0) - r_sav_m, q[:, :2].max(axis=0) + r_sav_m
        half = 0.5 * float(max(hi - lo))
        mid = 0.5 * (lo + hi)
        ax.set_xlim(mid[1] - half, mid[1] + half)
        ax.set_ylim(mid[0] - half, mid[0] + half)
        ax.set_aspect("equal", adjustable="box")
    else:
        ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)


def plot_top_view(path: str, record: Any, tracks: Mapping[int, tuple[np.ndarray, np.ndarray]],
                  obstacle_points_ned_m: np.ndarray, r_sav_m: float, title: str) -> None:
    """Top view. With more than one step a second panel zooms on the steps before the last
    (the formation changes), from take-off to the start of the last step."""
    plt = _plt()
    col = _colors(list(record.sysids))
    obs = np.asarray(obstacle_points_ned_m, float).reshape(-1, 3)
    steps = sorted(set(record.step_index))
    bounds = _steps_bounds(record)
    zoom = len(steps) > 2 and len(bounds) >= 2
    fig, axes = plt.subplots(1, 2 if zoom else 1, figsize=(15 if zoom else 9, 8), squeeze=False)
    _draw_top(axes[0, 0], record, tracks, obs, r_sav_m, col, None, steps)
    axes[0, 0].set_title("whole flight")
    axes[0, 0].legend(loc="best", fontsize=8)
    if zoom:
        t_end = bounds[-1][0]
        _draw_top(axes[0, 1], record, tracks, obs, r_sav_m, col, (0.0, t_end), steps[:-1])
        axes[0, 1].set_title(f"zoom: until step {bounds[-1][1] + 1} begins (t = {t_end:.1f} s)")
    fig.suptitle(title + "\n+ slot at the end of each step (circle: 0.5 r_sav); o start, s end")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def plot_separation(path: str, tracks: Mapping[int, tuple[np.ndarray, np.ndarray]], r_sav_m: float,
                    record: Any) -> None:
    plt = _plt()
    grid, pos = resample(tracks)
    seps = pair_separations(pos)
    fig, ax = plt.subplots(figsize=(10, 4.5))
    for (a, b), d in seps.items():
        ax.plot(grid, d, lw=1.2, label=f"{a}-{b}")
    ax.axhline(r_sav_m, color="g", ls="--", lw=1, label=f"r_sav = {r_sav_m:g} m")
    ax.axhline(0.5 * r_sav_m, color="r", ls="--", lw=1, label=f"0.5 r_sav = {0.5 * r_sav_m:g} m")
    _mark_phases(ax, record)
    ax.set_xlabel("sim time (s)")
    ax.set_ylabel("separation (m, truth)")
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, ncol=4, loc="upper right")
    ax.set_title("separation of every pair (SITL truth)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _mark_phases(ax: Any, record: Any) -> None:
    for name, t in record.phase_t_s.items():
        if name in ("mission", "land"):
            ax.axvline(t, color="0.5", lw=0.8, ls=":")
            ax.text(t, 0.02, f" {name}", transform=ax.get_xaxis_transform(), fontsize=8, va="bottom", color="0.4")


def plot_slot_error(path: str, record: Any, f_min_m: float) -> None:
    plt = _plt()
    col = _colors(list(record.sysids))
    fig, ax = plt.subplots(figsize=(10, 4.5))
    t = np.asarray(record.mission_t_s)
    for s in record.sysids:
        e = np.array([row.get(s, np.nan) for row in record.slot_error_m], float)
        ax.plot(t, e, color=col[s], lw=1.2, label=f"vehicle {s}")
    ax.axhline(f_min_m, color="g", ls="--", lw=1, label=f"F_min = {f_min_m:g} m")
    for tb, k in _steps_bounds(record):
        ax.axvline(tb, color="0.5", lw=0.8, ls=":")
        ax.text(tb, 0.98, f" step {k + 1}", transform=ax.get_xaxis_transform(), fontsize=8, va="top")
    ax.set_ylim(bottom=0)
    ax.set_xlabel("sim time (s)")
    ax.set_ylabel("|p_i - p_i0| (m)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("slot error per vehicle (ground station's view)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_field(path: str, record: Any, f_max_m: float | None) -> None:
    """|F_total| per vehicle; below it, one bar per vehicle where the F_max clamp was active."""
    plt = _plt()
    col = _colors(list(record.sysids))
    fig, (ax, bx) = plt.subplots(2, 1, figsize=(10, 5.5), sharex=True, gridspec_kw={"height_ratios": [4, 1]})
    t = np.asarray(record.mission_t_s)
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 0.1
    for row, s in enumerate(record.sysids):
        f = np.array([r.get(s, np.nan) for r in record.field_m], float)
        c = np.array([bool(r.get(s, False)) for r in record.clamped])
        ax.plot(t, f, color=col[s], lw=1.1, label=f"vehicle {s}")
        if c.any():
            bx.broken_barh([(float(x), dt) for x in t[c]], (row - 0.4, 0.8), color=col[s])
    if f_max_m:
        ax.axhline(f_max_m, color="r", ls="--", lw=1, label=f"F_max = {f_max_m:g} m")
    for tb, _k in _steps_bounds(record):
        ax.axvline(tb, color="0.5", lw=0.8, ls=":")
        bx.axvline(tb, color="0.5", lw=0.8, ls=":")
    ax.set_ylabel("|F_total| (m)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="upper right")
    ax.set_title("potential-field magnitude; below: F_max clamp active")
    bx.set_yticks(range(len(record.sysids)), [str(s) for s in record.sysids])
    bx.set_ylabel("clamped")
    bx.set_xlabel("sim time (s)")
    bx.set_ylim(-0.6, len(record.sysids) - 0.4)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_report(out_dir: str, record: Any, summary: dict, tracks: Mapping[int, tuple[np.ndarray, np.ndarray]],
                 obstacle_points_ned_m: np.ndarray, f_max_m: float | None, title: str) -> list[str]:
    """Write every file of the report (module docstring); returns their paths."""
    os.makedirs(out_dir, exist_ok=True)
    paths = []
    p = os.path.join(out_dir, "summary.json")
    with open(p, "w") as f:
        json.dump(summary, f, indent=2)
    paths.append(p)
    p = os.path.join(out_dir, "fleet_log.json")
    with open(p, "w") as f:
        json.dump(record.to_json(), f)
    paths.append(p)
    r_sav, f_min = summary["r_sav_m"], summary["f_min_m"]
    if tracks:
        plot_top_view(os.path.join(out_dir, "top_view.png"), record, tracks, obstacle_points_ned_m, r_sav, title)
        plot_separation(os.path.join(out_dir, "separation.png"), tracks, r_sav, record)
        paths += [os.path.join(out_dir, "top_view.png"), os.path.join(out_dir, "separation.png")]
    if record.mission_t_s:
        plot_slot_error(os.path.join(out_dir, "slot_error.png"), record, f_min)
        plot_field(os.path.join(out_dir, "field.png"), record, f_max_m)
        paths += [os.path.join(out_dir, "slot_error.png"), os.path.join(out_dir, "field.png")]
    return paths
