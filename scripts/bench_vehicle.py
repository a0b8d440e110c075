#!/usr/bin/env python3
"""Benchmark of whole vehicles (``xcell-sitl`` + ``xcell-autopilot``) flown over MAVLink, on this machine.

Measures in one run:

* the machine (CPU model, cores, Python, platform, date, load average before and after);
* **one flight at --speedup 0** (lockstep, as fast as the pair can run): a pymavlink client on
  TCP 127.0.0.1:5760+10N flies GUIDED, arm (retried until accepted), NAV_TAKEOFF
  ``--takeoff-alt`` m (sent right after arming: accepted during the rotor run-up, the climb
  starts when the rotor is at speed; the "rotor run-up" phase ends at lift-off),
  a ``--hover-seconds`` hover, a ``--leg-m`` leg north at ``--leg-speed`` m/s
  (MAV_CMD_DO_CHANGE_SPEED, then SET_POSITION_TARGET_LOCAL_NED in LOCAL_POSITION_NED
  coordinates, i.e. from the EKF origin) and MAV_CMD_NAV_LAND until the HEARTBEAT armed bit
  clears. Sim time comes from the messages' time_boot_ms; the figure is sim s / wall s from the
  GUIDED command to the disarmed HEARTBEAT (per phase as well);
* **a fleet at --speedup 1**: N vehicles together (N from ``--fleet``, default 1,2,4,6,8,
  stopping at the first N that fails), driven from this one process with one pymavlink
  connection (and one thread) per vehicle: each is armed, takes off and hovers
  ``--fleet-hover-seconds`` of sim time after reaching its height (``--fleet-ground``: armed
  and left spooled on the ground for that long instead). Then every SITL is stopped with the
  ``stop`` command on UDP 4660+N and its one-line JSON summary read: pacing lateness
  p50/p99/max, re-anchors (a step's frames > 0.25 s late: a lockstep stall), resends (the SITL
  repeated a step's frames after 0.5 s without an answer) and rtf. An N passes when every
  instance has no re-anchor beyond the initial one (the wait for the autopilot's first hello),
  resends within the start-up allowance, no "waiting for the autopilot" notice after sim time
  0, lateness p99 below the limit, and its flight profile completed;
* **the autopilot's CPU per 400 Hz step by stage** (``--stages-seconds``, issue 12): the
  autopilot runs in this process (``scripts/ap_inproc.py``) against a lockstep xcell-sitl,
  XC_ID_ENABLE 0, no polling spin, in a hover; once plain (process CPU per step) and once with
  a CPU timer on each stage (socket I/O, HIL decode/encode, EKF predict and updates, flight
  core, controller, observer, reconfiguration, failsafes, vehicle status, MAVLink services);
  and the CPU of each default telemetry message (build, pack, send) per second of sim time;
* the requirements "one vehicle flies >= 5x real time at --speedup 0" and "N >= 4 vehicles
  at --speedup 1 without a lockstep stall and with lateness p99 < 2.5 ms on every instance"
  as PASS/FAIL lines (informational: exit code 0 either way unless ``--strict``);
* where the time goes: CPU time of the SITL, the autopilot and this client per 2.5 ms step
  (from /proc, per flight phase), and the CPU that *other* processes used meanwhile (machine
  busy time minus ours; above 0.25 cores a WARNING says the figures are not ours alone; it is
  approximate, about +-0.15 cores: /proc/stat is sampled at the tick, per-process times are
  not, so it can come out slightly negative on a quiet machine); in
  the fleet, the moments where telemetry showed wall time running ahead of sim time by more
  than 0.1 s (with the vehicle's phase); with ``--profile-seconds S``, both processes of one
  vehicle under cProfile for S sim seconds of a hover at --speedup 0, top 15 by tottime.
  On a shared machine ``--wait-quiet S`` waits (up to S s) before each measurement for a 3 s
  window in which other processes use less than 0.25 cores.

Start order: all autopilots first (they build their LQR schedule at start-up), then, with the
autopilots paused (SIGSTOP), all SITLs; once every SITL has bound its ports the autopilots are
resumed and say hello, so no process start-up competes with vehicles that are already flying
(the SITLs count the wait at step 0 as their initial re-anchor). Telemetry is requested at
modest rates with SET_MESSAGE_INTERVAL; every COMMAND_LONG is retried up to 3 times (the
confirmation field counting up), as ground stations do.

Instances start at ``--base-instance`` (default 80, away from a developer's 0..9, the tests'
20..60 and bench_sitl's 70..); numbers whose HIL, control or MAVLink TCP port is busy are
skipped. Parameters, missions, tlogs and truth logs go to a temporary directory. Every process
the benchmark starts is stopped (terminate, then kill) before it exits.

``--quick`` (the smoke test): take-off 2 m, 1 s hover, 10 m leg, fleet 1,2 on the ground.

Usage: ``.venv/bin/python scripts/bench_vehicle.py [--fleet 1,2,4,6,8] [--hover-seconds 60]
[--fleet-hover-seconds 20] [--fleet-ground] [--profile-seconds 10] [--stages-seconds 10] [--skip-flight]
[--skip-fleet] [--wait-quiet 120] [--base-instance 80] [--json] [--quick] [--strict]``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import re
import signal
import sys
import tempfile
import threading
import time
from pathlib import Path

import ap_inproc
from benchlib import loadavg as _loadavg
from benchlib import machine_info

from autopilot.harness.children import DrainedChild, console_script
from autopilot.harness.launch import free_instances as _free_instances
from autopilot.harness.launch import release_instance
from autopilot.harness.link import VehicleLink
from autopilot.harness.sitl_control import control_command

REQ_FLIGHT_RTF = 5.0
#: issue 12: one vehicle >= 30x in lockstep; autopilot <= 80 us CPU per 400 Hz step (ID off)
REQ_FLIGHT_RTF_FAST = 30.0
REQ_AUTOPILOT_US = 80.0
#: in-process stage measurement: arm at the first healthy step (~3 s), rotor run-up 10 s, climb
#: to 5 m: hovering from about 16 s of sim time
STAGES_HOVER_FROM_S = 17.0
#: the stages in the order printed, and what each holds
STAGE_NAMES = (
    ("socket_io", "socket I/O (recv per datagram, send of the answer)"),
    ("hil_decode", "HIL decode (SensorReceiver.feed)"),
    ("ekf_predict", "EKF predict (strapdown, covariance, output predictor)"),
    ("ekf_updates", "EKF updates amortised (GPS, baro, mag, output correction)"),
    ("nav_status", "filter status (20 Hz)"),
    ("flight_core", "flight core: guidance and modes"),
    ("controller", "controller (LQR step)"),
    ("observer_id", "rotor-state observer (+ identification push when on)"),
    ("reconfig", "reconfiguration manager (fault monitor)"),
    ("failsafes_fuel", "failsafes and fuel (100 Hz)"),
    ("vehicle_status", "vehicle status for the GCS (100 Hz)"),
    ("mavlink_services", "MAVLink services and telemetry (100 Hz)"),
    ("hil_encode", "HIL encode (HIL_ACTUATOR_CONTROLS)"),
    ("loop_other", "sample handling (handle_sensor/gps body, nested timers)"),
)
REQ_FLEET_N = 4
REQ_P99_MS = 2.5
STEP_S = 0.0025  # the SITL's 400 Hz step (ARCHITECTURE §3)
RESEND_ALLOWANCE = 2  # the SITL counts resends while it waits for the autopilot's first hello
ACK_SIM_S = 3.0  # COMMAND_ACK wait per try, sim s (with a wall-clock cap)
ACK_WALL_S = 10.0
BUSY_OTHERS_CORES = 0.25  # other processes using more than this: the figures are not ours alone
GAP_REPORT_S = 0.1  # paced runs: wall time ahead of sim time by more than this between messages
COMMAND_TRIES = 3
#: telemetry asked for (message name, rate in Hz of sim time)
STREAM_RATES_HZ = (("LOCAL_POSITION_NED", 10.0), ("GLOBAL_POSITION_INT", 2.0), ("ATTITUDE", 2.0),
                   ("SYS_STATUS", 1.0), ("EXTENDED_SYS_STATE", 1.0), ("VFR_HUD", 1.0))
COPTER_MODES = {"GUIDED": 4, "LAND": 9, "RTL": 6}
#: runs MODULE's main() with a cProfile that SIGUSR1 enables and SIGUSR2 stops and dumps to OUT
#: (``python -c PROFILE_WRAPPER MODULE OUT ARGS...``); used by --profile-seconds only
PROFILE_WRAPPER = """
import cProfile, importlib, signal, sys

