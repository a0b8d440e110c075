"""The autopilot process loop: lockstep HIL client of its SITL, flight core, GCS services.

Per HIL_SENSOR sample (the SITL's step tick, sent after the step's HIL_GPS):
queued GPS fixes -> navigation filter (IMU predict, baro and magnetometer updates when their
``fields_updated`` bits say so) -> flight core -> HIL_ACTUATOR_CONTROLS stamped with the
sample's time_usec. Every ``gcs_period_s`` of sim time the GCS server (MAVLink links,
parameters, missions, telemetry) is polled with the vehicle status, after the fuel gauge
(:mod:`autopilot.fuel`, fed by the SITL's 4 Hz fuel-flow BATTERY_STATUS) and the failsafes.

Fleet clock (``--fleet-sync``, :mod:`autopilot.fleet_sync`, FLEET_PROTOCOL §D): at a step whose
time_usec is a fleet tick t_j the order is navigation filter -> state stamped t_j out
(LOCAL_POSITION_NED on every link, the Zenoh state) -> wait, polling the MAVLink links (every
message handled in arrival order) for the FLEET_TICK release or the timeout -> flight core ->
HIL_ACTUATOR_CONTROLS; the SITL holds sim time meanwhile (lockstep). Zenoh side: ``zenoh``
(:class:`autopilot.zenoh_side.ZenohSide`, its ``publish_json`` for other modules), None when off.

Sim time comes only from the HIL stamps. If the SITL's time goes backwards (it restarted),
the filter and flight core are rebuilt and the vehicle starts over on the ground.
"""

from __future__ import annotations

import gc
import math
import socket
import struct
import sys
import time

import numpy as np

from autopilot.control.controller import ControlLimits
from autopilot.control.design import LqrWeights, NominalDesignModel, design
from autopilot.failsafe import Failsafes, distance_2d
from autopilot.fence import FenceGeometry
from autopilot.fleet_sync import Decision, release_of
from autopilot.flight import FlightCore, FlightParams
from autopilot.fuel import FuelGauge
from autopilot.mavlink.mission import FENCE
from autopilot.navigation.config import NavConfig
from autopilot.navigation.ekf import NavFilter
from autopilot.zenoh_side import state_message
from sitl.common.frames import quaternion_to_euler
from sitl.common.geodesy import LocalFrame
from sitl.common.hil.codec import (
    HIL_SENSOR_BARO,
    HIL_SENSOR_MAG,
    HilFuelFlow,
    HilGpsFix,
    HilSensorSample,
    SensorReceiver,
    autopilot_encoder,
    sitl_identity,
)
from sitl.model.options import PHYSICAL

#: LQR weights of the default design (see autopilot/control/design.py for the state order)
#: (tuned on the nonlinear model in closed loop with the EKF: heave weight limited by the
#: rotor-speed/governor coupling the design model does not contain -- stronger heave gains
#: (R_col 100) limit-cycle on the collective). R_col 1000 and R_ped 500 (were 300 and 50):
#: with the servos and the one-step delay in the loop (xcell-margins) R_ped 50 put the yaw
#: loop's crossover at 33 rad/s, on the servo bandwidth: unstable at 31.6 rad/s, and the SITL
#: hover limit-cycled there (r std 0.63 rad/s, pedal rate-limited); R_col 300 had 5.3 dB.
#: R_ped 1000 meets the margins but slows the yaw loop so much that the 20 m/s leg's
#: cross-track grows (test_vehicle_flight); 500 is stable with 28-43 deg / 5.6-8.3 dB.
DEFAULT_WEIGHTS = LqrWeights(
    q_state=(1.0, 1.0, 4.0, 8.0, 8.0, 30.0, 0.5, 0.5, 5.0, 0.1, 0.1),
    q_integral=(0.3, 0.3, 1.0, 2.0),
    r_input=(3000.0, 3000.0, 1000.0, 500.0),
)


#: the HIL socket's receive timeout: with nothing from the SITL for this long the loop polls
#: the GCS links and, after 1 s, says hello again (struct timeval: seconds, microseconds)
_IDLE_TIMEVAL = struct.pack("ll", 0, 200000)


#: a HIL_SENSOR this much older (s) than the last one is a new simulation, not a late datagram
#: (HIL link faults delay by at most 1 s)
SIM_RESTART_S = 2.0


