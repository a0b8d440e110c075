"""``xcell-faults``: the fault campaign -- each scenario flown twice with the same seed, fixed
gains (``XC_RFC_MODE`` 0) and the reconfigurable mode, on real SITL + autopilot processes.

Per run (:mod:`autopilot.reconfig.campaign`): take-off, hover, the fault mid-hover through the
SITL's scenario faults, a 100 m leg at 10 m/s, the leg back, land; metrics from the SITL truth
log. Output in ``--out``: ``faults.json``, ``faults.md`` (a markdown table), one PNG per
scenario (position error and the key estimates, fixed vs reconfigurable on one plot), and each
run's logs under ``runs/``. ``--search FAMILY`` bisects the smallest fault severity that makes
the fixed gains crash or leave the 5 m tube.

Exit status: 0 done, 2 bad arguments.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace

from autopilot.reconfig.campaign import FlightPlan, Scenario, flight_metrics, scaled, scenario_toml, scenarios

KEY_ESTIMATES = ("A_lon", "B_lat", "M_a1", "L_b1", "Z_col", "N_dr")


class Flight:
    """One pymavlink session flying the campaign's plan (sim time from the vehicle's stamps)."""

    def __init__(self, port: int, wall_timeout_s: float) -> None:
        from pymavlink import mavutil

        self.mavutil = mavutil
        self.MAV = mavutil.mavlink
        self.deadline = time.monotonic() + wall_timeout_s
        self.m = None
        while time.monotonic() < self.deadline:
            try:
                self.m = mavutil.mavlink_connection(f"tcp:127.0.0.1:{port}", autoreconnect=False)
                break
            except OSError:
                time.sleep(0.5)
        if self.m is None or self.m.wait_heartbeat(timeout=60) is None:
            raise RuntimeError("no HEARTBEAT from the vehicle")
        self.sim_s = 0.0
        self.pos = None
        self.texts: list[tuple[float, str]] = []
        self._hb_t = -1.0
        self.healthy = False
        for msg_id, hz in ((self.MAV.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 10), (self.MAV.MAVLINK_MSG_ID_SYS_STATUS, 2)):
            self.m.mav.command_long_send(self.m.target_system, 1, self.MAV.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                         msg_id, 1e6 / hz, 0, 0, 0, 0, 0)

    def pump(self, timeout: float = 0.2):
        if time.monotonic() > self.deadline:
            raise TimeoutError(f"wall timeout at sim {self.sim_s:.1f} s")
        msg = self.m.recv_match(blocking=True, timeout=timeout)
        if msg is None:
            return None
        t = msg.get_type()
        if t == "LOCAL_POSITION_NED":
            self.sim_s = max(self.sim_s, msg.time_boot_ms * 1e-3)
            self.pos = (msg.x, msg.y, msg.z)
        elif t == "STATUSTEXT":
            self.texts.append((self.sim_s, msg.text))
        elif t == "SYS_STATUS":
            self.healthy = bool(msg.onboard_control_sensors_health & self.MAV.MAV_SYS_STATUS_AHRS)
        if self.sim_s - self._hb_t > 1.0:
            self._hb_t = self.sim_s
            self.m.mav.heartbeat_send(self.MAV.MAV_TYPE_GCS, self.MAV.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        return msg

    def wait_sim(self, t_s: float) -> None:
        while self.sim_s < t_s:
            self.pump()

    def wait(self, pred, sim_timeout_s: float) -> bool:
        end = self.sim_s + sim_timeout_s
        while self.sim_s < end:
            self.pump()
            if pred():
                return True
        return False

    def command(self, cmd: int, *params: float) -> int | None:
        p = list(params) + [0.0] * (7 - len(params))
        for conf in range(3):
            self.m.mav.command_long_send(self.m.target_system, 1, cmd, conf, *p)
            end = self.sim_s + 3.0
            while self.sim_s < end:
                msg = self.pump()
                if msg is not None and msg.get_type() == "COMMAND_ACK" and msg.command == cmd:
                    return msg.result
        return None

    def set_param(self, name: str, value: float) -> bool:
        for _ in range(3):
            self.m.mav.param_set_send(self.m.target_system, 1, name.encode(), float(value),
                                      self.MAV.MAV_PARAM_TYPE_REAL32)
            end = self.sim_s + 2.0
            while self.sim_s < end:
                msg = self.pump()
                if msg is not None and msg.get_type() == "PARAM_VALUE" and msg.param_id == name \
                        and abs(msg.param_value - value) < 1e-3 * max(1.0, abs(value)):
                    return True
        return False

    def set_mode(self, name: str) -> int | None:
        mode = self.m.mode_mapping()[name]
        return self.command(self.MAV.MAV_CMD_DO_SET_MODE, self.MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode)

    def goto(self, n: float, e: float, d: float) -> None:
        self.m.mav.set_position_target_local_ned_send(0, self.m.target_system, 1, self.MAV.MAV_FRAME_LOCAL_NED,
                                                      0b0000_1111_1111_1000, n, e, d, 0, 0, 0, 0, 0, 0, 0, 0)

    def close(self) -> None:
        if self.m is not None:
            self.m.close()


def fly_plan(fl: Flight, plan: FlightPlan, mode: int, params: dict[str, float] | None = None) -> dict:
    """Fly one run (``params``: extra parameters set before take-off); returns the sim times
    of its phases (s)."""
    MAV = fl.MAV
    if not fl.set_param("XC_RFC_MODE", mode) or not fl.set_param("WPNAV_SPEED", plan.leg_speed_m_s * 100.0):
        raise RuntimeError("parameters not accepted")
    for name, value in (params or {}).items():
        if not fl.set_param(name, value):
            raise RuntimeError(f"parameter {name} not accepted")
    fl.set_mode("GUIDED")
    if not fl.wait(lambda: fl.healthy and fl.pos is not None, 60.0):
        raise RuntimeError("navigation never healthy")
    while fl.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1) != 0:
        fl.wait_sim(fl.sim_s + 1.0)
    z0 = fl.pos[2]
    r = fl.command(MAV.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, plan.alt_m)
    if r not in (0, 5):  # ACCEPTED or IN_PROGRESS
        raise RuntimeError(f"take-off refused ({r})")
    if not fl.wait(lambda: fl.pos[2] < z0 - (plan.alt_m - 0.3), 60.0):
        raise RuntimeError("take-off height never reached")
    t_to = fl.sim_s + 2.0
    fl.wait_sim(t_to)
    anchor = fl.pos
    fl.wait_sim(plan.t_leg_s)
    far = (anchor[0] + plan.leg_m, anchor[1], anchor[2])
    fl.goto(*far)
    fl.wait(lambda: math.dist(fl.pos, far) < 2.0, plan.leg_m / plan.leg_speed_m_s + 25.0)
    fl.wait_sim(fl.sim_s + 3.0)
    fl.goto(*anchor)
    fl.wait(lambda: math.dist(fl.pos, anchor) < 2.0, plan.leg_m / plan.leg_speed_m_s + 25.0)
    fl.wait_sim(fl.sim_s + 3.0)
    t_land = fl.sim_s
    fl.set_mode("LAND")
    fl.wait_sim(t_land + 3.0)
    return {"t_takeoff_done_s": t_to, "t_land_start_s": t_land}


def run_one(sc: Scenario, mode: int, plan: FlightPlan, out_dir: str, seed: int, wall_timeout_s: float,
            params: dict[str, float] | None = None) -> dict:
    """One run on its own instance (``params``: extra vehicle parameters); the metrics, or an
    error."""
    from autopilot.harness.launch import VehicleConfig, VehicleProcess, free_instances
    from sitl.truthlog import load_truth

    run_dir = os.path.join(out_dir, "runs", f"{sc.name}-m{mode}")
    os.makedirs(run_dir, exist_ok=True)
    scen = os.path.join(run_dir, "scenario.toml")
    with open(scen, "w") as f:
        f.write(scenario_toml(sc, plan))
    (inst,) = free_instances(1)
    log_dir = os.path.join(run_dir, "logs")
    v = VehicleProcess(VehicleConfig(instance=inst, speedup=0.0, seed=seed, scenario=scen, log_dir=log_dir,
                                     state_dir=os.path.join(run_dir, "state")))
    v.start()
    fl = None
    res: dict = {"scenario": sc.name, "mode": mode}
    try:
        fl = Flight(v.tcp_port, wall_timeout_s)
        phases = fly_plan(fl, plan, mode, params)
        res.update(phases)
        res["params"] = dict(params or {})
    except (RuntimeError, TimeoutError, OSError) as exc:
        res["error"] = str(exc)
        phases = None
    finally:
        texts = fl.texts if fl is not None else []
        if fl is not None:
            fl.close()
        v.stop()
    res["statustexts"] = [(round(t, 2), x) for t, x in texts if x.startswith("RFC")]
    res["excitations"] = sum(x.startswith("RFC: excite ") for _, x in texts)
    det = next((t for t, x in texts if x.startswith("RFC: fault detected") and t >= plan.t_fault_s), None)
    res["swaps"] = sum("swapped in" in x for _, x in texts)
    res["rejections"] = sum("rejected" in x for _, x in texts if x.startswith("RFC"))
    path = v.truth_path()
    if path is None:
        res.setdefault("error", "no truth log")
        return res
    _, truth = load_truth(path)
    t_to = phases["t_takeoff_done_s"] if phases else plan.t_fault_s
    t_land = phases["t_land_start_s"] if phases else float(truth["t_s"][-1])
    res.update(flight_metrics(truth, plan, t_to, t_land, det))
    if not phases:
        res["survived"] = False
    res["truth_path"] = path
    est = [p for p in os.listdir(log_dir) if p.endswith("_estimates.csv")] if os.path.isdir(log_dir) else []
    res["estimates_csv"] = os.path.join(log_dir, est[0]) if est else None
    return res


def tlog_texts(path: str) -> list[tuple[float, str]]:
    """(sim time of the newest stamped message, text) of every STATUSTEXT in a .tlog."""
    from pymavlink import mavutil

    m = mavutil.mavlink_connection(path)
    t, out = 0.0, []
    while True:
        msg = m.recv_match(blocking=False)
        if msg is None:
            break
        if hasattr(msg, "time_boot_ms"):
            t = max(t, msg.time_boot_ms * 1e-3)
        if msg.get_type() == "STATUSTEXT":
            out.append((t, msg.text))
    m.close()
    return out


def rerun_from_logs(out_dir: str, plan: FlightPlan) -> list[dict]:
    """The results recomputed from ``out_dir/runs/<scenario>-m<mode>/`` (truth log and the
    TCP .tlog): phases from the vehicle's STATUSTEXTs ("Takeoff complete" + 2 s, "Mode LAND")."""
    import glob

    from sitl.truthlog import load_truth

    results = []
    for run in sorted(glob.glob(os.path.join(out_dir, "runs", "*-m[0-9]"))):
        name, _, mode = os.path.basename(run).rpartition("-m")
        truths = sorted(glob.glob(os.path.join(run, "logs", "*.truth")))
        tlogs = sorted(glob.glob(os.path.join(run, "logs", "*_tcp*.tlog")))
        res: dict = {"scenario": name, "mode": int(mode)}
        if not truths or not tlogs:
            res["error"] = "no logs"
            results.append(res)
            continue
        texts = tlog_texts(tlogs[-1])
        t_to = next((t + 2.0 for t, x in texts if x.startswith("Takeoff complete")), None)
        t_land = next((t for t, x in texts if x == "Mode LAND"), None)
        _, truth = load_truth(truths[-1])
        det = next((t for t, x in texts if x.startswith("RFC: fault detected") and t >= plan.t_fault_s), None)
        res["statustexts"] = [(round(t, 2), x) for t, x in texts if x.startswith("RFC")]
        res["swaps"] = sum("swapped in" in x for _, x in texts)
        res["rejections"] = sum("rejected" in x for _, x in texts if x.startswith("RFC"))
        res["excitations"] = sum(x.startswith("RFC: excite ") for _, x in texts)
        if t_to is None or t_land is None:
            res["error"] = "flight incomplete"
            t_to = t_to or plan.t_fault_s
            t_land = t_land or float(truth["t_s"][-1])
        res.update({"t_takeoff_done_s": t_to, "t_land_start_s": t_land})
        res.update(flight_metrics(truth, plan, t_to, t_land, det))
        if "error" in res:
            res["survived"] = False
        res["truth_path"] = truths[-1]
        est = glob.glob(os.path.join(run, "logs", "*_estimates.csv"))
        res["estimates_csv"] = est[0] if est else None
        results.append(res)
    return results


