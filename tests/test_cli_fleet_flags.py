"""xcell-autopilot / xcell-vehicle: the Zenoh and fleet-clock options are checked before
anything starts (exit 2 and a clear message), and xcell-vehicle passes them on."""

from __future__ import annotations

import socket
import subprocess
import sys

import pytest

from autopilot.cli.vehicle import build_parser, child_commands

BAD = {
    "rate not whole steps": (["--fleet-sync", "3"], "whole number of 2500 us"),
    "rate zero": (["--fleet-sync", "0"], "must be > 0"),
    "timeout without sync": (["--fleet-timeout", "2"], "needs --fleet-sync"),
    "negative timeout": (["--fleet-sync", "10", "--fleet-timeout", "-1"], "positive"),
    "sync without links": (["--fleet-sync", "10", "--no-gcs"], "drop --no-gcs"),
    "bad endpoint": (["--zenoh-connect", "127.0.0.1:7447"], "PROTO/ADDRESS"),
    "client listening": (["--zenoh-mode", "client", "--zenoh-listen", "tcp/127.0.0.1:0"], "cannot listen"),
    "origin out of range": (["--fleet-origin", "95,0,0"], "latitude -90..90"),
    "origin not numbers": (["--fleet-origin", "a,b,c"], "LAT,LON,ALT"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_options_exit_2(case):
    args, text = BAD[case]
    proc = subprocess.run([sys.executable, "-m", "autopilot.cli.autopilot", "--instance", "0", *args],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2, proc.stderr
    assert text in proc.stderr, proc.stderr


def test_vehicle_checks_them_too():
    proc = subprocess.run([sys.executable, "-m", "autopilot.cli.vehicle", "--fleet-sync", "7"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "whole number" in proc.stderr, proc.stderr


def test_no_router_is_exit_2():
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    proc = subprocess.run([sys.executable, "-m", "autopilot.cli.autopilot", "--no-gcs",
                           "--zenoh-connect", f"tcp/127.0.0.1:{port}"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2, proc.stderr
    assert "cannot open the Zenoh session" in proc.stderr


def test_vehicle_passes_options_through_in_order():
    args = build_parser().parse_args([
        "--instance", "3", "--zenoh-connect", "tcp/127.0.0.1:7447", "--fleet-sync", "10",
        "--fleet-origin", "42.1,-71.2,5", "--autopilot-arg=--mavlink", "--autopilot-arg=udpout:127.0.0.1:15000",
        "--sitl-arg=--free-run"])
    sitl, ap = child_commands(args)
    assert sitl[-1] == "--free-run"
    tail = ap[ap.index("--zenoh-connect"):]
    assert tail == ["--zenoh-connect", "tcp/127.0.0.1:7447", "--fleet-sync", "10",
                    "--fleet-origin", "42.1,-71.2,5", "--mavlink", "udpout:127.0.0.1:15000"]
