"""The SITL process loop: HIL link, lockstep or free-run, pacing, truth log (the thin shell).

Per 400 Hz step in lockstep (default, ARCHITECTURE §3):

1. the airframe samples its sensors at the current sim time t_k;
2. HIL_GPS (when a fix is due, 4 Hz), the fuel-flow sensor's BATTERY_STATUS (4 Hz, at
   t = 0, 0.25 s, ...: the steps of the default GPS rate), HIL_STATE_QUATERNION (truth, every
   ``truth_every`` steps) and, last, HIL_SENSOR (every step: the step's tick) go to the
   autopilot, one MAVLink frame per datagram, to the address the autopilot last sent from;
3. the SITL waits for HIL_ACTUATOR_CONTROLS stamped t_k. Sim time holds while it waits; after
   ``silence_notice_s`` of wall time it says so once, and every ``resend_s`` it sends the same
   frames again (a lost datagram does not hang the pair);
4. the physics advances one step with those controls; the truth log gets a record;
5. with ``speedup`` S > 0 the loop sleeps so that sim time runs at S x wall time; lateness
   (how late a step's sensor frame leaves against its schedule) is recorded. The paced loop
   sleeps right after sending step k's frames, until step k + 1 is due, and only then reads the
   answer to step k (it waits in the socket meanwhile; select only when it is not there yet):
   one wake-up per step instead of two, and the next frames leave after the physics step, the
   sensors and the encoding (a few tens of microseconds of lateness). The order of everything
   that touches the simulation is unchanged, so a fixed-seed run gives the same truth log.

The collector stays out of the loop: everything built before the loop is frozen
(``gc.collect(); gc.freeze()``), and a step allocates almost no objects that outlive it
(``scripts/bench_sitl.py`` reports the collections during its stage run: a handful of
young-generation passes in 4000 steps, none of the older generations).

``free_run``: the physics advances on wall time (``speedup``, 1 by default), using the newest
controls received; after ``failsafe_s`` without controls it applies the documented fail-safe
(cyclic and pedal centred, collective at minimum, engine off) until controls return.

A text control socket on 127.0.0.1:4660+N takes one command per datagram and answers it:
``fault <kind> key=value ...`` (same syntax as the scenario's run-time faults), ``status``,
``flush`` (write the buffered truth-log records now, so a reader sees the log up to this
step; answers ``ok flushed <time_usec>``), ``pacing`` (the pacing lateness summary of the
steps since the last ``pacing``: a measurement window), ``stop``.
"""

from __future__ import annotations

import gc
import json
import math
import os
import select
import socket
import sys
import time
from dataclasses import dataclass, field

from sitl.common.frames import euler_to_quaternion
from sitl.common.geodesy import LocalFrame
from sitl.common.hil.codec import HilReceiver, autopilot_identity, sitl_encoder
from sitl.linkfaults import FROM_AUTOPILOT, TO_AUTOPILOT, DelayLine, LinkFaults
from sitl.model.state import STATE_NAMES
from sitl.truthlog import TruthLogWriter
from sitl.world.airframe import STEP_US, TRUTH_EXTRAS, SimulatedAirframe

FAILSAFE_CONTROLS = (0.0, 0.0, -1.0, 0.0, 0.0)
#: steps between two fuel-flow sensor messages (BATTERY_STATUS at 4 Hz, at t = 0, 0.25 s, ...)
FUEL_SENSOR_EVERY = round(250_000 / STEP_US)
#: steps between two checks of the log cap (60 s of sim time)
LOG_CAP_EVERY_STEPS = round(60_000_000 / STEP_US)
#: at --speedup 0, how long to poll for the autopilot's answer before blocking (s)
SPIN_S = 0.0003
#: the pending record of a step the truth log does not keep (between two decimated records)
_NOT_LOGGED = ()


@dataclass
class PacingStats:
    """Lateness samples (s) of paced steps and counts of re-anchoring after long stalls."""

    lateness_s: list[float] = field(default_factory=list)
    reanchors: int = 0
    window_start: int = 0  # index of the first sample of the current measurement window

    def window(self) -> dict[str, float]:
        """:meth:`summary` of the samples since the last call (control command ``pacing``)."""
        start, self.window_start = self.window_start, len(self.lateness_s)
        return PacingStats(self.lateness_s[start:self.window_start], self.reanchors).summary()

    def summary(self) -> dict[str, float]:
        if not self.lateness_s:
            return {"n": 0}
        v = sorted(self.lateness_s)
        n = len(v)
        pick = lambda q: v[min(n - 1, int(q * n))]  # noqa: E731
        return {"n": n, "p50_ms": pick(0.5) * 1e3, "p99_ms": pick(0.99) * 1e3,
                "max_ms": v[-1] * 1e3, "reanchors": self.reanchors}


