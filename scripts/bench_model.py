#!/usr/bin/env python3
"""Benchmark of the X-Cell 60 model against the 400 Hz budget, with JSBSim's c172x beside it.

Measures in one run, on this machine:

* the machine (CPU model, cores, Python, numpy, platform), the date and the load average;
* microseconds per right-hand-side evaluation (``XCellModel.rhs`` with servos, and
  ``XCellModel.airframe`` alone) and per 400 Hz RK4 step (``Stepper.step``), at the physical
  hover trim and the 20 m/s trim, on a trajectory excited by small 3-2-1-1 / doublet inputs on
  the four servo commands (the rhs timings cycle through the precomputed trajectory states;
  the step timing integrates the trajectory forward and times the whole loop);
* the physics-only real-time factor (simulated seconds / wall seconds) of that run;
* the same figures for JSBSim's c172x at the same step (skipped if ``jsbsim`` is missing);
* the requirement "one 400 Hz RK4 step <= 50 us" as a PASS/FAIL line (informational: the exit
  code is 0 either way unless ``--strict``).

Each figure is timed ``--repeats`` times, interleaved over the cases so that a burst of load
from other processes hits all of them alike. The estimator is the minimum over the repeats (the
run least disturbed by other processes); the median is printed beside it. The garbage collector
stays enabled, as in the SITL loop; the precomputed trajectories are frozen out of its view
(``gc.freeze``) so that they do not inflate its collections.

``--backend`` picks the model implementation (``auto``: compiled when built, ``c``, ``python``:
the reference); the report names the one used for the airframe and for the step.

Usage: ``.venv/bin/python scripts/bench_model.py [--seconds 20] [--repeats 10] [--json]
[--strict] [--no-jsbsim] [--backend auto|c|python]``.
"""

from __future__ import annotations

import argparse
import datetime
import gc
import json
import math
import os
import platform
import statistics
import sys
import time
from collections.abc import Callable, Sequence

import numpy as np

from sitl.model.options import PHYSICAL
from sitl.model.simulate import Stepper
from sitl.model.state import OMEGA, PHI, PSI, THETA, P, Q, R, U, V, W, servo_index
from sitl.model.trim import trim
from sitl.model.xcell import XCellModel

RATE_HZ = 400
STEP_S = 1.0 / RATE_HZ
REQUIREMENT_STEP_US = 50.0
CONDITIONS = (("hover", 0.0), ("fwd20", 20.0))  # (key, trim speed m/s)
CONDITION_LABELS = {"hover": "hover", "fwd20": "20 m/s"}
ZERO_WIND_NED = (0.0, 0.0, 0.0)

# Excitation, repeated every EXCITATION_PERIOD_S with alternating sign (so the 3-2-1-1's
# non-zero mean does not make the open-loop trajectory drift off): per servo channel
# (start s, pulse unit s, amplitude rad of blade pitch, pattern of pulse signs).
EXCITATION_PERIOD_S = 5.0
EXCITATION = (
    (0.0, 0.2, 0.005, (1, 1, 1, -1, -1, 1, -1)),  # longitudinal cyclic: 3-2-1-1
    (1.6, 0.3, 0.005, (1, -1)),  # lateral cyclic: doublet
    (2.4, 0.3, 0.005, (1, -1)),  # collective: doublet
    (3.2, 0.3, 0.005, (1, -1)),  # pedal: doublet
)
EXCITATION_TEXT = ("3-2-1-1 on lon cyclic, doublets on lat cyclic, collective and pedal "
                   "(5 mrad each), repeated every 5 s with alternating sign")

# JSBSim reference case: c172x in trimmed level flight, engine running
JSBSIM_MODEL = "c172x"
JSBSIM_IC = (("ic/h-sl-ft", 4000.0), ("ic/vc-kts", 100.0), ("ic/psi-true-deg", 0.0),
             ("ic/gamma-deg", 0.0))
JSBSIM_CONTROLS = (("fcs/throttle-cmd-norm", 0.65), ("fcs/mixture-cmd-norm", 0.87),
                   ("propulsion/magneto_cmd", 3.0))
JSBSIM_INTEGRATORS = ("rate/rotational", "rate/translational", "position/rotational",
                      "position/translational")
# the property codes as documented in the jsbsim package (FGPropagate)
JSBSIM_INTEGRATOR_NAMES = {0: "none", 1: "rect. Euler", 2: "trapezoidal", 3: "Adams-Bashforth 2",
                           4: "Adams-Bashforth 3", 5: "Adams-Bashforth 4"}
