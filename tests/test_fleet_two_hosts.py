"""Two "hosts" joined through Zenoh routers: two network namespaces and a veth pair.

Host A (namespace ``xca<pid>``, 10.231.<k>.1/30 on its veth end): a Zenoh router
(``xcell-zenoh-router``) and two vehicles connected to it on A's own loopback. Host B
(``xcb<pid>``, 10.231.<k>.2/30): the ground station (``xcell-groundstation``), itself a Zenoh
router that connects to A's router across the veth. Nothing but Zenoh crosses between them:
MAVLink (setpoints, commands, the fleet-clock releases), the state JSON and the liveliness
tokens all go through the two routers. The fleet flies a short formation; the truth logs
prove it. The namespaces, the veth pair and its private addresses exist only for the test and
are deleted at the end. Skipped (with the reason) where namespaces cannot be made: not root,
no ``ip``, or a kernel / container that refuses ``ip netns add``.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time

import pytest

from groundstation.runner import home_positions_ned_m
from sitl.common.geodesy import LocalFrame
from sitl.world.airframe import DEFAULT_HOME
from tests.fleet_run import ROOT, SHORT_MISSION, seed_vehicle_params


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], capture_output=True, text=True, check=check, timeout=20)


@pytest.fixture
def two_namespaces():
    if os.geteuid() != 0:
        pytest.skip("needs root to create network namespaces (ip netns add)")
    if shutil.which("ip") is None:
        pytest.skip("no `ip` command (iproute2) on this machine")
    tag = f"{os.getpid() % 100000}"
    a, b = f"xca{tag}", f"xcb{tag}"
    va, vb = f"xcva{tag}", f"xcvb{tag}"
    k = os.getpid() % 250 + 1
    addr_a, addr_b = f"10.231.{k}.1", f"10.231.{k}.2"
    made = []
    try:
        r = _ip("netns", "add", a, check=False)
        if r.returncode != 0:
            pytest.skip(f"cannot create a network namespace here: {r.stderr.strip()}")
        made.append(a)
        _ip("netns", "add", b)
        made.append(b)
        _ip("link", "add", va, "type", "veth", "peer", "name", vb)
        _ip("link", "set", va, "netns", a)
        _ip("link", "set", vb, "netns", b)
        for ns, dev, addr in ((a, va, addr_a), (b, vb, addr_b)):
            _ip("-n", ns, "link", "set", "lo", "up")
            _ip("-n", ns, "addr", "add", f"{addr}/30", "dev", dev)
            _ip("-n", ns, "link", "set", dev, "up")
        yield {"a": a, "b": b, "addr_a": addr_a, "addr_b": addr_b}
    finally:
        for ns in made:  # deleting a namespace deletes its veth end (and so the pair)
            _ip("netns", "del", ns, check=False)


class _Procs:
    def __init__(self) -> None:
        self.procs: list[subprocess.Popen] = []

    def start(self, ns: str, argv: list[str], log: str) -> subprocess.Popen:
        f = open(log, "w")  # noqa: SIM115 - closed with the process
        p = subprocess.Popen(["ip", "netns", "exec", ns, *argv], cwd=ROOT, stdin=subprocess.DEVNULL, stdout=f,
                             stderr=subprocess.STDOUT, start_new_session=True)
        p.log_file = f
        self.procs.append(p)
        return p

    def stop_all(self) -> None:
        for p in reversed(self.procs):
            if p.poll() is None:
                try:
                    os.killpg(p.pid, signal.SIGTERM)
                except ProcessLookupError:
                    pass
        deadline = time.monotonic() + 15
        for p in self.procs:
            try:
                p.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                try:
                    os.killpg(p.pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
                p.wait(5)
            p.log_file.close()


def test_formation_across_two_hosts_through_zenoh_routers(two_namespaces, tmp_path):
    ns = two_namespaces
    mission = tmp_path / "short.toml"
    mission.write_text(SHORT_MISSION)
    logs = tmp_path / "logs"
    logs.mkdir()
    py = sys.executable
    procs = _Procs()
    try:
        procs.start(ns["a"], [py, "-m", "groundstation.cli.router", "--listen", "tcp/127.0.0.1:7447",
                              "--listen", f"tcp/{ns['addr_a']}:7447"], str(tmp_path / "router-a.log"))
        frame = LocalFrame(*DEFAULT_HOME[:3])
        origin = f"{DEFAULT_HOME[0]},{DEFAULT_HOME[1]},{DEFAULT_HOME[2]}"
        homes = home_positions_ned_m(2, 11.0)
        seed_vehicle_params(tmp_path / "state", (0, 1))  # DISARM_DELAY 1 s, as every fleet test
        for inst in (0, 1):
            lat, lon, alt = frame.ned_to_lla(*homes[inst])
            argv = [py, "-m", "autopilot.cli.vehicle", "--instance", str(inst), "--speedup", "0", "--seed", str(inst),
                    "--home", f"{lat:.9f},{lon:.9f},{alt:.3f},0", "--log-dir", str(logs),
                    "--state-dir", str(tmp_path / "state")]
            for a in ("--zenoh-connect", "tcp/127.0.0.1:7447", "--fleet-sync", "10", "--fleet-timeout", "60",
                      "--fleet-origin", origin):
                argv.append(f"--autopilot-arg={a}")
            procs.start(ns["a"], argv, str(tmp_path / f"vehicle-{inst}.log"))
        gs = procs.start(ns["b"], [py, "-m", "groundstation.cli.groundstation", "--mission", str(mission),
                                   "--count", "2", "--transport", "zenoh", "--zenoh-mode", "router",
                                   "--zenoh-listen", f"tcp/{ns['addr_b']}:7447",
                                   "--zenoh-connect", f"tcp/{ns['addr_a']}:7447",
                                   "--report", str(tmp_path / "report"), "--truth-dir", str(logs)],
                         str(tmp_path / "groundstation.log"))
        try:
            rc = gs.wait(1200)
        except subprocess.TimeoutExpired:
            rc = None
    finally:
        procs.stop_all()
    gs_log = (tmp_path / "groundstation.log").read_text()
    assert rc == 0, gs_log[-3000:] + "\n" + (tmp_path / "vehicle-0.log").read_text()[-2000:]
    summary = json.loads((tmp_path / "report" / "summary.json").read_text())
    assert summary["result"] == "completed"
    assert summary["transport"] == "zenoh"
    assert all(s["reached"] and s["max_slot_error_m"] <= summary["f_min_m"] for s in summary["steps"])
    assert not summary["vehicles_lost"]
    # the truth logs of host A's SITLs: both flew, and never closer than 0.5 r_sav
    assert summary["min_separation_m"] is not None and math.isfinite(summary["min_separation_m"])
    assert summary["min_separation_m"] >= 0.5 * summary["r_sav_m"]
