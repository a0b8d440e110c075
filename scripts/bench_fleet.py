"""Fleet benchmarks (printed, not timed tests): the whole system - N SITL + autopilot pairs and
the ground station as their fleet clock - flown by ``xcell-fleet``.

(a) ``--speedup 0`` (lockstep, as fast as the machine allows): sim/wall ratio of one fleet
    mission (default: the source's four-step mission, 3 vehicles, Zenoh), overall and for the
    flight itself (first tick of take-off to the end; process start-up excluded);
(b) ``--speedup 1``: the largest fleet that holds real time - fleets of 1, 2, 3, ... vehicles fly
    a short mission; a fleet holds real time when its sim/wall ratio over the flight is >= 0.97
    (the fleet clock makes the slowest vehicle pace all of them). Stops at the first size that
    does not hold.

    .venv/bin/python scripts/bench_fleet.py                 # (a) and (b), takes minutes
    .venv/bin/python scripts/bench_fleet.py --smoke         # 1 vehicle, short mission, both parts once
    .venv/bin/python scripts/bench_fleet.py --part a --count 3 --transport udp

Needs a quiet machine for meaningful numbers (run it once). Prints the machine, the inputs
and every ratio measured, then one JSON line.
"""

from __future__ import annotations

import argparse
import json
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
formation = "line"
leader = [0.0, 0.0, 8.0]
heading_deg = 0.0

[[step]]
formation = "circle"
leader = [30.0, 0.0, 8.0]
leader_speed = 3.0
heading_deg = 0.0
"""


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def fly(mission: Path, count: int, transport: str, speedup: float, work: Path) -> dict:
    """One xcell-fleet run; returns its summary plus the flight's sim/wall ratio."""
    t0 = time.monotonic()
    proc = subprocess.run([sys.executable, "-m", "groundstation.cli.fleet", "--count", str(count), "--mission",
                           str(mission), "--transport", transport, "--speedup", f"{speedup:g}", "--base-instance",
                           "auto", "--zenoh-listen", f"tcp/127.0.0.1:{_port()}", "--log-dir", str(work / "logs"),
                           "--report", str(work / "report"), "--quiet"], cwd=ROOT, capture_output=True, text=True)
    total_wall = time.monotonic() - t0
    summary_path = work / "report" / "summary.json"
    if not summary_path.exists():
        raise RuntimeError(f"xcell-fleet failed ({proc.returncode}):\n{proc.stdout[-2000:]}\n{proc.stderr[-2000:]}")
    summary = json.loads(summary_path.read_text())
    log = json.loads((work / "report" / "fleet_log.json").read_text())
    t, w = log["t_s"], log["wall_t_s"]
    k0 = next((i for i, p in enumerate(log["phase"]) if p != "connect"), 0)
    flight_ratio = (t[-1] - t[k0]) / max(1e-9, w[-1] - w[k0]) if len(t) > k0 + 1 else float("nan")
    if summary["result"] != "completed":  # say why (e.g. a vehicle that could not bind its ports)
        for f in sorted((work / "logs").glob("vehicle-*.stderr")):
            print(f"  {f.name}: ...{f.read_text(errors='replace')[-600:]}", file=sys.stderr)
        for lost in summary["vehicles_lost"]:
            print(f"  lost: {lost}", file=sys.stderr)
    return {"count": count, "transport": transport, "speedup": speedup, "result": summary["result"],
            "sim_s": summary["sim_s"], "loop_wall_s": summary["wall_s"], "process_wall_s": round(total_wall, 2),
            "ratio_overall": round(summary["sim_s"] / total_wall, 3), "ratio_flight": round(flight_ratio, 3),
            "min_separation_m": summary["min_separation_m"]}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--part", choices=("a", "b", "both"), default="both")
    ap.add_argument("--mission", default=str(ROOT / "groundstation" / "missions" / "source_four_step.toml"))
    ap.add_argument("--count", type=int, default=3, help="(a) fleet size")
    ap.add_argument("--transport", choices=("udp", "zenoh"), default="zenoh")
    ap.add_argument("--max-count", type=int, default=8, help="(b) largest fleet tried")
    ap.add_argument("--smoke", action="store_true", help="1 vehicle, the short mission, both parts once")
    args = ap.parse_args()
    info = machine_info()
    print(f"machine: {info['cpu_model']}, {info['cores_usable']} usable cores, {info['python']}, "
          f"load {info['loadavg_start']}, {info['date_utc']}")
    out: dict = {"machine": info, "a": None, "b": []}
    with tempfile.TemporaryDirectory(prefix="bench-fleet-") as tmp:
        tmp = Path(tmp)
        short = tmp / "short.toml"
        short.write_text(SHORT)
        if args.part in ("a", "both"):
            mission = short if args.smoke else Path(args.mission)
            count = 1 if args.smoke else args.count
            r = fly(mission, count, args.transport, 0.0, tmp / "a")
            out["a"] = r
            print(f"(a) {count} vehicles, {mission.name}, {args.transport}, --speedup 0: {r['result']}, "
                  f"sim {r['sim_s']:.1f} s in {r['process_wall_s']:.1f} s wall: {r['ratio_overall']:.2f}x real time "
                  f"overall, {r['ratio_flight']:.2f}x during the flight (min separation {r['min_separation_m']} m)")
        if args.part in ("b", "both"):
            largest = 0
            for n in range(1, (1 if args.smoke else args.max_count) + 1):
                r = fly(short, n, args.transport, 1.0, tmp / f"b{n}")
                holds = r["result"] == "completed" and r["ratio_flight"] >= 0.97
                r["holds_real_time"] = holds
                out["b"].append(r)
                print(f"(b) {n} vehicles at --speedup 1: sim/wall during the flight {r['ratio_flight']:.3f} -> "
                      f"{'holds' if holds else 'does NOT hold'} real time ({r['result']})")
                if not holds:
                    break
                largest = n
            out["largest_real_time_fleet"] = largest
            print(f"(b) largest fleet that holds real time: {largest} vehicles ({args.transport})")
    out["loadavg_end"] = loadavg()
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