JSBSIM_NOTE = ("JSBSim is compiled C++ behind a Python wrapper: each fdm.run() includes the "
               "wrapper's call overhead. It also evaluates its forces once per step (multistep "
               "integrators), while the X-Cell RK4 step evaluates the airframe four times.")


# ----------------------------------------------------------------------------- machine

_CPUINFO_KEYS = ("model name", "hardware", "cpu model", "processor name")


def _cpu_model() -> str:
    """The CPU model name from /proc/cpuinfo (first core), else what platform knows."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as f:
            for line in f:
                key, _, value = line.partition(":")
                if key.strip().lower() in _CPUINFO_KEYS and value.strip():
                    return value.strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown"


def _loadavg() -> list[float]:
    """1, 5 and 15 min load averages (empty where the OS has none)."""
    try:
        return [float(v) for v in os.getloadavg()]
    except (AttributeError, OSError):
        return []


def machine_info() -> dict:
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:
        usable = os.cpu_count() or 0
    return {
        "cpu_model": _cpu_model(),
        "cores_logical": os.cpu_count() or 0,
        "cores_usable": usable,
        "python": f"{platform.python_implementation()} {platform.python_version()}",
        "numpy": np.__version__,
        "platform": platform.platform(),
        "date_utc": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "loadavg_start": _loadavg(),
    }


# ----------------------------------------------------------------------------- statistics

def _stats(samples: Sequence[float]) -> dict[str, float]:
    """Minimum (the estimator) and median of repeated measurements."""
    return {"min": float(min(samples)), "median": float(statistics.median(samples))}


def _rtf_stats(wall_s: Sequence[float], sim_s: float) -> dict[str, float]:
    """Real-time factor of the least disturbed run (the estimator) and of the median run."""
    return {"best": sim_s / min(wall_s), "median": sim_s / statistics.median(wall_s)}


# ----------------------------------------------------------------------------- X-Cell

def _pulse(t_s: float, start_s: float, unit_s: float, pattern: Sequence[int]) -> float:
    if t_s < start_s:
        return 0.0
    k = int((t_s - start_s) // unit_s)
    return float(pattern[k]) if k < len(pattern) else 0.0


def excitation_commands(controls: Sequence[float], engine_command: float, n_steps: int
                        ) -> list[tuple[float, float, float, float, float]]:
    """Servo commands (rad) and engine command for n_steps at 400 Hz: trim plus excitation."""
    cmds = []
    for k in range(n_steps):
        t = k * STEP_S
        cycle = int(t // EXCITATION_PERIOD_S)
        sign = 1.0 if cycle % 2 == 0 else -1.0
        tp = t - cycle * EXCITATION_PERIOD_S
        d = [controls[ch] + sign * amp * _pulse(tp, start, unit, pattern)
             for ch, (start, unit, amp, pattern) in enumerate(EXCITATION)]
        cmds.append((d[0], d[1], d[2], d[3], engine_command))
    return cmds


def _trajectory(step: Callable, x0: Sequence[float], cmds: Sequence) -> list[list[float]]:
    """States x_0 .. x_{n-1}: x_k is the state at which cmds[k] is applied."""
    xs = []
    x = list(x0)
    for cmd in cmds:
        xs.append(x)
        x = step(x, cmd, ZERO_WIND_NED)
    if not all(math.isfinite(v) for v in x):
        raise RuntimeError("the benchmark trajectory diverged (non-finite state)")
    return xs


def _envelope(xs: Sequence[Sequence[float]]) -> dict[str, list[float]]:
    """[min, max] of the main states over the trajectory (m/s, deg, deg/s, rad/s)."""
    env = {}
    for name, i, scale in (("u_m_s", U, 1.0), ("v_m_s", V, 1.0), ("w_m_s", W, 1.0),
                           ("phi_deg", PHI, 180.0 / math.pi), ("theta_deg", THETA, 180.0 / math.pi),
                           ("psi_deg", PSI, 180.0 / math.pi), ("p_deg_s", P, 180.0 / math.pi),
                           ("q_deg_s", Q, 180.0 / math.pi), ("r_deg_s", R, 180.0 / math.pi),
                           ("omega_rad_s", OMEGA, 1.0)):
        vals = [x[i] * scale for x in xs]
        env[name] = [min(vals), max(vals)]
    return env


def _time_rhs(rhs: Callable, pairs: Sequence) -> float:
    """Wall seconds for one ``rhs`` call per (x, cmd) pair."""
    wind = ZERO_WIND_NED
    clock = time.perf_counter
    t0 = clock()
    for x, cmd in pairs:
        rhs(x, cmd, wind)
    return clock() - t0


def _time_airframe(airframe: Callable, args: Sequence) -> float:
    """Wall seconds for one ``airframe`` call per (x, d_lon, d_lat, d_col, d_ped, eng) tuple."""
    wind = ZERO_WIND_NED
    clock = time.perf_counter
    t0 = clock()
    for x, d_lon, d_lat, d_col, d_ped, eng in args:
        airframe(x, d_lon, d_lat, d_col, d_ped, eng, wind)
    return clock() - t0


def _time_steps(step: Callable, x0: Sequence[float], cmds: Sequence) -> tuple[float, list[float]]:
    """Wall seconds to integrate forward through ``cmds``, and the final state."""
    wind = ZERO_WIND_NED
    clock = time.perf_counter
    x = list(x0)
    t0 = clock()
    for cmd in cmds:
        x = step(x, cmd, wind)
    return clock() - t0, x


def _time_empty_loop(pairs: Sequence) -> float:
    clock = time.perf_counter
    t0 = clock()
    for _x, _cmd in pairs:
        pass
    return clock() - t0


class XCellCase:
    """One trim condition: its excitation, trajectory and the timing loops over them."""

    def __init__(self, model: XCellModel, stepper: Stepper, speed_m_s: float, n_steps: int) -> None:
        tr = trim(PHYSICAL, speed_m_s)
        self.speed_m_s = speed_m_s
        self.model = model
        self.stepper = stepper
        self.x0 = list(tr.state)
        self.cmds = excitation_commands(tr.controls, tr.engine_command, n_steps)
        xs = _trajectory(stepper.step, self.x0, self.cmds)  # also warms the step up
        self.envelope = _envelope(xs)
        self.pairs = list(zip(xs, self.cmds))
        ranges = PHYSICAL.limits.ranges()
        self.airframe_args = []
        for x, cmd in self.pairs:
            pitches = [min(max(x[servo_index(ch, 1)], lo), hi) for ch, (lo, hi) in enumerate(ranges)]
            self.airframe_args.append((x, *pitches, cmd[4]))
        self.rhs_s: list[float] = []
        self.airframe_s: list[float] = []
        self.step_s: list[float] = []
        self.empty_s: list[float] = []
        # warm the rhs and airframe paths up
        _time_rhs(model.rhs, self.pairs[:200])
        _time_airframe(model.airframe, self.airframe_args[:200])

    def run_once(self) -> None:
        self.rhs_s.append(_time_rhs(self.model.rhs, self.pairs))
        self.airframe_s.append(_time_airframe(self.model.airframe, self.airframe_args))
        wall, x_end = _time_steps(self.stepper.step, self.x0, self.cmds)
        if not all(math.isfinite(v) for v in x_end):
            raise RuntimeError("the timed X-Cell run diverged (non-finite state)")
        self.step_s.append(wall)
        self.empty_s.append(_time_empty_loop(self.pairs))

    def result(self) -> dict:
        n = len(self.cmds)
        per_us = 1e6 / n
        return {
            "trim_speed_m_s": self.speed_m_s,
            "calls_per_repeat": n,
            "rhs_us": _stats([s * per_us for s in self.rhs_s]),
            "airframe_us": _stats([s * per_us for s in self.airframe_s]),
            "step_us": _stats([s * per_us for s in self.step_s]),
            "rtf": _rtf_stats(self.step_s, n * STEP_S),
            "loop_overhead_us": _stats([s * per_us for s in self.empty_s]),
            "envelope": self.envelope,
        }


# ----------------------------------------------------------------------------- JSBSim

def _import_jsbsim():
    """(jsbsim module, "") or (None, reason it cannot be imported)."""
    try:
        import jsbsim
    except ImportError as exc:
        return None, f"cannot import jsbsim ({exc}); install the 'bench' extra to compare"
    return jsbsim, ""


class JSBSimCase:
    """JSBSim's c172x at 400 Hz in trimmed level flight; times ``fdm.run()``."""

    def __init__(self, jsbsim, n_steps: int) -> None:
        self.jsbsim = jsbsim
        self.n_steps = n_steps
        self.log = _make_quiet_logger(jsbsim)
        jsbsim.set_logger(self.log)  # keep its banner and messages off stdout (--json)
        self.root_dir = jsbsim.get_default_root_dir()
        fdm = jsbsim.FGFDMExec(self.root_dir)
        fdm.set_debug_level(0)
        if not fdm.load_model(JSBSIM_MODEL):
            raise RuntimeError(f"JSBSim could not load {JSBSIM_MODEL} from {self.root_dir}")
        fdm.disable_output()
        fdm.set_dt(STEP_S)
        self.fdm = fdm
        self.trimmed = self._initialise()
        codes = {k: int(fdm[f"simulation/integrator/{k}"]) for k in JSBSIM_INTEGRATORS}
        self.integrators = {k: JSBSIM_INTEGRATOR_NAMES.get(c, f"code {c}") for k, c in codes.items()}
        self.step_s: list[float] = []
        self.final: dict[str, float] = {}
        self.log_records_while_timing = 0
        # warm-up
        run = fdm.run
        for _ in range(min(n_steps, 400)):
            run()

    def _initialise(self) -> bool:
        """Initial conditions, engine running, trim. True if the trim converged."""
        fdm = self.fdm
        for name, value in JSBSIM_IC:
            fdm[name] = value
        for name, value in JSBSIM_CONTROLS:
            fdm[name] = value
        fdm["propulsion/set-running"] = -1  # all engines running
        fdm.run_ic()
        try:
            fdm["simulation/do_simple_trim"] = 1  # full trim, level flight
        except self.jsbsim.TrimFailureError:
            return False
        return True

    def run_once(self) -> None:
        self.trimmed = self._initialise() and self.trimmed
        run = self.fdm.run
        clock = time.perf_counter
        n_log = len(self.log.records)
        t0 = clock()
        for _ in range(self.n_steps):
            run()
        self.step_s.append(clock() - t0)
        self.log_records_while_timing += len(self.log.records) - n_log
        fdm = self.fdm
        self.final = {"vc_kts": fdm["velocities/vc-kts"], "h_sl_ft": fdm["position/h-sl-ft"],
                      "engine_rpm": fdm["propulsion/engine/engine-rpm"],
                      "sim_time_s": fdm.get_sim_time()}
        if not all(math.isfinite(v) for v in self.final.values()):
            raise RuntimeError("the timed JSBSim run diverged (non-finite state)")

    def result(self) -> dict:
        per_us = 1e6 / self.n_steps
        return {
            "version": self.jsbsim.__version__,
            "model": JSBSIM_MODEL,
            "root_dir": self.root_dir,
            "dt_s": self.fdm.get_delta_t(),
            "initial_conditions": dict(JSBSIM_IC),
            "trimmed": self.trimmed,
            "integrators": self.integrators,
            "calls_per_repeat": self.n_steps,
            "step_us": _stats([s * per_us for s in self.step_s]),
            "rtf": _rtf_stats(self.step_s, self.n_steps * STEP_S),
            "final_state": self.final,
            "log_records_during_timing": self.log_records_while_timing,
            "note": JSBSIM_NOTE,
        }


