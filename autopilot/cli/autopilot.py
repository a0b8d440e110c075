"""``xcell-autopilot``: the X-Cell autopilot for SITL instance N (lockstep HIL client + MAVLink).

    xcell-autopilot --instance N [--mavlink URL ...] [--state-dir DIR] [--log-dir DIR]
                    [--zenoh-connect EP ...] [--zenoh-listen EP ...] [--zenoh-mode peer|client]
                    [--fleet-sync HZ [--fleet-timeout S]] [--fleet-origin LAT,LON,ALT]

Talks HIL to its SITL on UDP 127.0.0.1:4560+N and serves MAVLink on TCP 127.0.0.1:5760+10*N
and UDP out 127.0.0.1:14550 and 127.0.0.1:14540+N (ARCHITECTURE §4). Parameters and missions
are kept in ``DIR/instance-N/``. Stops cleanly on Ctrl-C or SIGTERM.

Zenoh (FLEET_PROTOCOL §B): with ``--zenoh-connect``/``--zenoh-listen`` the autopilot opens a
Zenoh session (multicast scouting off) and serves ``xcell/<sysid>/mavlink/tx|rx`` (one more
MAVLink link), ``xcell/<sysid>/state`` (JSON at 10 Hz of sim time, in the fleet frame with
``--fleet-origin``) and the liveliness token ``xcell/<sysid>/alive``. ``--fleet-sync HZ``
holds every fleet tick until the ground station's FLEET_TICK release (FLEET_PROTOCOL §D).
"""

from __future__ import annotations

import argparse
import os
import signal
import sys


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="xcell-autopilot", description=__doc__.split("\n")[0])
    ap.add_argument("--instance", "-I", type=int, default=0)
    ap.add_argument("--mavlink", action="append", default=[],
                    help="extra MAVLink endpoint in pymavlink URL syntax (repeatable)")
    ap.add_argument("--state-dir", default=os.path.join("var", "state"),
                    help="where parameters and missions persist")
    ap.add_argument("--log-dir", default=os.path.join("var", "logs"), help="where .tlog files go")
    ap.add_argument("--no-gcs", action="store_true", help="HIL only, no MAVLink server")
    add_fleet_arguments(ap)
    from sitl.logcap import add_cap_arguments

    add_cap_arguments(ap)
    return ap


def add_fleet_arguments(ap: argparse.ArgumentParser) -> None:
    """The Zenoh and fleet-clock options (also taken by xcell-vehicle, passed through)."""
    ap.add_argument("--zenoh-connect", action="append", default=[], metavar="ENDPOINT",
                    help="Zenoh endpoint to connect to, e.g. tcp/127.0.0.1:7447 (repeatable)")
    ap.add_argument("--zenoh-listen", action="append", default=[], metavar="ENDPOINT",
                    help="Zenoh endpoint to listen on (repeatable)")
    ap.add_argument("--zenoh-mode", choices=("peer", "client"),
                    help="Zenoh mode (default: client with only --zenoh-connect, else peer)")
    ap.add_argument("--fleet-sync", type=float, metavar="HZ",
                    help="fleet clock: hold every 1/HZ s of sim time for the ground station's release")
    ap.add_argument("--fleet-timeout", type=float, metavar="S",
                    help="wall seconds without a release before flying on (default 5)")
    ap.add_argument("--fleet-origin", metavar="LAT,LON,ALT",
                    help="fleet frame origin (deg, deg, m MSL) of the Zenoh state's NED position")


