"""A point-mass fleet that follows the planner's setpoints: a pure simulation helper.

Not a model of the X-Cell: a kinematic stand-in for tests and tuning. Each vehicle follows

    law "velocity" (default):  v_cmd = v_ff + k_p (p_sp - p),   |v_cmd| <= v_max,   |dv/dt| <= a_max
    law "force" (the source's point mass (6.24), with e^n for the garbled e-dot, AMBIG-27):
                               a = (K1 (p_sp - p) + K2 (v_ff - v)) / m,   K1 = 6, K2 = 10, m = 8.2 kg
                               (wn 0.86 rad/s, zeta 0.71), |a| <= a_max, |v| <= v_max
    law "lag" (gs-fix; closer to the SITL X-Cells): v_cmd as "velocity", but from the setpoint
                               of ``delay_s`` ago, and the velocity follows it with a first-order
                               lag dv/dt = (v_cmd - v) / tau_v (|dv/dt| <= a_max). With the
                               defaults (tau_v 1 s, delay 0.3 s) the stiff repulsion in front of
                               a wall makes it limit-cycle like the real vehicles do (|F| swings
                               between ~1 and f_max instead of settling at 0).

and integrates p += v dt at ``substeps`` per planner tick (the planner runs at the mission's
rate_hz, all on one simulated clock). Optional white velocity noise (seeded) stands in for the
helicopters' noisy flight (spec §5 S-H3). A vehicle can be *killed* (it stops where it is,
the planner is told it is lost) and *revived* (it flies again, the planner is told it is back).

``simulate`` runs a whole mission and returns the trajectories, ticks' events, the smallest
pairwise separation and the smallest distance to any mission obstacle point.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from groundstation.mission import FleetMission
from groundstation.planner import Planner, PlanTick, VehicleState


@dataclass(frozen=True)
class KinematicParams:
    """Follower law and limits of the point masses."""

    k_p_1_s: float = 0.5  # position gain toward the setpoint (1/s)
    v_max_m_s: float = 10.0  # speed limit (m/s)
    a_max_m_s2: float = 3.0  # acceleration limit (m/s^2)
    noise_m_s: float = 0.0  # std of white velocity noise per substep (m/s)
    substeps: int = 4  # integration steps per planner tick
    seed: int = 0
    law: str = "velocity"  # "velocity" | "force" (see the module doc)
    k1_n_m: float = 6.0  # "force": position gain (N/m)
    k2_n_s_m: float = 10.0  # "force": velocity gain (N s/m)
    mass_kg: float = 8.2  # "force": mass (kg)
    tau_v_s: float = 1.0  # "lag": velocity time constant (s)
    delay_s: float = 0.3  # "lag": setpoint transport delay (s), rounded to whole planner ticks


@dataclass
class SimResult:
    """What a kinematic mission run produced."""

    sysids: tuple[int, ...]
    t_s: np.ndarray  # (T,) tick times
    pos_ned_m: np.ndarray  # (T, N, 3) positions at the ticks
    ticks: list[PlanTick]
    events: list[dict]
    min_separation_m: float  # over every substep and pair
    min_obstacle_distance_m: float  # from any vehicle to any mission obstacle point (inf: none)
    done: bool
    t_done_s: float | None
    planner: Planner
    slot_error_m: dict[int, list[float]] = field(default_factory=dict)

    def events_of(self, kind: str) -> list[dict]:
        """The events of one type."""
        return [e for e in self.events if e["type"] == kind]


class PointMassFleet:
    """N kinematic point masses in the fleet NED frame (m, m/s)."""

    def __init__(self, positions_ned_m: Mapping[int, np.ndarray], params: KinematicParams | None = None) -> None:
        self.p = params or KinematicParams()
        if self.p.law not in ("velocity", "force", "lag"):
            raise ValueError(f"unknown follower law {self.p.law!r} (velocity | force | lag)")
        self.sysids = tuple(sorted(positions_ned_m))
        self.pos = np.array([np.asarray(positions_ned_m[s], dtype=float) for s in self.sysids])
        self.vel = np.zeros_like(self.pos)
        self.dead: set[int] = set()
        self._rng = np.random.default_rng(self.p.seed)
        self._sp_queue: list[Mapping[int, object]] = []  # "lag": setpoints of the last ticks, oldest first

    def states(self, t_s: float) -> dict[int, VehicleState]:
        """States of the living vehicles."""
        return {s: VehicleState(self.pos[k].copy(), self.vel[k].copy(), t_s)
                for k, s in enumerate(self.sysids) if s not in self.dead}

    def step(self, setpoints: Mapping[int, object], dt_s: float) -> float:
        """Fly dt_s toward the setpoints (a vehicle without one holds still); returns the min separation (m)."""
        n_sub = max(1, int(self.p.substeps))
        h = dt_s / n_sub
        if self.p.law == "lag":
            self._sp_queue.append(dict(setpoints))
            delay_ticks = max(0, int(round(self.p.delay_s / dt_s))) if dt_s > 0 else 0
            del self._sp_queue[:-(delay_ticks + 1)]
            setpoints = self._sp_queue[0]
        min_sep = np.inf
        for _ in range(n_sub):
            for k, s in enumerate(self.sysids):
                sp = setpoints.get(s)
                if s in self.dead or sp is None:
                    self.vel[k] = 0.0
                    continue
                e = np.asarray(sp.pos_ned_m) - self.pos[k]
                if self.p.law == "force":
                    acc = (self.p.k1_n_m * e + self.p.k2_n_s_m * (np.asarray(sp.vel_ned_m_s) - self.vel[k])) \
                        / self.p.mass_kg
                    a_norm = np.linalg.norm(acc)
                    if a_norm > self.p.a_max_m_s2:
                        acc *= self.p.a_max_m_s2 / a_norm
                    self.vel[k] += acc * h
                    v_norm = np.linalg.norm(self.vel[k])
                    if v_norm > self.p.v_max_m_s:
                        self.vel[k] *= self.p.v_max_m_s / v_norm
                else:
                    v_cmd = np.asarray(sp.vel_ned_m_s) + self.p.k_p_1_s * e
                    sp_norm = np.linalg.norm(v_cmd)
                    if sp_norm > self.p.v_max_m_s:
                        v_cmd *= self.p.v_max_m_s / sp_norm
                    dv = v_cmd - self.vel[k]
                    if self.p.law == "lag":
                        dv *= min(1.0, h / max(self.p.tau_v_s, 1e-9))
                    dv_norm = np.linalg.norm(dv)
                    if dv_norm > self.p.a_max_m_s2 * h:
                        dv *= self.p.a_max_m_s2 * h / dv_norm
                    self.vel[k] += dv
                if self.p.noise_m_s > 0.0:
                    self.vel[k] += self._rng.normal(0.0, self.p.noise_m_s, 3)
                self.pos[k] += self.vel[k] * h
            min_sep = min(min_sep, pairwise_min_m(self.pos))
        return float(min_sep)


def pairwise_min_m(pos_ned_m: np.ndarray) -> float:
    """Smallest distance between two rows of pos (m); inf for fewer than two."""
    if len(pos_ned_m) < 2:
        return float("inf")
    d = np.linalg.norm(pos_ned_m[:, None, :] - pos_ned_m[None, :, :], axis=2)
    np.fill_diagonal(d, np.inf)
    return float(d.min())


def simulate(mission: FleetMission, start_ned_m: Mapping[int, np.ndarray], t_end_s: float,
             params: KinematicParams | None = None, kill_at_s: Mapping[int, float] | None = None,
             revive_at_s: Mapping[int, float] | None = None, stop_when_done: bool = True,
             hold_after_done_s: float = 0.0) -> SimResult:
    """Fly ``mission`` with point masses starting at ``start_ned_m`` until done (or t_end_s).

    kill_at_s / revive_at_s: sim times at which a vehicle dies (stops, reported lost) and comes back.
    """
    fleet = PointMassFleet(start_ned_m, params)
    planner = Planner(mission, fleet.sysids)
    dt = 1.0 / mission.field.rate_hz
    kill_at_s, revive_at_s = dict(kill_at_s or {}), dict(revive_at_s or {})
    obs = mission.obstacle_points_ned_m
    times, traj, ticks, events = [], [], [], []
    errors: dict[int, list[float]] = {s: [] for s in fleet.sysids}
    min_sep, min_obs = pairwise_min_m(fleet.pos), float("inf")
    t_done = None
    j = 0
    while True:
        t = j / mission.field.rate_hz
        if t > t_end_s + 1e-9:
            break
        for s, tk in kill_at_s.items():
            if t >= tk and s not in fleet.dead and not (s in revive_at_s and t >= revive_at_s[s]):
                fleet.dead.add(s)
        for s, tr in revive_at_s.items():
            if t >= tr and s in fleet.dead:
                fleet.dead.discard(s)
        tick = planner.update(t, fleet.states(t), lost=set(fleet.dead))
        ticks.append(tick)
        events += tick.events
        times.append(t)
        traj.append(fleet.pos.copy())
        for s in fleet.sysids:
            errors[s].append(tick.slot_error_m.get(s, float("nan")))
        if len(obs):
            d = np.linalg.norm(fleet.pos[:, None, :] - obs[None, :, :], axis=2)
            min_obs = min(min_obs, float(d.min()))
        if tick.done and t_done is None:
            t_done = t
        if stop_when_done and t_done is not None and t >= t_done + hold_after_done_s - 1e-9:
            break
        min_sep = min(min_sep, fleet.step(tick.setpoints, dt))
        j += 1
    return SimResult(sysids=fleet.sysids, t_s=np.array(times), pos_ned_m=np.array(traj), ticks=ticks, events=events,
                     min_separation_m=min_sep, min_obstacle_distance_m=min_obs, done=t_done is not None,
                     t_done_s=t_done, planner=planner, slot_error_m=errors)
