"""Run ``xcell-fleet`` as a real subprocess for the fleet tests and read its summary.

Every run uses free instance numbers (``--base-instance auto``), its own Zenoh router port, a
temporary log and report directory, lockstep unless told otherwise, and a wall-clock safety
timeout (the fleet itself runs on sim time).
"""

from __future__ import annotations

import json
import os
import shutil
import socket
import subprocess
import sys
import threading
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MISSIONS = ROOT / "groundstation" / "missions"

#: a short one-step mission for 2 vehicles (line abreast at 8 m), for the tests about the
#: system rather than the formation
SHORT_MISSION = """
[mission]
name = "short line"
vehicles = 2

[[step]]
formation = "line"
leader = [0.0, 0.0, 8.0]
heading_deg = 0.0
"""


#: 2 vehicles, line abreast along north turned by 180 deg: the slots swap the vehicles' homes, a
#: symmetric head-on crossing (gs-fix; the source's field, k_sav = 0 / k_tan = 0, let two SITL
#: X-Cells pass at 0.59-0.99 m truth)
HEAD_ON_MISSION = """
[mission]
name = "head-on swap"
vehicles = 2

[[step]]
formation = "line"
leader = [0.0, 0.0, 8.0]
heading_deg = 180.0
"""


#: vehicle parameters of every fleet the tests start. ``DISARM_DELAY`` 1 s instead of 10 s after
#: touchdown: the ground station's land phase ends when every vehicle has disarmed, so the
#: default made each fleet run sit 10 s of sim time on the ground doing nothing (the default
#: auto-disarm itself is proven in tests/test_vehicle_command_progress.py). ``LAND_SPEED``
#: 100 cm/s instead of 50 (in range, 30..200): the last 10 m of the landing take 10 s, not 20.
#: What the fleet tests prove happens before the landing; they still land every vehicle.
FLEET_TEST_PARAMS = {"DISARM_DELAY": 1, "LAND_SPEED": 100}


def seed_vehicle_params(state_dir: Path, instances, values: dict | None = None) -> None:
    """Write ``values`` (default :data:`FLEET_TEST_PARAMS`) as the stored parameters of each
    instance under ``state_dir`` (the autopilot's ``--state-dir``; its own file format, through
    :class:`autopilot.mavlink.params.ParamFile`), so the vehicles start with them."""
    from autopilot.mavlink.params import ParamFile, standard_registry

    registry = standard_registry()
    for name, value in (FLEET_TEST_PARAMS if values is None else values).items():
        registry.set(name, value)
    first: Path | None = None
    for inst in instances:
        d = Path(state_dir) / f"instance-{int(inst)}"
        d.mkdir(parents=True, exist_ok=True)
        if first is None:  # the product writes the file once; the others are copies (no fsync each)
            first = d / "params.json"
            ParamFile(first).save(registry)
        else:
            shutil.copyfile(first, d / "params.json")


def free_tcp_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def fleet_argv(mission: str | Path, tmp_path: Path, transport: str, count: int = 3, speedup: float = 0.0,
               seed: int = 0, extra: list[str] | None = None) -> list[str]:
    """The ``xcell-fleet`` command line; the vehicles' state directory (``tmp_path/state``) is
    seeded with :data:`FLEET_TEST_PARAMS` for every instance number ``auto`` may pick."""
    from autopilot.harness.launch import MAX_INSTANCE

    seed_vehicle_params(tmp_path / "state", range(20, MAX_INSTANCE + 1))
    return [sys.executable, "-m", "groundstation.cli.fleet", "--count", str(count), "--mission", str(mission),
            "--transport", transport, "--speedup", f"{speedup:g}", "--seed", str(seed), "--base-instance", "auto",
            "--zenoh-listen", f"tcp/127.0.0.1:{free_tcp_port()}", "--log-dir", str(tmp_path / "logs"),
            "--state-dir", str(tmp_path / "state"), "--report", str(tmp_path / "report"), *(extra or [])]


def run_fleet(mission: str | Path, tmp_path: Path, transport: str, count: int = 3, speedup: float = 0.0,
              seed: int = 0, extra: list[str] | None = None, timeout_s: float = 1500.0) -> tuple[int, str, dict | None]:
    """(exit code, stdout + stderr, summary or None)."""
    proc = subprocess.run(fleet_argv(mission, tmp_path, transport, count, speedup, seed, extra), cwd=ROOT,
                          stdin=subprocess.DEVNULL, capture_output=True, text=True, timeout=timeout_s)
    path = tmp_path / "report" / "summary.json"
    summary = json.loads(path.read_text()) if path.exists() else None
    return proc.returncode, proc.stdout + proc.stderr, summary


