"""``xcell-vehicle``: one SITL and its autopilot together (as ArduPilot's sim_vehicle.py does).

    xcell-vehicle --instance N [--speedup S] [--seed K] [--scenario FILE] [--free-run]
                  [--mavlink URL ...] [--state-dir DIR] [--log-dir DIR] [--duration T]
                  [--autopilot-arg=ARG ...] [--sitl-arg=ARG ...]
                  [--zenoh-connect EP ...] [--zenoh-listen EP ...] [--zenoh-mode M]
                  [--fleet-sync HZ] [--fleet-timeout S] [--fleet-origin LAT,LON,ALT]
                  [--log-max-mb MB] [--log-max-files N] [--truth-log-hz HZ | --truth-log-full]
                  [--autopilot-restarts N] [--restart-backoff S]

Starts ``xcell-sitl`` and ``xcell-autopilot`` for instance N, forwards the scenario, seed and
speed-up to the SITL, and stops both on Ctrl-C, SIGTERM or when either exits, leaving no
process behind. Exit status: that of the first child to fail, else 0.

Crash recovery: an autopilot that dies (killed by a signal other than SIGTERM/SIGINT, or an
exit status other than 0 and 2) is started again, at most ``--autopilot-restarts`` times
(default 3; 0: never) with a back-off of ``--restart-backoff`` s (default 0.5) doubled at every
restart up to 8 s, back to the start value after 60 s of wall time without a crash. A
deliberate stop is not a crash: exit 0 (SIGTERM, SIGINT, the GCS), exit 2 (bad options: a
restart would fail the same way), or SIGTERM/SIGINT before its handler was installed; then
``xcell-vehicle`` stops as before. Each crash, restart and the final give-up is printed on
stderr (``[vehicle N] ...``) and appended to ``LOG_DIR/autopilot-N-restarts.log`` (one line
each: UTC time, event). The restarted autopilot finds its parameters, missions and signing key
in the state dir, and, in the air, the in-flight record (autopilot/recovery.py): it resumes
armed in LOITER. In lockstep the SITL holds sim time until the new autopilot answers.

``--autopilot-arg=ARG`` / ``--sitl-arg=ARG`` (repeatable; write them with ``=`` when ARG starts
with ``-``) pass ARG on to xcell-autopilot / xcell-sitl unchanged, in order. The Zenoh and
fleet-clock options are taken directly as well (checked here, passed to the autopilot).
The log caps (``--log-max-mb``, ``--log-max-files``; see ``sitl.logcap``) go to both, the
truth-log rate (default 50 Hz, ``--truth-log-full`` every physics step) to the SITL.
"""

from __future__ import annotations

import argparse
import datetime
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
    ap.add_argument("--autopilot-restarts", type=int, default=3, metavar="N",
                    help="restart an autopilot that crashes at most N times (default 3; 0: never)")
    ap.add_argument("--restart-backoff", type=float, default=0.5, metavar="S",
                    help="wall seconds before the first restart, doubled at each one up to 8 s (default 0.5)")
    return ap


#: the back-off never exceeds this (s), and returns to its start after this long without a crash
BACKOFF_MAX_S = 8.0
BACKOFF_RESET_S = 60.0


def is_crash(returncode: int) -> bool:
    """True when an autopilot exit status means it died (restart it); False for a deliberate
    stop: 0, 2 (bad options), or killed by SIGTERM / SIGINT."""
    return returncode not in (0, 2, -signal.SIGTERM, -signal.SIGINT)


def describe_exit(returncode: int) -> str:
    if returncode < 0:
        try:
            return f"killed by {signal.Signals(-returncode).name}"
        except ValueError:
            return f"killed by signal {-returncode}"
    return f"exit status {returncode}"


def backoff_s(base_s: float, restart_index: int) -> float:
    """Wait before restart number ``restart_index`` (0-based): base * 2^k, at most 8 s."""
    return min(BACKOFF_MAX_S, base_s * (2.0 ** restart_index))


class RestartLog:
    """The supervisor's report: stderr and ``LOG_DIR/autopilot-N-restarts.log``."""

    def __init__(self, log_dir: str, instance: int) -> None:
        self.instance = instance
        self.path = os.path.join(log_dir, f"autopilot-{instance}-restarts.log")

    def event(self, text: str) -> None:
        print(f"[vehicle {self.instance}] {text}", file=sys.stderr, flush=True)
        stamp = datetime.datetime.now(datetime.UTC).isoformat(timespec="milliseconds")
        try:
            os.makedirs(os.path.dirname(self.path) or ".", exist_ok=True)
            with open(self.path, "a", encoding="utf-8") as f:
                f.write(f"{stamp} {text}\n")
        except OSError:
            pass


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
    if args.autopilot_restarts < 0:
        parser.error("--autopilot-restarts must be >= 0")
    if not (args.restart_backoff >= 0 and args.restart_backoff < 3600):
        parser.error("--restart-backoff must be 0..3600 s")
    sitl_cmd, ap_cmd = child_commands(args)
    stop = {"now": False}

    def on_signal(*_):
        stop["now"] = True

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    children = [subprocess.Popen(sitl_cmd), None]
    time.sleep(0.3)
    children[1] = subprocess.Popen(ap_cmd)
    report = RestartLog(args.log_dir, args.instance)
    restarts = 0
    backoff_index = 0
    ap_started = time.monotonic()
    rc = 0
    try:
        while not stop["now"]:
            sitl_rc = children[0].poll()
            if sitl_rc is not None:
                rc = sitl_rc
                break
            ap_rc = children[1].poll()
            if ap_rc is not None:
                if not is_crash(ap_rc):
                    rc = ap_rc
                    break
                ran_s = time.monotonic() - ap_started
                if restarts >= args.autopilot_restarts:
                    report.event(f"autopilot died ({describe_exit(ap_rc)}) after {ran_s:.1f} s; "
                                 f"{restarts} restart(s) used of {args.autopilot_restarts}: giving up, stopping")
                    rc = ap_rc
                    break
                if ran_s >= BACKOFF_RESET_S:
                    backoff_index = 0
                wait = backoff_s(args.restart_backoff, backoff_index)
                restarts += 1
                backoff_index += 1
                report.event(f"autopilot died ({describe_exit(ap_rc)}) after {ran_s:.1f} s; "
                             f"restart {restarts} of {args.autopilot_restarts} in {wait:g} s")
                deadline = time.monotonic() + wait
                while not stop["now"] and time.monotonic() < deadline and children[0].poll() is None:
                    time.sleep(min(0.05, max(0.0, deadline - time.monotonic())))
                if stop["now"] or children[0].poll() is not None:
                    continue
                children[1] = subprocess.Popen(ap_cmd)
                ap_started = time.monotonic()
                report.event(f"autopilot restarted (pid {children[1].pid})")
                continue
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
