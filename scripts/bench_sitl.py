#!/usr/bin/env python3
"""Benchmark of the ``xcell-sitl`` process: lockstep speed and pacing lateness, on this machine.

Measures in one run:

* the machine (CPU model, cores, Python, platform, date, load average before and after);
* **lockstep speed**: one ``xcell-sitl --speedup 0`` with an actuator-echo client written here
  (raw UDP socket, the codec's ``SensorReceiver``, every HIL_ACTUATOR_CONTROLS frame encoded
  before the clock starts), over ``--lockstep-seconds`` of sim time, twice: parked on the
  ground (rotor stopped) and in flight (engine on, collective down for 2.5 s while the rotor
  spools up, lift-off on trim collective + 0.3 for 1 s, then the open-loop hover trim; the
  airborne fraction is reported from the truth log). Real-time factor = sim s / wall s between
  the client's first and last HIL_SENSOR; each profile runs ``--repeats`` times (3) and the
  median run is reported with the spread (this machine's figures vary by +-15 % run to run).
  The echo client answers like the project's autopilot does: while samples come faster than
  real time it polls its socket for up to 0.3 ms for the next one before blocking in select;
* **pacing lateness** at ``--speedup 1`` with 1, 4 and 8 instances running together, each with
  its own echo client in its own process, over ``--pacing-seconds`` of sim time: p50/p99/max
  from each SITL's final JSON summary (the SITL measures how late each step's frames leave
  against the real-time schedule);
* **per-stage cost per step** (``stages``): the SITL's lockstep loop run in this process over
  ``--stage-seconds`` of the flight profile with real sockets to a sink, each stage timed
  (physics, sensors, HIL encode, socket send, truth log, socket receive, HIL decode; hot
  caches, no wake-ups), and the garbage collections during the loop;
* **SITL CPU per step in flight at --speedup 1** (``cpu``): one ``xcell-sitl --speedup 1``
  flying the flight profile with the echo client; the SITL process's CPU time (the scheduler's
  own account, /proc/<pid>/task/*/schedstat) and wake-ups (voluntary context switches) per
  step from 4 s (airborne) to ``--cpu-seconds``, median of ``--cpu-repeats``; beside it the
  **wake-up floor**, a do-nothing Python loop that paces and answers the same way (what one
  block-and-wake per step costs on this machine now) -- the rest of the per-step figure beyond
  the in-process stages is that floor plus the cold caches of a loaded machine;
* ``--baseline-src DIR``: a source tree with an older ``sitl`` package (``git archive <rev> sitl
  | tar -x -C DIR`` and, for its compiled model, ``cp sitl/model/_xcell_c*.so DIR/sitl/model/``):
  its stage costs and CPU runs alternate with this tree's and the ratios are printed;
* the requirements ">= 20x real time for one lockstep instance" (the parked run),
  "lateness p99 < 2 ms with 4 instances" (the worst of the 4) and issue 12's goal line
  "SITL us/step <= 40" (the CPU figure above) as PASS/FAIL lines (informational: exit code 0
  either way unless ``--strict``).

Instances start at ``--base-instance`` (default 70, away from a developer's 0..9 and the
tests' 20..60); busy ports are skipped. Truth logs go to a temporary directory. Every process
the benchmark starts is stopped before it exits.

Usage: ``.venv/bin/python scripts/bench_sitl.py [--lockstep-seconds 20] [--repeats 3] [--pacing-seconds 15]
[--instances 1,4,8] [--cpu-seconds 14] [--cpu-repeats 3] [--stage-seconds 10] [--baseline-src DIR]
[--sections lockstep,pacing,cpu,stages] [--json] [--quick] [--strict]``.
"""

from __future__ import annotations

import argparse
import json
import math
import multiprocessing
import os
import select
import socket
import struct
import sys
import tempfile
import time

from benchlib import loadavg as _loadavg
from benchlib import machine_info
from pymavlink.dialects.v20 import ardupilotmega as _mavlink

from autopilot.harness.children import DrainedChild, console_script
from autopilot.harness.launch import free_instances as _free_instances
from autopilot.harness.launch import release_instance
from sitl.common.hil.codec import crc16_mcrf4xx

REQ_LOCKSTEP_RTF = 20.0
_U64 = struct.Struct("<Q")
_HIL_SENSOR_ID = _mavlink.MAVLINK_MSG_ID_HIL_SENSOR
_HIL_SENSOR_EXTRA = bytes((_mavlink.MAVLink_hil_sensor_message.crc_extra,))
REQ_PACING_P99_MS = 2.0
REQ_PACING_INSTANCES = 4
#: issue 12's goal: SITL CPU per 400 Hz step in flight at --speedup 1, us
GOAL_SITL_US = 40.0
STEP_US = 2500  # 400 Hz (ARCHITECTURE §3)
SPOOL_S, CLIMB_S, CLIMB_EXTRA = 2.5, 1.0, 0.3


# ----------------------------------------------------------------------------- machine







# ----------------------------------------------------------------------------- control streams

def parked_controls(n_steps: int) -> list[tuple[tuple[float, ...], bool]]:
    """Rotor stopped: cyclic and pedal centred, collective down, engine off, disarmed."""
    return [((0.0, 0.0, -1.0, 0.0, 0.0), False)] * n_steps