def run_fleets(runs: dict, timeout_s: float = 1500.0) -> dict:
    """Several :func:`run_fleet` at once (one thread each; every run has its own instances,
    router port and directories): ``{key: run_fleet kwargs}`` -> ``{key: (exit code, output,
    summary or None)}``. For runs that mostly wait (paced at ``--speedup 1``) beside a lockstep one."""
    with ThreadPoolExecutor(len(runs)) as pool:
        futures = {k: pool.submit(run_fleet, timeout_s=timeout_s, **kw) for k, kw in runs.items()}
        return {k: f.result() for k, f in futures.items()}


def vehicle_errors(tmp_path: Path) -> str:
    out = []
    for p in sorted((tmp_path / "logs").glob("vehicle-*.stderr")):
        out.append(f"--- {p.name}\n" + p.read_text(errors="replace")[-1500:])
    return "\n".join(out)


def assert_converged(summary: dict, out: str) -> None:
    """Every step reached within F_min (the planner's check) and no pair closer than 0.5 r_sav."""
    assert summary["result"] == "completed", out[-3000:]
    for step in summary["steps"]:
        assert step["reached"], (step, out[-3000:])
        assert step["max_slot_error_m"] <= summary["f_min_m"] + 1e-9, step
    assert summary["min_separation_m"] >= 0.5 * summary["r_sav_m"], summary
    assert not summary["vehicles_lost"], summary["vehicles_lost"]


def children_of(pid: int) -> list[int]:
    """Every descendant process id of ``pid`` (from /proc)."""
    kids: dict[int, list[int]] = {}
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            with open(f"/proc/{d}/stat") as f:
                ppid = int(f.read().rsplit(")", 1)[1].split()[1])
        except (OSError, IndexError, ValueError):
            continue
        kids.setdefault(ppid, []).append(int(d))
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        for c in kids.get(p, []):
            out.append(c)
            todo.append(c)
    return out


def pids_below(fleet_pid: int, module: bytes) -> dict[int, int]:
    """instance -> pid of each process running ``python -m <module> --instance N`` below
    ``fleet_pid`` (e.g. ``b"autopilot.cli.vehicle"``, ``b"autopilot.cli.autopilot"``)."""
    out = {}
    for pid in children_of(fleet_pid):
        try:
            with open(f"/proc/{pid}/cmdline", "rb") as f:
                argv = f.read().split(b"\0")
        except OSError:
            continue
        if module in argv and b"--instance" in argv:
            out[int(argv[argv.index(b"--instance") + 1])] = pid
    return out


def fly_watching(argv: list[str], on_line: Callable[[str, int], None], timeout_s: float,
                 cleanup: Callable[[], None] | None = None) -> tuple[int, str]:
    """Run the ``xcell-fleet`` command ``argv`` and call ``on_line(line, fleet_pid)`` for every
    line it prints, as it prints it (a test acts on the progress: kills or stops a vehicle);
    ``cleanup`` runs after the fleet ended or was killed at ``timeout_s``. Returns (exit code,
    the whole output)."""
    proc = subprocess.Popen(argv, cwd=ROOT, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, bufsize=1)
    lines: list[str] = []

    def reader() -> None:
        for line in proc.stdout:
            lines.append(line)
            on_line(line, proc.pid)

    t = threading.Thread(target=reader, daemon=True)
    t.start()
    try:
        rc = proc.wait(timeout_s)
    finally:
        if proc.poll() is None:
            proc.kill()
        if cleanup is not None:
            cleanup()
    t.join(10)
    return rc, "".join(lines)


def skip_unless_runslow(config) -> None:
    """Skip a ``slow`` case unless ``--runslow`` (if the suite registers it) or XCELL_RUNSLOW=1."""
    import pytest

    try:
        on = bool(config.getoption("--runslow", default=False))
    except ValueError:
        on = False
    if not (on or os.environ.get("XCELL_RUNSLOW") == "1"):
        pytest.skip("slow fleet case: run with --runslow (or XCELL_RUNSLOW=1)")
