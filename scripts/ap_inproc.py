#!/usr/bin/env python3
"""One vehicle with its autopilot *in this process*: a real ``xcell-sitl`` child (lockstep or
paced) and :class:`autopilot.process.AutopilotProcess` (with its MAVLink services) running its
real loop here, so the autopilot's CPU can be split by stage and its commands land on fixed
steps of sim time (a fixed-seed run is repeatable: the truth log's hash is the determinism
check of issue 12).

Flight: the loop runs in 0.25 s chunks of sim time; at the first chunk end where the filter is
healthy with a 3-D fix: GUIDED, arm, take off to ``alt_m``; then it hovers to ``sim_s``.

Stages (``stages=True``): the loop's calls are wrapped with CPU timers (process time; each
stage is exclusive of the stages it calls): HIL decode (``SensorReceiver.feed``), EKF predict
(strapdown, covariance), EKF updates (GPS/baro/mag fusion, output correction), filter status,
flight core (guidance and modes) and controller, observer (+ identification push), failsafes
and fuel, MAVLink services (``GcsServer.poll``: links, telemetry), HIL encode, socket I/O
(select, recv, send), the rest of the loop. The timers cost about 0.3 us each (reported as
``timer_overhead_us``).

Used by ``scripts/bench_vehicle.py --stages`` and ``--determinism``; run alone:
``.venv/bin/python scripts/ap_inproc.py [--sim-s 20] [--stages] [--profile OUT] [--id 0|1]``.
"""

from __future__ import annotations

import argparse
import gc
import hashlib
import json
import os
import subprocess
import sys
import tempfile
import time

from autopilot.harness.children import console_script
from autopilot.harness.launch import free_instances, newest_truth_log, release_instance
from autopilot.harness.sitl_control import control_command

STEP_S = 0.0025
#: the switch of every compiled path (sitl.model.fast, autopilot.navigation.ekf, controller)
PURE_PYTHON_ENV = "XCELL_PURE_PYTHON"


class StageClock:
    """Exclusive CPU time per stage (nested calls are charged to the inner stage)."""

    def __init__(self) -> None:
        self.total_ns: dict[str, int] = {}
        self.calls: dict[str, int] = {}
        self._stack: list[list] = []  # [name, start_ns, child_ns]
        self._clock = time.process_time_ns

    def wrap(self, obj, attr: str, stage: str) -> None:
        fn = getattr(obj, attr)
        clock = self._clock
        stack = self._stack
        tot = self.total_ns
        calls = self.calls
        tot.setdefault(stage, 0)
        calls.setdefault(stage, 0)

        def timed(*a, **kw):
            frame = [stage, clock(), 0]
            stack.append(frame)
            try:
                return fn(*a, **kw)
            finally:
                stack.pop()
                dt = clock() - frame[1]
                tot[stage] += dt - frame[2]
                calls[stage] += 1
                if stack:
                    stack[-1][2] += dt

        setattr(obj, attr, timed)

    def overhead_ns(self, n: int = 20000) -> float:
        """CPU cost of one wrapped call around a no-op (ns)."""
        class _O:
            def f(self):
                return None
        o = _O()
        c = StageClock()
        c.wrap(o, "f", "x")
        t0 = time.process_time_ns()
        for _ in range(n):
            o.f()
        t1 = time.process_time_ns()
        for _ in range(n):
            _O.f(o)
        t2 = time.process_time_ns()
        return ((t1 - t0) - (t2 - t1)) / n


class _SockProxy:
    """The loop's UDP socket with its receive and send calls timed."""

    def __init__(self, sock, clock: StageClock) -> None:
        self._s = sock
        for name, stage in (("recv", "socket_io"), ("recvfrom", "socket_io"), ("sendto", "socket_io")):
            setattr(self, name, getattr(sock, name))
            clock.wrap(self, name, stage)

    def fileno(self) -> int:
        return self._s.fileno()

    def __getattr__(self, name):
        return getattr(self._s, name)


