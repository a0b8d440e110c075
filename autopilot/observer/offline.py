"""Offline evaluation of the rotor-state observer on the nonlinear SITL model with its sensor
models (no processes, sim time only): spec §5.8 V-td-turb and V-fd analogs.

The airframe (``sitl.world.airframe.SimulatedAirframe``: physics, servos, Dryden turbulence,
IMU with noise/bias/scale/quantisation) starts trimmed at ``speed_m_s`` 60 m up and is flown by
the autopilot's scheduled LQR on the true body state. The observer gets what it gets in flight:
the IMU sample with the navigation filter's converged bias estimate removed (here: the IMU's
own bias, i.e. a converged filter), attitude and body velocity with navigation-grade noise
(3 mrad, 0.05 m/s white; the ground speed -- turbulence is not in it), and the blade-pitch
commands. Excitation: the SYSTEMID waveforms of :mod:`autopilot.sysid`, closed loop, one axis
after the other. Truth a1, b1 come from the airframe state.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from autopilot.control.controller import Controller, ControlLimits
from autopilot.control.design import NominalDesignModel, design
from autopilot.sysid import Manoeuvre, SystemIdConfig

from . import metrics
from .observer import RotorStateObserver
from .schedule import ObserverSchedule, design_schedule

#: LQR weights of the flying autopilot (autopilot.process.DEFAULT_WEIGHTS)
_ALT_M = 60.0


@dataclass
class OfflineRun:
    """400 Hz histories of one run (after the burn-in): time, truth and estimated a1, b1 (rad),
    the commands (rad) and which excitation axis was active (0 none, 1-4)."""

    t_s: np.ndarray
    a1_true: np.ndarray
    b1_true: np.ndarray
    a1_hat: np.ndarray
    b1_hat: np.ndarray
    delta: np.ndarray
    axis: np.ndarray
    speed_m_s: float
    turbulence: str


def default_program(waveform: str = "3211") -> list[tuple[float, SystemIdConfig]]:
    """(start offset s, config) list: 3211s on lon, lat, col, ped (or log chirps 0.2-4 Hz on
    lon and lat for ``waveform="chirp"``)."""
    if waveform == "chirp":
        return [(0.0, SystemIdConfig(axis=1, magnitude=0.006, waveform=2, t_fade_in_s=1.0, t_rec_s=24.0,
                                     t_fade_out_s=1.0, f_start_hz=0.2, f_stop_hz=4.0)),
                (27.0, SystemIdConfig(axis=2, magnitude=0.006, waveform=2, t_fade_in_s=1.0, t_rec_s=24.0,
                                      t_fade_out_s=1.0, f_start_hz=0.2, f_stop_hz=4.0))]
    mags = (0.012, 0.012, 0.01, 0.03)
    return [(6.0 * i, SystemIdConfig(axis=i + 1, magnitude=mags[i], waveform=0, t_unit_s=0.3,
                                     t_fade_in_s=0.5, t_rec_s=2.5, t_fade_out_s=0.0, open_loop=False))
            for i in range(4)]


def simulate(speed_m_s: float = 0.0, turbulence: str = "none", seed: int = 1, duration_s: float = 26.0,
             program=None, schedule: ObserverSchedule | None = None, burn_in_s: float = 2.0,
             nav_noise: tuple[float, float] = (3e-3, 0.05), live=None, live_truth_flapping: bool = False) -> OfflineRun:
    """Fly one run (see module docstring); ``turbulence`` a Dryden level of the scenario format.
    ``live``: a :class:`autopilot.identification_live.LiveIdentification` fed each step with the
    15 identification inputs (navigation-grade attitude/velocity, bias-corrected gyro, the
    observer's a1/b1 -- truth a1/b1 with ``live_truth_flapping`` -- and the commands)."""
    from autopilot.process import DEFAULT_WEIGHTS
    from sitl.model.options import PHYSICAL
    from sitl.model.state import A1, B1, ZD
    from sitl.model.trim import trim
    from sitl.scenario import parse_scenario
    from sitl.world.airframe import SimulatedAirframe

    sc = parse_scenario(f'[turbulence]\nlevel = "{turbulence}"\n') if turbulence != "none" else None
    af = SimulatedAirframe(sc, seed=seed)
    tr = trim(PHYSICAL, speed_m_s)
    x = list(tr.state)
    x[ZD] = -_ALT_M
    af.x = x
    dm = NominalDesignModel()
    ctl = Controller(design(dm, weights=DEFAULT_WEIGHTS), ControlLimits.from_actuators(PHYSICAL.limits))
    ctl.a1_hat, ctl.b1_hat = x[A1], x[B1]
    obs = RotorStateObserver(schedule or design_schedule("physical"))
    rng = np.random.default_rng(seed + 101)
    program = default_program() if program is None else program
    prog = [(t0 + burn_in_s, Manoeuvre(c, t0 + burn_in_s)) for t0, c in program]
    lims = af.limits
    n = int(round(duration_s / 0.0025))
    rec = np.zeros((n, 9))
    delta_prev = list(tr.controls[:4])
    imu_model = af.sensors.imu
    sig_att, sig_vel = nav_noise
    vel_ref_ned = None
    for k in range(n):
        s, _ = af.sense()
        t = s.time_usec * 1e-6
        xs = af.x
        gb = imu_model.gyro_bias_rad_s
        ab = imu_model.accel_bias_m_s2
        gyro = (s.xgyro - gb[0], s.ygyro - gb[1], s.zgyro - gb[2])
        acc = (s.xacc - ab[0], s.yacc - ab[1], s.zacc - ab[2])
        na = rng.standard_normal(5)
        euler = (xs[3] + sig_att * na[0], xs[4] + sig_att * na[1])
        vn, ve, vd = af.velocity_ned
        if vel_ref_ned is None:  # hold the trim's NED velocity (level flight)
            vel_ref_ned = (vn, ve, 0.0)
        uvw_g = _ned_to_body(xs[3], xs[4], xs[5], vn, ve, vd)
        vel = (uvw_g[0] + sig_vel * na[2], uvw_g[1] + sig_vel * na[3], uvw_g[2] + sig_vel * na[4])
        est = obs.update(gyro, acc, delta_prev, speed_m_s, 0.0025, euler, vel)
        delta = ctl.update(0.0025, (xs[0], xs[1], xs[2]), (xs[3], xs[4], xs[5]), (xs[6], xs[7], xs[8]),
                           _ned_to_body(xs[3], xs[4], xs[5], *vel_ref_ned), 0.0, schedule_speed=speed_m_s)
        axis = 0
        for _, m in prog:
            if m.phase(t) != "done" and t >= m.t0_s:
                i = m.index
                delta[i] = m.apply(t, delta[i])
                axis = i + 1
        delta = [min(max(d, lo), hi) for d, (lo, hi) in zip(delta, lims)]
        controls = [(d - 0.5 * (lo + hi)) / (0.5 * (hi - lo)) for d, (lo, hi) in zip(delta, lims)] + [1.0]
        af.advance(controls, True)
        if live is not None:
            fl = (xs[A1], xs[B1]) if live_truth_flapping else (est.a1_rad, est.b1_rad)
            live.push(t, (*vel, *gyro, *euler, *fl, *est.blade_pitch_rad, 1.0))
            live.poll(t)
        rec[k] = (t, xs[A1], xs[B1], est.a1_rad, est.b1_rad, *delta[:3], axis)
        rec[k, 8] = axis
        delta_prev = delta
    keep = rec[:, 0] >= burn_in_s
    r = rec[keep]
    return OfflineRun(r[:, 0], r[:, 1], r[:, 2], r[:, 3], r[:, 4], r[:, 5:8], r[:, 8].astype(int),
                      float(speed_m_s), turbulence)


def _ned_to_body(phi, theta, psi, vn, ve, vd):
    sf, cf, st, ct, sp, cp = (math.sin(phi), math.cos(phi), math.sin(theta), math.cos(theta),
                              math.sin(psi), math.cos(psi))
    u = ct * cp * vn + ct * sp * ve - st * vd
    v = (sf * st * cp - cf * sp) * vn + (sf * st * sp + cf * cp) * ve + sf * ct * vd
    w = (cf * st * cp + sf * sp) * vn + (cf * st * sp - sf * cp) * ve + cf * ct * vd
    return u, v, w


def score(run: OfflineRun) -> dict:
    """J_rms (deg, both outputs), d1(a1), d1(b1), d1_bar against truth over the whole run."""
    z = np.column_stack([run.a1_true, run.b1_true])
    zh = np.column_stack([run.a1_hat, run.b1_hat])
    da1 = metrics.d1(z[:, 0], zh[:, 0])
    db1 = metrics.d1(z[:, 1], zh[:, 1])
    return {"speed_m_s": run.speed_m_s, "turbulence": run.turbulence,
            "jrms_deg": metrics.jrms(np.degrees(z), np.degrees(zh)),
            "d1_a1": da1, "d1_b1": db1, "d1_bar": metrics.d1_overall((da1, db1)),
            "rms_a1_deg": float(np.degrees(np.std(z[:, 0]))), "rms_b1_deg": float(np.degrees(np.std(z[:, 1])))}


def sweep_delay(run: OfflineRun) -> dict:
    """eps(omega) of a1 over the lon sweep and b1 over the lat sweep (1-20 rad/s, gamma^2 >= 0.6)."""
    out = {}
    for name, axis, zt, zh in (("a1", 1, run.a1_true, run.a1_hat), ("b1", 2, run.b1_true, run.b1_hat)):
        sel = run.axis == axis
        if sel.sum() < 400 * 8:
            continue
        out[name] = metrics.on_axis_summary(zt[sel], zh[sel], 400.0, nperseg=400 * 8)
    return out