def flight_controls(n_steps: int) -> list[tuple[tuple[float, ...], bool]]:
    """Spool-up with collective down, lift-off on trim collective + 0.3, then the hover trim."""
    from sitl.model.options import PHYSICAL
    from sitl.model.trim import trim

    tr = trim(PHYSICAL, 0.0)
    limits = PHYSICAL.limits.ranges()
    lon, lat, col, ped = (2.0 * (d - lo) / (hi - lo) - 1.0 for d, (lo, hi) in zip(tr.controls[:4], limits))
    out = []
    for k in range(n_steps):
        t = k * STEP_US * 1e-6
        c = -1.0 if t < SPOOL_S else (col + CLIMB_EXTRA if t < SPOOL_S + CLIMB_S else col)
        out.append(((lon, lat, c, ped, tr.engine_command), True))
    return out


# ----------------------------------------------------------------------------- echo client

def sample_times(data: bytes) -> tuple[int | None]:
    """(time_usec,) of a datagram that is exactly one CRC-valid MAVLink 2 HIL_SENSOR frame, else
    (None,): all an echo client needs (the SITL sends one frame per datagram; its GPS, truth and
    fuel frames are ignored here)."""
    n = len(data)
    if n < 20 or data[0] != 0xFD or n != 12 + data[1] or data[2] or \
            (data[7] | data[8] << 8 | data[9] << 16) != _HIL_SENSOR_ID:
        return (None,)
    if crc16_mcrf4xx(_HIL_SENSOR_EXTRA, crc16_mcrf4xx(data[1:n - 2])) != data[n - 2] | data[n - 1] << 8:
        return (None,)
    return (_U64.unpack_from(data, 10)[0],)


def echo_client(instance: int, n_steps: int, profile: str, result=None, ready=None, go=None,
                timeout_s: float = 120.0, marks: tuple[int, ...] = (), probe=None) -> dict:
    """Answer HIL_SENSOR k = 0 .. n_steps-1 with pre-encoded controls; returns the wall time
    between the first and the last sample and counts. It says HEARTBEAT every 10 ms until the
    first sample arrives. For process use: ``ready`` (queue) gets the instance once the frames
    are encoded, then the client waits for ``go`` (event); ``result`` (queue) gets the result.
    ``marks``: steps at which the client calls ``probe()`` (the SITL's CPU time, s) before
    answering (the SITL is blocked waiting meanwhile); the result's ``marks`` holds
    (step, probe value) pairs."""
    from sitl.common.hil.codec import autopilot_encoder

    mark_at = set(marks)
    marked: list[tuple[int, float]] = []

    enc = autopilot_encoder(instance)
    stream = flight_controls(n_steps) if profile == "flight" else parked_controls(n_steps)
    frames = [enc.hil_actuator_controls(k * STEP_US, c, armed) for k, (c, armed) in enumerate(stream)]
    addr = ("127.0.0.1", 4560 + instance)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    feed, recv, send = sample_times, sock.recv, sock.sendto
    hello = enc.heartbeat()
    if ready is not None:
        ready.put(instance)
    if go is not None and not go.wait(timeout_s):
        raise TimeoutError(f"instance {instance}: no go")
    send(hello, addr)
    sock.setblocking(False)  # polled below; select() does the blocking waits
    last = newest = -1
    t_first = t_last = None
    deadline = time.monotonic() + timeout_s
    answered = 0
    spin_s = 0.0003  # like the autopilot: poll briefly for the next sample before blocking
    clock = time.perf_counter
    wait = select.select
    fast = False
    t_rx = -1.0
    try:
        while last < n_steps - 1:
            data = None
            if fast:
                spin_end = clock() + spin_s
                while clock() < spin_end:
                    try:
                        data = recv(65536)
                        break
                    except BlockingIOError:
                        pass
            if data is None:
                if not wait([sock], [], [], 0.01 if t_first is None else 0.5)[0]:
                    if time.monotonic() > deadline:
                        raise TimeoutError(f"instance {instance}: stuck at step {last}")
                    send(frames[last] if last >= 0 else hello, addr)  # lost datagram or no peer yet
                    continue
                try:
                    data = recv(65536)
                except BlockingIOError:
                    continue
            now = clock()
            fast = now - t_rx < 0.001  # samples come faster than real time: poll for the next
            t_rx = now
            for t_us in feed(data):
                if t_us is not None:
                    k = t_us // STEP_US
                    if t_first is None:
                        t_first = clock()
                    if k in mark_at:
                        mark_at.discard(k)
                        marked.append((k, probe()))
                    send(frames[k], addr)
                    if k > newest:  # a step the SITL resent (its answer late under load) counts once
                        answered += 1
                        newest = k
                    last = k
        t_last = time.perf_counter()
        # the SITL ends the run (its --duration) after this answer; drain until it is quiet
        while wait([sock], [], [], 0.05)[0]:
            try:
                recv(65536)
            except OSError:
                break
    finally:
        sock.close()
    out = {"instance": instance, "steps": answered, "wall_s": t_last - t_first,
           "sim_s": (n_steps - 1) * STEP_US * 1e-6, "marks": marked}
    if result is not None:
        result.put(out)
    return out


