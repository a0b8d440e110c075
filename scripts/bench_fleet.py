"""Fleet benchmarks (printed, not timed tests): the whole system - N SITL + autopilot pairs and
the ground station as their fleet clock - flown by ``xcell-fleet``.

(a) ``--speedup 0`` (lockstep, as fast as the machine allows): sim/wall ratio of one fleet
    mission (default: the source's four-step mission, 3 vehicles, Zenoh), overall (process
    start-up included) and for the flight itself (first tick of take-off to the end);
(b) ``--speedup 1``: the largest fleet that holds real time. Fleets of N = --min-n .. --max-n
    vehicles fly a short mission (a circle that moves 30 m), its mission phase cut after
    --seconds of sim time (then they land). Per N it prints the flight's sim/wall ratio and the
    pacing: how far the fleet clock fell behind the wall clock (ground-station ticks:
    ``lag_end_s`` at the end of the flight, ``lag_max_s``) and the SITLs' pacing lateness
    (p50/p99/max of each paced step, worst vehicle; ``reanchors``: stalls longer than 0.25 s
    after which a SITL restarts its schedule). A fleet holds real time when it flew the whole
    run without losing a vehicle and its flight sim/wall ratio is >= 0.97 (the fleet clock
    makes the slowest vehicle pace all of them). Stops at the first N that does not hold.

Bounded run time: every run is cut after ``--seconds`` of mission (sim) and killed after
``--run-timeout`` wall seconds; (b) tries at most max-n - min-n + 1 sizes. The bound is printed
before the first run.

    .venv/bin/python scripts/bench_fleet.py                          # (a) and (b) up to 8 vehicles
    .venv/bin/python scripts/bench_fleet.py --part b --min-n 2 --max-n 2 --seconds 5   # smoke
    .venv/bin/python scripts/bench_fleet.py --part a --count 3 --transport udp

Needs a quiet machine for meaningful numbers (run it once). Prints the machine, the inputs
and every ratio measured, then one JSON line.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from benchlib import loadavg, machine_info  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
SHORT = """
[mission]
name = "bench short"

[[step]]
formation = "circle"
leader = [0.0, 0.0, 8.0]
heading_deg = 0.0