def instrument(proc, clock: StageClock) -> None:
    """Wrap the stages of ``proc`` (an AutopilotProcess) with ``clock``; re-applied after a
    reboot rebuilds the filter and flight core."""
    nav = proc.nav
    clock.wrap(proc.rx, "feed", "hil_decode")
    clock.wrap(nav, "predict", "ekf_predict")
    for name in ("update_gps", "update_baro", "update_mag", "_fuse_gps", "_fuse_baro", "_fuse_mag",
                 "_correct_output"):
        clock.wrap(nav, name, "ekf_updates")
    clock.wrap(nav, "status", "nav_status")
    clock.wrap(proc.flight, "update", "flight_core")
    clock.wrap(proc.flight.ctl, "update", "controller")
    if proc.estimation is not None:
        clock.wrap(proc.estimation, "step", "observer_id")
        clock.wrap(proc.estimation, "publish", "observer_id")
    if proc.reconfig is not None:
        clock.wrap(proc.reconfig, "step", "reconfig")
    clock.wrap(proc, "_check_failsafes", "failsafes_fuel")
    clock.wrap(proc, "_update_fuel", "failsafes_fuel")
    clock.wrap(proc, "status", "vehicle_status")
    if proc.gcs is not None:
        clock.wrap(proc.gcs, "poll", "mavlink_services")
    clock.wrap(proc.enc, "hil_actuator_controls", "hil_encode")
    clock.wrap(proc, "handle_sensor", "loop_other")
    clock.wrap(proc, "handle_gps", "loop_other")
    proc.sock = _SockProxy(proc.sock, clock)


