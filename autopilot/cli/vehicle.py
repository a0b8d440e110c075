"""``xcell-vehicle``: one SITL and its autopilot together (as ArduPilot's sim_vehicle.py does).

    xcell-vehicle --instance N [--speedup S] [--seed K] [--scenario FILE] [--free-run]
                  [--mavlink URL ...] [--state-dir DIR] [--log-dir DIR] [--duration T]

Starts ``xcell-sitl`` and ``xcell-autopilot`` for instance N, forwards the scenario, seed and
speed-up to the SITL, and stops both on Ctrl-C, SIGTERM or when either exits, leaving no
process behind. Exit status: that of the first child to fail, else 0.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import time


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="xcell-vehicle", description=__doc__.split("\n")[0])
    ap.add_argument("--instance", "-I", type=int, default=0)
    ap.add_argument("--speedup", type=float, default=1.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--scenario")
    ap.add_argument("--free-run", action="store_true")
    ap.add_argument("--home")
    ap.add_argument("--duration", type=float)
    ap.add_argument("--mavlink", action="append", default=[])
    ap.add_argument("--state-dir", default=os.path.join("var", "state"))
    ap.add_argument("--log-dir", default=os.path.join("var", "logs"))
    return ap


def child_commands(args) -> tuple[list[str], list[str]]:
    py = sys.executable
    sitl = [py, "-m", "sitl.cli.sitl", "--instance", str(args.instance), "--speedup",
            str(args.speedup), "--seed", str(args.seed), "--log-dir", args.log_dir]
    if args.scenario:
        sitl += ["--scenario", args.scenario]
    if args.free_run:
        sitl.append("--free-run")
    if args.home:
        sitl += ["--home", args.home]
    if args.duration is not None:
        sitl += ["--duration", str(args.duration)]
    ap = [py, "-m", "autopilot.cli.autopilot", "--instance", str(args.instance),
          "--state-dir", args.state_dir, "--log-dir", args.log_dir]
    for url in args.mavlink:
        ap += ["--mavlink", url]
    return sitl, ap


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    sitl_cmd, ap_cmd = child_commands(args)
    stop = {"now": False}

    def on_signal(*_):
        stop["now"] = True

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    children = [subprocess.Popen(sitl_cmd), None]
    time.sleep(0.3)
    children[1] = subprocess.Popen(ap_cmd)
    rc = 0
    try:
        while not stop["now"]:
            codes = [c.poll() for c in children]
            if any(code is not None for code in codes):
                rc = next(code for code in codes if code is not None)
                break
            time.sleep(0.1)
    finally:
        for c in reversed(children):
            if c.poll() is None:
                c.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + 5.0
        for c in children:
            try:
                c.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                c.kill()
                c.wait()
    return rc


if __name__ == "__main__":
    sys.exit(main())