[[step]]
formation = "circle"
leader = [30.0, 0.0, 8.0]
leader_speed = 3.0
heading_deg = 0.0
"""
#: results of a run that flew as asked: completed, or cut by --seconds
FLOWN = ("completed", "timeout in mission")
#: wall seconds for start-up, connect, take-off and landing of one run, beyond the mission
RUN_OVERHEAD_S = 120.0


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def sitl_pacing(log_dir: Path) -> dict:
    """The worst SITL pacing over the fleet, from each SITL's one-line JSON summary (its stdout,
    in ``vehicle-N.stdout``): lateness p50/p99/max (ms), re-anchors (sum), vehicles read."""
    worst = {"p50_ms": 0.0, "p99_ms": 0.0, "max_ms": 0.0, "reanchors": 0, "vehicles": 0}
    for f in sorted(log_dir.glob("vehicle-*.stdout")):
        for line in f.read_text(errors="replace").splitlines():
            line = line.strip()
            if not (line.startswith("{") and '"pacing"' in line):
                continue
            try:
                pacing = json.loads(line).get("pacing") or {}
            except ValueError:
                continue
            if not pacing.get("n"):
                continue
            worst["vehicles"] += 1
            for k in ("p50_ms", "p99_ms", "max_ms"):
                worst[k] = round(max(worst[k], float(pacing.get(k, 0.0))), 2)
            worst["reanchors"] += int(pacing.get("reanchors", 0))
    return worst


def fleet_lag(log: dict, speedup: float) -> tuple[float, float, float]:
    """(flight sim/wall ratio, lag at the end, largest lag) of the fleet clock behind the wall
    clock over the flight (first tick after ``connect`` to the last), from ``fleet_log.json``."""
    t, w = log["t_s"], log["wall_t_s"]
    k0 = next((i for i, p in enumerate(log["phase"]) if p != "connect"), 0)
    if len(t) <= k0 + 1:
        return math.nan, math.nan, math.nan
    ratio = (t[-1] - t[k0]) / max(1e-9, w[-1] - w[k0])
    if speedup <= 0:
        return ratio, math.nan, math.nan
    lags = [(w[i] - w[k0]) - (t[i] - t[k0]) / speedup for i in range(k0, len(t))]
    return ratio, lags[-1], max(lags)


def fly(mission: Path, count: int, transport: str, speedup: float, work: Path, seconds: float | None,
        run_timeout_s: float) -> dict:
    """One xcell-fleet run; returns its summary figures plus the flight's sim/wall ratio and pacing."""
    argv = [sys.executable, "-m", "groundstation.cli.fleet", "--count", str(count), "--mission", str(mission),
            "--transport", transport, "--speedup", f"{speedup:g}", "--base-instance", "auto", "--zenoh-listen",
            f"tcp/127.0.0.1:{_port()}", "--log-dir", str(work / "logs"), "--report", str(work / "report"), "--quiet"]
    if seconds is not None:
        argv += ["--max-mission-s", f"{seconds:g}"]
    t0 = time.monotonic()
    try:
        proc = subprocess.run(argv, cwd=ROOT, capture_output=True, text=True, timeout=run_timeout_s)
        rc, tail = proc.returncode, proc.stdout[-2000:] + proc.stderr[-2000:]
    except subprocess.TimeoutExpired as exc:  # xcell-fleet is killed; its vehicles die with it
        rc, tail = None, f"killed after {run_timeout_s:g} s wall: {exc}"
    total_wall = time.monotonic() - t0
    base = {"count": count, "transport": transport, "speedup": speedup, "process_wall_s": round(total_wall, 2)}
    summary_path = work / "report" / "summary.json"
    if rc is None or not summary_path.exists():
        print(f"  xcell-fleet failed ({rc}):\n{tail}", file=sys.stderr)
        return {**base, "result": "failed" if rc is not None else "run timeout", "vehicles_lost": [],
                "ratio_overall": math.nan, "ratio_flight": math.nan, "lag_end_s": math.nan, "lag_max_s": math.nan,
                "sim_s": math.nan, "pacing": sitl_pacing(work / "logs"), "min_separation_m": None}
    summary = json.loads(summary_path.read_text())
    log = json.loads((work / "report" / "fleet_log.json").read_text())
    ratio, lag_end, lag_max = fleet_lag(log, speedup)
    if summary["result"] not in FLOWN or summary["vehicles_lost"]:  # say why (e.g. a port taken)
        for f in sorted((work / "logs").glob("vehicle-*.stderr")):
            print(f"  {f.name}: ...{f.read_text(errors='replace')[-600:]}", file=sys.stderr)
        for lost in summary["vehicles_lost"]:
            print(f"  lost: {lost}", file=sys.stderr)
    return {**base, "result": summary["result"], "vehicles_lost": [e["sysid"] for e in summary["vehicles_lost"]],
            "sim_s": summary["sim_s"], "loop_wall_s": summary["wall_s"],
            "ratio_overall": round(summary["sim_s"] / total_wall, 3), "ratio_flight": round(ratio, 3),
            "lag_end_s": round(lag_end, 3), "lag_max_s": round(lag_max, 3), "pacing": sitl_pacing(work / "logs"),
            "min_separation_m": summary["min_separation_m"]}