def telemetry_costs(proc, repeats: int = 300) -> dict:
    """CPU per message of every default telemetry stream, from the flown vehicle's status:
    build (shared by the links), pack (per link: its sequence counter) and one UDP send (per
    link), and what the default rate costs per second of sim time per streaming link."""
    import socket as socket_mod

    from autopilot.mavlink import telemetry as tm
    from autopilot.mavlink.wire import new_mav

    tel = proc.gcs.telemetry
    status = proc.status()
    now = proc.last_t or 0.0
    enc = new_mav(tel.system_id, tel.component_id)
    rx = socket_mod.socket(socket_mod.AF_INET, socket_mod.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    tx = socket_mod.socket(socket_mod.AF_INET, socket_mod.SOCK_DGRAM)
    rx.setblocking(False)
    names = {v: k for k, v in vars(tm).items() if isinstance(v, int) and k.isupper() and not k.startswith("STREAM")}
    rows = []
    clock = time.process_time_ns
    try:
        for mid, iv in sorted(tm.default_intervals_s().items()):
            m = tel.build(mid, status, now)
            if m is None:
                rows.append({"id": mid, "name": names.get(mid, str(mid)), "rate_hz": 1.0 / iv,
                             "note": "nothing to send"})
                continue
            t0 = clock()
            for _ in range(repeats):
                tel.build(mid, status, now)
            t1 = clock()
            for _ in range(repeats):
                frame = m.pack(enc)
            t2 = clock()
            for _ in range(repeats):
                tx.sendto(frame, rx.getsockname())
                try:
                    rx.recv(512)
                except BlockingIOError:
                    pass
            t3 = clock()
            b, pk, snd = ((t1 - t0) / repeats / 1e3, (t2 - t1) / repeats / 1e3, (t3 - t2) / repeats / 1e3)
            rate = 1.0 / iv
            rows.append({"id": mid, "name": m.get_type(), "rate_hz": rate, "build_us": b, "pack_us": pk,
                         "send_us": snd, "us_per_s_one_link": rate * (b + pk + snd),
                         "us_per_s_per_extra_link": rate * (pk + snd)})
    finally:
        rx.close()
        tx.close()
    total_1 = sum(r.get("us_per_s_one_link", 0.0) for r in rows)
    extra = sum(r.get("us_per_s_per_extra_link", 0.0) for r in rows)
    links = [lk for lk in proc.gcs.links.active if lk.can_send and lk.streams is not None]
    n = len(links)
    total = total_1 + max(0, n - 1) * extra
    return {"rows": rows, "streaming_links": [lk.name for lk in links], "us_per_s_all_links": total,
            "us_per_step_all_links": total * STEP_S, "note": "send_us includes the receiving side's recv"}


def truth_digest(path: str, t_end_s: float) -> dict:
    """SHA-256 of the truth log's records up to ``t_end_s`` - 0.1 s (the header holds the start
    date; the SITL may have run a few steps past the end before it was stopped)."""
    from sitl.truthlog import load_truth

    header, rec = load_truth(path)
    rec = rec[rec["t_s"] <= t_end_s - 0.1]
    return {"sha256": hashlib.sha256(rec.tobytes()).hexdigest(), "records": len(rec),
            "t_end_s": float(rec["t_s"][-1]) if len(rec) else None}


def baseline_process_class(rev: str):
    """``AutopilotProcess`` of ``autopilot/process.py`` at git revision ``rev`` (the loop as it
    was), loaded beside the current one: a before/after in one run. The rest of the package is
    today's (run it with ``kernels="python"`` for the filter and controller as they were)."""
    import importlib.util
    import subprocess as sp

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    src = sp.run(["git", "-C", root, "show", f"{rev}:autopilot/process.py"], check=True,
                 capture_output=True, text=True).stdout
    path = os.path.join(tempfile.gettempdir(), f"ap_inproc_process_{rev}.py")
    with open(path, "w", encoding="utf-8") as f:
        f.write(src)
    spec = importlib.util.spec_from_file_location(f"autopilot._process_{rev}", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.AutopilotProcess


def fly(sim_s: float = 20.0, seed: int = 0, id_enable: int = 0, alt_m: float = 5.0, speedup: float = 0.0,
        stages: bool = False, profile: str | None = None, root: str | None = None,
        instance: int | None = None, gcs: bool = True, spin: bool = False,
        loop: str = "run", measure_from_s: float = 2.0, telemetry: bool = False,
        kernels: str = "auto", baseline: str | None = None) -> dict:
    """Fly the profile (module docstring) and return the figures: per-step process CPU of the
    autopilot loop (``cpu_us_per_step``), per-stage CPU (``stages_us``), the truth digest."""
    from autopilot.process import AutopilotProcess

    if baseline:
        AutopilotProcess = baseline_process_class(baseline)  # noqa: N806
    own_root = root is None
    tmp = tempfile.TemporaryDirectory(prefix="ap_inproc_") if own_root else None
    root = tmp.name if own_root else root
    if instance is None:
        (instance,) = free_instances(1, start=150)
    logs = os.path.join(root, "logs")
    os.makedirs(logs, exist_ok=True)
    sitl_err = open(os.path.join(root, "sitl.stderr"), "w")  # noqa: SIM115 (closed in finally)
    sitl = subprocess.Popen(console_script("xcell-sitl", "sitl.cli.sitl") + [
        "--instance", str(instance), "--speedup", str(speedup), "--seed", str(seed), "--log-dir", logs],
        stdout=subprocess.DEVNULL, stderr=sitl_err, cwd=root)
    proc = None
    saved_env = os.environ.get(PURE_PYTHON_ENV)
    if kernels == "python":  # this process only (the SITL child has started): the references
        os.environ[PURE_PYTHON_ENV] = "1"
    out: dict = {"instance": instance, "sim_s": sim_s, "seed": seed, "id_enable": id_enable,
                 "speedup": speedup}
    try:
        gcs_factory = None
        if gcs:
            from autopilot.vehicle_services import make_gcs_factory

            gcs_factory = make_gcs_factory(instance, os.path.join(root, "state"), logs)
        proc = AutopilotProcess(instance, gcs_factory=gcs_factory, log=lambda m: None)
        if not spin:
            proc.spin_s = 0.0  # (a baseline loop without the attribute spins as it did)
        out["kernels"] = {"navigation": proc.nav.backend, "controller": proc.flight.ctl.backend,
                          "observer": getattr(getattr(proc.estimation, "observer", None), "backend", None)}
        if proc.gcs is not None:
            proc.services.registry.set("XC_ID_ENABLE", float(id_enable))
        else:
            proc.flight_params.id_enable = float(id_enable)
        clock = None
        if stages:
            clock = StageClock()
            instrument(proc, clock)
        deadline = time.monotonic() + 60.0
        while not _sitl_up(instance):  # the SITL binds its HIL port, then we say hello
            if time.monotonic() > deadline or sitl.poll() is not None:
                raise RuntimeError("xcell-sitl did not start")
            time.sleep(0.1)
        state = {"armed_at": None, "prof": None, "cpu0": None}
        inner = proc.handle_sensor

        def hooked(sample):
            # commands and the measurement window on fixed steps of sim time (deterministic)
            t = sample.time_usec * 1e-6
            if state["cpu0"] is None and t >= measure_from_s:  # start-up (imports, hello) excluded
                if clock is not None:
                    for d in (clock.total_ns, clock.calls):
                        for k in d:
                            d[k] = 0
                state["cpu0"] = (time.process_time(), time.monotonic(), proc.steps)
                if profile:
                    import cProfile

                    state["prof"] = cProfile.Profile(time.process_time)
                    state["prof"].enable()
            controls = inner(sample)
            if (state["armed_at"] is None and proc._nav_ok and proc.last_gps is not None
                    and proc.last_gps.fix_type >= 3):
                proc.flight.set_mode("GUIDED")
                proc.flight.arm()
                proc.flight.takeoff(alt_m)
                state["armed_at"] = t
            return controls

        proc.handle_sensor = hooked
        gc_ns = [0, 0, 0]  # collections, CPU ns inside them, start of the current one

        def on_gc(phase, info):
            if state["cpu0"] is None:
                return
            if phase == "start":
                gc_ns[2] = time.process_time_ns()
            else:
                gc_ns[0] += 1
                gc_ns[1] += time.process_time_ns() - gc_ns[2]

        gc.callbacks.append(on_gc)
        getattr(proc, loop)(until_s=sim_s)
        armed_at, prof = state["armed_at"], state["prof"]
        cpu0, wall0, steps0 = state["cpu0"]
        cpu1, wall1, steps1 = time.process_time(), time.monotonic(), proc.steps
        if prof is not None:
            prof.disable()
            prof.dump_stats(profile)
        n = max(1, steps1 - steps0)
        out.update(armed_at_s=armed_at, steps=n, cpu_us_per_step=(cpu1 - cpu0) / n * 1e6,
                   wall_us_per_step=(wall1 - wall0) / n * 1e6, rtf=n * STEP_S / (wall1 - wall0),
                   final_pos_ned_m=list(proc.nav.pos_ned_m), phase=proc.flight.phase)
        gc.callbacks.remove(on_gc)
        out["gc_collections_per_s"] = gc_ns[0] / (n * STEP_S)
        out["gc_us_per_step"] = gc_ns[1] / n / 1e3
        if clock is not None:
            ov = clock.overhead_ns()
            out["timer_overhead_us"] = ov / 1e3
            out["stages_us"] = {k: v / n / 1e3 for k, v in clock.total_ns.items()}
            out["stage_calls_per_step"] = {k: c / n for k, c in clock.calls.items()}
            # the loop's own code (recv/dispatch bookkeeping, the answer, the GCS schedule) and
            # this script's hook
            out["unattributed_us"] = out["cpu_us_per_step"] - sum(out["stages_us"].values())
        if proc.gcs is not None and telemetry:
            out["telemetry"] = telemetry_costs(proc)
        try:
            control_command(instance, "stop", timeout_s=5.0)
        except (TimeoutError, OSError):
            pass
        try:
            sitl.wait(30)
        except subprocess.TimeoutExpired:
            pass
        path = newest_truth_log(logs, instance)
        if path is not None:
            out["truth"] = truth_digest(path, sim_s)
    finally:
        if kernels == "python":
            if saved_env is None:
                os.environ.pop(PURE_PYTHON_ENV, None)
            else:
                os.environ[PURE_PYTHON_ENV] = saved_env
        if proc is not None:
            proc.close()
        if sitl.poll() is None:
            sitl.terminate()
            try:
                sitl.wait(10)
            except subprocess.TimeoutExpired:
                sitl.kill()
        sitl_err.close()
        release_instance(instance)
        gc.collect()
        if tmp is not None:
            tmp.cleanup()
    return out


def _sitl_up(instance: int) -> bool:
    """True once something listens on the SITL's control port (it answers ``status``)."""
    try:
        control_command(instance, "status", timeout_s=0.3)
        return True
    except (TimeoutError, OSError):
        return False


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sim-s", type=float, default=20.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--id", type=int, default=0, help="XC_ID_ENABLE")
    ap.add_argument("--speedup", type=float, default=0.0)
    ap.add_argument("--stages", action="store_true")
    ap.add_argument("--no-gcs", action="store_true")
    ap.add_argument("--profile", help="cProfile output file (after 2 s of sim time)")
    ap.add_argument("--measure-from", type=float, default=2.0, help="sim s where the measurement starts")
    ap.add_argument("--telemetry", action="store_true", help="also the CPU per default telemetry message")
    ap.add_argument("--kernels", choices=("auto", "python"), default="auto",
                    help="python: the autopilot's filter and controller on their Python references")
    ap.add_argument("--baseline", metavar="GIT_REV",
                    help="the AutopilotProcess of autopilot/process.py at this revision (e.g. HEAD)")
    ap.add_argument("--loop", default="run", help="the AutopilotProcess method that runs the loop")
    ap.add_argument("--root", help="keep the logs here (default: a temporary directory)")
    a = ap.parse_args(argv)
    r = fly(a.sim_s, a.seed, a.id, speedup=a.speedup, stages=a.stages, profile=a.profile, gcs=not a.no_gcs,
          root=a.root, loop=a.loop,
          measure_from_s=a.measure_from, telemetry=a.telemetry, kernels=a.kernels,
          baseline=a.baseline)
    json.dump(r, sys.stdout, indent=1)
    print()
    return 0


if __name__ == "__main__":
    sys.exit(main())