module, out = sys.argv[1], sys.argv[2]
sys.argv = [module, *sys.argv[3:]]
prof = cProfile.Profile()
def _dump(*_):
    prof.disable()
    prof.dump_stats(out)
signal.signal(signal.SIGUSR1, lambda *_: prof.enable())
signal.signal(signal.SIGUSR2, _dump)
sys.exit(importlib.import_module(module).main())
"""
_HELD_RE = re.compile(r"waiting for the autopilot: sim time held at ([0-9.]+) s")


class BenchError(RuntimeError):
    """A step of a flight profile did not happen (the message says which)."""


# ----------------------------------------------------------------------------- machine



_CLK_TCK = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100


def proc_cpu_s(pid: int) -> float | None:
    """CPU time (user + system, s) of a live process, None when unknown."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / _CLK_TCK
    except (OSError, IndexError, ValueError):
        return None


def machine_busy_s() -> float | None:
    """CPU time (s, summed over cores) the whole machine has been busy since boot."""
    try:
        with open("/proc/stat") as f:
            v = [int(x) for x in f.readline().split()[1:]]
        return (sum(v[:8]) - v[3] - v[4]) / _CLK_TCK  # all but idle and iowait (guest is in user)
    except (OSError, IndexError, ValueError):
        return None


class CpuMeter:
    """CPU seconds used by our processes (by name), this process, and everything else on the
    machine, between consecutive ``take()`` calls."""

    def __init__(self, procs: dict[str, Child]) -> None:
        self.procs = procs
        self._last = self._sample()

    def _sample(self) -> dict[str, float | None]:
        out: dict[str, float | None] = {name: proc_cpu_s(c.pid) for name, c in self.procs.items()}
        out["client"] = time.process_time()
        out["machine"] = machine_busy_s()
        return out

    def take(self) -> dict[str, float | None]:
        now = self._sample()
        d = {k: (now[k] - self._last[k]) if now[k] is not None and self._last[k] is not None else None
             for k in now}
        self._last = now
        ours = [v for k, v in d.items() if k != "machine"]
        d["others"] = (d["machine"] - sum(ours)) if d["machine"] is not None and None not in ours else None
        del d["machine"]
        return d


def wait_quiet(max_s: float, window_s: float = 3.0) -> dict:
    """Wait (up to ``max_s``) for a ``window_s`` window in which the machine, with none of our
    vehicles running, is busy less than BUSY_OTHERS_CORES; returns what was seen."""
    t0 = time.monotonic()
    cores = None
    while True:
        b0, w0 = machine_busy_s(), time.monotonic()
        if b0 is None or max_s <= 0:
            return {"waited_s": 0.0, "others_cores": None, "quiet": None}
        time.sleep(window_s)
        b1, w1 = machine_busy_s(), time.monotonic()
        cores = (b1 - b0) / (w1 - w0)
        if cores < BUSY_OTHERS_CORES or w1 - t0 >= max_s:
            return {"waited_s": round(w1 - t0, 1), "others_cores": round(cores, 2),
                    "quiet": cores < BUSY_OTHERS_CORES}






# ----------------------------------------------------------------------------- processes

def free_instances(n: int, base: int) -> list[int]:
    """``n`` instance numbers from ``base`` whose ports are free (reserved by the harness)."""
    return _free_instances(n, start=base)


class Child(DrainedChild):
    """One subprocess whose stdout and stderr are drained by threads into lists (and stderr
    into a file in the run directory), so it never blocks on a full pipe; kept in ``registry``."""

    def __init__(self, argv: list[str], stderr_path: str, cwd: str, registry: list[Child]) -> None:
        super().__init__(argv, cwd=cwd, stderr_path=stderr_path)
        registry.append(self)


class VehicleProcs:
    """The two processes of one vehicle, with its state and log directories under ``root``."""

    def __init__(self, instance: int, speedup: float, seed: int, root: str, registry: list[Child]) -> None:
        self.instance = instance
        self.speedup = speedup
        self.seed = seed
        self.dir = os.path.join(root, f"vehicle-{instance}")
        self.state_dir = os.path.join(self.dir, "state")
        self.log_dir = os.path.join(self.dir, "logs")
        os.makedirs(self.state_dir, exist_ok=True)
        os.makedirs(self.log_dir, exist_ok=True)
        self.registry = registry
        self.autopilot: Child | None = None
        self.sitl: Child | None = None
        self.summary: dict | None = None
        #: set: both programs run under PROFILE_WRAPPER, dumping DIR/xcell-*.prof
        self.profile_dir: str | None = None

    def _program(self, name: str, module: str) -> list[str]:
        if self.profile_dir is None:
            return console_script(name, module)
        return [sys.executable, "-c", PROFILE_WRAPPER, module, os.path.join(self.profile_dir, f"{name}.prof")]

    def start_autopilot(self) -> None:
        argv = [*self._program("xcell-autopilot", "autopilot.cli.autopilot"), "--instance", str(self.instance),
                "--state-dir", self.state_dir, "--log-dir", self.log_dir]
        self.autopilot = Child(argv, os.path.join(self.dir, "autopilot.err"), self.dir, self.registry)

    def start_sitl(self) -> None:
        argv = [*self._program("xcell-sitl", "sitl.cli.sitl"), "--instance", str(self.instance),
                "--speedup", f"{self.speedup:g}", "--seed", str(self.seed), "--log-dir", self.log_dir]
        self.sitl = Child(argv, os.path.join(self.dir, "sitl.err"), self.dir, self.registry)

    def wait_autopilot(self, timeout_s: float = 60.0) -> None:
        if not self.autopilot.wait_stderr("X-Cell autopilot instance", timeout_s):
            raise BenchError(f"xcell-autopilot {self.instance} did not start:\n{self.autopilot.stderr_tail()}")

    def wait_sitl(self, timeout_s: float = 60.0) -> None:
        if not self.sitl.wait_stderr("X-Cell SITL instance", timeout_s):
            raise BenchError(f"xcell-sitl {self.instance} did not start:\n{self.sitl.stderr_tail()}")

    def stop_sitl(self, timeout_s: float = 30.0) -> dict:
        """``stop`` on the control socket; the SITL's JSON summary (stdout's last line)."""
        if self.sitl.proc.poll() is None:
            try:
                control_command(self.instance, "stop")
            except OSError:
                self.sitl.proc.terminate()  # SIGTERM also ends the run with a summary
        rc = self.sitl.wait_exit(timeout_s)
        if rc != 0 or not self.sitl.stdout:
            raise BenchError(f"xcell-sitl {self.instance} exited {rc}:\n{self.sitl.stderr_tail()}")
        self.summary = json.loads(self.sitl.stdout[-1])
        return self.summary

    def stall_notices(self) -> list[float]:
        """Sim times (s) at which the SITL said it was held waiting for the autopilot, after 0."""
        out = []
        for line in list(self.sitl.stderr) if self.sitl else []:
            m = _HELD_RE.search(line)
            if m and float(m.group(1)) > 0.0:
                out.append(float(m.group(1)))
        return out

    def close(self) -> None:
        for c in (self.autopilot, self.sitl):
            if c is not None:
                c.kill()
        release_instance(self.instance)


