"""``xcell-autopilot``: the X-Cell autopilot for SITL instance N (lockstep HIL client + MAVLink).

    xcell-autopilot --instance N [--mavlink URL ...] [--state-dir DIR] [--log-dir DIR]

Talks HIL to its SITL on UDP 127.0.0.1:4560+N and serves MAVLink on TCP 127.0.0.1:5760+10*N
and UDP out 127.0.0.1:14550 and 127.0.0.1:14540+N (ARCHITECTURE §4). Parameters and missions
are kept in ``DIR/instance-N/``. Stops cleanly on Ctrl-C or SIGTERM.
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
    return ap


def main(argv: list[str] | None = None) -> int:
    from autopilot.process import AutopilotProcess

    ap = build_parser()
    args = ap.parse_args(argv)
    if not 0 <= args.instance <= 200:
        ap.error("--instance must be 0..200")
    gcs_factory = None
    if not args.no_gcs:
        from autopilot.vehicle_services import make_gcs_factory

        gcs_factory = make_gcs_factory(args.instance, args.state_dir, args.log_dir, args.mavlink)
    try:
        proc = AutopilotProcess(args.instance, gcs_factory=gcs_factory)
    except OSError as exc:
        print(f"xcell-autopilot: {exc}", file=sys.stderr)
        return 2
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