# ----------------------------------------------------------------------------- SITL processes

class Sitl:
    """One xcell-sitl subprocess (the harness' drained child: stdout and stderr read by threads)."""

    READY = "X-Cell SITL instance"

    def __init__(self, instance: int, speedup: float, duration_s: float, log_dir: str,
                 extra: list[str] | None = None, src: str | None = None) -> None:
        self.instance = instance
        # src: run the sitl package of another source tree (a baseline), first on sys.path
        cmd = console_script("xcell-sitl", "sitl.cli.sitl") if src is None else [sys.executable, "-m", "sitl.cli.sitl"]
        argv = [*cmd, "--instance", str(instance),
                "--speedup", f"{speedup:g}", "--duration", f"{duration_s:.6f}", "--log-dir", log_dir,
                *(extra or ())]
        env = None
        if src is not None:
            env = {**os.environ, "PYTHONPATH": os.pathsep.join([src, *filter(None, [os.environ.get("PYTHONPATH")])])}
        # (python -m puts the working directory first on sys.path: run from the tree itself)
        self.child = DrainedChild(argv, env=env, cwd=src)
        self.proc = self.child.proc

    @classmethod
    def floor(cls, instance: int, n_steps: int) -> Sitl:
        """The wake-up floor: a do-nothing stand-in for the SITL (:data:`FLOOR_LOOP`) that paces
        and answers like it but simulates nothing (pre-encoded HIL_SENSOR frames)."""
        self = cls.__new__(cls)
        self.instance = instance
        self.child = DrainedChild([sys.executable, "-c", FLOOR_LOOP, str(instance), str(n_steps)])
        self.proc = self.child.proc
        return self

    def wait_ready(self, timeout_s: float = 30.0) -> None:
        if self.child.wait_stderr(self.READY, timeout_s) is None or self.proc.poll() is not None:
            raise RuntimeError(f"xcell-sitl {self.instance} did not start:\n" + self.child.stderr_text)

    def summary(self, timeout_s: float = 60.0) -> dict:
        """The final JSON line of stdout, once the SITL has ended its run (--duration)."""
        rc = self.child.wait_exit(timeout_s)
        lines = [ln.strip() for ln in self.child.stdout if ln.strip()]
        if rc != 0 or not lines:
            raise RuntimeError(f"xcell-sitl {self.instance} exited {rc}:\n" + self.child.stderr_text)
        return json.loads(lines[-1])

    def kill(self) -> None:
        self.child.kill(term_s=3.0)
        release_instance(self.instance)


def free_instances(n: int, base: int) -> list[int]:
    """``n`` instance numbers from ``base`` whose ports are free (reserved by the harness)."""
    return _free_instances(n, start=base)


# ----------------------------------------------------------------------------- measurements

def lockstep_run(profile: str, seconds: float, base: int, log_dir: str) -> dict:
    """One instance at --speedup 0 with the echo client in this process."""
    n = round(seconds * 1e6 / STEP_US)
    (inst,) = free_instances(1, base)
    sitl = Sitl(inst, 0.0, n * STEP_US * 1e-6, os.path.join(log_dir, f"lockstep-{profile}"))
    try:
        sitl.wait_ready()
        res = echo_client(inst, n, profile)
        summ = sitl.summary()
    finally:
        sitl.kill()
    out = {"profile": profile, "sim_s": res["sim_s"], "wall_s": res["wall_s"],
           "rtf": res["sim_s"] / res["wall_s"], "steps": res["steps"],
           "sitl_rtf": summ["rtf"], "sitl_steps": summ["steps"]}
    if summ.get("truth_log"):
        from sitl.truthlog import load_truth

        _, rec = load_truth(summ["truth_log"])
        out["airborne_fraction"] = float((rec["on_ground"] == 0.0).mean()) if len(rec) else 0.0
        out["max_height_m"] = float(rec["z_d"][0] - rec["z_d"].min()) if len(rec) else 0.0
    return out


