"""`xcell-vehicle` starts a SITL and its autopilot and stops both, leaving nothing behind."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest
from pymavlink import mavutil

INSTANCE = 116


def _children(pid: int) -> list[int]:
    out = subprocess.run(["ps", "-o", "pid=", "--ppid", str(pid)], capture_output=True, text=True)
    return [int(p) for p in out.stdout.split()]


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    with open(f"/proc/{pid}/stat") as f:  # a zombie is not alive
        return f.read().split()[2] != "Z"


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_vehicle_serves_mavlink_and_stops_both_children_on_signal(tmp_path, sig):
    proc = subprocess.Popen([sys.executable, "-m", "autopilot.cli.vehicle", "--instance",
                             str(INSTANCE), "--speedup", "1", "--log-dir", str(tmp_path / "logs"),
                             "--state-dir", str(tmp_path / "state")],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        m = None
        deadline = time.monotonic() + 30
        while m is None and time.monotonic() < deadline:
            try:
                m = mavutil.mavlink_connection(f"tcp:127.0.0.1:{5760 + 10 * INSTANCE}",
                                               autoreconnect=False)
            except OSError:
                time.sleep(0.3)
        assert m is not None
        hb = m.wait_heartbeat(timeout=20)
        assert hb is not None and hb.type == mavutil.mavlink.MAV_TYPE_HELICOPTER
        assert m.target_system == INSTANCE + 1
        kids = _children(proc.pid)
        assert len(kids) == 2  # sitl and autopilot
        m.close()
        proc.send_signal(sig)
        assert proc.wait(15) == 0
        t_end = time.monotonic() + 5
        while any(_alive(k) for k in kids) and time.monotonic() < t_end:
            time.sleep(0.1)
        assert not any(_alive(k) for k in kids)
        assert list((tmp_path / "logs").glob("sitl-*.truth"))  # the SITL closed its truth log
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