def write_outputs(out_dir: str, plan: FlightPlan, seed: int, results: list[dict], search: dict) -> str:
    summary = {"plan": plan.__dict__, "seed": seed, "results": results, "search": search}
    with open(os.path.join(out_dir, "faults.json"), "w") as f:
        json.dump(summary, f, indent=1, default=str)
    md = markdown_table(results)
    with open(os.path.join(out_dir, "faults.md"), "w") as f:
        f.write(md + "\n")
    for name in dict.fromkeys(r["scenario"] for r in results):
        try:
            plot_scenario(name, [r for r in results if r["scenario"] == name], plan,
                          os.path.join(out_dir, f"{name}.png"))
        except (OSError, ValueError, KeyError) as exc:
            print(f"plot {name}: {exc}", file=sys.stderr)
    return md


def _read_estimates(path: str | None) -> dict[str, list[tuple[float, float]]]:
    out: dict[str, list[tuple[float, float]]] = {k: [] for k in KEY_ESTIMATES}
    if not path or not os.path.exists(path):
        return out
    with open(path, newline="") as f:
        for row in csv.DictReader(f):
            for k in KEY_ESTIMATES:
                try:
                    v = float(row.get(k, "nan"))
                    t = float(row["t_applied_s"])
                except (TypeError, ValueError, KeyError):
                    continue
                if math.isfinite(v):
                    out[k].append((t, v))
    return out