class NavView:
    """The navigation filter's current-time solution as the flight core reads it (cheap
    properties, no covariance work)."""

    __slots__ = ("pos_ned_m", "vel_ned_m_s", "euler_rad", "body_rate_rad_s")

    def __init__(self, nav: NavFilter) -> None:
        self.pos_ned_m = nav.pos_ned_m
        self.vel_ned_m_s = nav.vel_ned_m_s
        self.euler_rad = quaternion_to_euler(nav.q_wxyz)
        self.body_rate_rad_s = nav.body_rate_rad_s


class _VehicleProxy:
    """The GCS's handle on the vehicle: forwards to the current flight core (which a reboot
    replaces) and converts geodetic targets with the navigation origin."""

    def __init__(self, proc: AutopilotProcess) -> None:
        self._proc = proc

    def __getattr__(self, name):
        return getattr(self._proc.flight, name)

    def goto_global(self, lat_deg, lon_deg, alt_rel_m, yaw_rad=None):
        return self._proc.goto_global(lat_deg, lon_deg, alt_rel_m, yaw_rad)


class AutopilotProcess:
    """One vehicle's autopilot (see module docstring)."""

    def __init__(self, instance: int = 0, sitl_host: str = "127.0.0.1", sitl_port: int | None = None,
                 flight_params: FlightParams | None = None, gcs_factory=None,
                 gcs_period_s: float = 0.01, log=None, nav_config: NavConfig | None = None) -> None:
        self.instance = instance
        self.sitl_addr = (sitl_host, 4560 + instance if sitl_port is None else sitl_port)
        self.log = log or (lambda m: print(f"[autopilot {instance}] {m}", file=sys.stderr, flush=True))
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((sitl_host, 0))
        self.sock.setblocking(False)
        self.enc = autopilot_encoder(instance)
        sysid, compid = sitl_identity(instance)
        self.rx = SensorReceiver(sysid, compid)
        self.flight_params = flight_params or FlightParams()
        self.nav_config = nav_config or NavConfig(height_source="baro", gps_pos_v_std_m=3.0)
        self.limits = ControlLimits.from_actuators(PHYSICAL.limits)
        self.design_model = NominalDesignModel()
        self.weights = DEFAULT_WEIGHTS
        self.schedule = design(self.design_model, weights=self.weights)
        self.gcs_period_s = gcs_period_s
        self.running = True
        self.config_hook = None
        self.failsafes = Failsafes()
        #: fuel gauge from the fuel-flow sensor; kept across reboots (the sensor's count is
        #: cumulative since the SITL started)
        self.fuel = FuelGauge()
        self.mission_store = None
        self._fence_built_from: tuple | None = None  # (fence items, origin) of the geometry
        self._reboot = False
        #: crash recovery (autopilot/recovery.py): the in-flight record writer and, in a process
        #: restarted in the air, the warm start in progress; None = off
        self.recorder = None
        self.warm = None
        self.vehicle = _VehicleProxy(self)
        self._reset_vehicle()
        self._gcs_busy = False
        self.gcs = gcs_factory(self) if gcs_factory is not None else None
        self.steps = 0
        #: lockstep at full speed: poll this long (wall s) for the next sample before sleeping
        #: in recv (0: always sleep; the benchmarks measure the loop without the spin)
        self.spin_s = 0.0003
        #: fleet clock (autopilot.fleet_sync.FleetSync, --fleet-sync) and Zenoh side
        #: (autopilot.zenoh_side.ZenohSide); None = off, at no cost
        self.fleet = None
        self.zenoh = None
        self.fleet_origin: LocalFrame | None = None  # frame of the Zenoh state (--fleet-origin)
        self._next_state_t = 0.0
        #: rotor-state observer + live identification (autopilot/identification_live.py)
        from autopilot.identification_live import EstimationHook

        links = getattr(self.gcs, "links", None)
        self.estimation = EstimationHook(self.flight_params, self.flight.hil_ranges,
                                         getattr(links, "log_dir", None), instance + 1)
        #: reconfigurable control, XC_RFC_MODE (autopilot/reconfig/manager.py)
        from autopilot.reconfig.manager import Reconfigurator

        self.reconfig = Reconfigurator(self.design_model, lambda: self.weights)

    def _reset_vehicle(self) -> None:
        if self.config_hook is not None:  # parameters that apply at (re)start: EK_*
            self.config_hook(self)
        self.nav = NavFilter(self.nav_config)
        self.flight = FlightCore(self.schedule, self.limits, self.flight_params)
        if self.mission_store is not None:
            self.attach_missions(self.mission_store)
        self.origin: LocalFrame | None = None
        self.last_t: float | None = None
        self.last_gps: HilGpsFix | None = None
        self.next_gcs_t = 0.0
        self.last_sensor: HilSensorSample | None = None
        #: (time_usec, frame) of the last HIL_ACTUATOR_CONTROLS sent: a resent HIL_SENSOR of that
        #: step (its answer was lost on the HIL link) is answered again, so the lockstep goes on
        self._last_answer: tuple[int, bytes] | None = None
        self._next_status_t = 0.0
        self._nav_ok = False
        self._nav_status = None
        self._baro_alt_m: float | None = None
        self._announce_origin = False
        self._home_lla: tuple | None = None  # (origin, home_ned, home lat/lon/alt) of status()

    def set_weights(self, weights: LqrWeights) -> None:
        """Redesign the controller with new LQR weights (in flight: the integrators stay)."""
        if weights == self.weights:
            return
        try:
            schedule = design(self.design_model, weights=weights)
        except (ValueError, np.linalg.LinAlgError) as exc:
            self.flight._text(3, f"LQR redesign rejected: {exc}")
            return
        self.weights, self.schedule = weights, schedule
        self.flight.ctl.redesign(schedule)
        self.flight._text(6, "Controller redesigned from new weights")

    def set_velocity_error_max(self, v: float) -> None:
        from dataclasses import replace

        self.limits = replace(self.limits, vel_error_max=v)
        self.flight.limits = self.limits
        self.flight.ctl.limits = self.limits

    def reset_vehicle(self) -> None:
        """Rebuild the filter and flight core (start-up after the parameters are loaded)."""
        self._reset_vehicle()

    def attach_missions(self, store) -> None:
        """AUTO flies the mission in ``store`` (a :class:`MissionStore`)."""
        from autopilot.auto import MissionRunner

        self.mission_store = store
        self.flight.mission_runner = MissionRunner(store, self.to_ned)

    def to_ned(self, lat_deg: float, lon_deg: float, alt_m: float) -> tuple[float, float, float] | None:
        """Geodetic (alt MSL) to the navigation frame; None before the origin is known."""
        if self.origin is None:
            return None
        return self.origin.lla_to_ned(lat_deg, lon_deg, alt_m)

    def home_alt_msl(self) -> float:
        return self.origin.alt_m - self.flight.home_ned[2] if self.origin is not None else 0.0

    def goto_global(self, lat_deg, lon_deg, alt_rel_m, yaw_rad=None):
        from autopilot.vehicle_api import CommandResult

        ned = self.to_ned(lat_deg, lon_deg, alt_rel_m + self.home_alt_msl())
        if ned is None:
            return CommandResult(1, "no position yet")
        return self.flight.goto_ned(*ned, yaw_rad)

    def request_reboot(self) -> None:
        """PREFLIGHT_REBOOT_SHUTDOWN: restart the flight software at the next sample."""
        self._reboot = True

    def _answer_again(self, data: bytes) -> bool:
        """``data`` held a stale frame: when it is the HIL_SENSOR of the step last answered (the
        SITL resent it), send that answer again (same bytes; the SITL keeps the first it gets).
        A HIL_SENSOR more than SIM_RESTART_S older than our clock means a new simulation (the
        SITL restarted at t = 0): the receiver forgets its times and True is returned (feed the
        datagram again; handle_sensor then sees time go back and starts over)."""
        from sitl.linkfaults import frame_identity

        last = self._last_answer
        msg_id, t_usec = frame_identity(data)
        if msg_id == 107 and t_usec is not None and self.last_t is not None and \
                t_usec * 1e-6 < self.last_t - SIM_RESTART_S:
            self.rx.reset()
            return True
        if last is not None and msg_id == 107 and t_usec == last[0]:  # HIL_SENSOR
            try:
                self.sock.sendto(last[1], self.sitl_addr)
            except OSError:
                pass
        return False

    # ------------------------------------------------------------------ per sample
    def handle_gps(self, fix: HilGpsFix) -> None:
        self.last_gps = fix
        if self.warm is not None:
            self.warm.on_gps(self, fix)
        if fix.fix_type < 3:
            return
        if self.origin is None:
            # horizontal origin from the first fix, height datum from the barometer (the
            # vertical reference, NavConfig.height_source): GPS altitude errors (~1 m) do not
            # enter the height. Without a barometer sample yet, wait for the next fix.
            if self._baro_alt_m is None:
                return
            self.origin = LocalFrame(fix.lat_deg, fix.lon_deg, self._baro_alt_m)
            self._announce_origin = True  # GPS_GLOBAL_ORIGIN to every link (as ArduPilot)
            self.log(f"navigation origin {fix.lat_deg:.7f}, {fix.lon_deg:.7f}, "
                     f"{self._baro_alt_m:.2f} m (barometric)")
        n, e, d = self.origin.lla_to_ned(fix.lat_deg, fix.lon_deg, fix.alt_msl_m)
        self.nav.update_gps(fix.time_usec * 1e-6, (n, e, d), (fix.vn_m_s, fix.ve_m_s, fix.vd_m_s))

    def handle_sensor(self, s: HilSensorSample) -> list[float]:
        t = s.time_usec * 1e-6
        if self._reboot:
            self._reboot = False
            self.log("reboot: restarting the navigation filter and flight core")
            self._reset_vehicle()
        if self.last_t is not None and t <= self.last_t:
            if t < self.last_t:
                self.log(f"sim time went back ({self.last_t:.3f} -> {t:.3f} s): restarting")
                self._reset_vehicle()
            else:
                return self.flight.controls  # duplicate (the SITL resent): same answer
        dt = 0.0025 if self.last_t is None else t - self.last_t
        self.last_t = t
        self.last_sensor = s
        nav = self.nav
        nav.predict(t, (s.xgyro_rad_s, s.ygyro_rad_s, s.zgyro_rad_s), (s.xacc_m_s2, s.yacc_m_s2, s.zacc_m_s2))
        if s.fields_updated & HIL_SENSOR_MAG:
            nav.update_mag(t, (s.xmag_gauss, s.ymag_gauss, s.zmag_gauss))
        if s.fields_updated & HIL_SENSOR_BARO:
            self._baro_alt_m = s.pressure_alt_m
            if self.origin is not None:
                nav.update_baro(t, s.pressure_alt_m - self.origin.alt_m)
        if t >= self._next_status_t:  # filter health at 20 Hz (status() is not free)
            st = nav.status(t)
            self._nav_status = st
            self._nav_ok = st.healthy and st.aligned
            self._next_status_t = t + 0.05
        fix = self.last_gps.fix_type if self.last_gps is not None else 0
        if self.fleet is not None:  # state stamped t_j out, wait for the release (FLEET_PROTOCOL §D)
            self._fleet_tick(s.time_usec, t)
        if self.warm is not None:  # restarted in the air: trim controls while aligning in motion
            held = self.warm.on_sensor(self, s, t)
            if held is not None:
                return held
            nav = self.nav
        if not nav.initialised:  # not initialised yet: stay disarmed and safe
            return [0.0, 0.0, -1.0, 0.0, 0.0]
        controls = self.flight.update(t, dt, NavView(nav), self._nav_ok, fix)
        if self.estimation is not None:
            self.estimation.step(t, dt, nav, self.flight, controls)
        if self.reconfig is not None:
            self.reconfig.step(t, self)
        return controls

    # ------------------------------------------------------------------ loop
    def hello(self) -> None:
        try:
            self.sock.sendto(self.enc.heartbeat(), self.sitl_addr)
        except OSError:
            pass

    def run(self, until_s: float | None = None) -> None:
        # start-up objects live as long as the process: keep them out of the collector's full
        # passes (tens of ms each, a late step at --speedup 1; see sitl.process)
        gc.collect()
        gc.freeze()
        self.hello()
        sock = self.sock
        # one system call per datagram: a blocking recv that gives up after IDLE_S (the
        # kernel's receive timeout) instead of select() + recv() + a recv() that says EAGAIN
        sock.setblocking(True)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVTIMEO, _IDLE_TIMEVAL)
        recv = sock.recv
        sendto = sock.sendto
        addr = self.sitl_addr
        peek_flags = socket.MSG_PEEK | socket.MSG_DONTWAIT
        rx = self.rx
        stats = rx.stats
        enc = self.enc
        monotonic = time.monotonic
        last_rx_wall = monotonic()
        spin = False
        try:
            while self.running:
                if spin and self.spin_s > 0.0:
                    # samples are coming faster than real time (lockstep at full speed): poll a
                    # short while for the next one before sleeping (see sitl.process SPIN_S)
                    spin_end = time.perf_counter() + self.spin_s
                    while time.perf_counter() < spin_end:
                        try:
                            if recv(1, peek_flags):
                                break
                        except (BlockingIOError, InterruptedError):
                            continue
                        except OSError:
                            break
                try:
                    data = recv(65536)
                except (BlockingIOError, InterruptedError, OSError):
                    # nothing for IDLE_S (or an ICMP error of a SITL not up yet)
                    if self.gcs is not None:
                        self.gcs.poll(self.last_t or 0.0, self.status(), 0.0)
                    if monotonic() - last_rx_wall > 1.0:
                        self.hello()  # the SITL learns (or re-learns) our address
                        last_rx_wall = monotonic()
                    spin = False
                    continue
                now_wall = monotonic()
                spin = now_wall - last_rx_wall < 0.001
                last_rx_wall = now_wall
                stale0 = stats.stale
                msgs = rx.feed(data)
                if stats.stale != stale0 and self._answer_again(data):
                    msgs = rx.feed(data)  # the SITL restarted: its clock from now on
                for m in msgs:
                    if isinstance(m, HilSensorSample):
                        controls = self.handle_sensor(m)
                        answer = enc.hil_actuator_controls(m.time_usec, controls, self.flight.armed)
                        self._last_answer = (m.time_usec, answer)
                        try:
                            sendto(answer, addr)
                        except OSError:
                            pass
                        self.steps += 1
                        t = m.time_usec * 1e-6
                        if t >= self.next_gcs_t or self._gcs_busy:
                            self._gcs_step(t, m.time_usec)
                        if until_s is not None and t >= until_s:
                            self.running = False
                    elif isinstance(m, HilGpsFix):
                        self.handle_gps(m)
                    elif isinstance(m, HilFuelFlow):  # 4 Hz, before its step's HIL_SENSOR
                        self.fuel.on_sensor(self.last_t or 0.0, m.consumed_ml, m.flow_ml_h)
        finally:
            sock.setblocking(False)

    def _gcs_step(self, t: float, time_usec: int) -> None:
        """Every ``gcs_period_s`` of sim time (and every step while a link is busy): fuel,
        failsafes, Zenoh state, estimates, the origin announcement, the GCS server's poll."""
        if t >= self.next_gcs_t:
            self.next_gcs_t = t + self.gcs_period_s
            self._update_fuel(t)
            self._check_failsafes(t)
            if self.recorder is not None:
                self.recorder.update(t, self)
            if self.zenoh is not None and t >= self._next_state_t:
                self._publish_zenoh_state(time_usec)
            if self.estimation is not None:
                self.estimation.publish(t, self.gcs, getattr(self.zenoh, "publish_json", None))
            if self._announce_origin and self.gcs is not None:
                # (the status carries the origin once the filter has a solution)
                origin_msg = self.gcs.telemetry.gps_global_origin(self.status(), t)
                if origin_msg is not None:
                    self._announce_origin = False
                    self.gcs.broadcast(origin_msg)
        if self.gcs is not None:
            # a link that just talked is polled every step: transfers (missions, parameters)
            # are not held to the poll period
            self._gcs_busy = self.gcs.poll(t, self.status(), 0.0) > 0

    def _check_failsafes(self, t: float) -> None:
        fc = self.flight
        if fc.nav is None:
            return
        flying = fc.armed and not fc.landed
        st = self._current_nav_status()
        hb = self.gcs.last_gcs_heartbeat_s if self.gcs is not None else None
        pos = fc.nav.pos_ned_m
        geometry = self._fence_geometry()
        for action, text in self.failsafes.evaluate(
                t, flying, fc.mode, st.healthy, hb, fc.home_ned[2] - pos[2],
                distance_2d(pos, fc.home_ned),
                position_ne_m=(pos[0], pos[1]) if geometry is not None else None):
            fc._text(2, text)
            self.log(text)
            if action is not None and fc.mode != action:
                fc.set_mode(action)

    def _fence_geometry(self) -> FenceGeometry | None:
        """The fence mission's zones in the navigation frame (``failsafes.fence_geometry``),
        rebuilt only when the committed fence list (a new tuple at every commit) or the
        origin changed; None without an origin or without zones."""
        store = self.mission_store
        if store is None:
            return None
        items = store.items(FENCE)
        origin = self.origin
        built = self._fence_built_from
        if built is None or built[0] is not items or built[1] is not origin:
            self._fence_built_from = (items, origin)
            geometry = None
            if items and origin is not None:
                geometry = FenceGeometry.from_items(
                    items, lambda lat, lon: origin.lla_to_ned(lat, lon, origin.alt_m)[:2])
                for reason in geometry.rejected:
                    self.flight._text(4, f"Fence: {reason}")
                    self.log(f"fence: {reason}")
                self.log(f"fence: {len(geometry.zones)} zone(s) from {len(items)} item(s)")
                if not geometry:
                    geometry = None
            self.failsafes.fence_geometry = geometry
        return self.failsafes.fence_geometry

    def _current_nav_status(self):
        """The filter status computed at 20 Hz in the sample loop (status() is not free)."""
        if self._nav_status is None:
            self._nav_status = self.nav.status(self.last_t or 0.0)
        return self._nav_status

    def _update_fuel(self, t: float) -> None:
        """The fuel gauge at the failsafe period: BATT_* from the failsafe settings, sensor
        health (the engine should run while armed), the failsafe's input, the arming check."""
        p = self.failsafes.p
        g = self.fuel
        g.configure(p.batt_capacity_ml, p.batt_low_ml, p.batt_crt_ml)
        g.update(t, self.flight.armed)
        self.failsafes.fuel_remaining_ml = g.remaining_ml
        self.flight.fuel_prearm = g.prearm_failure()

    def status(self):
        """The flight core's VehicleStatus, completed with navigation and sensor data."""
        s = self.flight.status
        s.failsafe = bool(self.failsafes.active)
        nav = self.nav
        st = self._current_nav_status()
        s.nav_healthy = st.healthy
        s.nav_aligned = st.aligned
        s.nav_reasons = st.reasons
        if nav.initialised:
            # the current-time solution (the same values as nav.solution(), without its
            # standard deviations, which nothing here reads)
            pos = nav.pos_ned_m
            s.position_ned_m = pos
            s.velocity_ned_m_s = nav.vel_ned_m_s
            s.euler_rad = quaternion_to_euler(nav.q_wxyz)
            s.rates_rad_s = nav.body_rate_rad_s
            origin = self.origin
            if origin is not None:
                lat, lon, alt = origin.ned_to_lla(*pos)
                s.lat_deg, s.lon_deg, s.alt_msl_m = lat, lon, alt
                s.origin_lat_deg, s.origin_lon_deg, s.origin_alt_m = (
                    origin.lat_deg, origin.lon_deg, origin.alt_m)
                home = self.flight.home_ned
                cached = self._home_lla
                if cached is None or cached[0] is not origin or cached[1] != home:
                    cached = self._home_lla = (origin, home, origin.ned_to_lla(*home))
                s.home_lat_deg, s.home_lon_deg, s.home_alt_m = cached[2]
                s.home_set = True
                s.alt_rel_m = home[2] - pos[2]
        ls = self.last_sensor
        if ls is not None:
            s.accel_m_s2 = (ls.xacc_m_s2, ls.yacc_m_s2, ls.zacc_m_s2)
            s.gyro_rad_s = (ls.xgyro_rad_s, ls.ygyro_rad_s, ls.zgyro_rad_s)
            s.mag_gauss = (ls.xmag_gauss, ls.ymag_gauss, ls.zmag_gauss)
            s.pressure_hpa = ls.abs_pressure_hpa
            s.temperature_c = ls.temperature_degc
        g = self.last_gps
        if g is not None:
            s.gps_fix_type = g.fix_type
            s.gps_satellites = g.satellites_visible
            s.gps_lat_deg, s.gps_lon_deg, s.gps_alt_m = g.lat_deg, g.lon_deg, g.alt_msl_m
            s.gps_eph, s.gps_epv = g.hdop, g.vdop
            s.gps_vel_m_s = math.hypot(g.vn_m_s, g.ve_m_s)
            s.gps_cog_deg = math.degrees(math.atan2(g.ve_m_s, g.vn_m_s)) % 360.0
            s.gps_time_s = g.time_usec * 1e-6
        fuel = self.fuel
        s.fuel_fraction = fuel.fraction
        s.fuel_remaining_ml = fuel.remaining_ml
        s.fuel_consumed_ml = fuel.consumed_ml
        s.fuel_flow_ml_h = fuel.flow_ml_h
        s.fuel_time_remaining_s = fuel.time_remaining_s
        s.fuel_state = fuel.state
        s.fuel_healthy = fuel.healthy
        return s

    def stop(self) -> None:
        self.running = False

    # ------------------------------------------------------------------ fleet clock, Zenoh
    def enable_fleet_sync(self, fleet) -> None:
        """Hold every fleet tick until the ground station's release (``fleet``: a
        :class:`autopilot.fleet_sync.FleetSync`); needs the GCS server (its links carry the
        releases)."""
        if self.gcs is None:
            raise ValueError("the fleet clock needs the MAVLink links (no --no-gcs)")
        self.fleet = fleet
        self.gcs.links.on_message = self._on_link_message

    def _on_link_message(self, link, msg) -> None:
        rel = release_of(msg)
        if rel is None or self.fleet is None:
            return
        if not self.fleet.on_release(*rel) and self.fleet.counters.rejected == 1:
            self.log(f"fleet clock: release {rel} rejected (time_boot_ms must be tick * "
                     f"{self.fleet.period_us / 1000:g} ms)")

    def _publish_zenoh_state(self, time_usec: int, tick: int | None = None) -> None:
        self._next_state_t = time_usec * 1e-6 + 0.1
        sysid = self.gcs.system_id if self.gcs is not None else self.instance + 1
        self.zenoh.publish_state(state_message(sysid, time_usec, self.status(), self._nav_ok,
                                               self.origin, self.fleet_origin, tick,
                                               position_known=self.nav.initialised))

    def _publish_tick_state(self, time_usec: int, tick: int, status) -> None:
        """LOCAL_POSITION_NED stamped t_j (EKF-origin frame) on every link, and the Zenoh
        state JSON of tick ``tick``."""
        gcs = self.gcs
        n, e, d = status.position_ned_m
        vn, ve, vd = status.velocity_ned_m_s
        gcs.broadcast(gcs.telemetry.mav.local_position_ned_encode(
            self.fleet.tick_ms(tick), n, e, d, vn, ve, vd))
        gcs.links.flush(time_usec * 1e-6)
        if self.zenoh is not None:
            self._publish_zenoh_state(time_usec, tick)

    def _fleet_tick(self, time_usec: int, t: float) -> None:
        """At tick t_j: publish the state, then poll the links (every message handled in
        arrival order) until the release, or the timeout."""
        fleet = self.fleet
        tick = fleet.tick_of(time_usec)
        if tick is None:
            return
        status = self.status()
        self._publish_tick_state(time_usec, tick, status)
        if not fleet.arrive(tick, time.monotonic()):
            return
        gcs = self.gcs
        while self.running:
            gcs.poll(t, status, 0.05)
            now = time.monotonic()
            decision = fleet.poll(now)
            if decision is Decision.GO:
                return
            if decision is Decision.LOST:
                text = ("fleet clock lost" if fleet.counters.releases else
                        "fleet clock: no first release, running free")
                self.log(f"{text} (no FLEET_TICK {tick} within {fleet.timeout_s:g} s wall)")
                gcs.send_statustext(4, text)  # MAV_SEVERITY_WARNING
                return
            status = self.status()
            if fleet.resend_due(now):
                self._publish_tick_state(time_usec, tick, status)

    def close(self) -> None:
        if self.estimation is not None:
            self.estimation.close()
        if self.reconfig is not None:
            self.reconfig.close()
        if self.gcs is not None:
            self.gcs.close()
        if self.zenoh is not None:
            self.zenoh.close()
        self.sock.close()
