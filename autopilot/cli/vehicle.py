"""``xcell-vehicle``: one SITL and its autopilot together (as ArduPilot's sim_vehicle.py does).

    xcell-vehicle --instance N [--speedup S] [--seed K] [--scenario FILE] [--free-run]
                  [--mavlink URL ...] [--state-dir DIR] [--log-dir DIR] [--duration T]
                  [--autopilot-arg=ARG ...] [--sitl-arg=ARG ...]
                  [--zenoh-connect EP ...] [--zenoh-listen EP ...] [--zenoh-mode M]
                  [--fleet-sync HZ] [--fleet-timeout S] [--fleet-origin LAT,LON,ALT]
                  [--log-max-mb MB] [--log-max-files N] [--truth-log-hz HZ | --truth-log-full]

Starts ``xcell-sitl`` and ``xcell-autopilot`` for instance N, forwards the scenario, seed and
speed-up to the SITL, and stops both on Ctrl-C, SIGTERM or when either exits, leaving no
process behind. Exit status: that of the first child to fail, else 0.

``--autopilot-arg=ARG`` / ``--sitl-arg=ARG`` (repeatable; write them with ``=`` when ARG starts
with ``-``) pass ARG on to xcell-autopilot / xcell-sitl unchanged, in order. The Zenoh and
fleet-clock options are taken directly as well (checked here, passed to the autopilot).
The log caps (``--log-max-mb``, ``--log-max-files``; see ``sitl.logcap``) go to both, the
truth-log rate (default 50 Hz, ``--truth-log-full`` every physics step) to the SITL.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import time

from autopilot.cli.autopilot import add_fleet_arguments, fleet_settings
from sitl.logcap import add_cap_arguments, check_cap_arguments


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
    ap.add_argument("--autopilot-arg", action="append", default=[], metavar="ARG",
                    help="argument passed to xcell-autopilot (repeatable; --autopilot-arg=--flag)")
    ap.add_argument("--sitl-arg", action="append", default=[], metavar="ARG",
                    help="argument passed to xcell-sitl (repeatable; --sitl-arg=--flag)")
    add_fleet_arguments(ap)
    add_cap_arguments(ap)
    ap.add_argument("--truth-log-hz", type=float, help="SITL truth log rate, Hz (default 50)")
    ap.add_argument("--truth-log-full", action="store_true", help="SITL truth log at every physics step")
    return ap


def fleet_passthrough(args) -> list[str]:
    """The Zenoh and fleet-clock options given to xcell-vehicle, as xcell-autopilot arguments."""
    out: list[str] = []
    for ep in args.zenoh_connect:
        out += ["--zenoh-connect", ep]
    for ep in args.zenoh_listen:
        out += ["--zenoh-listen", ep]
    for flag, value in (("--zenoh-mode", args.zenoh_mode), ("--fleet-sync", args.fleet_sync),
                        ("--fleet-timeout", args.fleet_timeout),
                        ("--fleet-origin", args.fleet_origin)):
        if value is not None:
            out += [flag, value if isinstance(value, str) else f"{value:g}"]
    return out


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
    caps = ["--log-max-mb", f"{args.log_max_mb:g}", "--log-max-files", str(args.log_max_files)]
    sitl += caps
    if args.truth_log_hz is not None:
        sitl += ["--truth-log-hz", f"{args.truth_log_hz:g}"]
    if args.truth_log_full:
        sitl.append("--truth-log-full")
    sitl += args.sitl_arg
    ap = [py, "-m", "autopilot.cli.autopilot", "--instance", str(args.instance),
          "--state-dir", args.state_dir, "--log-dir", args.log_dir]
    for url in args.mavlink:
        ap += ["--mavlink", url]
    ap += caps + fleet_passthrough(args) + args.autopilot_arg
    return sitl, ap


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        fleet_settings(args)  # bad Zenoh / fleet options: exit 2 before anything starts
    except ValueError as exc:
        parser.error(str(exc))
    check_cap_arguments(parser, args)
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
