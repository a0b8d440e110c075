"""``xcell-groundstation``: the ground-station process alone, against vehicles already running.

    xcell-groundstation --mission FILE (--sysids 1,2,3 | --count N [--base-instance B])
                        [--transport udp|zenoh] [--zenoh-connect EP ...] [--zenoh-listen EP ...]
                        [--zenoh-mode client|peer|router] [--origin LAT,LON,ALT] [--report DIR]
                        [--truth-dir DIR] [--log-dir DIR] [--loss-timeout S] [--max-mission-s S]

The vehicles must run with ``--fleet-sync RATE`` (the mission's ``rate_hz``) - this process
is their fleet clock (FLEET_PROTOCOL §D); they wait for its first release only for their
``--fleet-timeout`` (default 5 s), so give them a longer one (e.g. 60) if this starts later -
and, for Zenoh, ``--zenoh-connect`` to the same
router (or ``--fleet-origin``-free: the MAVLink positions are converted with each vehicle's
GPS_GLOBAL_ORIGIN). UDP: binds 127.0.0.1:14540+N per vehicle (``--udp-host`` to change).
The fleet origin defaults to the mission's ``[mission] origin``, else the SITL's default home.
``--truth-dir``: where the SITLs write their truth logs (for the summary's separations);
without it the summary has no truth-based numbers. Exit status as ``xcell-fleet``.
"""

from __future__ import annotations

import argparse
import signal
import sys
import time


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="xcell-groundstation", description=__doc__.split("\n")[0])
    ap.add_argument("--mission", "-m", required=True)
    ap.add_argument("--sysids", help="comma-separated MAVLink system ids of the vehicles")
    ap.add_argument("--count", "-n", type=int, help="vehicles BASE..BASE+N-1 (sysid = instance + 1)")
    ap.add_argument("--base-instance", type=int, default=0)
    ap.add_argument("--transport", choices=("udp", "zenoh"), default="zenoh")
    ap.add_argument("--zenoh-connect", action="append", default=[], metavar="ENDPOINT")
    ap.add_argument("--zenoh-listen", action="append", default=[], metavar="ENDPOINT")
    ap.add_argument("--zenoh-mode", choices=("client", "peer", "router"))
    ap.add_argument("--udp-host", default="127.0.0.1", help="bind address of the UDP links")
    ap.add_argument("--origin", help="fleet origin LAT,LON,ALT (deg, deg, m MSL)")
    ap.add_argument("--report", help="report directory")
    ap.add_argument("--truth-dir", help="directory of the SITLs' truth logs")
    ap.add_argument("--log-dir", help="ground-station tlogs")
    ap.add_argument("--loss-timeout", type=float, default=10.0)
    ap.add_argument("--startup-timeout", type=float, default=120.0, help="wall s to wait for the first tick")
    ap.add_argument("--max-mission-s", type=float, default=600.0)
    ap.add_argument("--speedup", type=float, default=None,
                    help="the vehicles' --speedup, recorded in the summary (default: unknown, null)")
    return ap


def _bad(msg: str) -> int:
    print(f"xcell-groundstation: {msg}", file=sys.stderr)
    return 2


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from autopilot.harness.launch import newest_truth_log
    from groundstation.mission import MissionError, load_mission
    from groundstation.process import GroundStationConfig
    from groundstation.runner import check_rate, finish_report, fleet_origin, make_ground_station, takeoff_alt_m
    from sitl.common.geodesy import LocalFrame

    if args.sysids:
        try:
            sysids = [int(x) for x in args.sysids.split(",") if x.strip()]
        except ValueError:
            return _bad(f"--sysids {args.sysids!r}: comma-separated integers")
    elif args.count:
        sysids = [args.base_instance + k + 1 for k in range(args.count)]
    else:
        return _bad("give --sysids or --count")
    if not sysids or any(not 1 <= s <= 254 for s in sysids) or len(set(sysids)) != len(sysids):
        return _bad(f"system ids {sysids}: distinct, 1..254")
    try:
        mission = load_mission(args.mission, n_vehicles=len(sysids))
        mission.check_slots(len(sysids))
    except MissionError as exc:
        return _bad(f"bad mission: {exc}")
    why = check_rate(mission.field.rate_hz)
    if why:
        return _bad(f"bad mission: {args.mission}: field.rate_hz: {why}")
    override = None
    if args.origin:
        try:
            override = tuple(float(v) for v in args.origin.split(","))
            assert len(override) == 3
        except (ValueError, AssertionError):
            return _bad("--origin takes LAT,LON,ALT")
    origin = fleet_origin(mission, override)
    frame = LocalFrame(*origin)

    stop = {"signal": 0}

    def on_signal(signum, _frame):
        stop["signal"] = signum

    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, on_signal)
    session = None
    if args.transport == "zenoh":
        from groundstation.links.zenoh import ZenohTransport, open_session

        mode = args.zenoh_mode or ("client" if args.zenoh_connect and not args.zenoh_listen else "peer")
        try:
            session = open_session(mode, listen=args.zenoh_listen, connect=args.zenoh_connect)
        except Exception as exc:
            return _bad(f"cannot open the Zenoh session: {exc}")
        transport = ZenohTransport(sysids, session, log_dir=args.log_dir)
    else:
        from groundstation.links.udp import UdpTransport

        try:
            transport = UdpTransport(sysids, host=args.udp_host, log_dir=args.log_dir)
        except OSError as exc:
            return _bad(str(exc))
    cfg = GroundStationConfig(rate_hz=mission.field.rate_hz, loss_timeout_wall_s=args.loss_timeout,
                              startup_timeout_wall_s=args.startup_timeout, mission_timeout_s=args.max_mission_s,
                              takeoff_alt_m=takeoff_alt_m(mission))
    gs = make_ground_station(transport, sysids, mission, frame, cfg, should_stop=lambda: bool(stop["signal"]))
    print(f"[groundstation] {len(sysids)} vehicles (sysid {', '.join(map(str, sysids))}) over {args.transport}; "
          f"mission {args.mission}", flush=True)
    t0 = time.monotonic()
    try:
        record = gs.run()
    finally:
        transport.close()
        if session is not None:
            try:
                session.close()
            except Exception:
                pass
    wall_s = time.monotonic() - t0
    truth = {}
    if args.truth_dir:
        for s in sysids:
            truth[s] = newest_truth_log(args.truth_dir, s - 1)
    summary, paths = finish_report(gs, mission, truth, args.report, origin, args.transport, args.speedup, wall_s)
    if args.report is None:
        import json

        print(json.dumps(summary, indent=1))
    print(f"[groundstation] {record.result}; lost {[x['sysid'] for x in summary['vehicles_lost']]}", flush=True)
    for p in paths:
        print(f"[groundstation]   {p}", flush=True)
    if stop["signal"]:
        return 128 + stop["signal"]
    return 0 if record.result == "completed" else 1


if __name__ == "__main__":
    sys.exit(main())