def _no_nan(obj):
    """``obj`` with NaN floats as None (strict JSON)."""
    if isinstance(obj, dict):
        return {k: _no_nan(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_no_nan(v) for v in obj]
    return None if isinstance(obj, float) and math.isnan(obj) else obj


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--part", choices=("a", "b", "both"), default="both")
    ap.add_argument("--mission", default=str(ROOT / "groundstation" / "missions" / "source_four_step.toml"),
                    help="(a) mission")
    ap.add_argument("--count", type=int, default=3, help="(a) fleet size")
    ap.add_argument("--transport", choices=("udp", "zenoh"), default="zenoh")
    ap.add_argument("--min-n", type=int, default=1, help="(b) smallest fleet tried")
    ap.add_argument("--max-n", "--max-count", dest="max_n", type=int, default=8, help="(b) largest fleet tried")
    ap.add_argument("--seconds", type=float, default=None,
                    help="sim s of mission per run before it is cut (then the fleet lands); default: (a) the whole "
                         "mission, (b) 40")
    ap.add_argument("--run-timeout", type=float, default=None,
                    help="wall s before one run is killed (default: 3 x (seconds + 120) / max(speedup, 1/3))")
    ap.add_argument("--smoke", action="store_true", help="= --part b --min-n 1 --max-n 1 --seconds 5")
    args = ap.parse_args(argv)
    if args.smoke:
        args.part, args.min_n, args.max_n, args.seconds = "b", 1, 1, 5.0
    if not (1 <= args.min_n <= args.max_n <= 64) or args.count < 1:
        ap.error("need 1 <= --min-n <= --max-n <= 64 and --count >= 1")
    if args.seconds is not None and not args.seconds > 0:
        ap.error("--seconds must be > 0")
    sec_b = args.seconds if args.seconds is not None else 40.0
    timeout_a = args.run_timeout or 3.0 * ((args.seconds or 600.0) + RUN_OVERHEAD_S)
    timeout_b = args.run_timeout or 3.0 * (sec_b + RUN_OVERHEAD_S)
    info = machine_info()
    print(f"machine: {info['cpu_model']}, {info['cores_usable']} usable cores, {info['python']}, "
          f"load {info['loadavg_start']}, {info['date_utc']}")
    bound = (timeout_a if args.part in ("a", "both") else 0.0) + \
        ((args.max_n - args.min_n + 1) * timeout_b if args.part in ("b", "both") else 0.0)
    parts = []
    if args.part in ("a", "both"):
        parts.append(f"(a) {args.count} vehicles, {Path(args.mission).name}, "
                     f"{f'{args.seconds:g} s of mission' if args.seconds else 'the whole mission'}")
    if args.part in ("b", "both"):
        parts.append(f"(b) N = {args.min_n}..{args.max_n}, {sec_b:g} s of mission each")
    print(f"inputs: transport {args.transport}; {'; '.join(parts)}; at most {bound / 60:.0f} min wall", flush=True)
    out: dict = {"machine": info, "a": None, "b": []}
    with tempfile.TemporaryDirectory(prefix="bench-fleet-") as tmp:
        tmp = Path(tmp)
        short = tmp / "short.toml"
        short.write_text(SHORT)
        if args.part in ("a", "both"):
            mission = Path(args.mission)
            r = fly(mission, args.count, args.transport, 0.0, tmp / "a", args.seconds, timeout_a)
            out["a"] = r
            cut = " (cut by --seconds)" if r["result"] == "timeout in mission" and args.seconds else ""
            print(f"(a) {args.count} vehicles, {mission.name}, {args.transport}, --speedup 0: {r['result']}{cut}, "
                  f"sim {r['sim_s']:.1f} s in {r['process_wall_s']:.1f} s wall: {r['ratio_overall']:.2f}x real time "
                  f"overall, {r['ratio_flight']:.2f}x during the flight (min separation {r['min_separation_m']} m)",
                  flush=True)
        if args.part in ("b", "both"):
            largest = 0
            for n in range(args.min_n, args.max_n + 1):
                r = fly(short, n, args.transport, 1.0, tmp / f"b{n}", sec_b, timeout_b)
                holds = r["result"] in FLOWN and not r["vehicles_lost"] and r["ratio_flight"] >= 0.97
                r["holds_real_time"] = holds
                out["b"].append(r)
                p = r["pacing"]
                print(f"(b) {n} vehicles at --speedup 1: sim/wall during the flight {r['ratio_flight']:.3f}, "
                      f"fleet clock behind the wall clock {r['lag_end_s']:.2f} s at the end "
                      f"(max {r['lag_max_s']:.2f} s), "
                      f"SITL lateness p50/p99/max {p['p50_ms']:.1f}/{p['p99_ms']:.1f}/{p['max_ms']:.1f} ms "
                      f"({p['reanchors']} re-anchors, {p['vehicles']} SITLs) -> "
                      f"{'holds' if holds else 'does NOT hold'} real time ({r['result']})", flush=True)
                if not holds:
                    break
                largest = n
            out["largest_real_time_fleet"] = largest
            print(f"(b) largest fleet that holds real time: {largest} vehicles ({args.transport}; tried N = "
                  f"{args.min_n}..{n}{', stopped at the first that did not hold' if n < args.max_n else ''})")
    out["loadavg_end"] = loadavg()
    print(json.dumps(_no_nan(out)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
