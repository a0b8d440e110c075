"""The flight core: modes, arming, take-off, landing, RTL, GUIDED targets (no sockets).

:class:`FlightCore` is driven at the IMU rate by the process loop with the navigation solution
and returns the HIL controls. It implements :class:`autopilot.vehicle_api.VehicleCommands` and
fills a :class:`VehicleStatus`. Everything runs on sim time passed in.

Phases of a flight (ArduPilot Copter behaviour where it applies):

* disarmed: engine off, collective at minimum, cyclic and pedal centred;
* armed on the ground: the rotor runs up through the governor (the governor setpoint ramps
  0 -> 1 over ``spool_time_s``); a take-off asked for during the run-up is accepted and waits:
  the climb starts once the rotor is spooled (a mode change or a disarm cancels it);
* take-off (GUIDED/AUTO, NAV_TAKEOFF): climb at ``speed_up`` to the target height above the
  take-off point, then hold position; the controller's integrators run once airborne;
* LOITER/GUIDED hold, GUIDED position/velocity/yaw targets, legs with acceptance radius;
* RTL: climb to ``rtl_alt_m`` (if lower), return at ``rtl_speed``, land;
* LAND: descend at ``land_speed`` (``speed_down`` above 10 m); touchdown = a descent demand that
  produces no descent for ``touchdown_s`` near the ground; then collective to minimum and
  disarm after ``disarm_delay_s``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from autopilot.control.controller import Controller, ControlLimits
from autopilot.guidance import GuidanceLimits, LegGuidance, wrap_pi, yaw_toward
from autopilot.vehicle_api import MODES, CommandResult, VehicleStatus

ACCEPTED, TEMP_REJECTED, DENIED, UNSUPPORTED, FAILED, IN_PROGRESS = 0, 1, 2, 3, 4, 5
SEV_CRITICAL, SEV_ERROR, SEV_WARNING, SEV_NOTICE, SEV_INFO = 2, 3, 4, 5, 6

G = 9.81

FLYABLE_MODES = {"GUIDED", "LOITER", "RTL", "LAND", "AUTO", "STABILIZE", "ALT_HOLD", "POSHOLD",
                 "BRAKE", "SYSTEMID"}


@dataclass
class FlightParams:
    """Tunables in SI units (the MAVLink parameters map onto these)."""

    wp_speed: float = 5.0
    speed_up: float = 2.5
    speed_down: float = 1.5
    accel: float = 2.5
    wp_radius: float = 2.0
    land_speed: float = 0.5
    rtl_alt_m: float = 15.0
    rtl_speed: float = 0.0  # 0: wp_speed
    takeoff_alt_m: float = 10.0
    spool_time_s: float = 8.0
    spool_settle_s: float = 2.0
    disarm_delay_s: float = 2.0
    touchdown_s: float = 1.0
    yaw_rate_max: float = math.radians(45.0)
    face_travel_m: float = 5.0  # legs longer than this turn the nose along the track
    max_speed: float = 20.0
    velocity_timeout_s: float = 3.0  # GUIDED velocity targets expire like ArduPilot's
    max_tilt_rad: float = math.radians(30.0)  # ANGLE_MAX: bound on the attitude feed-forward
    track_align_rad: float = math.radians(20.0)  # nose this far off a long leg: slow down
    turn_speed: float = 2.0  # m/s while turning onto the leg
    rotor_setpoint: float = 1.0  # governor setpoint, fraction of the nominal rotor speed
    arming_check: float = 1.0  # 0: no pre-arm checks (ARMING_CHECK)
    # SYSTEMID excitation (SID_* parameters; autopilot/sysid.py)
    sid_axis: float = 1.0  # 1 lon, 2 lat, 3 col, 4 ped, 5 throttle
    sid_magnitude: float = 0.01  # rad (throttle: setpoint fraction)
    sid_t_fade_in_s: float = 1.0
    sid_t_rec_s: float = 5.0
    sid_t_fade_out_s: float = 1.0
    sid_f_start_hz: float = 0.5
    sid_f_stop_hz: float = 5.0
    sid_waveform: float = 0.0  # 0 3211, 1 doublet, 2 chirp
    sid_t_unit_s: float = 0.3
    sid_open_loop: float = 0.0  # XC_SID_OPENLOOP: 1 freezes the excited axis's feedback
    # online identification (XC_ID_*; autopilot/identification_live.py)
    id_enable: float = 1.0
    id_method: float = 2.0  # 0 dm, 1 mdm, 2 rls (XC_ID_METHOD)
    id_window: float = 150.0
    # reconfigurable control (XC_RFC_*; autopilot/reconfig/)
    rfc_mode: float = 0.0  # 0 fixed gains, 1 LQR redesign, 2 NN-RFC
    rfc_threshold: float = 0.1  # relative model change that triggers a redesign
    rfc_excite: float = 1.0  # XC_RFC_EXCITE: 0 off, 1 after a fault or hover error (mode 1), 2 also periodically
    rfc_exc_magnitude: float = 0.005  # XC_RFC_EXC_MAG (rad)
    rfc_exc_period_s: float = 20.0  # XC_RFC_EXC_PER (s of steady hover)
    rfc_rnorm: float = 1.0  # XC_RFC_RNORM: 0..1, exponent of the effectiveness normalisation of R


class FlightCore:
    """See module docstring. ``schedule``: LQR gain schedule from the design model."""

    def __init__(self, schedule, limits: ControlLimits, params: FlightParams | None = None,
                 hil_ranges: tuple[tuple[float, float], ...] | None = None) -> None:
        self.p = params or FlightParams()
        self.limits = limits
        self.ctl = Controller(schedule, limits)
        self.guide = LegGuidance(GuidanceLimits(self.p.wp_speed, self.p.speed_up,
                                                self.p.speed_down, self.p.accel))
        self.hil_ranges = hil_ranges or (limits.lon_rad, limits.lat_rad, limits.col_rad,
                                         limits.ped_rad)
        self.status = VehicleStatus()
        self.armed = False
        self.mode = "STABILIZE"
        self.landed = True
        self.spool = 0.0  # governor setpoint fraction commanded
        self.spool_start_s: float | None = None
        self.phase = "idle"  # idle, spool, takeoff, fly, land, landed_wait
        self.home_ned = (0.0, 0.0, 0.0)
        self.target_ned: tuple[float, float, float] | None = None
        self.target_yaw: float | None = None
        self.psi_ref = 0.0
        self.vel_target: tuple[float, float, float] | None = None
        self.vel_target_t = 0.0
        self.yaw_rate_target: float | None = None
        self.speed_override: float | None = None
        self.rtl_stage = ""
        self.land_still_s = 0.0
        self.touchdown_t: float | None = None
        self.t = 0.0
        self.nav = None
        self.nav_ok = False
        self.gps_ok = False
        self.fix_type = 0
        self.controls = [0.0, 0.0, -1.0, 0.0, 0.0]
        self.mission_runner = None  # AUTO executes this (set by the process; see auto.py)
        self.rtl_in_auto = False  # a NAV_RETURN_TO_LAUNCH item flown without leaving AUTO
        self._prev_vel_ref = None
        self._acc_ff = [0.0, 0.0, 0.0]
        self._turning_to_track = False
        #: (t, (u, v, w)): the navigation velocity in body axes (m/s) of the flying step at sim
        #: time t (the estimation hook reuses it instead of rotating again)
        self.vel_body_at: tuple[float, tuple[float, float, float]] | None = None
        #: why the fuel forbids arming (set by the process from the fuel gauge), or None
        self.fuel_prearm: str | None = None
        from autopilot.sysid import SystemIdMode

        self.sysid = SystemIdMode()  # the SYSTEMID mode (mode 25)
        #: the reconfiguration's automatic excitation (autopilot/reconfig/excitation.py), or None
        self.excitation = None
        #: take-off height (m above home) accepted during the rotor run-up, flown once spooled
        self.pending_takeoff_alt_m: float | None = None

    # ------------------------------------------------------------------ helpers
    def _text(self, sev: int, text: str) -> None:
        self.status.statustexts.append((sev, text))

    def _pos(self):
        return self.nav.pos_ned_m

    def _alt_above_home(self) -> float:
        return self.home_ned[2] - self._pos()[2]

    def rotor_spooled(self) -> bool:
        return (self.armed and self.spool >= self.p.rotor_setpoint and self.spool_start_s is not None
                and self.t - self.spool_start_s >= self.p.spool_time_s + self.p.spool_settle_s)

    def _hold_here(self) -> None:
        pos = self._pos()
        self.target_ned = tuple(pos)
        self.guide.hold(pos, self.nav.vel_ned_m_s)
        self.vel_target = None

    # ------------------------------------------------------------------ commands
    def arm(self, force: bool = False) -> CommandResult:
        if self.armed:
            return CommandResult(ACCEPTED, "already armed")
        if not force and self.p.arming_check:
            reasons = []
            if not self.nav_ok:
                reasons.append("navigation filter not healthy")
            if self.fix_type < 3:
                reasons.append("no 3D GPS fix")
            if not self.landed:
                reasons.append("not on the ground")
            if self.spool > 0.0:
                reasons.append("rotor not stopped")
            if self.mode not in ("STABILIZE", "GUIDED", "LOITER", "ALT_HOLD", "POSHOLD", "AUTO",
                                 "BRAKE"):  # BRAKE: MAVSDK's "Hold" on the ArduPilot profile
                reasons.append(f"cannot arm in {self.mode}")
            if self.fuel_prearm is not None:  # at or below BATT_LOW_MAH
                reasons.append(self.fuel_prearm)
            if reasons:
                text = "PreArm: " + "; ".join(reasons)
                self._text(SEV_CRITICAL, text)
                return CommandResult(DENIED, text)
        self.armed = True
        self.spool_start_s = self.t
        self.phase = "spool"
        self.ctl.reset()
        if self.nav is not None:
            self.home_ned = tuple(self._pos())
            self.psi_ref = self.nav.euler_rad[2]
            self._hold_here()
        self._text(SEV_INFO, "Arming motors: rotor run-up")
        return CommandResult(ACCEPTED)

    def disarm(self, force: bool = False) -> CommandResult:
        if not self.armed:
            return CommandResult(ACCEPTED, "already disarmed")
        if not self.landed and not force:
            self._text(SEV_WARNING, "Disarm refused: flying (use force)")
            return CommandResult(DENIED, "flying")
        self._do_disarm("Disarming motors")
        return CommandResult(ACCEPTED)

    def _do_disarm(self, why: str) -> None:
        self.armed = False
        self.spool = 0.0
        self.spool_start_s = None
        self.phase = "idle"
        self.pending_takeoff_alt_m = None
        self._text(SEV_INFO, why)

    def set_mode(self, name: str) -> CommandResult:
        name = name.upper()
        if name not in MODES:
            return CommandResult(UNSUPPORTED, f"unknown mode {name}")
        if name not in FLYABLE_MODES:
            self._text(SEV_WARNING, f"Mode {name} not available")
            return CommandResult(DENIED, f"mode {name} not available")
        if name == "AUTO" and self.mission_runner is None:
            return CommandResult(DENIED, "no mission")
        if name in ("RTL", "LAND") and self.landed and not self.armed:
            self.mode = name
            return CommandResult(ACCEPTED)
        if name == "SYSTEMID" or self.sysid.active:
            if name == "SYSTEMID":
                if self.sysid.active:
                    return CommandResult(ACCEPTED)
                why = self.sysid.start(self)
                if why is not None:
                    self._text(SEV_WARNING, why)
                    return CommandResult(DENIED, why)
                self.mode = name
                self._text(SEV_INFO, "Mode SYSTEMID")
                return CommandResult(ACCEPTED)
            self.sysid.abort()  # any other mode (pilot, failsafe, fence) ends the manoeuvre
        prev = self.mode
        self.mode = name
        self.rtl_in_auto = False
        if name != prev:
            self.pending_takeoff_alt_m = None  # a take-off waiting for the run-up is cancelled
        if self.nav is not None and not self.landed:
            if name in ("LOITER", "GUIDED", "POSHOLD", "BRAKE", "ALT_HOLD", "STABILIZE"):
                self._hold_here()
            elif name == "RTL":
                self._start_rtl()
            elif name == "LAND":
                self._start_land()
            elif name == "AUTO" and self.mission_runner is not None:
                self.mission_runner.start(self)
        elif name == "AUTO" and self.mission_runner is not None:
            self.mission_runner.start(self)
        if prev != name:
            self._text(SEV_INFO, f"Mode {name}")
        return CommandResult(ACCEPTED)

    def takeoff(self, altitude_rel_m: float) -> CommandResult:
        if self.mode not in ("GUIDED", "AUTO"):
            return CommandResult(DENIED, "takeoff needs GUIDED")
        if not self.armed:
            return CommandResult(DENIED, "not armed")
        if not self.landed:
            return CommandResult(DENIED, "already flying")
        if not self.rotor_spooled():
            # arm() then takeoff() at once (MAVSDK, MAVProxy): accepted now, the climb starts in
            # update() when the rotor is at speed; a mode change or a disarm cancels it
            self.pending_takeoff_alt_m = float(altitude_rel_m)
            self._text(SEV_INFO, "Takeoff: climb starts when the rotor is at speed")
            return CommandResult(ACCEPTED, "rotor running up")
        return self._start_takeoff(altitude_rel_m)

    def _start_takeoff(self, altitude_rel_m: float) -> CommandResult:
        self.pending_takeoff_alt_m = None
        alt = altitude_rel_m if altitude_rel_m > 0.5 else self.p.takeoff_alt_m
        pos = self._pos()
        self.home_ned = tuple(pos) if self.home_ned is None else self.home_ned
        self.target_ned = (pos[0], pos[1], pos[2] - alt)
        self.guide.set_leg(pos, self.target_ned, (0.0, 0.0, 0.0))
        self.phase = "takeoff"
        self.psi_ref = self.nav.euler_rad[2]
        self.target_yaw = self.psi_ref
        self._text(SEV_INFO, f"Takeoff to {alt:.1f} m")
        return CommandResult(ACCEPTED)

    def land(self) -> CommandResult:
        return self.set_mode("LAND")

    def return_to_launch(self) -> CommandResult:
        return self.set_mode("RTL")

    def _guided_ready(self) -> CommandResult | None:
        if self.mode != "GUIDED":
            return CommandResult(DENIED, "not in GUIDED")
        if self.landed or self.phase not in ("fly", "takeoff"):
            return CommandResult(DENIED, "not flying")
        return None

    def goto_ned(self, north_m, east_m, down_m, yaw_rad=None, speed_m_s=None) -> CommandResult:
        bad = self._guided_ready()
        if bad:
            return bad
        vals = (north_m, east_m, down_m)
        if not all(math.isfinite(v) for v in vals):
            return CommandResult(DENIED, "target not finite")
        self.target_ned = vals
        self.guide.set_leg(self._pos(), vals)
        self.target_yaw = yaw_rad
        self.vel_target = None
        self.speed_override = speed_m_s if speed_m_s else self.speed_override
        self.phase = "fly"
        return CommandResult(ACCEPTED)

    def goto_global(self, lat_deg, lon_deg, alt_rel_m, yaw_rad=None) -> CommandResult:
        return CommandResult(UNSUPPORTED, "needs the geodetic frame (process level)")

    def set_velocity_ned(self, vn, ve, vd, yaw_rad=None, yaw_rate_rad_s=None) -> CommandResult:
        bad = self._guided_ready()
        if bad:
            return bad
        v = (vn, ve, vd)
        if not all(math.isfinite(c) for c in v):
            return CommandResult(DENIED, "velocity not finite")
        s = math.hypot(vn, ve)
        if s > self.p.max_speed:
            v = (vn * self.p.max_speed / s, ve * self.p.max_speed / s, vd)
        self.vel_target = v
        self.vel_target_t = self.t
        self.target_yaw = yaw_rad
        self.yaw_rate_target = yaw_rate_rad_s
        self.phase = "fly"
        return CommandResult(ACCEPTED)

    def set_yaw(self, yaw_rad, rate_rad_s=None, relative=False) -> CommandResult:
        if self.landed:
            return CommandResult(DENIED, "not flying")
        y = yaw_rad + (self.nav.euler_rad[2] if relative else 0.0)
        self.target_yaw = wrap_pi(y)
        return CommandResult(ACCEPTED)

    def set_speed(self, speed_m_s) -> CommandResult:
        if not (0.0 < speed_m_s <= self.p.max_speed):
            return CommandResult(DENIED, f"speed {speed_m_s} outside 0..{self.p.max_speed}")
        self.speed_override = speed_m_s
        return CommandResult(ACCEPTED)

    def set_home(self, lat_deg, lon_deg, alt_m) -> CommandResult:
        if self.nav is not None:
            self.home_ned = tuple(self._pos())
        return CommandResult(ACCEPTED)

    # ------------------------------------------------------------------ mode logic
    def _start_rtl(self) -> None:
        pos = self._pos()
        up = max(self.p.rtl_alt_m, self._alt_above_home())
        climb_to = (pos[0], pos[1], self.home_ned[2] - up)
        self.rtl_stage = "climb"
        self.target_ned = climb_to
        self.guide.set_leg(pos, climb_to, self.nav.vel_ned_m_s)
        self.target_yaw = None
        self.vel_target = None

    def _start_land(self, spot_ne: tuple[float, float] | None = None) -> None:
        """Descend over ``spot_ne`` (NED north, east; default: where we are)."""
        self.phase = "land"
        self.land_still_s = 0.0
        pos = self._pos()
        n, e = spot_ne if spot_ne is not None else (pos[0], pos[1])
        self.target_ned = (n, e, pos[2])
        self.guide.set_leg(pos, self.target_ned, self.nav.vel_ned_m_s)
        self.vel_target = None

    def _update_rtl(self) -> None:
        g = self.guide
        if self.rtl_stage == "climb" and g.distance_m < 1.0:
            pos = self._pos()
            tgt = (self.home_ned[0], self.home_ned[1], pos[2])
            self.rtl_stage = "return"
            self.target_ned = tgt
            g.set_leg(pos, tgt)
        elif self.rtl_stage == "return" and g.distance_m < max(self.p.wp_radius, 1.0) and \
                math.hypot(*self.nav.vel_ned_m_s[:2]) < 1.0:
            self.rtl_stage = "land"
            self._start_land((self.home_ned[0], self.home_ned[1]))

    def _land_velocity(self, dt: float) -> tuple[float, float, float]:
        """Hold the landing spot horizontally and descend."""
        pos = self._pos()
        vn, ve, _ = self.guide.update((pos[0], pos[1], self.target_ned[2]), dt)
        height = self._alt_above_home()
        vd = self.p.land_speed if height < 10.0 else self.p.speed_down
        return vn, ve, vd

    # ------------------------------------------------------------------ the 400 Hz update
    def update(self, t: float, dt: float, nav, nav_ok: bool, fix_type: int) -> list[float]:
        """Controls (HIL: 4 x -1..1, governor 0..1) for this step."""
        self.t = t
        self.nav = nav
        self.nav_ok = nav_ok
        g, p = self.guide.limits, self.p  # parameters may change in flight
        g.speed, g.speed_up, g.speed_down, g.accel = p.wp_speed, p.speed_up, p.speed_down, p.accel
        self.fix_type = fix_type
        if not self.armed:
            self.controls = [0.0, 0.0, -1.0, 0.0, 0.0]
            self._fill_status()
            return self.controls
        # rotor run-up through the governor setpoint
        target = self.p.rotor_setpoint
        if self.spool != target:
            ramp = target * (t - self.spool_start_s) / max(self.p.spool_time_s, 1e-3)
            self.spool = target if ramp >= target or self.spool > target else ramp
        euler = nav.euler_rad
        if self.pending_takeoff_alt_m is not None and self.phase == "spool" and self.rotor_spooled():
            self._start_takeoff(self.pending_takeoff_alt_m)  # accepted during the run-up
        if self.landed and self.phase in ("spool", "idle", "landed_wait"):
            # on the ground: collective flat, cyclic neutral, pedal to hold the torque
            self.psi_ref = euler[2]
            if self.mode == "AUTO" and self.mission_runner is not None and self.phase == "spool":
                self.mission_runner.on_ground(self)
            if self.phase == "landed_wait" and self.touchdown_t is not None and \
                    t - self.touchdown_t >= self.p.disarm_delay_s:
                self._do_disarm("Landed: disarming")
            self.controls = self._ground_controls()
            self._fill_status()
            return self.controls
        vel_ref = self._velocity_reference(dt)
        # acceleration demand (NED) from the slewed velocity reference, low-passed
        if self._prev_vel_ref is None:
            self._prev_vel_ref = vel_ref
        k = min(1.0, dt / 0.1)
        for i in range(3):
            a = (vel_ref[i] - self._prev_vel_ref[i]) / dt
            self._acc_ff[i] += k * (a - self._acc_ff[i])
        self._prev_vel_ref = vel_ref
        # yaw reference
        desired = self.target_yaw
        if desired is None and self.yaw_rate_target is not None:
            desired = wrap_pi(self.psi_ref + self.yaw_rate_target * 0.5)
        if desired is None and self.phase in ("fly",) and self.target_ned is not None:
            pos = self._pos()
            dn, de = self.target_ned[0] - pos[0], self.target_ned[1] - pos[1]
            if math.hypot(dn, de) > self.p.face_travel_m:
                desired = math.atan2(de, dn)
        self._turning_to_track = False
        if desired is not None:
            if self.target_yaw is None and abs(wrap_pi(desired - euler[2])) > self.p.track_align_rad:
                self._turning_to_track = True
            self.psi_ref = yaw_toward(self.psi_ref, desired, self.p.yaw_rate_max, dt)
        # body-axis velocity reference and schedule speed
        sf, cf = math.sin(euler[0]), math.cos(euler[0])
        st, ct = math.sin(euler[1]), math.cos(euler[1])
        sp, cp = math.sin(euler[2]), math.cos(euler[2])
        vn, ve, vd = vel_ref
        ub = ct * cp * vn + ct * sp * ve - st * vd
        vb = (sf * st * cp - cf * sp) * vn + (sf * st * sp + cf * cp) * ve + sf * ct * vd
        wb = (cf * st * cp + sf * sp) * vn + (cf * st * sp - sf * cp) * ve + cf * ct * vd
        v = nav.vel_ned_m_s
        u_m = ct * cp * v[0] + ct * sp * v[1] - st * v[2]
        v_m = (sf * st * cp - cf * sp) * v[0] + (sf * st * sp + cf * cp) * v[1] + sf * ct * v[2]
        w_m = (cf * st * cp + sf * sp) * v[0] + (cf * st * sp - sf * cp) * v[1] + cf * ct * v[2]
        self.vel_body_at = (t, (u_m, v_m, w_m))
        airborne = not self.landed
        sched = max(0.0, min(20.0, math.hypot(vn, ve) if ub > 0 else 0.0))
        an, ae = self._acc_ff[0], self._acc_ff[1]
        a_fwd = an * cp + ae * sp
        a_right = -an * sp + ae * cp
        att_ff = (math.atan2(a_right, G), -math.atan2(a_fwd, G)) if airborne else (0.0, 0.0)
        tilt = self.p.max_tilt_rad
        att_ff = (max(-tilt, min(tilt, att_ff[0])), max(-tilt, min(tilt, att_ff[1])))
        delta = self.ctl.update(dt, (u_m, v_m, w_m), euler, nav.body_rate_rad_s, (ub, vb, wb),
                                self.psi_ref, integrate=airborne, schedule_speed=sched,
                                attitude_ff=att_ff)
        self._check_liftoff_touchdown(dt)
        spool = self.spool
        if self.sysid.active:
            delta, spool = self.sysid.step(self, delta, spool)
        elif self.excitation is not None and self.excitation.active:  # XC_RFC_EXCITE (reconfig/excitation.py)
            delta = self.excitation.apply(self.t, delta)
        self.controls = self._to_hil(delta, spool)
        self._fill_status()
        return self.controls

    def _velocity_reference(self, dt: float) -> tuple[float, float, float]:
        pos = self._pos()
        if self.phase == "land":
            return self._land_velocity(dt)
        if self.mode == "RTL" or self.rtl_in_auto:
            self._update_rtl()
            if self.phase == "land":
                return self._land_velocity(dt)
        if self.mode == "AUTO" and self.mission_runner is not None and self.phase != "takeoff" \
                and not self.rtl_in_auto:
            self.mission_runner.update(self, dt)
            if self.phase == "land":
                return self._land_velocity(dt)
        if self.vel_target is not None:
            if self.t - self.vel_target_t > self.p.velocity_timeout_s:
                self._text(SEV_INFO, "GUIDED velocity target expired: holding")
                self._hold_here()
            else:
                g = self.guide
                # slew toward the velocity target at the acceleration limit
                c = g.v_cmd
                dh = g.limits.accel * dt
                out = []
                for k in range(3):
                    d = self.vel_target[k] - c[k]
                    out.append(c[k] + max(-dh, min(dh, d)))
                g.v_cmd = out
                return tuple(out)
        speed = self.speed_override or self.p.wp_speed
        if (self.mode == "RTL" or self.rtl_in_auto) and self.p.rtl_speed > 0:
            speed = self.p.rtl_speed
        if self._turning_to_track:
            # a helicopter turns its nose onto a long leg before it speeds up along it
            speed = min(speed, self.p.turn_speed)
        v = self.guide.update(pos, dt, speed)
        if self.phase == "takeoff" and self.guide.distance_m < 0.5:
            self.phase = "fly"
            self._text(SEV_INFO, "Takeoff complete")
        return v

    def _check_liftoff_touchdown(self, dt: float) -> None:
        height = self._alt_above_home()
        vz = self.nav.vel_ned_m_s[2]
        if self.landed:
            if height > 0.5 or vz < -0.3:
                self.landed = False
                self._text(SEV_INFO, "Airborne")
            return
        if self.phase == "land":
            if height < 1.5 and abs(vz) < 0.15:
                self.land_still_s += dt
            else:
                self.land_still_s = 0.0
            if self.land_still_s >= self.p.touchdown_s:
                self.landed = True
                self.phase = "landed_wait"
                self.touchdown_t = self.t
                self._text(SEV_INFO, "Landed")
                if self.mission_runner is not None and self.mode == "AUTO":
                    self.mission_runner.landed(self)

    def _ground_controls(self) -> list[float]:
        lim = self.limits
        d_ped = float(self.ctl.schedule[0].delta0[3]) * self.spool * self.spool
        col = 0.0 if self.phase != "landed_wait" else lim.col_rad[0]
        return self._to_hil((0.0, 0.0, max(col, lim.col_rad[0]), d_ped), self.spool)

    def _to_hil(self, delta, throttle: float) -> list[float]:
        out = []
        for d, (lo, hi) in zip(delta, self.hil_ranges):
            c = 2.0 * (d - lo) / (hi - lo) - 1.0
            out.append(-1.0 if c < -1.0 else (1.0 if c > 1.0 else c))
        out.append(throttle)
        return out

    def _fill_status(self) -> None:
        s = self.status
        s.time_s = self.t
        s.armed = self.armed
        s.mode = self.mode
        s.landed = self.landed
        s.landed_state = 1 if self.landed else (4 if self.phase == "land" else
                                                (3 if self.phase == "takeoff" else 2))
        s.actuators = tuple(self.controls)
        s.prearm_ok = self.armed or (self.nav_ok and self.fix_type >= 3 and self.landed
                                     and self.spool == 0.0 and self.fuel_prearm is None)
        s.rotor_spooled = self.rotor_spooled()
        s.target_position_ned_m = self.target_ned
        s.target_yaw_rad = self.target_yaw
        s.wp_distance_m = self.guide.distance_m
        s.xtrack_error_m = self.guide.cross_track_m