def _make_quiet_logger(jsbsim):
    """A JSBSim logger that keeps the records in memory instead of printing them."""

    class QuietLogger(jsbsim.FGLogger):
        def __init__(self) -> None:
            super().__init__()
            self.records: list[list] = []

        def set_level(self, level) -> None:
            self.records.append([level, ""])

        def file_location(self, filename: str, line: int) -> None:
            pass

        def message(self, message: str) -> None:
            if self.records:
                self.records[-1][1] += message

        def format(self, fmt) -> None:
            pass

        def flush(self) -> None:
            pass

    return QuietLogger()


# ----------------------------------------------------------------------------- report

def _fmt(s: dict, digits: int = 2) -> str:
    return f"{s['min']:.{digits}f} ({s['median']:.{digits}f})"


def _fmt_rtf(s: dict) -> str:
    return f"{s['best']:.1f} ({s['median']:.1f})"


def format_report(res: dict) -> str:
    m, st = res["machine"], res["settings"]
    la = lambda v: " ".join(f"{x:.2f}" for x in v) or "n/a"  # noqa: E731
    lines = [
        "X-Cell 60 model benchmark",
        f"  date (UTC)   : {m['date_utc']}",
        f"  CPU          : {m['cpu_model']}, {m['cores_logical']} logical cores "
        f"({m['cores_usable']} usable by this process)",
        f"  Python       : {m['python']}, numpy {m['numpy']}",
        f"  platform     : {m['platform']}",
        f"  load average : {la(m['loadavg_start'])} at start, {la(m['loadavg_end'])} at end "
        "(1/5/15 min; other processes may be running)",
        f"  settings     : {st['seconds']:g} s per run at {st['rate_hz']} Hz ({st['steps']} steps), "
        f"{st['repeats']} repeats, gc enabled (set-up data frozen)",
        "  figures      : min over repeats (median in brackets)",
        "",
        f"X-Cell model (sitl.model, {res['xcell']['profile']} profile, servos in the loop, "
        f"{res['xcell']['backend']} airframe, {res['xcell']['step_backend']} step)",
        f"  trajectory   : trim + {res['xcell']['excitation']}",
    ]
    conds = [k for k, _ in CONDITIONS]
    head = "".join(f"{CONDITION_LABELS[k]:>22}" for k in conds)
    lines.append(f"  {'':40}{head}")
    rows = (("model.rhs (29 states, servos)   µs/call", "rhs_us", _fmt),
            ("model.airframe (17 states)      µs/call", "airframe_us", _fmt),
            ("Stepper.step (400 Hz RK4)       µs/step", "step_us", _fmt),
            ("physics-only real-time factor   sim/wall", "rtf", _fmt_rtf),
            ("empty loop overhead (included)  µs/item", "loop_overhead_us", _fmt))
    for label, key, f in rows:
        lines.append(f"  {label:40}" + "".join(f"{f(res['xcell'][k][key]):>22}" for k in conds))
    for k in conds:
        env = res["xcell"][k]["envelope"]
        lines.append(f"  envelope {CONDITION_LABELS[k]:>7}: " + ", ".join(
            f"{n.split('_')[0]} [{lo:.3g}, {hi:.3g}]" for n, (lo, hi) in env.items()))
    lines.append("    (u v w m/s; phi theta psi deg; p q r deg/s; omega rad/s)")
    lines.append("")
    js = res["jsbsim"]
    if "skipped" in js:
        lines.append(f"JSBSim: skipped -- {js['skipped']}")
    else:
        integ = ", ".join(f"{k} {v}" for k, v in js["integrators"].items())
        ic = res["jsbsim"]["initial_conditions"]
        fin = js["final_state"]
        lines += [
            f"JSBSim {js['version']} {js['model']} (data: {js['root_dir']})",
            f"  setup        : dt {js['dt_s']:.6g} s, level flight {ic['ic/h-sl-ft']:g} ft, "
            f"{ic['ic/vc-kts']:g} kt, engine running, trim {'converged' if js['trimmed'] else 'FAILED'}",
            f"  integrators  : {integ}",
            f"  fdm.run()                       µs/step{_fmt(js['step_us']):>22}",
            f"  physics-only real-time factor   sim/wall{_fmt_rtf(js['rtf']):>21}",
            f"  end of run   : {fin['vc_kts']:.1f} kt, {fin['h_sl_ft']:.0f} ft, "
            f"{fin['engine_rpm']:.0f} rpm; log records while timing: {js['log_records_during_timing']}",
            f"  note         : {js['note']}",
        ]
        cmp = res["comparison"]
        lines += [
            "",
            "X-Cell vs JSBSim (min estimates)",
            "  RK4 step / fdm.run() : " + ", ".join(
                f"{CONDITION_LABELS[k]} {cmp['step_ratio'][k]:.2f}x" for k in conds),
            "  real-time factor     : " + ", ".join(
                f"X-Cell {CONDITION_LABELS[k]} {res['xcell'][k]['rtf']['best']:.1f}" for k in conds)
            + f" | JSBSim c172x {js['rtf']['best']:.1f}",
        ]
    req = res["requirement"]
    lines += [
        "",
        f"REQUIREMENT one 400 Hz RK4 step <= {req['limit_us']:g} µs: {'PASS' if req['pass'] else 'FAIL'} "
        f"(worst condition {CONDITION_LABELS[req['worst_condition']]}: {req['worst_step_us']:.2f} µs, "
        f"min over {st['repeats']} repeats; informational, exit code 1 only with --strict)",
    ]
    return "\n".join(lines)


