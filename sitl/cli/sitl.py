"""``xcell-sitl``: one X-Cell airframe process (HIL over UDP, lockstep or free-run).

    xcell-sitl --instance N [--speedup S] [--seed K] [--scenario FILE] [--free-run]
               [--home LAT,LON,ALT,HDG] [--duration T] [--log-dir DIR | --no-truth-log]
               [--truth-log-hz HZ | --truth-log-full] [--log-max-mb MB] [--log-max-files N]

Binds UDP 127.0.0.1:4560+N for the autopilot and 127.0.0.1:4660+N for text commands. Writes a
truth log ``DIR/sitl-N-seedK-<utc>.truth`` (load with ``sitl.truthlog.load_truth``) at 50 Hz of
sim time by default (every 8th physics step, ~23 KB/s; ``--truth-log-full`` or
``--truth-log-hz 400``: every step, ~180 KB/s); the logs in DIR are capped (``--log-max-mb``,
``--log-max-files``, oldest removed first, see ``sitl.logcap``). Stops on
Ctrl-C, SIGTERM or the ``stop`` command and prints a one-line JSON summary on stdout.
Exit status: 0 normal stop, 2 bad arguments or scenario.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import sys
import time

from sitl.logcap import LogCap, add_cap_arguments, check_cap_arguments
from sitl.scenario import ScenarioError, apply_sensor_overrides, load_scenario
from sitl.sensors import BaroConfig, GpsConfig, ImuConfig, MagConfig, SensorSuiteConfig

PHYSICS_HZ = 400.0
#: default truth-log rate (Hz of sim time): what its readers need (trajectories, separations,
#: cross-track errors, interpolated to telemetry times) at an eighth of the full-rate size
TRUTH_LOG_HZ = 50.0


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="xcell-sitl", description=__doc__.split("\n")[0])
    ap.add_argument("--instance", "-I", type=int, default=0)
    ap.add_argument("--speedup", type=float, default=1.0, help="sim/wall pacing; 0 = as fast as possible")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--scenario", help="scenario TOML file (home, wind, turbulence, sensors, faults)")
    ap.add_argument("--free-run", action="store_true", help="advance on wall time, no lockstep")
    ap.add_argument("--home", help="LAT,LON,ALT,HEADING (deg, deg, m MSL, deg)")
    ap.add_argument("--duration", type=float, help="stop after this many sim seconds")
    ap.add_argument("--log-dir", default=os.path.join("var", "logs"))
    ap.add_argument("--no-truth-log", action="store_true")
    ap.add_argument("--truth-rate", type=float, default=50.0, help="HIL_STATE_QUATERNION rate, Hz")
    ap.add_argument("--truth-log-hz", type=float, default=TRUTH_LOG_HZ,
                    help=f"truth log record rate, Hz of sim time (a divisor of 400; default {TRUTH_LOG_HZ:g})")
    ap.add_argument("--truth-log-full", action="store_true",
                    help="truth log record at every physics step (400 Hz)")
    add_cap_arguments(ap)
    ap.add_argument("--hil-port", type=int, help="override the HIL UDP port (default 4560+N)")
    ap.add_argument("--control-port", type=int, help="override the command port (default 4660+N)")
    return ap


def truth_log_every(hz: float, full: bool) -> int:
    """Physics steps per truth-log record for ``hz`` (ValueError unless 400/hz is a whole number)."""
    if full:
        return 1
    if not (math.isfinite(hz) and 0 < hz <= PHYSICS_HZ):
        raise ValueError(f"--truth-log-hz must be in (0, {PHYSICS_HZ:g}] Hz")
    every = round(PHYSICS_HZ / hz)
    if abs(PHYSICS_HZ / every - hz) > 1e-9 * hz:
        raise ValueError(f"--truth-log-hz {hz:g}: 400 Hz / rate must be a whole number (e.g. 400, 200, 100, 50, 10)")
    return every


SENSOR_CONFIGS = {"imu": ImuConfig, "gps": GpsConfig, "baro": BaroConfig, "mag": MagConfig}


def main(argv: list[str] | None = None) -> int:
    from sitl.process import SitlProcess
    from sitl.world.airframe import Home, SimulatedAirframe

    ap = build_parser()
    args = ap.parse_args(argv)
    if not 0 <= args.instance <= 200:
        ap.error("--instance must be 0..200")
    if not (math.isfinite(args.speedup) and args.speedup >= 0):
        ap.error("--speedup must be a finite number >= 0")
    if not (math.isfinite(args.truth_rate) and 0 < args.truth_rate <= 400):
        ap.error("--truth-rate must be in (0, 400] Hz")
    try:
        log_every = truth_log_every(args.truth_log_hz, args.truth_log_full)
    except ValueError as exc:
        ap.error(str(exc))
    check_cap_arguments(ap, args)
    if args.seed < 0 or args.seed >= 2**63:
        ap.error("--seed must be a non-negative integer")
    if args.duration is not None and not (math.isfinite(args.duration) and args.duration >= 0):
        ap.error("--duration must be a finite number of seconds >= 0")
    for name in ("hil_port", "control_port"):
        port = getattr(args, name)
        if port is not None and not 1 <= port <= 65535:
            ap.error(f"--{name.replace('_', '-')} must be a port number 1..65535")
    scenario = None
    sensor_cfg = SensorSuiteConfig()
    if args.scenario:
        try:
            scenario = load_scenario(args.scenario, sensor_configs=SENSOR_CONFIGS)
        except (ScenarioError, OSError) as exc:
            print(f"xcell-sitl: {exc}", file=sys.stderr)
            return 2
        over = {k: apply_sensor_overrides(getattr(sensor_cfg, k), v) for k, v in scenario.sensors.items()}
        sensor_cfg = SensorSuiteConfig(**{**{k: getattr(sensor_cfg, k) for k in SENSOR_CONFIGS}, **over})
    home = None
    if args.home:
        try:
            vals = [float(v) for v in args.home.split(",")]
            home = Home(*vals) if len(vals) in (3, 4) else None
        except ValueError:
            home = None
        if home is None or not all(math.isfinite(v) for v in vals):
            ap.error("--home takes LAT,LON,ALT[,HEADING] (finite numbers)")
        if not (-90.0 <= home.lat_deg <= 90.0 and -180.0 <= home.lon_deg <= 180.0
                and -500.0 <= home.alt_m <= 9000.0):
            ap.error("--home latitude must be -90..90, longitude -180..180, altitude -500..9000 m")
    airframe = SimulatedAirframe(scenario, seed=args.seed, home=home, sensor_config=sensor_cfg)
    truth_path = None
    log_cap = None
    if not args.no_truth_log:
        try:
            os.makedirs(args.log_dir, exist_ok=True)
        except OSError as exc:
            ap.error(f"--log-dir {args.log_dir!r} is not usable: {exc}")
        log_cap = LogCap(args.log_dir, args.log_max_mb, args.log_max_files,
                         warn=lambda text: print(f"[sitl {args.instance}] {text}", file=sys.stderr, flush=True))
        log_cap.check(0.0)  # before this run's log exists: room for it
        stamp = time.strftime("%Y%m%dT%H%M%SZ", time.gmtime())
        truth_path = os.path.join(args.log_dir, f"sitl-{args.instance}-seed{args.seed}-{stamp}.truth")
    duration = args.duration
    if duration is None and scenario is not None:
        duration = scenario.duration_s
    try:
        proc = SitlProcess(airframe, args.instance, args.speedup, args.free_run,
                           port=args.hil_port, control_port=args.control_port,
                           truth_path=truth_path, truth_every=round(400 / max(args.truth_rate, 1e-3)),
                           duration_s=duration, truth_log_every=log_every, log_cap=log_cap,
                           link_seed=args.seed)
    except (OSError, OverflowError, ValueError) as exc:
        print(f"xcell-sitl: cannot start (HIL/command port or truth log): {exc}", file=sys.stderr)
        return 2
    signal.signal(signal.SIGTERM, lambda *_: proc.stop())
    signal.signal(signal.SIGINT, lambda *_: proc.stop())
    proc.log(f"X-Cell SITL instance {args.instance}: HIL udp 127.0.0.1:{proc.sock.getsockname()[1]}, "
             f"{'free-run' if args.free_run else 'lockstep'}, speedup {args.speedup:g}, seed {args.seed}"
             + (f", truth log {truth_path}" if truth_path else ""))
    summary = proc.run()
    proc.close()
    summary["truth_log"] = truth_path
    print(json.dumps(summary), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