def launch(vehicles: list[VehicleProcs], pause_autopilots: bool) -> None:
    """Autopilots first (all ready), then the SITLs (all ready), with the autopilots paused
    meanwhile if asked (and resumed 0.5 s after the last SITL is up); returns with every vehicle
    running."""
    for v in vehicles:
        v.start_autopilot()
    for v in vehicles:
        v.wait_autopilot()
    if pause_autopilots:
        for v in vehicles:
            v.autopilot.pause()
    try:
        for v in vehicles:
            v.start_sitl()
        for v in vehicles:
            v.wait_sitl()
        if pause_autopilots:
            # the SITLs' schedules start when they do: held > 0.25 s at step 0 they re-anchor
            # once (the initial re-anchor), instead of running a catch-up burst of late steps
            time.sleep(0.5)
    finally:
        for v in vehicles:
            v.autopilot.resume()


# ----------------------------------------------------------------------------- MAVLink client

class Link:
    """A pymavlink TCP connection to one autopilot, with sim time from time_boot_ms.

    Every wait has a sim-time limit and the wall-clock ``deadline`` as a safety net."""

    def __init__(self, instance: int, deadline: float, speedup: float = 0.0) -> None:
        from pymavlink import mavutil

        self.mavutil = mavutil
        self.MAV = mavutil.mavlink
        self.instance = instance
        self.deadline = deadline
        self.speedup = speedup  # > 0: sim time is paced, so wall gaps are stalls (see ``gaps``)
        self.sim_s = 0.0
        self._gcs_hb_sim = -math.inf
        self._gcs_hb_wall = 0.0
        self.armed = False
        self.last_local = None
        self.last_hb = None
        self.messages = 0
        #: what the profile is doing (labels the gaps below)
        self.phase = "connect"
        #: moments where wall time ran ahead of sim time between two time-stamped messages by
        #: more than GAP_REPORT_S (a stall of the pair, or of this client): sim s, phase, excess ms
        self.gaps: list[dict] = []
        self._last_stamp: tuple[float, float] | None = None
        # connected by the harness (retries while the autopilot starts, waits for its HEARTBEAT);
        # this client pumps by itself (its own GCS heartbeat, stall detection), no streams asked yet
        try:
            self.harness_link = VehicleLink.connect(f"tcp:127.0.0.1:{5760 + 10 * instance}",
                                                    wall_timeout_s=max(5.0, min(30.0, deadline - time.monotonic())),
                                                    rates={}, gcs_heartbeat=False)
        except AssertionError as exc:
            raise BenchError(f"instance {instance}: {exc}") from None
        self.m = self.harness_link.mavlink
        self.last_hb = self.harness_link.last("HEARTBEAT")
        self.system = self.harness_link.sysid

    def _check_deadline(self, what: str) -> None:
        if time.monotonic() > self.deadline:
            raise BenchError(f"instance {self.instance}: wall-clock deadline passed waiting for {what} "
                             f"(sim {self.sim_s:.1f} s)")

    def pump(self, timeout_s: float = 0.2):
        """One message (or None); keeps sim time, the armed flag, the last position, and says
        HEARTBEAT as a ground station once per second (sim or wall, whichever comes first)."""
        msg = self.m.recv_match(blocking=True, timeout=timeout_s)
        now = time.monotonic()
        if self.sim_s - self._gcs_hb_sim >= 1.0 or now - self._gcs_hb_wall >= 1.0:
            self._gcs_hb_sim, self._gcs_hb_wall = self.sim_s, now
            self.m.mav.heartbeat_send(self.MAV.MAV_TYPE_GCS, self.MAV.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        if msg is None:
            return None
        self.messages += 1
        t = msg.get_type()
        if t == "BAD_DATA":
            return None
        tb = getattr(msg, "time_boot_ms", None)
        if tb is not None:
            sim = tb * 1e-3
            if self.speedup > 0 and self._last_stamp is not None and sim > self._last_stamp[1]:
                # wall seconds this stretch took beyond what its sim seconds should have taken
                excess_s = (now - self._last_stamp[0]) - (sim - self._last_stamp[1]) / self.speedup
                if excess_s > GAP_REPORT_S:
                    self.gaps.append({"sim_s": round(sim, 3), "phase": self.phase,
                                      "excess_ms": round(excess_s * 1e3, 1)})
            if sim > self.sim_s:
                self._last_stamp = (now, sim)
            self.sim_s = max(self.sim_s, sim)
        if t == "HEARTBEAT" and msg.get_srcComponent() == 1:
            self.last_hb = msg
            self.armed = bool(msg.base_mode & self.MAV.MAV_MODE_FLAG_SAFETY_ARMED)
        elif t == "LOCAL_POSITION_NED":
            self.last_local = msg
        return msg

    def wait_for(self, pred, sim_timeout_s: float, what: str, wall_s: float | None = None):
        """Pump until ``pred(msg)``; BenchError after ``sim_timeout_s`` of sim time (or
        ``wall_s`` of wall time, or the deadline)."""
        t_end = self.sim_s + sim_timeout_s
        w_end = time.monotonic() + wall_s if wall_s is not None else math.inf
        while self.sim_s < t_end:
            self._check_deadline(what)
            if time.monotonic() > w_end:
                raise BenchError(f"instance {self.instance}: no {what} within {wall_s:g} s wall")
            m = self.pump()
            if m is not None and pred(m):
                return m
        raise BenchError(f"instance {self.instance}: no {what} within {sim_timeout_s:g} s sim")

    def wait_sim(self, t_s: float, what: str = "sim time") -> None:
        while self.sim_s < t_s:
            self._check_deadline(f"{what} (sim {t_s:.1f} s)")
            self.pump()

    def command(self, cmd: int, *params: float) -> int:
        """COMMAND_LONG with up to COMMAND_TRIES tries (confirmation 0, 1, 2); the ACK result."""
        p = [*params, *([0.0] * (7 - len(params)))]
        for confirmation in range(COMMAND_TRIES):
            self.m.mav.command_long_send(self.system, 1, cmd, confirmation, *p)
            try:
                ack = self.wait_for(lambda m: m.get_type() == "COMMAND_ACK" and m.command == cmd,
                                    ACK_SIM_S, f"COMMAND_ACK {cmd}", wall_s=ACK_WALL_S)
                return int(ack.result)
            except BenchError:
                if confirmation == COMMAND_TRIES - 1:
                    raise
        raise AssertionError("unreachable")

    def set_rates(self) -> None:
        for name, hz in STREAM_RATES_HZ:
            msg_id = getattr(self.MAV, f"MAVLINK_MSG_ID_{name}")
            r = self.command(self.MAV.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / hz)
            if r != 0:
                raise BenchError(f"instance {self.instance}: SET_MESSAGE_INTERVAL {name} answered {r}")

    def set_mode(self, name: str) -> None:
        try:
            number = self.m.mode_mapping()[name]
        except (KeyError, TypeError, AttributeError):
            number = COPTER_MODES[name]
        r = self.command(self.MAV.MAV_CMD_DO_SET_MODE, self.MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, number)
        if r != 0:
            raise BenchError(f"instance {self.instance}: mode {name} answered {r}")

    def arm(self, sim_timeout_s: float = 60.0) -> int:
        """Arm, retried every sim second until accepted; returns the number of tries."""
        t0 = self.sim_s
        tries = 0
        while True:
            tries += 1
            if self.command(self.MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1) == 0:
                return tries
            if self.sim_s - t0 > sim_timeout_s:
                raise BenchError(f"instance {self.instance}: arming refused for {sim_timeout_s:g} s sim")
            self.wait_sim(self.sim_s + 1.0, "arming retry")

    def take_off(self, alt_m: float, sim_timeout_s: float = 40.0) -> int:
        """NAV_TAKEOFF (accepted during the rotor run-up: IN_PROGRESS); retried every sim second
        while an older vehicle answers TEMPORARILY_REJECTED."""
        t0 = self.sim_s
        tries = 0
        while True:
            tries += 1
            r = self.command(self.MAV.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, alt_m)
            if r in (0, self.MAV.MAV_RESULT_IN_PROGRESS):  # IN_PROGRESS: the final ACK follows
                return tries
            if r != self.MAV.MAV_RESULT_TEMPORARILY_REJECTED or self.sim_s - t0 > sim_timeout_s:
                raise BenchError(f"instance {self.instance}: NAV_TAKEOFF answered {r}")
            self.wait_sim(self.sim_s + 1.0, "take-off retry")

    def wait_local(self, sim_timeout_s: float = 30.0):
        if self.last_local is None:
            self.wait_for(lambda m: m.get_type() == "LOCAL_POSITION_NED", sim_timeout_s, "LOCAL_POSITION_NED")
        return self.last_local

    def wait_height(self, z_ground: float, alt_m: float, sim_timeout_s: float = 60.0) -> None:
        self.wait_for(lambda m: m.get_type() == "LOCAL_POSITION_NED" and m.z < z_ground - (alt_m - 0.5),
                      sim_timeout_s, f"take-off height {alt_m:g} m")

    def goto_local(self, n: float, e: float, d: float) -> None:
        mask = 0b0000_1111_1111_1000  # position only (velocity, acceleration, yaw, yaw rate ignored)
        self.m.mav.set_position_target_local_ned_send(0, self.system, 1, self.MAV.MAV_FRAME_LOCAL_NED, mask,
                                                      n, e, d, 0, 0, 0, 0, 0, 0, 0, 0)

    def close(self) -> None:
        try:
            self.m.close()
        except OSError:
            pass


# ----------------------------------------------------------------------------- (a) one flight

class PhaseClock:
    """Sim time, wall time and CPU time of consecutive phases of a flight."""

    def __init__(self, link: Link, cpu: CpuMeter) -> None:
        self.link = link
        self.cpu = cpu
        self.phases: list[dict] = []
        self.cpu_total: dict[str, float] = {}
        cpu.take()
        self.sim0 = self._sim = link.sim_s
        self.wall0 = self._wall = time.monotonic()

    def mark(self, name: str, **extra) -> None:
        sim, wall = self.link.sim_s, time.monotonic()
        cpu = self.cpu.take()
        ds, dw = sim - self._sim, wall - self._wall
        for k, v in cpu.items():
            if v is not None:
                self.cpu_total[k] = self.cpu_total.get(k, 0.0) + v
        self.phases.append({"phase": name, "sim_s": ds, "wall_s": dw, "rtf": ds / dw if dw > 0 else math.nan,
                            "cpu_s": cpu, **extra})
        self._sim, self._wall = sim, wall

    def totals(self) -> tuple[float, float]:
        return self._sim - self.sim0, self._wall - self.wall0


def fly_profile(link: Link, s: argparse.Namespace, cpu: CpuMeter) -> dict:
    """The single-vehicle flight; returns phases and totals."""
    MAV = link.MAV
    link.set_rates()
    link.wait_for(lambda m: getattr(m, "time_boot_ms", None) is not None, 30.0, "a time-stamped message",
                  wall_s=60.0)
    clock = PhaseClock(link, cpu)
    out = {"phases": clock.phases}
    try:
        link.set_mode("GUIDED")
        out["arm_tries"] = link.arm()
        clock.mark("guided+arm")
        z_ground = link.wait_local().z
        out["takeoff_tries"] = link.take_off(s.takeoff_alt)
        link.wait_for(lambda m: m.get_type() == "LOCAL_POSITION_NED" and m.z < z_ground - 0.3, 40.0, "lift-off")
        clock.mark("rotor run-up")
        link.wait_height(z_ground, s.takeoff_alt)
        clock.mark("climb")
        link.wait_sim(link.sim_s + s.hover_seconds, "hover")
        clock.mark("hover")
        r = link.command(MAV.MAV_CMD_DO_CHANGE_SPEED, 1, s.leg_speed, -1)
        if r != 0:
            raise BenchError(f"DO_CHANGE_SPEED answered {r}")
        start = link.last_local
        target = (start.x + s.leg_m, start.y, start.z)
        link.goto_local(*target)
        max_speed = 0.0
        t_leg0 = link.sim_s
        sends = 1
        leg_timeout = s.leg_m / s.leg_speed * 3.0 + 60.0
        while True:
            link.wait_for(lambda m: m.get_type() == "LOCAL_POSITION_NED", 10.0, "LOCAL_POSITION_NED on the leg")
            lp = link.last_local
            speed = math.hypot(lp.vx, lp.vy)
            max_speed = max(max_speed, speed)
            dist = math.hypot(target[0] - lp.x, target[1] - lp.y)
            if dist < 2.0 and speed < 1.0:
                break
            if link.sim_s - t_leg0 > 5.0 * sends and dist > s.leg_m - 1.0 and sends < COMMAND_TRIES:
                link.goto_local(*target)  # not moving yet: say it again
                sends += 1
            if link.sim_s - t_leg0 > leg_timeout:
                raise BenchError(f"leg not flown within {leg_timeout:g} s sim ({dist:.1f} m to go)")
        clock.mark("leg", max_speed_m_s=max_speed, target_sends=sends)
        r = link.command(MAV.MAV_CMD_NAV_LAND)
        if r not in (0, MAV.MAV_RESULT_IN_PROGRESS):
            raise BenchError(f"NAV_LAND answered {r}")
        link.wait_for(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1 and not link.armed,
                      150.0, "disarmed HEARTBEAT after landing")
        clock.mark("land+disarm")
        out["ok"] = True
    except BenchError as exc:
        clock.mark("failed")
        out["ok"] = False
        out["error"] = str(exc)
    sim, wall = clock.totals()
    out.update(sim_s=sim, wall_s=wall, rtf=sim / wall if wall > 0 else math.nan, messages=link.messages,
               cpu_s=clock.cpu_total)
    others = clock.cpu_total.get("others")
    out["others_cores"] = others / wall if others is not None and wall > 0 else None
    steps = sim / STEP_S
    out["cpu_us_per_step"] = {k: v / steps * 1e6 for k, v in clock.cpu_total.items()} if steps > 0 else {}
    return out


def single_flight(s: argparse.Namespace, root: str, registry: list[Child]) -> dict:
    quiet = wait_quiet(s.wait_quiet)
    (inst,) = free_instances(1, s.base_instance)
    v = VehicleProcs(inst, 0.0, s.seed, os.path.join(root, "flight"), registry)
    res: dict = {"instance": inst, "speedup": 0.0, "quiet_wait": quiet}
    link = None
    try:
        launch([v], pause_autopilots=False)
        link = Link(inst, time.monotonic() + s.wall_timeout)
        res.update(fly_profile(link, s, CpuMeter({"sitl": v.sitl, "autopilot": v.autopilot})))
        summ = v.stop_sitl()
        res["sitl"] = {k: summ.get(k) for k in ("steps", "sim_s", "wall_s", "rtf", "resends", "crashed")}
        res["stall_notices"] = v.stall_notices()
    except (BenchError, OSError, ValueError) as exc:
        res["ok"] = False
        res["error"] = res.get("error") or str(exc)
    finally:
        if link is not None:
            link.close()
        if not res.get("ok"):
            res["stderr_tail"] = {"sitl": v.sitl.stderr_tail() if v.sitl else "",
                                  "autopilot": v.autopilot.stderr_tail() if v.autopilot else ""}
        v.close()
    res.setdefault("rtf", math.nan)
    return res


# ----------------------------------------------------------------------------- (b) fleet

def fleet_profile(link: Link, s: argparse.Namespace, out: dict) -> None:
    """Arm, take off (unless --fleet-ground) and hover; fills ``out`` (sim times)."""
    link.phase = "set rates"
    link.set_rates()
    link.phase = "guided+arm"
    link.set_mode("GUIDED")
    link.arm()
    out["t_armed_s"] = link.sim_s
    if s.fleet_ground:
        link.phase = "spooled"
        link.wait_sim(link.sim_s + s.fleet_hover_seconds, "spooled on the ground")
    else:
        link.phase = "rotor run-up"
        link.take_off(s.takeoff_alt)
        out["t_takeoff_s"] = link.sim_s
        link.phase = "climb"
        z_ground = link.wait_local().z
        link.wait_height(z_ground, s.takeoff_alt)
        out["t_height_s"] = link.sim_s
        link.phase = "hover"
        link.wait_sim(link.sim_s + s.fleet_hover_seconds, "hover")
    out["t_end_s"] = link.sim_s
    out["flew"] = True


def fleet_run(n: int, s: argparse.Namespace, root: str, registry: list[Child]) -> dict:
    quiet = wait_quiet(s.wait_quiet)
    insts = free_instances(n, s.base_instance)
    vehicles = [VehicleProcs(i, 1.0, s.seed, os.path.join(root, f"fleet-{n}"), registry) for i in insts]
    per = [{"instance": i, "flew": False} for i in insts]
    reasons: list[str] = []
    cpu_run: dict = {}
    # wall budget: start-up, arming, run-up, climb and hover in real time, with a margin
    budget = 60.0 + 3.0 * (30.0 + s.takeoff_alt / 2.5 + s.fleet_hover_seconds)
    try:
        launch(vehicles, pause_autopilots=True)
        deadline = time.monotonic() + min(budget, s.wall_timeout)
        cpu = CpuMeter({f"{kind}-{v.instance}": getattr(v, kind) for v in vehicles for kind in ("sitl", "autopilot")})
        t_run0 = time.monotonic()

        def drive(k: int) -> None:
            link = None
            try:
                link = Link(insts[k], deadline, speedup=1.0)
                fleet_profile(link, s, per[k])
            except (BenchError, OSError) as exc:
                per[k]["error"] = str(exc)
            finally:
                if link is not None:
                    per[k]["client_gaps"] = link.gaps
                    link.close()

        threads = [threading.Thread(target=drive, args=(k,), daemon=True) for k in range(n)]
        for t in threads:
            t.start()
        for t in threads:
            t.join(max(1.0, deadline - time.monotonic() + 15.0))
        used = cpu.take()
        wall_run = time.monotonic() - t_run0
        cpu_run = {"wall_s": wall_run, "client_s": used["client"], "others_s": used["others"],
                   "sitl_s": sum(v or 0.0 for k, v in used.items() if k.startswith("sitl-")),
                   "autopilot_s": sum(v or 0.0 for k, v in used.items() if k.startswith("autopilot-"))}
        cpu_run["others_cores"] = (used["others"] / wall_run if used["others"] is not None and wall_run > 0
                                   else None)
        for v, p in zip(vehicles, per):
            try:
                summ = v.stop_sitl()
            except (BenchError, OSError, ValueError) as exc:
                p["error"] = p.get("error") or f"no summary: {exc}"
                continue
            pace = summ.get("pacing", {})
            p.update({k: pace.get(k) for k in ("n", "p50_ms", "p99_ms", "max_ms", "reanchors")})
            p["extra_reanchors"] = max(0, (pace.get("reanchors") or 0) - 1)
            p.update({k: summ.get(k) for k in ("steps", "sim_s", "wall_s", "rtf", "resends", "crashed")})
            p["stall_notices"] = v.stall_notices()
    except BenchError as exc:
        reasons.append(str(exc))
    finally:
        for v in vehicles:
            v.close()
    for p in per:
        i = p["instance"]
        if p.get("error"):
            reasons.append(f"instance {i}: {p['error']}")
        if not p.get("flew"):
            reasons.append(f"instance {i}: profile not completed")
        if p.get("p99_ms") is None:
            reasons.append(f"instance {i}: no pacing figures")
            continue
        if p["extra_reanchors"] > 0:
            reasons.append(f"instance {i}: {p['extra_reanchors']} re-anchor(s) beyond the initial one")
        if (p.get("resends") or 0) > RESEND_ALLOWANCE:
            reasons.append(f"instance {i}: {p['resends']} resends (allowance {RESEND_ALLOWANCE})")
        if p["stall_notices"]:
            reasons.append(f"instance {i}: held waiting for the autopilot at sim {p['stall_notices']} s")
        if p["p99_ms"] >= s.p99_limit_ms:
            reasons.append(f"instance {i}: lateness p99 {p['p99_ms']:.3f} ms >= {s.p99_limit_ms:g} ms")
        if p.get("crashed"):
            reasons.append(f"instance {i}: crashed")
    p99s = [p["p99_ms"] for p in per if p.get("p99_ms") is not None]
    return {"vehicles": n, "instances": insts, "ok": not reasons, "reasons": reasons, "per_instance": per,
            "quiet_wait": quiet,
            "worst_p99_ms": max(p99s) if p99s else math.nan,
            "worst_max_ms": max((p["max_ms"] for p in per if p.get("max_ms") is not None), default=math.nan),
            "extra_reanchors": sum(p.get("extra_reanchors") or 0 for p in per), "cpu": cpu_run,
            "resends": sum(p.get("resends") or 0 for p in per)}


# ----------------------------------------------------------------------------- (c) profile

def top_functions(path: str, steps: float, n: int = 15) -> dict:
    """The ``n`` functions with the most own time (tottime) in a cProfile dump."""
    import pstats

    st = pstats.Stats(path)
    root = str(Path(__file__).resolve().parents[1]) + os.sep
    rows = []
    for (file, line, name), (_cc, nc, tt, ct, _callers) in st.stats.items():
        where = file.replace(root, "") if file != "~" else ""
        rows.append({"function": f"{where}:{line}({name})" if where else name, "ncalls": nc, "tottime_s": tt,
                     "cumtime_s": ct, "tottime_us_per_step": tt / steps * 1e6 if steps > 0 else None})
    rows.sort(key=lambda r: r["tottime_s"], reverse=True)
    return {"total_tottime_s": st.total_tt, "top": rows[:n]}


def profile_hover(s: argparse.Namespace, root: str, registry: list[Child]) -> dict:
    """Both processes of one vehicle at --speedup 0 under cProfile for ``--profile-seconds`` of
    sim time of a hover (after take-off and 5 s of settling)."""
    (inst,) = free_instances(1, s.base_instance)
    v = VehicleProcs(inst, 0.0, s.seed, os.path.join(root, "profile"), registry)
    v.profile_dir = v.dir
    res: dict = {"instance": inst, "seconds": s.profile_seconds}
    link = None
    try:
        launch([v], pause_autopilots=False)
        link = Link(inst, time.monotonic() + s.wall_timeout)
        link.set_rates()
        link.set_mode("GUIDED")
        link.arm()
        link.take_off(s.takeoff_alt)
        link.wait_height(link.wait_local().z, s.takeoff_alt)
        link.wait_sim(link.sim_s + 5.0, "settling")
        sim0, wall0 = link.sim_s, time.monotonic()
        for c in (v.sitl, v.autopilot):
            c.proc.send_signal(signal.SIGUSR1)
        link.wait_sim(link.sim_s + s.profile_seconds, "profiled hover")
        for c in (v.sitl, v.autopilot):
            c.proc.send_signal(signal.SIGUSR2)
        res.update(sim_s=link.sim_s - sim0, wall_s=time.monotonic() - wall0)
        time.sleep(2.0)  # the dumps are written by the signal handlers
        v.stop_sitl()
        steps = res["sim_s"] / STEP_S
        for name in ("xcell-sitl", "xcell-autopilot"):
            res[name] = top_functions(os.path.join(v.dir, f"{name}.prof"), steps)
        res["ok"] = True
    except (BenchError, OSError) as exc:
        res.update(ok=False, error=str(exc))
    finally:
        if link is not None:
            link.close()
        v.close()
    return res


# ----------------------------------------------------------------------------- report

def _finite_or_none(x):
    """The report with non-finite floats as None (strict JSON)."""
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {k: _finite_or_none(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_finite_or_none(v) for v in x]
    return x


def _alive(pid: int) -> bool:
    """True if ``pid`` is a live (not zombie) process."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            state = f.read().rsplit(")", 1)[1].split()[0]
        return state != "Z"
    except (OSError, IndexError):
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            return False
        except PermissionError:
            return True
        return sys.platform != "linux"


def _f(v, fmt: str = ".3f") -> str:
    return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(v, fmt)


def _print_quiet(w, q: dict | None, indent: str) -> None:
    if q and q.get("quiet") is not None:
        w(f"{indent}waited {q['waited_s']:.1f} s for a quiet machine: "
          + ("quiet" if q["quiet"] else "gave up") + f", other processes at {q['others_cores']:.2f} cores")


def print_text(rep: dict, out) -> None:
    m, s = rep["machine"], rep["settings"]
    w = lambda text="": print(text, file=out)  # noqa: E731
    w("xcell vehicle benchmark (xcell-sitl + xcell-autopilot flown over MAVLink)")
    w(f"machine   {m['cpu_model']}; {m['cores_logical']} logical cores ({m['cores_usable']} usable); "
      f"{m['python']}; {m['platform']}")
    w(f"date      {m['date_utc']}; load average start {m['loadavg_start']} end {m['loadavg_end']}")
    w(f"settings  flight at --speedup 0: take-off {s['takeoff_alt_m']:g} m, hover {s['hover_seconds']:g} s, "
      f"leg {s['leg_m']:g} m at {s['leg_speed_m_s']:g} m/s, NAV_LAND")
    what = "on the ground, spooled" if s["fleet_ground"] else "hover"
    w(f"          fleet at --speedup 1: N in {s['fleet']}, {what} {s['fleet_hover_seconds']:g} s sim; "
      f"p99 limit {s['p99_limit_ms']:g} ms; resend allowance {s['resend_allowance']}; "
      f"base instance {s['base_instance']}; seed {s['seed']}"
      + ("; QUICK" if s["quick"] else ""))
    w(f"          telemetry asked: {', '.join(f'{k} {v:g} Hz' for k, v in s['stream_rates_hz'].items())}")
    w()
    f = rep["flight"]
    if f.get("skipped"):
        w("(a) one vehicle, lockstep --speedup 0: skipped (--skip-flight)")
    else:
        w(f"(a) one vehicle, lockstep --speedup 0, instance {f['instance']}: "
          + ("flown" if f.get("ok") else f"FAILED: {f.get('error')}"))
    if f.get("phases"):
        w("    phase            sim s    wall s   sim/wall   CPU us per 2.5 ms step: sitl  autopilot  client"
          "   other processes, cores")

        def cpu_cols(cpu: dict, sim_s: float, wall_s: float) -> str:
            steps = sim_s / STEP_S
            per = [_f(cpu.get(k) / steps * 1e6 if steps > 0 and cpu.get(k) is not None else None, ".0f")
                   for k in ("sitl", "autopilot", "client")]
            others = cpu.get("others")
            return (f"{per[0]:>33} {per[1]:>10} {per[2]:>7}   "
                    f"{_f(others / wall_s if others is not None and wall_s > 0 else None, '.2f'):>8}")

        for p in f["phases"]:
            extra = f"   max speed {p['max_speed_m_s']:.1f} m/s" if "max_speed_m_s" in p else ""
            w(f"    {p['phase']:<14} {p['sim_s']:7.2f}  {p['wall_s']:8.2f}  {_f(p['rtf'], '8.2f')}x"
              f"{cpu_cols(p['cpu_s'], p['sim_s'], p['wall_s'])}{extra}")
        w(f"    whole flight   {f['sim_s']:7.2f}  {f['wall_s']:8.2f}  {_f(f['rtf'], '8.2f')}x"
          f"{cpu_cols(f.get('cpu_s', {}), f['sim_s'], f['wall_s'])}")
        w(f"    ({f.get('messages', 0)} MAVLink messages received; CPU from /proc, 'other processes' = machine "
          "busy time minus ours, per wall second)")
    if f.get("sitl"):
        st = f["sitl"]
        w(f"    SITL summary: {st['steps']} steps, {_f(st['sim_s'], '.2f')} s sim in {_f(st['wall_s'], '.2f')} s "
          f"wall ({_f(st['rtf'], '.2f')}x incl. start-up and client connect), resends {st['resends']}, "
          f"crashed {st['crashed']}")
    _print_quiet(w, f.get("quiet_wait"), "    ")
    if (f.get("others_cores") or 0.0) > BUSY_OTHERS_CORES:
        w(f"    WARNING: other processes kept {f['others_cores']:.2f} cores busy during the flight: "
          "the figures are not this vehicle's alone")
    if f.get("stderr_tail"):
        for k, v in f["stderr_tail"].items():
            w(f"    {k} stderr tail:\n      " + v.replace("\n", "\n      "))
    w()
    fl = rep["fleet"]
    w(f"(b) fleet at --speedup 1 ({'armed, spooled on the ground' if s['fleet_ground'] else 'armed, take-off, hover'};"
      " lateness of each step's frames against the real-time schedule)")
    w("     N  ok    worst p99 ms  worst max ms  extra reanchors  resends  per instance p50/p99/max ms "
      "[reanchors, resends, rtf]")
    for r in fl["runs"]:
        per = "  ".join(f"{_f(p.get('p50_ms'))}/{_f(p.get('p99_ms'))}/{_f(p.get('max_ms'), '.2f')}"
                        f"[{p.get('reanchors', '-')},{p.get('resends', '-')},{_f(p.get('rtf'), '.3f')}]"
                        for p in r["per_instance"])
        w(f"    {r['vehicles']:>2}  {'yes' if r['ok'] else 'NO ':<4} {_f(r['worst_p99_ms'], '12.3f')}  "
          f"{_f(r['worst_max_ms'], '12.2f')}  {r['extra_reanchors']:15d}  {r['resends']:7d}  {per}")
        _print_quiet(w, r.get("quiet_wait"), "        ")
        c = r.get("cpu") or {}
        if c.get("wall_s"):
            w(f"        CPU over {c['wall_s']:.1f} s wall: SITLs {c['sitl_s']:.1f} s, "
              f"autopilots {c['autopilot_s']:.1f} s, client {_f(c['client_s'], '.1f')} s, "
              f"other processes {_f(c['others_s'], '.1f')} s "
              f"({_f(c.get('others_cores'), '.2f')} cores)")
            if (c.get("others_cores") or 0.0) > BUSY_OTHERS_CORES:
                w(f"        WARNING: other processes kept {c['others_cores']:.2f} cores busy: the figures are not "
                  "these vehicles' alone")
        for p in r["per_instance"]:
            if p.get("client_gaps"):
                gaps = ", ".join(f"{g['excess_ms']:.0f} ms at sim {g['sim_s']:.1f} s ({g['phase']})"
                                 for g in p["client_gaps"][:6])
                w(f"        instance {p['instance']}: telemetry gaps (wall ahead of sim): {gaps}")
        for why in r["reasons"]:
            w(f"        fail: {why}")
    w(f"    largest N passing: {fl['largest_ok']}")
    if rep.get("stages"):
        w()
        print_stages(w, rep["stages"])
    pf = rep.get("profile")
    if pf:
        w()
        if not pf.get("ok"):
            w(f"(c) profile FAILED: {pf.get('error')}")
        else:
            w(f"(c) cProfile of {pf['sim_s']:.2f} s sim of a hover at --speedup 0 (instance {pf['instance']}, "
              f"both processes under the profiler: {pf['wall_s']:.2f} s wall); top 15 by tottime")
            for name in ("xcell-sitl", "xcell-autopilot"):
                prof = pf[name]
                w(f"    {name}: total tottime {prof['total_tottime_s']:.3f} s")
                w("        ncalls   tottime s  us/step   cumtime s  function")
                for r in prof["top"]:
                    w(f"      {r['ncalls']:8d}  {r['tottime_s']:10.3f}  {_f(r['tottime_us_per_step'], '7.1f')}  "
                      f"{r['cumtime_s']:10.3f}  {r['function']}")
    w()
    pr = rep["processes"]
    w(f"processes started {len(pr['started'])}, left running {pr['left_running']}")
    for req in rep["requirements"]:
        w(f"REQUIREMENT {req['text']}: {'PASS' if req['pass'] else 'FAIL'} ({req['measured']})")


def autopilot_stages(s: argparse.Namespace) -> dict:
    """The autopilot in this process (scripts/ap_inproc.py) against a lockstep xcell-sitl, in a
    hover with XC_ID_ENABLE 0 and no polling spin (one blocking recv per datagram, as at
    --speedup 1): once plain (the per-step process CPU) and once with a CPU timer on each stage
    (the split; the timers add their own cost, reported). Also the CPU of each default telemetry
    message."""
    hover_from = 2.0 if s.quick else STAGES_HOVER_FROM_S
    sim_s = hover_from + (2.0 if s.quick else s.stages_seconds)
    out: dict = {"hover_from_s": hover_from, "sim_s": sim_s}
    try:
        out["plain"] = None  # --quick: the timed run only
        if not s.quick:
            (inst,) = free_instances(1, s.base_instance + 40)
            out["plain"] = ap_inproc.fly(sim_s, s.seed, id_enable=0, speedup=0.0, measure_from_s=hover_from,
                                         instance=inst)
        (inst,) = free_instances(1, s.base_instance + 40)
        out["staged"] = ap_inproc.fly(sim_s, s.seed, id_enable=0, speedup=0.0, measure_from_s=hover_from,
                                      instance=inst, stages=True, telemetry=True)
        out["ok"] = True
    except Exception as exc:  # reported, the rest of the benchmark goes on
        out["ok"] = False
        out["error"] = f"{type(exc).__name__}: {exc}"
    return out


def print_stages(w, st: dict) -> None:
    if not st.get("ok"):
        w(f"(d) autopilot stages FAILED: {st.get('error')}")
        return
    plain, staged = st["plain"] or st["staged"], st["staged"]
    w(f"(d) autopilot CPU per 400 Hz step by stage: the autopilot in this process, lockstep xcell-sitl, "
      f"XC_ID_ENABLE 0, no polling spin; sim {st['hover_from_s']:g}..{st['sim_s']:g} s "
      f"({staged['phase']}); process CPU, not wall")
    w(f"    {'without timers' if st['plain'] else '(--quick: timed run only)'}: "
      f"{plain['cpu_us_per_step']:.1f} us per step over {plain['steps']} steps "
      f"({plain['rtf']:.2f}x real time for the pair); GC {plain['gc_collections_per_s']:.2f} "
      f"collections/s, {plain['gc_us_per_step']:.2f} us per step")
    w(f"    with a timer on each stage: {staged['cpu_us_per_step']:.1f} us per step "
      f"(one timed call costs {staged['timer_overhead_us']:.2f} us, charged to the caller's stage)")
    w("    stage                                                        us/step  calls/step")
    us, calls = staged["stages_us"], staged["stage_calls_per_step"]
    for key, text in STAGE_NAMES:
        if key in us:
            w(f"    {text:<60} {us[key]:7.1f}  {calls[key]:9.2f}")
    w(f"    {'the loop itself (not in a stage; includes the script hook)':<60} "
      f"{staged['unattributed_us']:7.1f}")
    w(f"    {'sum of the stages':<60} {sum(us.values()):7.1f}")
    tel = staged.get("telemetry")
    if tel:
        w(f"    default telemetry, CPU per message (build once, pack + UDP send per link) and per second "
          f"on the {len(tel['streaming_links'])} streaming links {tel['streaming_links']}:")
        w("      message                      Hz  build us  pack us  send us   us per s (first link, each more)")
        for r in tel["rows"]:
            if "build_us" not in r:
                w(f"      {r['name']:<26} {r['rate_hz']:4.1f}  ({r['note']})")
                continue
            w(f"      {r['name']:<26} {r['rate_hz']:4.1f}  {r['build_us']:8.1f} {r['pack_us']:8.1f} "
              f"{r['send_us']:8.1f}   {r['us_per_s_one_link']:7.1f}, {r['us_per_s_per_extra_link']:7.1f}")
        w(f"      all default streams on all streaming links: {tel['us_per_s_all_links']:.0f} us per s "
          f"= {tel['us_per_step_all_links']:.2f} us per step (send includes the receiver's recv)")


def _exit_on_signal(signum, _frame) -> None:
    raise SystemExit(128 + signum)


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--takeoff-alt", type=float, default=10.0, help="take-off height, m")
    ap.add_argument("--hover-seconds", type=float, default=60.0, help="hover of the single flight, sim s")
    ap.add_argument("--leg-m", type=float, default=200.0, help="length of the leg north, m")
    ap.add_argument("--leg-speed", type=float, default=10.0, help="DO_CHANGE_SPEED for the leg, m/s")
    ap.add_argument("--fleet", default="1,2,4,6,8", help="comma-separated vehicle counts at --speedup 1")
    ap.add_argument("--fleet-hover-seconds", type=float, default=20.0, help="hover after take-off, sim s")
    ap.add_argument("--fleet-ground", action="store_true", help="fleet: arm and sit spooled, no take-off")
    ap.add_argument("--p99-limit-ms", type=float, default=REQ_P99_MS)
    ap.add_argument("--base-instance", type=int, default=80)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--wall-timeout", type=float, default=900.0, help="safety net per flight, wall s")
    ap.add_argument("--profile-seconds", type=float, default=0.0,
                    help="also profile both processes (cProfile) over this much sim time of a hover")
    ap.add_argument("--wait-quiet", type=float, default=0.0,
                    help=f"before each measurement wait up to this many s for other processes to use "
                         f"< {BUSY_OTHERS_CORES:g} cores (0: do not wait)")
    ap.add_argument("--stages-seconds", type=float, default=10.0,
                    help="sim s of hover for the autopilot's per-stage CPU (in-process autopilot; 0: skip)")
    ap.add_argument("--skip-flight", action="store_true", help="only the fleet")
    ap.add_argument("--skip-fleet", action="store_true", help="only the single flight")
    ap.add_argument("--quick", action="store_true", help="tiny settings (smoke test)")
    ap.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    ap.add_argument("--strict", action="store_true", help="exit 1 if a requirement fails")
    return ap


def main(argv: list[str] | None = None) -> int:
    ap = build_parser()
    s = ap.parse_args(argv)
    if s.quick:
        s.takeoff_alt, s.hover_seconds, s.leg_m, s.fleet_hover_seconds, s.fleet = 2.0, 1.0, 10.0, 1.0, "1,2"
        s.fleet_ground = True
    counts = [int(v) for v in s.fleet.split(",") if v.strip()]
    if (not counts or min(counts) < 1 or s.takeoff_alt <= 0.5 or s.hover_seconds < 0 or s.leg_m <= 0
            or s.leg_speed <= 0 or s.fleet_hover_seconds < 0 or not 0 <= s.base_instance <= 200
            or s.profile_seconds < 0):
        ap.error("counts must be >= 1, take-off > 0.5 m, leg and speed > 0, durations >= 0, base 0..200")
    # SIGTERM / SIGHUP unwind like Ctrl-C, through the clean-up below
    for sig in (signal.SIGTERM, signal.SIGHUP):
        signal.signal(sig, _exit_on_signal)
    # pymavlink prints connection notices on stdout; keep stdout for the report alone
    out, sys.stdout = sys.stdout, sys.stderr
    registry: list[Child] = []
    rep = {"machine": machine_info(),
           "settings": {"takeoff_alt_m": s.takeoff_alt, "hover_seconds": s.hover_seconds, "leg_m": s.leg_m,
                        "leg_speed_m_s": s.leg_speed, "fleet": counts, "fleet_ground": s.fleet_ground,
                        "fleet_hover_seconds": s.fleet_hover_seconds, "p99_limit_ms": s.p99_limit_ms,
                        "resend_allowance": RESEND_ALLOWANCE, "base_instance": s.base_instance, "seed": s.seed,
                        "stream_rates_hz": dict(STREAM_RATES_HZ), "wait_quiet_s": s.wait_quiet,
                        "quick": s.quick}}
    try:
        with tempfile.TemporaryDirectory(prefix="bench_vehicle-") as root:
            try:
                rep["flight"] = ({"instance": None, "ok": False, "skipped": True, "error": "skipped (--skip-flight)",
                                  "rtf": math.nan} if s.skip_flight else single_flight(s, root, registry))
                if s.stages_seconds > 0:
                    rep["stages"] = autopilot_stages(s)
                runs = []
                if not s.skip_fleet:
                    for n in counts:
                        r = fleet_run(n, s, root, registry)
                        runs.append(r)
                        if not r["ok"]:
                            break
                passing = [r["vehicles"] for r in runs if r["ok"]]
                rep["fleet"] = {"mode": "ground" if s.fleet_ground else "fly", "runs": runs,
                                "largest_ok": max(passing) if passing else 0}
                if s.profile_seconds > 0:
                    rep["profile"] = profile_hover(s, root, registry)
            finally:
                for c in registry:
                    c.kill()
    finally:
        sys.stdout = out
    rep["machine"]["loadavg_end"] = _loadavg()
    rep["processes"] = {"started": [c.pid for c in registry],
                        "left_running": [c.pid for c in registry if _alive(c.pid)]}
    f = rep["flight"]
    rtf = f.get("rtf", math.nan)
    largest = rep["fleet"]["largest_ok"]
    rep["requirements"] = [
        {"text": f"one vehicle flies >= {REQ_FLIGHT_RTF:g}x real time (lockstep, --speedup 0)",
         "pass": bool(f.get("ok")) and rtf >= REQ_FLIGHT_RTF,
         "measured": f"{_f(rtf, '.2f')}x" + ("" if f.get("ok") else f", flight failed: {f.get('error')}")
                     + (f"; other processes used {f['others_cores']:.2f} cores meanwhile"
                        if f.get("others_cores") is not None else "")},
        {"text": f">= {REQ_FLEET_N} vehicles at --speedup 1, no lockstep stall, lateness p99 < "
                 f"{s.p99_limit_ms:g} ms on every instance",
         "pass": largest >= REQ_FLEET_N,
         "measured": f"largest N {largest} of {counts}" + "".join(
             f"; N={r['vehicles']}: worst p99 {_f(r['worst_p99_ms'], '.3f')} ms, extra reanchors "
             f"{r['extra_reanchors']}, other processes {_f(r['cpu'].get('others_cores'), '.2f')} cores"
             for r in rep["fleet"]["runs"] if not r["ok"])},
        {"text": f"issue 12: one vehicle flies the flight above >= {REQ_FLIGHT_RTF_FAST:g}x real time (lockstep)",
         "pass": bool(f.get("ok")) and rtf >= REQ_FLIGHT_RTF_FAST,
         "measured": f"{_f(rtf, '.2f')}x"},
    ]
    st = rep.get("stages")
    if st is not None:
        ok = bool(st.get("ok"))
        cpu = (st["plain"] or st["staged"])["cpu_us_per_step"] if ok else math.nan
        obs = st["staged"]["stages_us"].get("observer_id", 0.0) if ok else math.nan
        rep["requirements"].append(
            {"text": f"issue 12: autopilot <= {REQ_AUTOPILOT_US:g} us CPU per 400 Hz step in a hover "
                     "(XC_ID_ENABLE 0, no polling spin, everything the loop does)",
             "pass": ok and cpu <= REQ_AUTOPILOT_US,
             "measured": (f"{cpu:.1f} us; without the rotor-state observer ~{cpu - obs:.1f} us "
                          f"(its timed share {obs:.1f} us); load average {_loadavg()}") if ok else st.get("error")})
    if s.json:
        print(json.dumps(_finite_or_none(rep)), file=out)
    else:
        print_text(rep, out)
    out.flush()
    return 1 if s.strict and not all(r["pass"] for r in rep["requirements"]) else 0


if __name__ == "__main__":
    sys.exit(main())
