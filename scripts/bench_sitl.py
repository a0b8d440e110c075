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
* the requirements ">= 20x real time for one lockstep instance" (the parked run) and
  "lateness p99 < 2 ms with 4 instances" (the worst of the 4) as PASS/FAIL lines
  (informational: exit code 0 either way unless ``--strict``).

Instances start at ``--base-instance`` (default 70, away from a developer's 0..9 and the
tests' 20..60); busy ports are skipped. Truth logs go to a temporary directory. Every process
the benchmark starts is stopped before it exits.

Usage: ``.venv/bin/python scripts/bench_sitl.py [--lockstep-seconds 20] [--repeats 3] [--pacing-seconds 15]
[--instances 1,4,8] [--json] [--quick] [--strict]``.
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
                timeout_s: float = 120.0) -> dict:
    """Answer HIL_SENSOR k = 0 .. n_steps-1 with pre-encoded controls; returns the wall time
    between the first and the last sample and counts. It says HEARTBEAT every 10 ms until the
    first sample arrives. For process use: ``ready`` (queue) gets the instance once the frames
    are encoded, then the client waits for ``go`` (event); ``result`` (queue) gets the result."""
    from sitl.common.hil.codec import autopilot_encoder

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
    last = -1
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
                    send(frames[k], addr)
                    answered += 1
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
           "sim_s": (n_steps - 1) * STEP_US * 1e-6}
    if result is not None:
        result.put(out)
    return out


# ----------------------------------------------------------------------------- SITL processes

class Sitl:
    """One xcell-sitl subprocess (the harness' drained child: stdout and stderr read by threads)."""

    READY = "X-Cell SITL instance"

    def __init__(self, instance: int, speedup: float, duration_s: float, log_dir: str) -> None:
        self.instance = instance
        argv = [*console_script("xcell-sitl", "sitl.cli.sitl"), "--instance", str(instance),
                "--speedup", f"{speedup:g}", "--duration", f"{duration_s:.6f}", "--log-dir", log_dir]
        self.child = DrainedChild(argv)
        self.proc = self.child.proc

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


# ----------------------------------------------------------------------------- report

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
    for r in rep["lockstep"].values():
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
    for r in rep["pacing"]:
        per = "  ".join(f"{p['p50_ms']:.3f}/{p['p99_ms']:.3f}/{p['max_ms']:.2f}" for p in r["per_instance"])
        print(f"  {r['instances']:>4}  {r['worst_p99_ms']:12.3f}  {r['worst_max_ms']:12.2f}  "
              f"{r['median_p50_ms']:13.3f}  {r['reanchors']:9d}  {per}")
    print()
    for req in rep["requirements"]:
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
    args = ap.parse_args(argv)
    if args.quick:
        args.lockstep_seconds, args.pacing_seconds, args.instances, args.repeats = 1.0, 1.0, "1,2", 1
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
                        "repeats": args.repeats}}
    with tempfile.TemporaryDirectory(prefix="bench_sitl-") as logs:
        rep["lockstep"] = {
            "parked": median_run([lockstep_run("parked", args.lockstep_seconds, args.base_instance, logs)
                                  for _ in range(args.repeats)]),
            "flight": median_run([lockstep_run("flight", flight_s, args.base_instance, logs)
                                  for _ in range(args.repeats)]),
        }
        rep["pacing"] = [pacing_run(n, args.pacing_seconds, args.base_instance, logs) for n in counts]
    rep["machine"]["loadavg_end"] = _loadavg()
    rtf = rep["lockstep"]["parked"]["rtf"]
    reqs = [{"text": f"one lockstep instance >= {REQ_LOCKSTEP_RTF:g}x real time (parked)",
             "pass": rtf >= REQ_LOCKSTEP_RTF, "measured": f"{rtf:.2f}x"}]
    four = [r for r in rep["pacing"] if r["instances"] == REQ_PACING_INSTANCES]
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
