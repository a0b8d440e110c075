"""The public harness' process plumbing: no vehicle process outlives the program that started
it (killed with SIGKILL, or interrupted with Ctrl-C), and instance numbers are never handed to
two runs at once (across processes too, including N and N+100, which share a UDP port).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from autopilot.harness.launch import free_instances, release_instance

STARTER = textwrap.dedent('''
    import sys, time
    from autopilot.harness.vehicle import SimVehicle
    with SimVehicle.start(sys.argv[1]) as v:
        print(v.instance, flush=True)
        v.wait_sim(1.0)
        print("flying", flush=True)
        while True:
            v.link.pump(0.1)
''')


def _pids_of_instance(n: int) -> list[int]:
    """Live SITL / autopilot / vehicle processes started with ``--instance n``."""
    out = []
    for name in os.listdir("/proc"):
        if not name.isdigit():
            continue
        try:
            argv = Path(f"/proc/{name}/cmdline").read_bytes().split(b"\0")
            state = Path(f"/proc/{name}/stat").read_text().split(") ")[1][0]
        except OSError:
            continue
        if state == "Z" or b"--instance" not in argv:
            continue
        i = argv.index(b"--instance")
        if i + 1 < len(argv) and argv[i + 1] == str(n).encode() and any(b"cli." in a for a in argv):
            out.append(int(name))
    return out


def _start(tmp_path: Path) -> tuple[subprocess.Popen, int]:
    p = subprocess.Popen([sys.executable, "-c", STARTER, str(tmp_path / "run")], stdout=subprocess.PIPE,
                         stderr=subprocess.PIPE, text=True)
    instance = int(p.stdout.readline())
    assert p.stdout.readline().strip() == "flying", p.stderr.read()
    assert len(_pids_of_instance(instance)) == 3  # xcell-vehicle, its SITL, its autopilot
    return p, instance


def _gone_within(instance: int, wall_s: float) -> list[int]:
    end = time.monotonic() + wall_s
    while (left := _pids_of_instance(instance)) and time.monotonic() < end:
        time.sleep(0.2)
    return left


@pytest.mark.parametrize("how", [signal.SIGKILL, signal.SIGINT])
def test_no_vehicle_process_outlives_its_starter(tmp_path, how):
    p, instance = _start(tmp_path)
    try:
        p.send_signal(how)  # SIGKILL: no cleanup code runs at all -- PR_SET_PDEATHSIG must do it
        p.wait(30)
        assert _gone_within(instance, 20.0) == []
    finally:
        for pid in _pids_of_instance(instance):  # never leave one behind, even when failing
            os.kill(pid, signal.SIGKILL)
        if p.poll() is None:
            p.kill()
            p.wait()


def test_an_instance_is_never_handed_out_twice(tmp_path):
    (n,) = free_instances(1, start=40)
    try:
        assert n not in free_instances(3, start=n)  # this process already holds it
        holder = subprocess.run([sys.executable, "-c", textwrap.dedent(f'''
            from autopilot.harness.launch import free_instances
            for k in ({n}, {n + 100}):
                try:
                    print(free_instances(1, start=k, stop=k))
                except RuntimeError as exc:
                    print("refused", exc)
            ''')], capture_output=True, text=True, timeout=60)
        lines = holder.stdout.splitlines()
        assert lines[0].startswith("refused") and lines[1].startswith("refused"), holder.stdout + holder.stderr
    finally:
        release_instance(n)
    assert free_instances(1, start=n, stop=n) == [n]  # given back
    release_instance(n)