def median_run(runs: list[dict]) -> dict:
    """The run with the median real-time factor, with every run's factor in ``rtf_runs``."""
    ordered = sorted(runs, key=lambda r: r["rtf"])
    out = dict(ordered[(len(ordered) - 1) // 2])
    out["rtf_runs"] = [r["rtf"] for r in runs]
    return out


def pacing_run(n_instances: int, seconds: float, base: int, log_dir: str) -> dict:
    """n instances at --speedup 1 together, each with an echo client process (parked: the
    lateness is the SITL's own, the client's work is minimal)."""
    n = round(seconds * 1e6 / STEP_US)
    insts = free_instances(n_instances, base)
    ctx = multiprocessing.get_context("spawn")
    queue, ready, go = ctx.Queue(), ctx.Queue(), ctx.Event()
    sitls: list[Sitl] = []
    clients = []
    try:
        # every process is started and has finished importing before any client says hello;
        # the SITLs then wait > 0.25 s at step 0, which they count as a stall (one re-anchor
        # each), so start-up is not measured as lateness of the first steps
        for i in insts:
            c = ctx.Process(target=echo_client, args=(i, n, "parked", queue, ready, go), daemon=True)
            c.start()
            clients.append(c)
        for _ in insts:
            ready.get(timeout=60.0)
        for i in insts:
            sitls.append(Sitl(i, 1.0, n * STEP_US * 1e-6, os.path.join(log_dir, f"pacing-{n_instances}")))
        for s in sitls:
            s.wait_ready()
        time.sleep(0.5)
        go.set()
        summaries = [s.summary(timeout_s=seconds * 4 + 60) for s in sitls]
        for c in clients:
            c.join(30.0)
        rtfs = []
        while not queue.empty():
            r = queue.get_nowait()
            rtfs.append(r["sim_s"] / r["wall_s"])
    finally:
        for c in clients:
            if c.is_alive():
                c.terminate()
                c.join(5.0)
                if c.is_alive():
                    c.kill()
                    c.join(5.0)
        for s in sitls:
            s.kill()
    per = [{"instance": i, **s["pacing"], "steps": s["steps"]} for i, s in zip(insts, summaries)]
    return {"instances": n_instances, "sim_s": n * STEP_US * 1e-6, "per_instance": per,
            "worst_p99_ms": max(p["p99_ms"] for p in per), "worst_max_ms": max(p["max_ms"] for p in per),
            "median_p50_ms": sorted(p["p50_ms"] for p in per)[len(per) // 2],
            "reanchors": sum(p["reanchors"] for p in per),
            "client_rtf_min": min(rtfs) if rtfs else math.nan}


#: the wake-up floor's loop (argv: instance, steps): bind the HIL port, learn the client from its
#: HEARTBEAT, then per step send the pre-encoded HIL_SENSOR k, sleep until step k + 1 is due and
#: read the answer (select when it is not there yet) -- the SITL's paced lockstep, no simulation
FLOOR_LOOP = """
import json, select, socket, sys, time
from sitl.common.hil.codec import sitl_encoder
inst, n = int(sys.argv[1]), int(sys.argv[2])
enc = sitl_encoder(inst)
frames = [enc.hil_sensor(k * 2500, *([0.0] * 13)) for k in range(n)]
sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
sock.bind(("127.0.0.1", 4560 + inst))
print(f"X-Cell SITL instance {inst} (wake-up floor)", file=sys.stderr, flush=True)
_, peer = sock.recvfrom(65536)
sock.setblocking(False)
anchor = time.monotonic()
late = []
for k in range(n):
    now = time.monotonic()
    late.append(max(0.0, now - (anchor + k * 0.0025)))
    sock.sendto(frames[k], peer)
    due = anchor + (k + 1) * 0.0025
    now = time.monotonic()
    if now < due:
        time.sleep(due - now)
    while True:
        try:
            sock.recv(65536)
            break
        except BlockingIOError:
            select.select([sock], [], [], 0.05)
late.sort()
print(json.dumps({"steps": n, "pacing": {"p50_ms": late[n // 2] * 1e3, "p99_ms": late[int(0.99 * n)] * 1e3}}))
"""


def process_cpu_s(pid: int) -> tuple[float, int]:
    """(CPU time in s, voluntary context switches) of a process so far, all its threads: the
    scheduler's own account (/proc/<pid>/task/*/schedstat, ns, finer than the 10 ms ticks of
    /proc/<pid>/stat) and its wake-ups (each voluntary switch is one block-then-wake)."""
    cpu_ns = switches = 0
    for tid in os.listdir(f"/proc/{pid}/task"):
        with open(f"/proc/{pid}/task/{tid}/schedstat") as f:
            cpu_ns += int(f.read().split()[0])
        with open(f"/proc/{pid}/task/{tid}/status") as f:
            for line in f:
                if line.startswith("voluntary_ctxt_switches"):
                    switches += int(line.split()[1])
    return cpu_ns * 1e-9, switches


def cpu_run(seconds: float, base: int, log_dir: str, src: str | None = None,
            from_s: float = SPOOL_S + CLIMB_S + 0.5, floor: bool = False) -> dict:
    """One instance at --speedup 1 flying the flight profile with the echo client in this
    process: the SITL process's CPU time (the scheduler's account, all threads) and its
    wake-ups (voluntary context switches) per step from sim time ``from_s`` (default: the
    spool-up and the climb are done, in flight) to the end. At --speedup 1 the SITL never polls
    (it blocks in select / sleeps), so no spin is counted. ``src``: run the sitl package of that
    source tree instead (the baseline of a before/after comparison). ``floor``: the same for
    the wake-up floor (:data:`FLOOR_LOOP`): what pacing and one wake-up per step cost a Python
    process on this machine now, with nothing simulated."""
    n = round(seconds * 1e6 / STEP_US)
    k0 = round(from_s * 1e6 / STEP_US)
    if n < k0 + 40:
        raise ValueError(f"the CPU run must last > {(k0 + 40) * STEP_US * 1e-6:.2f} s of sim time")
    (inst,) = free_instances(1, base)
    if floor:
        sitl = Sitl.floor(inst, n)
    else:
        sitl = Sitl(inst, 1.0, n * STEP_US * 1e-6, os.path.join(log_dir, "cpu-flight"), src=src)
    pid = sitl.proc.pid
    try:
        sitl.wait_ready()
        res = echo_client(inst, n, "flight", marks=(k0, n - 1), probe=lambda: process_cpu_s(pid))
        summ = sitl.summary()
    finally:
        sitl.kill()
    (s0, (c0, w0)), (s1, (c1, w1)) = res["marks"]
    out = {"src": "wake-up floor" if floor else (src or "this tree"), "sim_s": res["sim_s"], "from_s": from_s,
           "steps_measured": s1 - s0,
           "cpu_s": c1 - c0, "cpu_us_per_step": (c1 - c0) / (s1 - s0) * 1e6,
           "wakeups_per_step": (w1 - w0) / (s1 - s0), "pacing": summ["pacing"]}
    if summ.get("truth_log"):
        from sitl.truthlog import load_truth

        _, rec = load_truth(summ["truth_log"])
        t = rec["t_s"]
        sel = (t >= s0 * STEP_US * 1e-6) & (t < s1 * STEP_US * 1e-6)
        out["airborne_fraction_measured"] = float((rec["on_ground"][sel] == 0.0).mean()) if sel.any() else 0.0
    return out


#: the per-step stages of stage_costs(), in loop order
STAGES = ("physics", "sensors", "HIL encode", "socket send", "truth log", "socket receive",
          "HIL decode")


def stage_costs(seconds: float, log_dir: str, truth_log_hz: float = 50.0) -> dict:
    """The SITL's per-step work in this process, stage by stage, over the flight profile: the
    loop of :meth:`sitl.process.SitlProcess.run` in lockstep, its stages timed one by one
    (perf_counter around each, the timer's own cost subtracted), with real sockets to a sink
    and from a source in this process (system-call cost without the wake-ups). Steps whose
    total exceeds 5x the median (preempted on a loaded machine) are left out and counted.

    physics: airframe.sense() without its sensor calls (wind, model derivative) + advance()
    (command mapping, integration step, ground, fuel); sensors: the suite's IMU sample (mag,
    baro, GPS truth record included) and GPS fixes; HIL encode: the step's frames; socket send:
    their sendto(s); truth log: building the record and TruthLogWriter.write (every step, as the
    loop does); socket receive: select + recvfrom until EAGAIN; HIL decode: HilReceiver.feed."""
    import gc
    import inspect
    import select as _select

    import sitl.process as sitl_process
    from sitl.common.hil import codec
    from sitl.common.hil.codec import autopilot_encoder
    from sitl.process import SitlProcess
    from sitl.world.airframe import SimulatedAirframe

    n = round(seconds * 1e6 / STEP_US)
    clock = time.perf_counter_ns
    # the timer's own cost per interval (two calls, one counted)
    t_cal = [clock() for _ in range(2001)]
    timer_ns = min(b - a for a, b in zip(t_cal, t_cal[1:]))
    af = SimulatedAirframe(seed=0)
    os.makedirs(log_dir, exist_ok=True)
    proc = SitlProcess(af, instance=0, speedup=0.0, port=0, control_port=0,
                       truth_path=os.path.join(log_dir, "stages.truth"),
                       truth_log_every=max(1, round(400 / truth_log_hz)), log=lambda _m: None)
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    sink.setblocking(False)
    src = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    src.bind(("127.0.0.1", 0))
    proc.peer = sink.getsockname()
    proc_addr = proc.sock.getsockname()
    enc = autopilot_encoder(0)
    ctl = [enc.hil_actuator_controls(k * STEP_US, c, armed) for k, (c, armed) in enumerate(flight_controls(n))]
    sens_ns = [0]
    sensors = af.sensors
    imu_sample, gps_sample = sensors.imu_sample, sensors.gps_sample

    def timed_imu(*a):
        t = clock()
        r = imu_sample(*a)
        sens_ns[0] += clock() - t
        return r

    def timed_gps(*a):
        t = clock()
        r = gps_sample(*a)
        sens_ns[0] += clock() - t
        return r

    sensors.imu_sample, sensors.gps_sample = timed_imu, timed_gps
    dec_ns = [0]
    rx = proc.rx
    feed = rx.feed

    def timed_feed(data):
        t = clock()
        r = feed(data)
        dec_ns[0] += clock() - t
        return r

    rx.feed = timed_feed
    # this tree's loop or an older one (a baseline tree): read the answer the way it does
    lean = "until_answer" in inspect.signature(proc._drain).parameters
    due = getattr(proc.truth, "due", None)
    rows = []
    sock = proc.sock
    gc.collect()
    gc.freeze()
    gc0 = [g["collections"] for g in gc.get_stats()]
    try:
        for k in range(n):
            sens_ns[0] = 0
            t0 = clock()
            imu, gps = af.sense()
            t1 = clock()
            frames = proc._frames(imu, gps)
            t2 = clock()
            proc._send(frames)
            t3 = clock()
            proc._after_step()
            t4 = clock()
            t_k, x_k = af.time_s, af.x
            rx.expect(af.time_usec)
            src.sendto(ctl[k], proc_addr)  # the autopilot's answer (not the SITL's cost)
            dec_ns[0] = 0
            t5 = clock()
            if lean:
                while rx.waiting:  # (the answer is in the socket: sent just above)
                    proc._drain(until_answer=True)
            else:
                _select.select([sock, proc.ctl], [], [], 0.05)
                proc._drain()
            t6 = t7 = clock()
            c = rx.last_controls
            af.advance(c.controls, c.armed)
            proc.steps += 1
            t8 = clock()
            if due is None or due():
                proc._pending = (t_k, x_k, af.loads(), af.applied_cmd(), af.wind_ned, af.faults_mask(),
                                 af.extras())
            else:
                proc._pending = sitl_process._NOT_LOGGED
            t9 = clock()
            while True:  # empty the sink (the autopilot's side)
                try:
                    sink.recv(65536)
                except BlockingIOError:
                    break
            s = sens_ns[0] - (2 if gps is not None else 1) * timer_ns
            d = dec_ns[0] - timer_ns
            rows.append((t1 - t0 - s + t8 - t7, s, t2 - t1, t3 - t2, t4 - t3 + t9 - t8, t6 - t5 - d, d))
        proc._after_step()
        gc_runs = [g["collections"] - c for g, c in zip(gc.get_stats(), gc0)]
    finally:
        gc.unfreeze()
        if proc.truth is not None:
            proc.truth.close()
        proc.close()
        sink.close()
        src.close()
    n_timed = (1, 0, 1, 1, 2, 1, 0)  # timer intervals per stage (sensors, decode: subtracted above)
    totals = sorted(sum(r) for r in rows)
    limit = 5 * totals[len(totals) // 2]
    kept = [r for r in rows if sum(r) <= limit]
    per = {name: max(0.0, (sum(r[i] for r in kept) / len(kept) - n_timed[i] * timer_ns) * 1e-3)
           for i, name in enumerate(STAGES)}
    return {"steps": n, "steps_left_out": n - len(kept), "timer_ns": timer_ns,
            "truth_log_hz": truth_log_hz, "us_per_step": per, "sum_us": sum(per.values()),
            "gc_collections_per_generation": gc_runs,
            "compiled": {"imu": bool(getattr(af.sensors.imu, "compiled", False)),
                         "hil_codec": getattr(codec, "_codec_c", None) is not None,
                         "model": af.stepper.backend == "c"}}


# ----------------------------------------------------------------------------- report

def stages_in_subprocess(seconds: float, log_dir: str, src: str | None) -> dict:
    """:func:`stage_costs` of this tree or of the source tree ``src`` (a baseline), in a fresh
    interpreter (a process imports one ``sitl`` package)."""
    import subprocess

    env = None
    if src is not None:
        env = {**os.environ, "PYTHONPATH": os.pathsep.join([src, *filter(None, [os.environ.get("PYTHONPATH")])])}
    proc = subprocess.run([sys.executable, os.path.abspath(__file__), "--stages-json", f"{seconds:g}",
                           "--log-dir", log_dir], capture_output=True, text=True, env=env, cwd=src,
                          timeout=600)
    if proc.returncode != 0:
        raise RuntimeError(f"stage costs ({src or 'this tree'}) failed:\n{proc.stderr}")
    out = json.loads(proc.stdout)
    out["src"] = src or "this tree"
    return out


def median_of(runs: list[dict], key: str) -> dict:
    """The run with the median ``key``, with every run's value in ``<key>_runs``."""
    ordered = sorted(runs, key=lambda r: r[key])
    out = dict(ordered[(len(ordered) - 1) // 2])
    out[f"{key}_runs"] = [r[key] for r in runs]
    return out


def print_cpu(rep: dict) -> None:
    st = rep.get("stages")
    if st:
        cur = st["this"]
        base = st.get("baseline")
        print(f"per-stage cost per 400 Hz step, in-process (hot caches, no wake-ups; {cur['steps']} steps of the "
              f"flight profile, truth log {cur['truth_log_hz']:g} Hz; compiled: "
              + ", ".join(f"{k} {'yes' if v else 'no'}" for k, v in cur["compiled"].items()) + ")")
        print("  stage             this tree us" + ("   baseline us   ratio" if base else ""))
        for name in STAGES:
            v = cur["us_per_step"][name]
            line = f"  {name:<16} {v:13.2f}"
            if base:
                b = base["us_per_step"].get(name, math.nan)
                line += f"  {b:12.2f}  {v / b if b else math.nan:6.2f}"
            print(line)
        line = f"  {'sum':<16} {cur['sum_us']:13.2f}"
        if base:
            line += f"  {base['sum_us']:12.2f}  {cur['sum_us'] / base['sum_us']:6.2f}"
        print(line)
        if base:
            print(f"  (baseline: {base['src']})")
        print()
    c = rep.get("cpu")
    if c:
        cur = c["this"]
        base = c.get("baseline")
        print(f"SITL process CPU per step at --speedup 1 in flight (scheduler's account, from {cur['from_s']:g} s "
              f"to {cur['sim_s']:.1f} s sim, echo client; median of {len(cur['cpu_us_per_step_runs'])} runs)")
        for r in [cur] + ([base] if base else []) + [c["floor"]]:
            each = ", ".join(f"{v:.1f}" for v in r["cpu_us_per_step_runs"])
            air = 100 * r.get("airborne_fraction_measured", 0.0)
            print(f"  {r['src']:<28} {r['cpu_us_per_step']:7.1f} us/step  ({each}); "
                  f"wake-ups {r['wakeups_per_step']:.2f}/step; airborne {air:.0f} %; "
                  f"lateness p50/p99 {r['pacing']['p50_ms']:.2f}/{r['pacing']['p99_ms']:.2f} ms")
        if base:
            print(f"  ratio this/baseline {cur['cpu_us_per_step'] / base['cpu_us_per_step']:.2f}")
        fl = c["floor"]["cpu_us_per_step"]
        print(f"  this tree above the wake-up floor: {cur['cpu_us_per_step'] - fl:.1f} us/step"
              + (f" (baseline {base['cpu_us_per_step'] - fl:.1f})" if base else ""))
        print(f"  rest of the step beyond the in-process stages (loop, pacing, wake-ups, cache misses under load): "
              f"{cur['cpu_us_per_step'] - (st['this']['sum_us'] if st else 0.0):.1f} us" if st else "")
        print()


def print_text(rep: dict) -> None:
    m = rep["machine"]
    s = rep["settings"]
    print("xcell-sitl process benchmark")
    print(f"machine   {m['cpu_model']}; {m['cores_logical']} logical cores ({m['cores_usable']} usable); "
          f"{m['python']}; {m['platform']}")
    print(f"date      {m['date_utc']}; load average start {m['loadavg_start']} end {m['loadavg_end']}")
    print(f"settings  lockstep {s['lockstep_seconds']:g} s sim at --speedup 0; pacing {s['pacing_seconds']:g} s "
          f"sim at --speedup 1 with {s['instances']} instances; base instance {s['base_instance']}"
          + ("; QUICK" if s["quick"] else ""))
    print()
    print("lockstep, one instance, actuator-echo client (pre-encoded controls)")
    for r in rep.get("lockstep", {}).values():
        extra = ""
        if "airborne_fraction" in r:
            extra = f"  airborne {100 * r['airborne_fraction']:.0f} %, max height {r['max_height_m']:.1f} m"
        print(f"  {r['profile']:<7} {r['sim_s']:7.2f} s sim in {r['wall_s']:6.2f} s wall: "
              f"{r['rtf']:6.2f}x real time (SITL's own figure {r['sitl_rtf']:.2f}x){extra}")
        if len(r["rtf_runs"]) > 1:
            print(f"          median of {len(r['rtf_runs'])} runs: "
                  + ", ".join(f"{v:.2f}x" for v in r["rtf_runs"]))
    print()
    print("pacing at --speedup 1 (lateness of each step's frames against the real-time schedule)")
    print("  inst  worst p99 ms  worst max ms  median p50 ms  reanchors  per instance p50/p99/max ms")
    for r in rep.get("pacing", []):
        per = "  ".join(f"{p['p50_ms']:.3f}/{p['p99_ms']:.3f}/{p['max_ms']:.2f}" for p in r["per_instance"])
        print(f"  {r['instances']:>4}  {r['worst_p99_ms']:12.3f}  {r['worst_max_ms']:12.2f}  "
              f"{r['median_p50_ms']:13.3f}  {r['reanchors']:9d}  {per}")
    print()
    print_cpu(rep)
    for req in rep["requirements"]:
        if req["text"].startswith("SITL us/step"):  # the goal line
            print(f"{req['text'].split(' (')[0]}: {'PASS' if req['pass'] else 'FAIL'} ({req['measured']})")
        else:
            print(f"REQUIREMENT {req['text']}: {'PASS' if req['pass'] else 'FAIL'} ({req['measured']})")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--lockstep-seconds", type=float, default=20.0)
    ap.add_argument("--pacing-seconds", type=float, default=15.0)
    ap.add_argument("--instances", default="1,4,8", help="comma-separated instance counts for pacing")
    ap.add_argument("--base-instance", type=int, default=70)
    ap.add_argument("--repeats", type=int, default=3,
                    help="lockstep runs per profile; the median run is reported (and the spread)")
    ap.add_argument("--quick", action="store_true", help="tiny settings (smoke test)")
    ap.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    ap.add_argument("--strict", action="store_true", help="exit 1 if a requirement fails")
    ap.add_argument("--cpu-seconds", type=float, default=14.0,
                    help="sim seconds of the --speedup 1 flight whose SITL CPU per step is measured (from 4 s)")
    ap.add_argument("--cpu-repeats", type=int, default=3, help="CPU runs per tree (median reported)")
    ap.add_argument("--stage-seconds", type=float, default=10.0, help="sim seconds of the in-process stage timing")
    ap.add_argument("--baseline-src", help="a source tree with an older sitl package (e.g. `git archive <rev> sitl "
                    "| tar -x -C DIR`, plus its built .so files): its CPU runs and stages alternate with this "
                    "tree's, ratios printed")
    ap.add_argument("--sections", default="lockstep,pacing,cpu,stages",
                    help="comma-separated subset of lockstep,pacing,cpu,stages")
    ap.add_argument("--stages-json", type=float, help=argparse.SUPPRESS)  # internal: one stage run
    ap.add_argument("--log-dir", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.stages_json is not None:
        print(json.dumps(stage_costs(args.stages_json, args.log_dir or tempfile.mkdtemp(prefix="bench_sitl-"))))
        return 0
    sections = {v.strip() for v in args.sections.split(",") if v.strip()}
    if sections - {"lockstep", "pacing", "cpu", "stages"}:
        ap.error(f"unknown --sections {sorted(sections - {'lockstep', 'pacing', 'cpu', 'stages'})}")
    cpu_from_s = SPOOL_S + CLIMB_S + 0.5
    if args.quick:
        args.lockstep_seconds, args.pacing_seconds, args.instances, args.repeats = 1.0, 1.0, "1,2", 1
        # quick: CPU from 0.5 s (on the ground, spooling up: not the in-flight figure)
        args.cpu_seconds, args.cpu_repeats, args.stage_seconds, cpu_from_s = 1.5, 1, 1.0, 0.5
    if args.cpu_seconds < cpu_from_s + 0.2 or args.cpu_repeats < 1 or args.stage_seconds <= 0:
        ap.error(f"--cpu-seconds must be > {cpu_from_s + 0.2:g}, --cpu-repeats >= 1, --stage-seconds > 0")
    counts = [int(v) for v in args.instances.split(",") if v.strip()]
    if not counts or min(counts) < 1 or args.lockstep_seconds <= 0 or args.pacing_seconds <= 0 \
            or args.repeats < 1:
        ap.error("--instances needs positive counts and the durations must be > 0")
    # the flight profile needs the spool-up and the climb to be in flight at all
    flight_s = max(args.lockstep_seconds, SPOOL_S + CLIMB_S + 1.0)
    rep = {"machine": machine_info(),
           "settings": {"lockstep_seconds": args.lockstep_seconds, "flight_seconds": flight_s,
                        "pacing_seconds": args.pacing_seconds, "instances": counts,
                        "base_instance": args.base_instance, "quick": args.quick,
                        "repeats": args.repeats, "sections": sorted(sections),
                        "cpu_seconds": args.cpu_seconds, "cpu_from_s": cpu_from_s,
                        "cpu_repeats": args.cpu_repeats, "stage_seconds": args.stage_seconds,
                        "baseline_src": args.baseline_src}}
    base_src = os.path.abspath(args.baseline_src) if args.baseline_src else None
    with tempfile.TemporaryDirectory(prefix="bench_sitl-") as logs:
        if "lockstep" in sections:
            rep["lockstep"] = {
                "parked": median_run([lockstep_run("parked", args.lockstep_seconds, args.base_instance, logs)
                                      for _ in range(args.repeats)]),
                "flight": median_run([lockstep_run("flight", flight_s, args.base_instance, logs)
                                      for _ in range(args.repeats)]),
            }
        if "pacing" in sections:
            rep["pacing"] = [pacing_run(n, args.pacing_seconds, args.base_instance, logs) for n in counts]
        trees = [None] + ([base_src] if base_src else [])
        if "stages" in sections:
            got = [stages_in_subprocess(args.stage_seconds, os.path.join(logs, f"stages-{k}"), t)
                   for k, t in enumerate(trees)]
            rep["stages"] = {"this": got[0], **({"baseline": got[1]} if base_src else {})}
        if "cpu" in sections:
            runs: dict = {t: [] for t in trees}
            runs["floor"] = []
            for _ in range(args.cpu_repeats):  # alternate the trees: the machine's load drifts
                for t in trees:
                    runs[t].append(cpu_run(args.cpu_seconds, args.base_instance, logs, src=t, from_s=cpu_from_s))
                runs["floor"].append(cpu_run(args.cpu_seconds, args.base_instance, logs, from_s=cpu_from_s,
                                             floor=True))
            rep["cpu"] = {"this": median_of(runs[None], "cpu_us_per_step"),
                          "floor": median_of(runs["floor"], "cpu_us_per_step"),
                          **({"baseline": median_of(runs[base_src], "cpu_us_per_step")} if base_src else {})}
    rep["machine"]["loadavg_end"] = _loadavg()
    reqs = []
    if "lockstep" in sections:
        rtf = rep["lockstep"]["parked"]["rtf"]
        reqs.append({"text": f"one lockstep instance >= {REQ_LOCKSTEP_RTF:g}x real time (parked)",
                     "pass": rtf >= REQ_LOCKSTEP_RTF, "measured": f"{rtf:.2f}x"})
    if "cpu" in sections:
        us = rep["cpu"]["this"]["cpu_us_per_step"]
        reqs.append({"text": f"SITL us/step <= {GOAL_SITL_US:g} (CPU at --speedup 1 in flight)",
                     "pass": us <= GOAL_SITL_US,
                     "measured": f"{us:.1f} us/step, load average {rep['machine']['loadavg_end']}"
                     + ("; QUICK: on the ground" if args.quick else "")})
    four = [r for r in rep.get("pacing", []) if r["instances"] == REQ_PACING_INSTANCES]
    if four:
        p99 = four[0]["worst_p99_ms"]
        reqs.append({"text": f"pacing lateness p99 < {REQ_PACING_P99_MS:g} ms with {REQ_PACING_INSTANCES} instances",
                     "pass": p99 < REQ_PACING_P99_MS, "measured": f"worst p99 {p99:.3f} ms"})
    rep["requirements"] = reqs
    if args.json:
        print(json.dumps(rep))
    else:
        print_text(rep)
    return 1 if args.strict and not all(r["pass"] for r in reqs) else 0


if __name__ == "__main__":
    sys.exit(main())
