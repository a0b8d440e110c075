"""``xcell-zenoh-router``: a Zenoh router, for fleets that span hosts (one router per host).

    xcell-zenoh-router [--listen ENDPOINT ...] [--connect ENDPOINT ...]

Multicast scouting is off (ARCHITECTURE §4): routers find each other only through the
endpoints given. Typical two-host set-up (README "Formation flight across hosts"): on the
vehicles' host ``xcell-zenoh-router --listen tcp/127.0.0.1:7447 --listen tcp/HOST_A:7447``,
the vehicles ``--zenoh-connect tcp/127.0.0.1:7447``; on the ground station's host the ground
station is the second router (``xcell-groundstation --zenoh-mode router --zenoh-connect
tcp/HOST_A:7447``). Any Zenoh 1.x router (e.g. ``zenohd``) does the same job. Runs until
SIGINT / SIGTERM; prints one line when it is listening.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading

from groundstation.links.zenoh import DEFAULT_ROUTER_ENDPOINT, open_session


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="xcell-zenoh-router", description=__doc__.split("\n")[0])
    ap.add_argument("--listen", action="append", default=[], metavar="ENDPOINT")
    ap.add_argument("--connect", action="append", default=[], metavar="ENDPOINT")
    args = ap.parse_args(argv)
    listen = args.listen or [DEFAULT_ROUTER_ENDPOINT]
    done = threading.Event()
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, lambda *_: done.set())
    try:
        session = open_session("router", listen=listen, connect=args.connect)
    except Exception as exc:
        print(f"xcell-zenoh-router: {exc}", file=sys.stderr)
        return 2
    print(f"xcell-zenoh-router: listening on {', '.join(listen)}"
          + (f"; connecting to {', '.join(args.connect)}" if args.connect else ""), flush=True)
    try:
        while not done.wait(0.5):
            pass
    finally:
        session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