def plot_scenario(name: str, runs: list[dict], plan: FlightPlan, out_png: str) -> None:
    """Position error and key estimates over time, each mode on the same axes."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from autopilot.identification.reference import reference_derivatives
    from autopilot.reconfig.campaign import distance_to_path, path_segments
    from sitl.truthlog import load_truth

    ref = reference_derivatives("physical", 0.0)
    fig, axes = plt.subplots(1 + len(KEY_ESTIMATES) // 2, 1, figsize=(9, 10), sharex=True)
    for r in runs:
        if not r.get("truth_path"):
            continue
        _, tr = load_truth(r["truth_path"])
        t = tr["t_s"]
        pos = np.column_stack([tr["x_n"], tr["y_e"], tr["z_d"]])
        i0 = int(np.searchsorted(t, r.get("t_takeoff_done_s", plan.t_fault_s)))
        err = distance_to_path(pos, path_segments(pos[min(i0, len(pos) - 1)], plan))
        sel = t >= r.get("t_takeoff_done_s", 0.0)
        label = f"mode {r['mode']} ({'fixed' if r['mode'] == 0 else 'reconfigurable'})"
        line = axes[0].plot(t[sel], err[sel], label=label)[0]
        texts = r.get("statustexts") or []
        for ts, x in texts:  # redesigns swapped in: dashed verticals in the run's colour
            if "swapped in" in x and "redesign" in x:
                axes[0].axvline(ts, color=line.get_color(), lw=0.7, ls="--")
        est = _read_estimates(r.get("estimates_csv"))
        for j, k in enumerate(KEY_ESTIMATES):
            ax = axes[1 + j // 2]
            if est[k] and ref.get(k):
                tt, vv = zip(*est[k])
                ax.plot(tt, np.array(vv) / ref[k], ls="-" if r["mode"] == 0 else "--", label=f"{k} m{r['mode']}")
            # the excitation's instrumental-variable estimates ("RFC: A_lon 0.20x +-0.01 ok")
            iv = [(ts, float(x.split()[2][:-1])) for ts, x in texts
                  if x.startswith(f"RFC: {k} ") and x.split()[2].endswith("x")]
            if iv:
                ax.plot(*zip(*iv), "o", ms=5, label=f"{k} IV m{r['mode']}")
    axes[0].axvline(plan.t_fault_s, color="k", lw=0.8)
    axes[0].axhline(plan.tube_m, color="r", lw=0.8, ls=":")
    axes[0].set_ylabel("position error (m)")
    axes[0].set_title(name)
    axes[0].legend(fontsize=8)
    for ax in axes[1:]:
        ax.axvline(plan.t_fault_s, color="k", lw=0.8)
        ax.legend(fontsize=7, ncol=2)
        ax.set_ylim(-1.0, 3.0)
        ax.set_ylabel("estimate / hover nominal")
    axes[-1].set_xlabel("sim time (s)")
    fig.tight_layout()
    fig.savefig(out_png, dpi=80)
    plt.close(fig)


def markdown_table(results: list[dict]) -> str:
    cols = ("survived", "max_pos_error_m", "rms_pos_error_m", "rms_att_error_deg", "t_recover_s", "t_detect_s",
            "swaps", "rejections", "excitations")
    lines = ["| scenario | mode | " + " | ".join(cols) + " |", "|---|---|" + "---|" * len(cols)]
    for r in results:
        vals = [("error: " + r["error"][:40]) if c == "survived" and "error" in r else r.get(c) for c in cols]
        cells = " | ".join("" if v is None else str(v) for v in vals)
        lines.append(f"| {r['scenario']} | {r['mode']} | {cells} |")
    return "\n".join(lines)


def parse_sets(items: list[str]) -> dict[str, float]:
    """``NAME=VALUE`` strings -> {NAME: float}; ValueError on a malformed one."""
    out = {}
    for it in items:
        name, sep, val = it.partition("=")
        if not sep or not name.strip():
            raise ValueError(f"--set takes NAME=VALUE, not {it!r}")
        try:
            out[name.strip().upper()] = float(val)
        except ValueError:
            raise ValueError(f"--set {it!r}: the value is not a number") from None
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="xcell-faults", description=__doc__.splitlines()[0])
    ap.add_argument("--out", default="var/faults", help="output directory")
    ap.add_argument("--only", default="", help="comma-separated scenario names (default: all)")
    ap.add_argument("--no-turbulence", action="store_true", help="skip the light-turbulence variants")
    ap.add_argument("--mode", type=int, default=1, choices=(1,), help="the reconfigurable mode flown against 0")
    ap.add_argument("--modes", default="", help="fly only these modes (comma separated; default 0 and --mode)")
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--jobs", type=int, default=1, help="runs in parallel (each is a SITL + autopilot pair)")
    ap.add_argument("--search", default="", help="fault family for the smallest-fault search "
                    "(lon_loe, lat_loe, lon_bias, engine, tail)")
    ap.add_argument("--search-steps", type=int, default=4)
    ap.add_argument("--wall-timeout", type=float, default=900.0, help="wall seconds per run")
    ap.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                    help="a vehicle parameter for every run (repeatable)")
    ap.add_argument("--set-rfc", action="append", default=[], metavar="NAME=VALUE",
                    help="a vehicle parameter for the reconfigurable-mode runs only (repeatable), "
                    "e.g. XC_RFC_EXCITE=2 XC_RFC_EXC_PER=10")
    ap.add_argument("--from-runs", action="store_true",
                    help="fly nothing: recompute the outputs from the runs already in --out")
    args = ap.parse_args(argv)
    plan = FlightPlan()
    if args.from_runs:
        print(write_outputs(args.out, plan, args.seed, rerun_from_logs(args.out, plan), {}))
        return 0
    scs = scenarios(turbulence=not args.no_turbulence)
    if args.only:
        want = set(args.only.split(","))
        unknown = want - {s.name for s in scs}
        if unknown:
            print(f"xcell-faults: unknown scenarios {sorted(unknown)}", file=sys.stderr)
            return 2
        scs = [s for s in scs if s.name in want]
    if args.jobs < 1 or args.search_steps < 1:
        print("xcell-faults: --jobs and --search-steps must be >= 1", file=sys.stderr)
        return 2
    os.makedirs(args.out, exist_ok=True)
    try:
        modes = tuple(int(x) for x in args.modes.split(",")) if args.modes else (0, args.mode)
    except ValueError:
        print("xcell-faults: --modes takes integers", file=sys.stderr)
        return 2
    try:
        common = parse_sets(args.set)
        rfc = {**common, **parse_sets(args.set_rfc)}
    except ValueError as exc:
        print(f"xcell-faults: {exc}", file=sys.stderr)
        return 2
    jobs = [(s, m) for s in scs for m in modes]
    with ThreadPoolExecutor(max_workers=args.jobs) as ex:
        results = list(ex.map(lambda j: run_one(j[0], j[1], plan, args.out, args.seed, args.wall_timeout,
                                                rfc if j[1] != 0 else common), jobs))
    search = []
    if args.search:
        try:
            scaled(args.search, 0.5)
        except ValueError as exc:
            print(f"xcell-faults: {exc}", file=sys.stderr)
            return 2
        lo, hi = 0.0, 1.0
        for _ in range(args.search_steps):
            mid = 0.5 * (lo + hi)
            r = run_one(scaled(args.search, mid), 0, replace(plan), args.out, args.seed, args.wall_timeout)
            search.append({"severity": mid, **{k: r.get(k) for k in ("survived", "max_pos_error_m", "error")}})
            lo, hi = (mid, hi) if r.get("survived") else (lo, mid)
        search.append({"smallest_failing_severity_bound": hi, "largest_surviving": lo})
    print(write_outputs(args.out, plan, args.seed, results, {args.search: search} if args.search else {}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