def run_benchmark(seconds: float, repeats: int, use_jsbsim: bool, backend: str = "auto") -> dict:
    machine = machine_info()
    n_steps = max(1, round(seconds * RATE_HZ))
    model = XCellModel(options=PHYSICAL, backend=backend)
    stepper = Stepper(model, h_s=STEP_S)
    cases = {key: XCellCase(model, stepper, speed, n_steps) for key, speed in CONDITIONS}

    jsb_case = None
    jsbsim_skip = ""
    if use_jsbsim:
        jsbsim, jsbsim_skip = _import_jsbsim()
        if jsbsim is not None:
            try:
                jsb_case = JSBSimCase(jsbsim, n_steps)
            except Exception as exc:  # a broken install must not hide the X-Cell figures
                jsbsim_skip = f"JSBSim set-up failed: {type(exc).__name__}: {exc}"
    else:
        jsbsim_skip = "disabled by --no-jsbsim"

    # The precomputed trajectories are benchmark scaffolding: move them out of the collector's
    # view so a full collection during a timed loop does not scan them. The collector stays
    # enabled for everything the timed code allocates.
    gc.collect()
    gc.freeze()
    for _ in range(repeats):
        for case in cases.values():
            case.run_once()
        if jsb_case is not None:
            jsb_case.run_once()
    machine["loadavg_end"] = _loadavg()

    xcell = {"profile": PHYSICAL.name, "backend": model.backend, "step_backend": stepper.backend,
             "h_s": STEP_S, "excitation": EXCITATION_TEXT}
    xcell.update({key: case.result() for key, case in cases.items()})
    res = {
        "machine": machine,
        "settings": {"seconds": seconds, "repeats": repeats, "rate_hz": RATE_HZ, "steps": n_steps,
                     "estimator": "min over repeats (median also given)"},
        "xcell": xcell,
    }
    if jsb_case is not None:
        res["jsbsim"] = jsb_case.result()
        js_us = res["jsbsim"]["step_us"]["min"]
        res["comparison"] = {
            "step_ratio": {k: xcell[k]["step_us"]["min"] / js_us for k, _ in CONDITIONS},
            "rtf": {**{k: xcell[k]["rtf"]["best"] for k, _ in CONDITIONS},
                    "jsbsim": res["jsbsim"]["rtf"]["best"]},
        }
    else:
        res["jsbsim"] = {"skipped": jsbsim_skip}
    worst = max((k for k, _ in CONDITIONS), key=lambda k: xcell[k]["step_us"]["min"])
    worst_us = xcell[worst]["step_us"]["min"]
    res["requirement"] = {"text": f"one 400 Hz RK4 step <= {REQUIREMENT_STEP_US:g} us",
                          "limit_us": REQUIREMENT_STEP_US, "worst_condition": worst,
                          "worst_step_us": worst_us, "pass": worst_us <= REQUIREMENT_STEP_US}
    return res


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=20.0,
                    help="simulated seconds per timed run at 400 Hz (default 20)")
    ap.add_argument("--repeats", type=int, default=10, help="timed repeats per figure (default 10)")
    ap.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    ap.add_argument("--strict", action="store_true", help="exit 1 if the 50 us requirement fails")
    ap.add_argument("--no-jsbsim", action="store_true", help="skip the JSBSim comparison")
    ap.add_argument("--backend", choices=("auto", "c", "python"), default="auto",
                    help="model implementation: auto (compiled when built), c or python (default auto)")
    args = ap.parse_args(argv)
    if not (args.seconds > 0.0 and math.isfinite(args.seconds)):
        ap.error("--seconds must be a positive number")
    if args.repeats < 1:
        ap.error("--repeats must be at least 1")

    res = run_benchmark(args.seconds, args.repeats, not args.no_jsbsim, args.backend)
    skipped = res["jsbsim"].get("skipped", "")
    if skipped and not args.no_jsbsim:
        print(f"bench_model: JSBSim comparison skipped: {skipped}", file=sys.stderr)
    if args.json:
        print(json.dumps(res, indent=2, allow_nan=False))
    else:
        if hasattr(sys.stdout, "reconfigure"):
            sys.stdout.reconfigure(errors="backslashreplace")
        print(format_report(res))
    return 1 if args.strict and not res["requirement"]["pass"] else 0


if __name__ == "__main__":
    sys.exit(main())