def fleet_settings(args) -> tuple:
    """(ZenohOptions, FleetSync | None, fleet origin LocalFrame | None) from the parsed
    options; raises ValueError with the message for the user."""
    import math

    from autopilot.fleet_sync import FleetSync
    from autopilot.zenoh_side import ZenohOptions
    from sitl.common.geodesy import LocalFrame

    zopts = ZenohOptions.parse(args.zenoh_connect, args.zenoh_listen, args.zenoh_mode)
    fleet = None
    if args.fleet_sync is not None:
        timeout = 5.0 if args.fleet_timeout is None else args.fleet_timeout
        if not (math.isfinite(timeout) and timeout > 0):
            raise ValueError(f"--fleet-timeout {timeout!r}: must be a positive number of seconds")
        try:
            fleet = FleetSync(args.fleet_sync, timeout)
        except ValueError as exc:
            raise ValueError(f"--fleet-sync: {exc}") from None
        if getattr(args, "no_gcs", False):
            raise ValueError("--fleet-sync needs the MAVLink links (the releases come on them): drop --no-gcs")
    elif args.fleet_timeout is not None:
        raise ValueError("--fleet-timeout needs --fleet-sync")
    origin = None
    if args.fleet_origin is not None:
        parts = args.fleet_origin.split(",")
        try:
            lat, lon, alt = (float(x) for x in parts)
        except ValueError:
            raise ValueError(f"--fleet-origin {args.fleet_origin!r}: expected LAT,LON,ALT "
                             "(degrees, degrees, metres MSL)") from None
        if not (math.isfinite(alt) and -90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0
                and -1000.0 < alt < 20000.0):
            raise ValueError(f"--fleet-origin {args.fleet_origin!r}: latitude -90..90, "
                             "longitude -180..180, altitude -1000..20000 m")
        origin = LocalFrame(lat, lon, alt)
    return zopts, fleet, origin


def main(argv: list[str] | None = None) -> int:
    ap = build_parser()
    args = ap.parse_args(argv)
    if not 0 <= args.instance <= 200:
        ap.error("--instance must be 0..200")
    try:
        zopts, fleet, fleet_origin = fleet_settings(args)
    except ValueError as exc:
        ap.error(str(exc))
    if fleet_origin is not None and not zopts.enabled:
        print("xcell-autopilot: --fleet-origin only sets the frame of the Zenoh state; "
              "without --zenoh-connect/--zenoh-listen it has no effect", file=sys.stderr)
    from autopilot.process import AutopilotProcess
    from sitl.logcap import LogCap, check_cap_arguments

    check_cap_arguments(ap, args)
    log_cap = LogCap(args.log_dir, args.log_max_mb, args.log_max_files,
                     warn=lambda text: print(f"[autopilot {args.instance}] {text}", file=sys.stderr, flush=True))
    log_cap.check(0.0, force=True)  # before this run's tlogs are opened
    gcs_factory = None
    if not args.no_gcs:
        from autopilot.vehicle_services import make_gcs_factory

        gcs_factory = make_gcs_factory(args.instance, args.state_dir, args.log_dir, args.mavlink)
    try:
        proc = AutopilotProcess(args.instance, gcs_factory=gcs_factory)
    except OSError as exc:
        print(f"xcell-autopilot: {exc}", file=sys.stderr)
        return 2
    if proc.gcs is not None:
        proc.gcs.links.log_cap = log_cap  # re-applied every minute of sim time, open tlogs kept
        from autopilot.recovery import attach as attach_recovery

        proc.log(attach_recovery(proc, proc.services.dir))  # in-flight record, warm start after a crash
    if zopts.enabled:
        from autopilot.zenoh_side import ZenohSide

        sysid = proc.gcs.system_id if proc.gcs is not None else args.instance + 1
        try:
            proc.zenoh = ZenohSide(zopts, sysid)
        except RuntimeError as exc:
            print(f"xcell-autopilot: {exc}", file=sys.stderr)
            proc.close()
            return 2
        if proc.gcs is not None:
            proc.zenoh.attach_mavlink(proc.gcs.links)
        proc.fleet_origin = fleet_origin
        proc.log(f"Zenoh {zopts.resolved_mode}: connect {list(zopts.connect)} listen "
                 f"{list(zopts.listen)}, keys xcell/{sysid}/...")
    if fleet is not None:
        proc.enable_fleet_sync(fleet)
        proc.log(f"fleet clock: ticks every {fleet.period_us / 1e6:g} s of sim time, "
                 f"timeout {fleet.timeout_s:g} s")
    signal.signal(signal.SIGTERM, lambda *_: proc.stop())
    signal.signal(signal.SIGINT, lambda *_: proc.stop())
    proc.log(f"X-Cell autopilot instance {args.instance}: HIL to udp {proc.sitl_addr[0]}:{proc.sitl_addr[1]}")
    try:
        proc.run()
    finally:
        proc.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
