"""Synthetic trajectories and sensor streams for the navigation-filter tests.

A trajectory is built from smooth (C2) ramps of speed, course rate and climb rate; the attitude
is that of a helicopter flying it (nose along the course, banked for the turn rate, pitched
for the along-track acceleration). Angular rates and accelerations come from central
differences of the smooth analytic functions, position from Simpson integration of the
velocity, so the IMU samples are consistent with the truth to ~1e-8.

Sensors follow the brief's small-UAV MEMS figures; every random draw comes from the
``numpy.random.Generator`` passed in.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

G = 9.81


def _s(tau: np.ndarray) -> np.ndarray:
    """C2 smoothstep 0 -> 1 on [0, 1], clamped outside."""
    t = np.clip(tau, 0.0, 1.0)
    return t * t * t * (10.0 - 15.0 * t + 6.0 * t * t)


def _s_int(tau: np.ndarray) -> np.ndarray:
    """Integral of the clamped smoothstep from 0 to tau."""
    t = np.clip(tau, 0.0, 1.0)
    inside = t ** 6 - 3.0 * t ** 5 + 2.5 * t ** 4
    return inside + np.maximum(tau - 1.0, 0.0)


@dataclass(frozen=True)
class Ramp:
    """Change of a profile by ``delta`` over [t0, t0 + duration], smooth at both ends."""

    t0: float
    duration: float
    delta: float

    def value(self, t: np.ndarray) -> np.ndarray:
        return self.delta * _s((t - self.t0) / self.duration)

    def integral(self, t: np.ndarray) -> np.ndarray:
        return self.delta * self.duration * _s_int((t - self.t0) / self.duration)


@dataclass(frozen=True)
class Plan:
    """Profiles of ground speed (m/s), course rate (rad/s) and climb rate (m/s, up)."""

    duration_s: float
    course0_rad: float = 0.0
    speed: tuple[Ramp, ...] = ()
    course_rate: tuple[Ramp, ...] = ()
    climb: tuple[Ramp, ...] = ()

    def speed_m_s(self, t):
        return sum((r.value(t) for r in self.speed), np.zeros_like(t))

    def course_rad(self, t):
        return self.course0_rad + sum((r.integral(t) for r in self.course_rate), np.zeros_like(t))

    def course_rate_rad_s(self, t):
        return sum((r.value(t) for r in self.course_rate), np.zeros_like(t))

    def climb_m_s(self, t):
        return sum((r.value(t) for r in self.climb), np.zeros_like(t))

    def vel_ned(self, t):
        v = self.speed_m_s(t)
        c = self.course_rad(t)
        return np.stack([v * np.cos(c), v * np.sin(c), -self.climb_m_s(t)], axis=-1)

    def euler(self, t, h: float = 1e-4):
        """(phi, theta, psi): bank for the turn, pitch for the along-track acceleration."""
        v = self.speed_m_s(t)
        accel = (self.speed_m_s(t + h) - self.speed_m_s(t - h)) / (2.0 * h)
        phi = np.arctan2(v * self.course_rate_rad_s(t), G)
        theta = -np.arctan2(accel, G)
        psi = self.course_rad(t)
        return np.stack([phi, theta, psi], axis=-1)


def _dcm_ned_to_body(eul: np.ndarray) -> np.ndarray:
    """(N, 3, 3) L_BI for 3-2-1 Euler angles (v_body = L @ v_ned)."""
    sf, cf = np.sin(eul[:, 0]), np.cos(eul[:, 0])
    st, ct = np.sin(eul[:, 1]), np.cos(eul[:, 1])
    sp, cp = np.sin(eul[:, 2]), np.cos(eul[:, 2])
    m = np.empty((len(eul), 3, 3))
    m[:, 0, 0] = ct * cp
    m[:, 0, 1] = ct * sp
    m[:, 0, 2] = -st
    m[:, 1, 0] = sf * st * cp - cf * sp
    m[:, 1, 1] = sf * st * sp + cf * cp
    m[:, 1, 2] = sf * ct
    m[:, 2, 0] = cf * st * cp + sf * sp
    m[:, 2, 1] = cf * st * sp - sf * cp
    m[:, 2, 2] = cf * ct
    return m


def _euler_to_q(eul: np.ndarray) -> np.ndarray:
    cr, sr = np.cos(0.5 * eul[:, 0]), np.sin(0.5 * eul[:, 0])
    cp, sp = np.cos(0.5 * eul[:, 1]), np.sin(0.5 * eul[:, 1])
    cy, sy = np.cos(0.5 * eul[:, 2]), np.sin(0.5 * eul[:, 2])
    return np.stack([
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ], axis=-1)


@dataclass(frozen=True)
class Truth:
    """Truth sampled at the IMU times: t (N,), q body->NED (N,4), euler (N,3), vel/pos NED
    (N,3), body rate (N,3), specific force body (N,3), L_BI (N,3,3)."""

    t: np.ndarray
    q: np.ndarray
    euler: np.ndarray
    vel_ned: np.ndarray
    pos_ned: np.ndarray
    omega_body: np.ndarray
    f_body: np.ndarray
    dcm_ned_to_body: np.ndarray


def build_truth(plan: Plan, rate_hz: float = 400.0, h: float = 1e-4) -> Truth:
    n = int(round(plan.duration_s * rate_hz)) + 1
    t = np.arange(n) / rate_hz
    eul = plan.euler(t)
    deul = (plan.euler(t + h) - plan.euler(t - h)) / (2.0 * h)
    deul[:, 2] = plan.course_rate_rad_s(t)  # exact: psi is the analytic course
    phi, theta = eul[:, 0], eul[:, 1]
    p = deul[:, 0] - deul[:, 2] * np.sin(theta)
    q = deul[:, 1] * np.cos(phi) + deul[:, 2] * np.cos(theta) * np.sin(phi)
    r = -deul[:, 1] * np.sin(phi) + deul[:, 2] * np.cos(theta) * np.cos(phi)
    vel = plan.vel_ned(t)
    acc = (plan.vel_ned(t + h) - plan.vel_ned(t - h)) / (2.0 * h)
    # Simpson: p_k = p_{k-1} + dt/6 (v_{k-1} + 4 v_mid + v_k)
    dt = 1.0 / rate_hz
    v_mid = plan.vel_ned(t[:-1] + 0.5 * dt)
    inc = dt / 6.0 * (vel[:-1] + 4.0 * v_mid + vel[1:])
    pos = np.vstack([np.zeros((1, 3)), np.cumsum(inc, axis=0)])
    dcm = _dcm_ned_to_body(eul)
    f_ned = acc - np.array([0.0, 0.0, G])
    f_body = np.einsum("nij,nj->ni", dcm, f_ned)
    return Truth(t, _euler_to_q(eul), eul, vel, pos, np.stack([p, q, r], axis=-1), f_body, dcm)


def stationary_plan(duration_s: float, heading_rad: float = 0.0) -> Plan:
    return Plan(duration_s=duration_s, course0_rad=heading_rad)


def manoeuvre_plan(heading0_rad: float = 0.3) -> Plan:
    """10 s at rest, climb + accelerate to 8 m/s, a ~150 deg constant-rate turn (0.3 rad/s),
    decelerate to hover, a hover yaw turn; 50 s."""
    return Plan(
        duration_s=50.0,
        course0_rad=heading0_rad,
        speed=(Ramp(10.0, 6.0, 8.0), Ramp(34.0, 6.0, -8.0)),
        course_rate=(Ramp(20.0, 1.5, 0.3), Ramp(27.0, 1.5, -0.3),
                     Ramp(42.0, 1.0, 0.5), Ramp(46.0, 1.0, -0.5)),
        climb=(Ramp(10.0, 2.0, 1.5), Ramp(16.0, 2.0, -1.5)),
    )


@dataclass(frozen=True)
class SensorSpec:
    """Sensor noise and rates (the brief's figures)."""

    gyro_noise_rad_s: float = 0.005
    accel_noise_m_s2: float = 0.05
    gyro_bias_rad_s: float = 0.01  # magnitude; direction drawn from the generator
    accel_bias_m_s2: float = 0.1
    #: fixed bias vectors (body) instead of the random directions above
    gyro_bias_body: tuple[float, float, float] | None = None
    accel_bias_body: tuple[float, float, float] | None = None
    gps_h_std_m: float = 0.5
    gps_v_std_m: float = 1.0
    gps_vel_std_m_s: float = 0.1
    gps_latency_s: float = 0.1
    gps_every: int = 100  # 4 Hz at 400 Hz
    baro_std_m: float = 0.3
    baro_alt0_m: float = 120.0  # baro reading at the origin
    baro_every: int = 8  # 50 Hz
    mag_std_gauss: float = 0.005
    mag_every: int = 4  # 100 Hz
    mag_declination_rad: float = math.radians(10.0)
    mag_inclination_rad: float = math.radians(60.0)
    mag_field_gauss: float = 0.5
    rate_hz: float = 400.0

    def mag_ned(self) -> np.ndarray:
        h = self.mag_field_gauss * math.cos(self.mag_inclination_rad)
        return np.array([h * math.cos(self.mag_declination_rad),
                         h * math.sin(self.mag_declination_rad),
                         self.mag_field_gauss * math.sin(self.mag_inclination_rad)])


def _random_direction(rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=3)
    return v / np.linalg.norm(v)


@dataclass
class Sensors:
    """Sensor samples aligned with the truth: IMU every sample; GPS/baro/mag with the index of
    the IMU sample they arrive with. ``gps_*`` refer to the truth ``latency`` earlier."""

    gyro: np.ndarray
    accel: np.ndarray
    gyro_bias: np.ndarray
    accel_bias: np.ndarray
    gps_idx: np.ndarray
    gps_pos: np.ndarray
    gps_vel: np.ndarray
    baro_idx: np.ndarray
    baro_alt: np.ndarray
    mag_idx: np.ndarray
    mag_body: np.ndarray
    spec: SensorSpec = field(default_factory=SensorSpec)


def make_sensors(truth: Truth, rng: np.random.Generator, spec: SensorSpec | None = None) -> Sensors:
    spec = spec or SensorSpec()
    n = len(truth.t)
    bg = spec.gyro_bias_rad_s * _random_direction(rng)
    ba = spec.accel_bias_m_s2 * _random_direction(rng)
    if spec.gyro_bias_body is not None:
        bg = np.array(spec.gyro_bias_body, dtype=float)
    if spec.accel_bias_body is not None:
        ba = np.array(spec.accel_bias_body, dtype=float)
    gyro = truth.omega_body + bg + rng.normal(0.0, spec.gyro_noise_rad_s, (n, 3))
    accel = truth.f_body + ba + rng.normal(0.0, spec.accel_noise_m_s2, (n, 3))
    lag = int(round(spec.gps_latency_s * spec.rate_hz))
    gps_idx = np.arange(max(lag, 1), n, spec.gps_every)
    src = gps_idx - lag
    gps_pos = truth.pos_ned[src] + rng.normal(0.0, 1.0, (len(src), 3)) * np.array(
        [spec.gps_h_std_m, spec.gps_h_std_m, spec.gps_v_std_m])
    gps_vel = truth.vel_ned[src] + rng.normal(0.0, spec.gps_vel_std_m_s, (len(src), 3))
    baro_idx = np.arange(0, n, spec.baro_every)
    baro_alt = spec.baro_alt0_m - truth.pos_ned[baro_idx, 2] + rng.normal(
        0.0, spec.baro_std_m, len(baro_idx))
    mag_idx = np.arange(0, n, spec.mag_every)
    m_ned = spec.mag_ned()
    mag_body = np.einsum("nij,j->ni", truth.dcm_ned_to_body[mag_idx], m_ned) + rng.normal(
        0.0, spec.mag_std_gauss, (len(mag_idx), 3))
    return Sensors(gyro, accel, bg, ba, gps_idx, gps_pos, gps_vel, baro_idx, baro_alt,
                   mag_idx, mag_body, spec)


@dataclass
class Run:
    """Filter outputs at every IMU sample; biases and 1-sigma values every ``SOLUTION_EVERY``
    samples (indices ``sol_idx``); status snapshots at the requested times."""

    q: np.ndarray
    vel: np.ndarray
    pos: np.ndarray
    aligned: np.ndarray
    sol_idx: np.ndarray
    gyro_bias: np.ndarray
    accel_bias: np.ndarray
    att_std: np.ndarray
    pos_std: np.ndarray
    vel_std: np.ndarray
    statuses: dict
    final_status: object
    nav: object


SOLUTION_EVERY = 40


def run_filter(nav, truth: Truth, sens: Sensors, *, reported_latency_s: float | None = None,
               gps_stop_s: float | None = None, gps_overrides: dict | None = None,
               status_times: tuple[float, ...] = ()) -> Run:
    """Feed the sensor stream into ``nav`` (a NavFilter) and record its solution.

    ``reported_latency_s``: latency the caller tells the filter (default: the true one);
    ``gps_stop_s``: no GPS after this time; ``gps_overrides``: {gps sample number: pos_ned}
    to inject outliers; ``status_times``: times (s) at which ``nav.status()`` is recorded.
    """
    n = len(truth.t)
    lat = sens.spec.gps_latency_s if reported_latency_s is None else reported_latency_s
    gps_at = {int(k): j for j, k in enumerate(sens.gps_idx)}
    baro_at = {int(k): j for j, k in enumerate(sens.baro_idx)}
    mag_at = {int(k): j for j, k in enumerate(sens.mag_idx)}
    status_at = {int(round(ts * sens.spec.rate_hz)): ts for ts in status_times}
    overrides = gps_overrides or {}
    q = np.empty((n, 4))
    vel = np.empty((n, 3))
    pos = np.empty((n, 3))
    aligned = np.zeros(n, dtype=bool)
    sol_idx = np.arange(0, n, SOLUTION_EVERY)
    m = len(sol_idx)
    bgs, bas, att_sd, pos_sd, vel_sd = (np.empty((m, 3)) for _ in range(5))
    statuses = {}
    gyro = sens.gyro.tolist()
    accel = sens.accel.tolist()
    mag = sens.mag_body.tolist()
    baro = sens.baro_alt.tolist()
    gps_vel = sens.gps_vel.tolist()
    t = truth.t.tolist()
    sp = sens.spec
    pos_std = (sp.gps_h_std_m, sp.gps_v_std_m)
    for k in range(n):
        tk = t[k]
        nav.predict(tk, gyro[k], accel[k])
        j = mag_at.get(k)
        if j is not None:
            nav.update_mag(tk, mag[j])
        j = baro_at.get(k)
        if j is not None:
            nav.update_baro(tk, baro[j])
        j = gps_at.get(k)
        if j is not None and (gps_stop_s is None or tk < gps_stop_s):
            p = overrides.get(j, sens.gps_pos[j])
            nav.update_gps(tk, list(p), gps_vel[j], pos_std, sp.gps_vel_std_m_s, lat)
        q[k] = nav.q_wxyz
        vel[k] = nav.vel_ned_m_s
        pos[k] = nav.pos_ned_m
        aligned[k] = nav.aligned
        if k % SOLUTION_EVERY == 0:
            i = k // SOLUTION_EVERY
            s = nav.solution()
            bgs[i] = s.gyro_bias_rad_s
            bas[i] = s.accel_bias_m_s2
            att_sd[i] = s.att_std_rad
            pos_sd[i] = s.pos_std_m
            vel_sd[i] = s.vel_std_m_s
        if k in status_at:
            statuses[status_at[k]] = nav.status()
    return Run(q, vel, pos, aligned, sol_idx, bgs, bas, att_sd, pos_sd, vel_sd, statuses,
               nav.status(), nav)


def attitude_error_rad(q_true: np.ndarray, q_est: np.ndarray) -> np.ndarray:
    """Rotation angle between two quaternion arrays (N, 4), rad."""
    dot = np.abs(np.sum(q_true * q_est, axis=1))
    return 2.0 * np.arccos(np.clip(dot, -1.0, 1.0))


def euler_errors_rad(q_true: np.ndarray, q_est: np.ndarray) -> np.ndarray:
    """(N, 3) roll/pitch/yaw-axis components of the NED-frame rotation taking the estimate
    onto the truth (small-angle vector of q_true (x) q_est^-1), rad."""
    w1, x1, y1, z1 = q_true.T
    w2, x2, y2, z2 = q_est.T
    # q_true * conj(q_est)
    w = w1 * w2 + x1 * x2 + y1 * y2 + z1 * z2
    x = -w1 * x2 + x1 * w2 - y1 * z2 + z1 * y2
    y = -w1 * y2 + y1 * w2 - z1 * x2 + x1 * z2
    z = -w1 * z2 + z1 * w2 - x1 * y2 + y1 * x2
    sgn = np.where(w < 0.0, -1.0, 1.0)
    return 2.0 * np.stack([x, y, z], axis=1) * sgn[:, None]


def quat_to_euler(q: np.ndarray) -> np.ndarray:
    """(N, 3) 3-2-1 Euler angles (phi, theta, psi), rad, of quaternions (N, 4) [w, x, y, z]."""
    w, x, y, z = q.T
    phi = np.arctan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    theta = np.arcsin(np.clip(2.0 * (w * y - z * x), -1.0, 1.0))
    psi = np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return np.stack([phi, theta, psi], axis=1)


def wrap_pi(a: np.ndarray) -> np.ndarray:
    return (a + np.pi) % (2.0 * np.pi) - np.pi
