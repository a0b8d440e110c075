"""``xcell-fleet``: N simulated X-Cells, the ground station, a formation mission, a report.

    xcell-fleet --count N --mission FILE [--transport udp|zenoh] [--speedup S] [--seed K]
                [--scenario FILE] [--report DIR] [--log-dir DIR] [--zenoh-listen ENDPOINT]
                [--base-instance N|auto] [--loss-timeout S] [--max-mission-s S]

1. checks the mission (and the scenario file) before anything starts: a bad file exits 2 with
   its line and key;
2. opens the transport - for ``zenoh`` an in-process Zenoh ROUTER listening on
   ``--zenoh-listen`` (default ``tcp/127.0.0.1:7447``), for ``udp`` the ports 14540+N;
3. starts N vehicles (``autopilot.harness.launch``: instances 0..N-1, or from
   ``--base-instance``; ``auto`` picks free ones) with distinct homes around the fleet origin
   (no two closer than r_sav), each autopilot with ``--fleet-sync RATE --fleet-origin ...``
   (and ``--zenoh-connect`` to the router);
4. runs the ground station (:mod:`groundstation.process`): connect, arm and take off all,
   fly the mission, land all; progress lines on stdout;
5. stops every vehicle (also on Ctrl-C, SIGTERM or an error) and writes the report
   (:mod:`groundstation.report`) to ``--report`` (default ``LOG_DIR/../report``).

Exit status: 0 mission completed (vehicles lost on the way are reported, not failures),
1 mission not completed, 2 bad input, 130 / 143 interrupted by SIGINT / SIGTERM.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import time

from groundstation.links.zenoh import DEFAULT_ROUTER_ENDPOINT

EXIT_BAD_INPUT = 2


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="xcell-fleet", description=__doc__.split("\n")[0])
    ap.add_argument("--count", "-n", type=int, required=True, help="number of vehicles")
    ap.add_argument("--mission", "-m", required=True, help="formation mission TOML")
    ap.add_argument("--transport", choices=("udp", "zenoh"), default="zenoh")
    ap.add_argument("--speedup", type=float, default=1.0, help="sim/wall pacing; 0 = as fast as possible")
    ap.add_argument("--seed", type=int, default=0, help="vehicle k gets seed K + k")
    ap.add_argument("--scenario", help="SITL scenario TOML for every vehicle (wind, faults, ...)")
    ap.add_argument("--report", help="report directory (default: LOG_DIR/../report)")
    ap.add_argument("--log-dir", default=os.path.join("var", "fleet", "logs"))
    ap.add_argument("--state-dir", help="vehicle state (parameters) directory (default: LOG_DIR/../state)")
    ap.add_argument("--zenoh-listen", default=DEFAULT_ROUTER_ENDPOINT, help="endpoint of the embedded router")
    ap.add_argument("--base-instance", default="0",
                    help="first instance number (instances BASE..BASE+N-1), or 'auto' for free ones from 20")
    ap.add_argument("--loss-timeout", type=float, default=10.0, help="wall s without a state before LOST")
    ap.add_argument("--max-mission-s", type=float, default=600.0, help="sim s before the mission is abandoned")
    ap.add_argument("--quiet", action="store_true", help="no progress lines")
    return ap


def _bad(msg: str) -> int:
    print(f"xcell-fleet: {msg}", file=sys.stderr)
    return EXIT_BAD_INPUT


def _connect_endpoint(listen: str) -> str:
    """The endpoint the local vehicles dial for a router listening on ``listen``."""
    proto, _, rest = listen.partition("/")
    host, _, port = rest.rpartition(":")
    if host in ("0.0.0.0", "[::]", ""):
        host = "127.0.0.1"
    return f"{proto}/{host}:{port}"


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    # --- 1. check everything before starting anything -----------------------------------------
    from groundstation.mission import MissionError, load_mission

    if not 1 <= args.count <= 64:
        return _bad(f"--count {args.count}: 1..64 vehicles")
    if not (args.speedup >= 0 and args.speedup < 1e6):
        return _bad(f"--speedup {args.speedup}: must be >= 0")
    try:
        mission = load_mission(args.mission, n_vehicles=args.count)
        mission.check_slots(args.count)
    except MissionError as exc:
        return _bad(f"bad mission: {exc}")
    from groundstation.runner import check_rate

    why = check_rate(mission.field.rate_hz)
    if why:
        return _bad(f"bad mission: {args.mission}: field.rate_hz: {why}")
    if args.scenario:
        from sitl.scenario import ScenarioError, load_scenario

        try:
            load_scenario(args.scenario)
        except (ScenarioError, OSError) as exc:
            return _bad(f"bad scenario: {exc}")
    for w in getattr(mission, "warnings", []):
        print(f"xcell-fleet: warning: {w}", file=sys.stderr)
    return run(args, mission)


def run(args: argparse.Namespace, mission) -> int:
    from autopilot.harness.launch import VehicleConfig, VehicleProcess, free_instances
    from groundstation.process import GroundStationConfig
    from groundstation.runner import (
        finish_report,
        fleet_origin,
        home_positions_ned_m,
        make_ground_station,
        takeoff_alt_m,
    )
    from sitl.common.geodesy import LocalFrame

    n = args.count
    if args.base_instance == "auto":
        instances = free_instances(n)
    else:
        try:
            base = int(args.base_instance)
        except ValueError:
            return _bad(f"--base-instance {args.base_instance!r}: a number or 'auto'")
        instances = list(range(base, base + n))
    sysids = [k + 1 for k in instances]
    origin = fleet_origin(mission)
    frame = LocalFrame(*origin)
    log_dir = os.path.abspath(args.log_dir)
    root = os.path.dirname(log_dir)
    state_dir = os.path.abspath(args.state_dir or os.path.join(root, "state"))
    report_dir = os.path.abspath(args.report or os.path.join(root, "report"))
    os.makedirs(log_dir, exist_ok=True)
    rate = mission.field.rate_hz

    stop = {"signal": 0}

    def on_signal(signum, _frame):
        stop["signal"] = signum

    old = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    session = transport = None
    vehicles: list[VehicleProcess] = []
    say = (lambda text: None) if args.quiet else (lambda text: print(text, flush=True))
    try:
        # --- 2. transport first, so the vehicles find it when they come up ----------------------
        if args.transport == "zenoh":
            from groundstation.links.zenoh import ZenohTransport, open_session

            try:
                session = open_session("router", listen=[args.zenoh_listen])
            except Exception as exc:  # zenoh.ZError: port in use, bad endpoint
                return _bad(f"cannot open the Zenoh router on {args.zenoh_listen}: {exc}")
            transport = ZenohTransport(sysids, session, log_dir=log_dir)
            extra = ["--zenoh-connect", _connect_endpoint(args.zenoh_listen)]
            say(f"[fleet] Zenoh router listening on {args.zenoh_listen}")
        else:
            from groundstation.links.udp import UdpTransport

            try:
                transport = UdpTransport(sysids, log_dir=log_dir)
            except OSError as exc:
                return _bad(str(exc))
            extra = []
        # --- 3. vehicles ------------------------------------------------------------------------
        homes = home_positions_ned_m(n, mission.field.r_sav_m)
        origin_arg = f"{origin[0]:.9f},{origin[1]:.9f},{origin[2]:.3f}"
        fleet_timeout = max(30.0, 3.0 * args.loss_timeout)
        for k, inst in enumerate(instances):
            lat, lon, alt = frame.ned_to_lla(*homes[k])
            cfg = VehicleConfig(
                instance=inst, speedup=args.speedup, seed=args.seed + k, scenario=args.scenario,
                home=f"{lat:.9f},{lon:.9f},{alt:.3f},0", log_dir=log_dir, state_dir=state_dir,
                autopilot_args=["--fleet-sync", f"{rate:g}", "--fleet-timeout", f"{fleet_timeout:g}",
                                "--fleet-origin", origin_arg, *extra])
            vehicles.append(VehicleProcess(cfg).start())
        by_sysid = {v.sysid: v for v in vehicles}
        say(f"[fleet] {n} vehicles (sysid {', '.join(map(str, sysids))}) over {args.transport}, "
            f"speed-up {args.speedup:g}, mission {args.mission}")
        # --- 4. the ground station ------------------------------------------------------------
        gcfg = GroundStationConfig(rate_hz=rate, loss_timeout_wall_s=args.loss_timeout,
                                   mission_timeout_s=args.max_mission_s, takeoff_alt_m=takeoff_alt_m(mission))
        out = open(os.devnull, "w") if args.quiet else sys.stdout  # noqa: SIM115
        gs = make_ground_station(transport, sysids, mission, frame, gcfg, out=out,
                                 should_stop=lambda: bool(stop["signal"]),
                                 process_alive=lambda s: by_sysid[s].alive())
        t0 = time.monotonic()
        record = gs.run()
        wall_s = time.monotonic() - t0
    finally:
        if vehicles:  # all at once: each stop waits for that vehicle's SITL and autopilot to exit
            from concurrent.futures import ThreadPoolExecutor

            with ThreadPoolExecutor(len(vehicles)) as pool:
                list(pool.map(lambda v: v.stop(), vehicles))
        if transport is not None:
            transport.close()
        if session is not None:
            try:
                session.close()
            except Exception:
                pass
        for s, h in old.items():
            signal.signal(s, h)
    # --- 5. report ----------------------------------------------------------------------------
    truth = {v.sysid: v.truth_path() for v in vehicles}
    summary, paths = finish_report(gs, mission, truth, report_dir, origin, args.transport, args.speedup, wall_s)
    print(f"[fleet] {record.result}: {len(summary['steps'])} steps, "
          f"{sum(1 for s in summary['steps'] if s['reached'])} reached; min separation "
          f"{summary['min_separation_m']} m (truth); lost {[x['sysid'] for x in summary['vehicles_lost']]}; "
          f"sim {summary['sim_s']:.1f} s in {wall_s:.1f} s wall", flush=True)
    print(f"[fleet] report: {report_dir}", flush=True)
    for p in paths:
        print(f"[fleet]   {p}", flush=True)
    if stop["signal"]:
        return 128 + stop["signal"]
    return 0 if record.result == "completed" else 1


if __name__ == "__main__":
    sys.exit(main())
