"""Crash recovery in the autopilot process: the in-flight record on disk and the warm start of a
process restarted in the air (the shell around :mod:`autopilot.warmstart`).

* :class:`InFlightRecorder` writes ``STATE_DIR/instance-N/inflight.json`` every
  ``period_s`` (0.5 s) of sim time while the vehicle is armed and its filter initialised, and
  once more when it lands or disarms (``flying`` false). The write is atomic (temporary file,
  then ``os.replace``) but, unlike the parameters, **not fsync'ed**: the record exists for a
  process that dies (kill -9, an exception), after which the kernel still holds the written
  pages; after a power loss the helicopter is not flying anyway. A reader therefore sees the
  old or the new record, never a torn one, and the 400 Hz loop never waits for the disk.
* :class:`WarmStart`: created at start-up when a record says "armed and flying". At the first
  sensor sample the record must belong to this flight (:func:`autopilot.warmstart.record_usable`);
  then the navigation origin is restored, the autopilot answers armed with the recorded trim
  controls and the rotor at its setpoint while :class:`autopilot.warmstart.MotionAlignment`
  collects its window, the barometer must say airborne, and the filter is initialised in motion
  (samples after the solution's time replayed), the flight core armed and flying in LOITER where
  it is, with the recorded LQR integrators. Otherwise: a normal cold start (disarmed).
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from pathlib import Path

from autopilot.warmstart import (
    InFlightRecord,
    MotionAlignment,
    record_usable,
    reference_field_ned,
    resume_decision,
    rotor_lifting,
)
from sitl.common.geodesy import LocalFrame
from sitl.common.hil.codec import HIL_SENSOR_BARO, HIL_SENSOR_MAG

RECORD_NAME = "inflight.json"
#: controls low-pass time constant for the recorded trim, s
TRIM_TAU_S = 0.3
#: the alignment gives up after this much sim time without a solution (s): cold start
ALIGN_TIMEOUT_S = 3.0
#: mode flown after an in-flight restart (ArduPilot's watchdog restart keeps flying; we hold)
RESUME_MODE = "LOITER"


def stopping_point(pos_ned_m, vel_ned_m_s, accel_m_s2: float, accel_z_m_s2: float) -> tuple[float, float, float]:
    """Where a vehicle at ``pos_ned_m`` moving at ``vel_ned_m_s`` stops when it brakes at
    ``accel_m_s2`` horizontally and ``accel_z_m_s2`` vertically (NED, m)."""
    n, e, d = pos_ned_m
    vn, ve, vd = vel_ned_m_s
    vh = math.hypot(vn, ve)
    k = vh / (2.0 * max(accel_m_s2, 0.1))
    return n + vn * k, e + ve * k, d + vd * abs(vd) / (2.0 * max(accel_z_m_s2, 0.1))


def record_path(state_dir_instance: str | os.PathLike) -> Path:
    return Path(state_dir_instance) / RECORD_NAME


def write_record(path: str | os.PathLike, rec: InFlightRecord) -> None:
    """Atomic replace without fsync (see the module docstring)."""
    target = Path(path)
    fd, tmp = tempfile.mkstemp(prefix="." + target.name + ".", suffix=".tmp", dir=str(target.parent))
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(json.dumps(rec.to_json(), allow_nan=False))
        os.replace(tmp, target)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


def read_record(path: str | os.PathLike) -> tuple[InFlightRecord | None, str]:
    """The record and a note for the log; (None, why) when missing or unusable (a malformed
    record is ignored, never fatal: the vehicle then starts cold)."""
    try:
        with open(path, encoding="utf-8") as fh:
            data = json.load(fh)
    except FileNotFoundError:
        return None, "no in-flight record"
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        return None, f"in-flight record unreadable ({exc})"
    try:
        return InFlightRecord.from_json(data), "ok"
    except (ValueError, TypeError) as exc:
        return None, f"in-flight record malformed ({exc})"


class InFlightRecorder:
    """Keeps the in-flight record of one autopilot up to date (see the module docstring)."""

    def __init__(self, path: str | os.PathLike, period_s: float = 0.5, log=None) -> None:
        self.path = Path(path)
        self.period_s = period_s
        self.log = log or (lambda m: None)
        self._next_t = 0.0
        self._trim: list[float] | None = None
        self._last_t: float | None = None
        self._was_flying = False
        self.writes = 0
        self.errors = 0
        #: (sim time, STATUSTEXT) to send once more: a TCP ground station that reconnects after
        #: the restart has missed the first one
        self.repeat: tuple[float, str] | None = None

    def update(self, t: float, proc) -> None:
        """Called at the GCS period of the loop (100 Hz of sim time) with the process."""
        fc = proc.flight
        if self._last_t is not None and t < self._last_t:  # a new simulation (the SITL restarted)
            self._next_t, self._last_t, self._was_flying, self._trim = 0.0, None, False, None
            self.repeat = None
        if self.repeat is not None and t >= self.repeat[0]:
            fc._text(2, self.repeat[1])
            self.repeat = None
        if proc.warm is not None or proc.origin is None or not proc.nav.initialised:
            return
        flying = fc.armed and not fc.landed
        if flying:
            c = fc.controls
            dt = 0.0 if self._last_t is None else max(0.0, t - self._last_t)
            if self._trim is None:
                self._trim = list(c)
            else:
                k = min(1.0, dt / TRIM_TAU_S)
                self._trim = [a + k * (b - a) for a, b in zip(self._trim, c)]
        else:
            self._trim = None
        self._last_t = t
        if (flying or self._was_flying) and (t >= self._next_t or not flying):
            self._write(t, proc, flying)
        self._was_flying = flying

    def _write(self, t: float, proc, flying: bool) -> None:
        fc = proc.flight
        sol = proc.nav.solution()
        o = proc.origin
        trim = self._trim or list(fc.controls)
        trim = [max(-1.0, min(1.0, v)) for v in trim[:4]] + [max(0.0, min(1.5, trim[4]))]
        rec = InFlightRecord(t, bool(fc.armed), flying, fc.mode, (o.lat_deg, o.lon_deg, o.alt_m),
                             tuple(float(v) for v in fc.home_ned), tuple(sol.gyro_bias_rad_s),
                             tuple(sol.accel_bias_m_s2), float(sol.baro_datum_m), tuple(trim),
                             tuple(float(v) for v in fc.ctl.z))
        self._next_t = t + self.period_s
        try:
            write_record(self.path, rec)
            self.writes += 1
        except (OSError, ValueError) as exc:  # a full disk must not stop the flight
            self.errors += 1
            if self.errors == 1:
                self.log(f"in-flight record not written: {exc}")


class WarmStart:
    """The restart-in-flight sequence of one process (see the module docstring)."""

    def __init__(self, rec: InFlightRecord, log) -> None:
        self.rec = rec
        self.log = log
        self.align: MotionAlignment | None = None
        self._t0: float | None = None
        self.result = None

    # --- hooks called by the process -----------------------------------------------------------
    def on_gps(self, proc, fix) -> None:
        if self.align is None or fix.fix_type < 3 or proc.origin is None:
            return
        n, e, d = proc.origin.lla_to_ned(fix.lat_deg, fix.lon_deg, fix.alt_msl_m)
        self.align.gps(fix.time_usec * 1e-6, (n, e, d), (fix.vn_m_s, fix.ve_m_s, fix.vd_m_s))
        self._fix_stamps.append((fix.time_usec * 1e-6, (n, e, d), (fix.vn_m_s, fix.ve_m_s, fix.vd_m_s)))

    def on_sensor(self, proc, s, t: float) -> list[float] | None:
        """Controls to send while aligning; None when the warm start is over (resumed, or a
        cold start: ``proc.warm`` is then None)."""
        rec = self.rec
        if self.align is None:
            verdict = record_usable(rec, t)
            if not verdict.resume:
                self.log(f"restart: cold start ({verdict.reason})")
                return self._cold(proc)
            cfg = proc.nav_config
            self.align = MotionAlignment(rec.gyro_bias_rad_s, rec.accel_bias_m_s2, cfg.gps_latency_s,
                                         reference_field_ned(cfg.mag_declination_rad, cfg.mag_inclination_rad),
                                         gps_vel_std_m_s=cfg.gps_vel_std_m_s, baro_datum_m=rec.baro_datum_m)
            self._fix_stamps: list[tuple] = []
            self._t0 = t
            proc.origin = LocalFrame(*rec.origin)
            fc = proc.flight
            fc.armed = True  # the HIL answers say armed: the engine keeps running
            fc.mode = RESUME_MODE
            st = fc.status  # what the GCS sees meanwhile: armed, flying, LOITER
            st.armed, st.mode, st.landed, st.landed_state = True, RESUME_MODE, False, 2
            self.log(f"restart in flight? {verdict.reason}: aligning the navigation filter in motion")
            if proc.last_gps is not None:  # this step's fix arrived before the origin was set
                self.on_gps(proc, proc.last_gps)
        mag = (s.xmag_gauss, s.ymag_gauss, s.zmag_gauss) if s.fields_updated & HIL_SENSOR_MAG else None
        self.align.imu(t, (s.xgyro_rad_s, s.ygyro_rad_s, s.zgyro_rad_s), (s.xacc_m_s2, s.yacc_m_s2, s.zacc_m_s2),
                       mag)
        if s.fields_updated & HIL_SENSOR_BARO:
            self.align.baro(t, s.pressure_alt_m - proc.origin.alt_m)
        try:
            res = self.align.solve()
        except ValueError as exc:
            res = None
            if t - self._t0 > ALIGN_TIMEOUT_S:
                self.log(f"restart: alignment failed ({exc}): cold start")
                return self._cold(proc)
        if res is None:
            if t - self._t0 > ALIGN_TIMEOUT_S:
                self.log("restart: no GPS window for the alignment: cold start")
                return self._cold(proc)
            return self._trim_controls(proc)
        height = -res.pos_ned_m[2] + rec.home_ned_m[2]
        fix = proc.last_gps.fix_type if proc.last_gps is not None else 0
        verdict = resume_decision(rec, height, fix)
        if not verdict.resume:
            self.log(f"restart: cold start ({verdict.reason})")
            return self._cold(proc)
        self._resume(proc, res, t, verdict.reason)
        return None

    # --- outcomes ---------------------------------------------------------------------------------
    def _trim_controls(self, proc) -> list[float]:
        c = list(self.rec.trim)
        c[4] = proc.flight.p.rotor_setpoint
        proc.flight.controls = c
        return c

    def _cold(self, proc) -> None:
        proc.warm = None
        proc._reset_vehicle()
        return None

    def _resume(self, proc, res, t: float, why: str) -> None:
        from autopilot.process import NavView

        rec = self.rec
        cfg = proc.nav_config
        nav = proc.nav
        nav.initialise_in_flight(res.t_s, res.q_wxyz, res.vel_ned_m_s, res.pos_ned_m, rec.gyro_bias_rad_s,
                                 rec.accel_bias_m_s2, rec.baro_datum_m,
                                 {"tilt": res.tilt_std_rad, "heading": res.heading_std_rad,
                                  "vel": max(cfg.gps_vel_std_m_s, 0.15), "pos_h": max(cfg.gps_pos_h_std_m, 0.5),
                                  "pos_v": 0.5, "gyro_bias": 0.003, "accel_bias": 0.1, "baro": 0.3})
        # replay what came after the solution's time (up to and including this sample)
        fixes = [f for f in self._fix_stamps if f[0] - cfg.gps_latency_s > res.t_s + 1e-9]
        baro = self.align.baro_after(res.t_s)
        for k in self.align.samples_after(res.t_s):
            tk, gyro, acc, mag = self.align.sample(k)
            while fixes and fixes[0][0] <= tk + 1e-9:
                ts, p, v = fixes.pop(0)
                nav.update_gps(ts, p, v)
            nav.predict(tk, gyro, acc)
            if mag is not None:
                nav.update_mag(tk, mag)
            while baro and baro[0][0] <= tk + 1e-9:
                nav.update_baro(*baro.pop(0))
        fc = proc.flight
        view = NavView(nav)
        fc.t = t
        fc.nav = view
        fc.armed = True
        fc.landed = False
        fc.phase = "fly"
        fc.spool = fc.p.rotor_setpoint
        fc.spool_start_s = t - fc.p.spool_time_s - fc.p.spool_settle_s - 1.0
        fc.home_ned = rec.home_ned_m
        fc.mode = RESUME_MODE
        fc.set_mode(RESUME_MODE)
        # hold at the stopping point (as ArduPilot's loiter): braking from the current velocity at
        # WPNAV_ACCEL / the vertical limit, then holding there, nose where it is
        stop = stopping_point(view.pos_ned_m, view.vel_ned_m_s, fc.guide.limits.accel, fc.guide.limits.accel_z)
        fc.target_ned = stop
        fc.guide.hold(stop, view.vel_ned_m_s)
        fc.psi_ref = view.euler_rad[2]
        fc.target_yaw = view.euler_rad[2]
        fc.ctl.z = [float(v) for v in rec.integrators]
        lifting = rotor_lifting(res.specific_force_norm_m_s2)
        text = f"Autopilot restarted in flight: armed, {RESUME_MODE}"
        fc._text(2, text)  # MAV_SEVERITY_CRITICAL, as ArduPilot's watchdog report
        if proc.recorder is not None:  # once more, 3 s later, for ground stations reconnecting
            proc.recorder.repeat = (t + 3.0, f"{text} at {t:.1f} s")
        self.result = res
        e = view.euler_rad
        self.log(f"{text} ({why}; was {rec.mode}); filter aligned in motion over {res.window_s:.2f} s: "
                 f"roll {math.degrees(e[0]):.1f} pitch {math.degrees(e[1]):.1f} yaw {math.degrees(e[2]):.1f} deg, "
                 f"v {res.vel_ned_m_s[0]:.2f} {res.vel_ned_m_s[1]:.2f} {res.vel_ned_m_s[2]:.2f} m/s, "
                 f"mean accel {math.hypot(*res.mean_accel_ned_m_s2[:2]):.2f} m/s^2 horizontal, "
                 f"rotor {'carrying the weight' if lifting else 'NOT carrying the weight'} "
                 f"(|f| {res.specific_force_norm_m_s2:.2f} m/s^2), {t - self._t0:.2f} s after the restart")
        proc.warm = None


def attach(proc, state_dir_instance: str | os.PathLike) -> str:
    """Give ``proc`` (an AutopilotProcess, before :meth:`run`) its recorder and, when the
    record says it was flying, its warm start. Returns a line for the log."""
    path = record_path(state_dir_instance)
    proc.recorder = InFlightRecorder(path, log=proc.log)
    rec, why = read_record(path)
    if rec is None:
        return f"in-flight record: {why}"
    if not (rec.armed and rec.flying):
        return "in-flight record: on the ground"
    proc.warm = WarmStart(rec, proc.log)
    return f"in-flight record of {rec.t_s:.3f} s says armed and flying in {rec.mode}: warm start if the sensors agree"