class SitlProcess:
    """One airframe's process loop (see module docstring)."""

    def __init__(self, airframe: SimulatedAirframe, instance: int = 0, speedup: float = 1.0,
                 free_run: bool = False, host: str = "127.0.0.1", port: int | None = None,
                 control_port: int | None = None, truth_path: str | None = None,
                 truth_every: int = 8, duration_s: float | None = None,
                 failsafe_s: float = 0.5, silence_notice_s: float = 1.0, resend_s: float = 0.5,
                 log=None, truth_log_every: int = 1, log_cap=None, link_seed: int = 0) -> None:
        if speedup < 0 or not math.isfinite(speedup):
            raise ValueError(f"speedup must be >= 0, got {speedup}")
        self.af = airframe
        self.instance = instance
        self.speedup = speedup
        self.free_run = free_run
        self.duration_s = duration_s
        self.failsafe_s = failsafe_s
        self.silence_notice_s = silence_notice_s
        self.resend_s = resend_s
        self.truth_every = max(1, int(truth_every))
        self.log = log or (lambda msg: print(f"[sitl {instance}] {msg}", file=sys.stderr, flush=True))
        self.enc = sitl_encoder(instance)
        sysid, compid = autopilot_identity(instance)
        self.rx = HilReceiver(sysid, compid)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((host, 4560 + instance if port is None else port))
        self.sock.setblocking(False)
        self.ctl = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.ctl.bind((host, 4660 + instance if control_port is None else control_port))
        self.ctl.setblocking(False)
        self.peer: tuple[str, int] | None = None
        self.pacing = PacingStats()
        self.running = True
        self.frame = LocalFrame(airframe.home.lat_deg, airframe.home.lon_deg, airframe.home.alt_m)
        self.truth = None
        if truth_path:
            self.truth = TruthLogWriter(
                truth_path, extra_columns=TRUTH_EXTRAS, instance=instance,
                scenario_text=airframe.scenario.source_text if airframe.scenario else "",
                scenario_path=airframe.scenario.source_path if airframe.scenario else None,
                model_profile=airframe.options.name, dt_s=STEP_US * 1e-6,
                decimation=max(1, int(truth_log_every)),
                metadata={"home": list(vars(airframe.home).values()), "state_names": STATE_NAMES})
        #: sitl.logcap.LogCap applied every LOG_CAP_EVERY_STEPS (keeps this run's truth log)
        self.log_cap = log_cap
        if log_cap is not None and truth_path:
            log_cap.keep.add(os.path.abspath(truth_path))
        #: HIL link faults of the scenario ([hil_link]; None: a perfect link) and their queues
        hl = airframe.scenario.hil_link if airframe.scenario is not None else None
        self.link_faults = LinkFaults(hl, link_seed) if hl is not None and hl.active else None
        self._out_line = DelayLine()
        self._in_line = DelayLine()
        if self.link_faults is not None:  # resend soon after a lost datagram, not after 0.5 s
            self.resend_s = min(self.resend_s, 4.0 * hl.delay_ms * 1e-3 + 0.005)
        self._controls = None
        self._last_controls_wall = None
        self._failsafe = False
        self.steps = 0
        self._pending = None
        self._seen_events = 0
        self._fuel_reported = False  # the 'fuel exhausted' event has been logged
        self.wait_notices = 0
        self.resends = 0
        #: wall time spent waiting for the autopilot's answers (lockstep, from the 2nd step), s
        self.wait_s = 0.0

    # --- I/O helpers ----------------------------------------------------------------------------
    def _send(self, frames: list[bytes]) -> None:
        peer = self.peer
        if peer is None:
            return
        faults = self.link_faults
        if faults is None:  # a perfect link: straight to the socket
            send = self.sock.sendto
            for f in frames:
                try:
                    send(f, peer)
                except OSError:
                    pass  # peer gone; keep going, the next datagram from it sets the address again
            return
        now = time.monotonic()
        for f in frames:
            if faults is not None:
                for delay in faults.fate(TO_AUTOPILOT, f).delays_s:
                    if delay > 0.0:
                        self._out_line.push(now + delay, (f, self.peer))
                    else:
                        self._sendto(f, self.peer)
                continue
            self._sendto(f, self.peer)

    def _sendto(self, f: bytes, peer) -> None:
        try:
            self.sock.sendto(f, peer)
        except OSError:
            pass  # peer gone; keep going, the next datagram from it sets the address again

    def _pump_delayed(self) -> None:
        """Deliver the delayed datagrams that are due (HIL link faults)."""
        if self.link_faults is None:
            return
        now = time.monotonic()
        for f, peer in self._out_line.pop_due(now):
            self._sendto(f, peer)
        for data, addr in self._in_line.pop_due(now):
            self._receive(data, addr)

    def _select_timeout(self) -> float:
        """How long the lockstep wait may block: 50 ms, less when a delayed datagram is due."""
        if self.link_faults is None:
            return 0.05
        due = [d for d in (self._out_line.next_due_s(), self._in_line.next_due_s()) if d is not None]
        if not due:
            return 0.05
        return max(0.0, min(0.05, min(due) - time.monotonic()))

    def _drain(self, until_answer: bool = False) -> None:
        """Read every pending datagram; learn the peer; keep the accepted controls.
        ``until_answer`` (lockstep): stop at the datagram that brings the awaited controls (what
        is behind it is read at the next step: one receive call per step, not two)."""
        faults = self.link_faults
        recv = self.sock.recvfrom
        rx = self.rx
        while True:
            try:
                data, addr = recv(65536)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                break
            if faults is None:
                self._receive(data, addr)
                if until_answer and not rx.waiting:
                    break
                continue
            now = time.monotonic()
            for delay in faults.fate(FROM_AUTOPILOT, data).delays_s:
                if delay > 0.0:
                    self._in_line.push(now + delay, (data, addr))
                else:
                    self._receive(data, addr)
        self._pump_delayed()

    def _receive(self, data: bytes, addr) -> None:
        """One datagram from the autopilot's side: parse, learn the peer, keep the controls."""
        before = self.rx.stats.accepted + self.rx.stats.heartbeats
        got = self.rx.feed(data)
        if self.rx.stats.accepted + self.rx.stats.heartbeats > before:
            self.peer = addr  # only a valid frame from the autopilot's identity counts
        if got:
            self._controls = got[-1]
            self._last_controls_wall = time.monotonic()

    def _poll_control(self) -> None:
        while True:
            try:
                data, addr = self.ctl.recvfrom(4096)
            except (BlockingIOError, InterruptedError, OSError):
                return
            reply = self.handle_command(data.decode("utf-8", "replace").strip())
            try:
                self.ctl.sendto(reply.encode(), addr)
            except OSError:
                pass

    def handle_command(self, text: str) -> str:
        """One control-socket command; returns the reply text (never raises)."""
        try:
            if text == "status":
                return json.dumps(self.status())
            if text == "pacing":  # lateness since the last 'pacing' (a measurement window)
                return json.dumps(self.pacing.window())
            if text == "stop":
                self.running = False
                return "ok stopping"
            if text == "flush":  # the truth log up to now on disk (readers of a running SITL)
                if self.truth is not None:
                    self.truth.flush()
                return f"ok flushed {self.af.time_usec}"
            if text.startswith("fault"):
                fid = self.af.command_fault(text)
                return f"ok fault {fid}"
            return f"error unknown command {text.split()[0] if text else ''!r}"
        except Exception as exc:  # a bad command must not stop the simulation
            return f"error {exc}"

    def status(self) -> dict:
        af = self.af
        return {"instance": self.instance, "time_usec": af.time_usec, "steps": self.steps,
                "peer": list(self.peer) if self.peer else None, "on_ground": af.ground.on_ground,
                "crashed": af.ground.crashed, "faults": af.faults_mask(),
                "link": self.rx.stats.as_dict(), "pacing": self.pacing.summary(),
                "events": [(e.kind, e.t_s, e.vertical_speed_m_s) for e in af.ground.events[-10:]],
                "fuel": self.fuel_status(),
                "hil_link_faults": self.link_faults.counts if self.link_faults is not None else None,
                "resends": self.resends,
                # this process's CPU time so far (user + system, s): per-step cost = its
                # difference between two status replies over the steps between them
                "cpu_s": time.process_time()}

    def fuel_status(self) -> dict:
        """The tank (ml) and when it ran dry (``exhausted_t_s``, None while fuel is left)."""
        return {**self.af.fuel.summary(), "exhausted_t_s": self.af.fuel_exhausted_t_s}

    # --- the loop ----------------------------------------------------------------------------
    def _frames(self, imu, gps) -> list[bytes]:
        """This step's frames; HIL_SENSOR goes last: it is the step's tick, so an autopilot that
        answers it has already received the step's GPS fix (deterministic lockstep)."""
        af = self.af
        frames = []
        if gps is not None:
            frames.append(self.enc.hil_gps(
                gps.time_usec, gps.lat_deg, gps.lon_deg, gps.alt_m, gps.vn_m_s, gps.ve_m_s,
                gps.vd_m_s, gps.fix_type, gps.hdop, gps.vdop, gps.satellites_visible))
        if af.step_count % FUEL_SENSOR_EVERY == 0:  # the fuel-flow sensor, 4 Hz
            tank = af.fuel
            frames.append(self.enc.fuel_flow(tank.consumed_ml, tank.flow_ml_s * 3600.0))
        if self.steps % self.truth_every == 0:
            x = af.x
            lat, lon, alt = self.frame.ned_to_lla(x[9], x[10], x[11])
            vn, ve, vd = af.velocity_ned
            wn, we, wd = af.wind_ned
            tas = math.sqrt((vn - wn) ** 2 + (ve - we) ** 2 + (vd - wd) ** 2)
            o = af._out
            frames.append(self.enc.hil_state_quaternion(
                af.time_usec, euler_to_quaternion(x[3], x[4], x[5]), x[6], x[7], x[8],
                lat, lon, alt, vn, ve, vd, tas, tas, o[21], o[22], o[23]))
        frames.append(self.enc.hil_sensor(*imu))
        return frames

    def run(self) -> dict:
        """Run until stopped (``stop`` command, :meth:`stop`, duration). Returns the summary."""
        af = self.af
        # everything built so far (modules, model, sensors) lives as long as the process: keep
        # it out of the collector, whose full passes over it took ~30 ms -- a paced step late
        gc.collect()
        gc.freeze()
        t_wall0 = time.monotonic()
        cpu0 = time.process_time()
        anchor_wall = t_wall0
        anchor_sim = af.time_s
        try:
            while self.running:
                if self.duration_s is not None and af.time_s >= self.duration_s - 1e-9:
                    break
                imu, gps = af.sense()
                frames = self._frames(imu, gps)
                # pacing: this step's frames are due at anchor + (t - t0)/S
                if self.speedup > 0:
                    due = anchor_wall + (af.time_s - anchor_sim) / self.speedup
                    now = time.monotonic()
                    if now < due:
                        time.sleep(due - now)
                        now = time.monotonic()
                    late = now - due
                    if late > 0.25:  # a stall (autopilot paused): start a new schedule
                        self.pacing.reanchors += 1
                        anchor_wall, anchor_sim = now, af.time_s
                        late = 0.0
                    self.pacing.lateness_s.append(late)
                if self.free_run:
                    self._drain()  # (in lockstep the wait below reads the socket)
                self._send(frames)
                # work that does not need this step's controls overlaps the autopilot's turn
                self._after_step()
                if not self.steps & 7:  # the text control socket: every 8th step (20 ms sim)
                    self._poll_control()
                t_k, x_k = af.time_s, af.x
                if self.free_run:
                    ctl = self._free_run_controls()
                    af.advance(ctl[0], ctl[1])
                else:
                    rx = self.rx
                    rx.expect(af.time_usec)
                    if self.speedup > 0:
                        # paced: sleep until the next step is due *before* reading this step's
                        # answer, which waits in the socket meanwhile -- one wake-up per step
                        # (the sleep's) instead of two (the answer's, then the sleep's); the
                        # next frames leave after the physics step, sensors and encoding
                        due = anchor_wall + ((af.step_count + 1) * STEP_US / 1e6 - anchor_sim) / self.speedup
                        now = time.monotonic()
                        if now < due:
                            time.sleep(due - now)
                        self._drain(until_answer=True)
                    elif rx.waiting:
                        # as fast as possible: poll for the answer a short while before
                        # sleeping in select -- a core that stays awake hands the lockstep
                        # turn back without the wake-up latency of an idle core
                        clock = time.perf_counter
                        spin_end = clock() + SPIN_S
                        while rx.waiting and clock() < spin_end:
                            self._drain(until_answer=True)
                    if rx.waiting and not self._await_controls(frames):
                        break  # stopped while waiting
                    c = rx.last_controls
                    af.advance(c.controls, c.armed)
                self.steps += 1
                # record k: state, loads and wind at t_k, controls over [t_k, t_k + h); built
                # only for the steps the truth log keeps (its decimation)
                truth = self.truth
                if truth is not None and truth.due():
                    self._pending = (t_k, x_k, af.loads(), af.applied_cmd(), af.wind_ned, af.faults_mask(),
                                     af.extras())
                else:
                    self._pending = _NOT_LOGGED
            self._after_step()
        finally:
            if self.truth is not None:
                self.truth.close()
        wall = time.monotonic() - t_wall0
        summary = {"steps": self.steps, "sim_s": af.time_s, "wall_s": wall,
                   "rtf": af.time_s / wall if wall > 0 else math.inf,
                   "pacing": self.pacing.summary(), "link": self.rx.stats.as_dict(),
                   "resends": self.resends, "crashed": af.ground.crashed,
                   "hil_link_faults": self.link_faults.counts if self.link_faults is not None else None,
                   "lockstep_wait_s": self.wait_s,
                   "cpu_s": time.process_time() - cpu0,
                   "fuel": self.fuel_status()}
        return summary

    def _await_controls(self, frames: list[bytes]) -> bool:
        """Lockstep: block until the autopilot's controls for the expected step arrive, serving
        the control socket, saying once that sim time is held (after ``silence_notice_s``) and
        sending the step's frames again every ``resend_s``. False if stopped meanwhile."""
        af = self.af
        rx = self.rx
        wait0 = last_send = time.monotonic()
        wait_t0 = time.perf_counter()
        announced = False
        rlist = [self.sock, self.ctl]
        while self.running and rx.waiting:
            r, _, _ = select.select(rlist, [], [], self._select_timeout())
            self._pump_delayed()
            if self.sock in r:
                had_peer = self.peer
                self._drain(until_answer=True)
                if self.peer is not None and self.peer != had_peer:
                    # the autopilot just said hello (a restarted one comes from a new port):
                    # this step's frames at once, sim time held until it answers
                    self._send(frames)
            if self.ctl in r:
                self._poll_control()
            if not rx.waiting:
                break
            now = time.monotonic()
            if not announced and now - wait0 > self.silence_notice_s:
                self.log(f"waiting for the autopilot: sim time held at "
                         f"{af.time_s:.4f} s (HIL on UDP {self.sock.getsockname()[1]})")
                announced = True
                self.wait_notices += 1
            if now - last_send > self.resend_s:
                self._send(frames)
                self.resends += 1
                last_send = now
        if not self.running:
            return False
        if announced:
            self.log(f"autopilot answering, sim time runs from {af.time_s:.4f} s")
        if self.steps:  # the first wait is for the autopilot to start
            self.wait_s += time.perf_counter() - wait_t0
        return True

    def _after_step(self) -> None:
        """Truth record and ground events of the step just taken (once per step)."""
        rec = self._pending
        if rec is None:
            return
        self._pending = None
        af = self.af
        if self.truth is not None:
            if rec is _NOT_LOGGED:
                self.truth.skip()
            else:
                self.truth.write(*rec)
        if self.log_cap is not None and self.steps % LOG_CAP_EVERY_STEPS == 0:
            self.log_cap.check(af.time_s)
        events = af.ground.events
        if len(events) != self._seen_events:
            for e in events[self._seen_events:]:
                self.log(f"ground: {e.kind} at {e.t_s:.2f} s"
                         + (f", vertical speed {e.vertical_speed_m_s:.2f} m/s"
                            if e.kind in ("touchdown", "hard_landing") else ""))
            self._seen_events = len(events)
        if af.fuel_exhausted_t_s is not None and not self._fuel_reported:
            self._fuel_reported = True
            self.log(f"fuel: exhausted at {af.fuel_exhausted_t_s:.2f} s, engine stopped "
                     f"({af.fuel.consumed_ml:.1f} ml burnt, {af.fuel.leaked_ml:.1f} ml leaked)")

    def _free_run_controls(self):
        self._drain()
        now = time.monotonic()
        c = self._controls
        if c is None or now - self._last_controls_wall > self.failsafe_s:
            if not self._failsafe:
                self.log("no controls: fail-safe (cyclic/pedal centred, collective min, engine off)")
                self._failsafe = True
            return FAILSAFE_CONTROLS, False
        if self._failsafe:
            self.log("controls back: fail-safe ended")
            self._failsafe = False
        return c.controls, c.armed

    def stop(self) -> None:
        self.running = False

    def close(self) -> None:
        for s in (self.sock, self.ctl):
            try:
                s.close()
            except OSError:
                pass
