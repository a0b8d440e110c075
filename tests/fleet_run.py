"""Run ``xcell-fleet`` as a real subprocess for the fleet tests and read its summary.

Every run uses free instance numbers (``--base-instance auto``), its own Zenoh router port, a
temporary log and report directory, lockstep unless told otherwise, and a wall-clock safety
timeout (the fleet itself runs on sim time).
"""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys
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


def free_tcp_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def fleet_argv(mission: str | Path, tmp_path: Path, transport: str, count: int = 3, speedup: float = 0.0,
               seed: int = 0, extra: list[str] | None = None) -> list[str]:
    return [sys.executable, "-m", "groundstation.cli.fleet", "--count", str(count), "--mission", str(mission),
            "--transport", transport, "--speedup", f"{speedup:g}", "--seed", str(seed), "--base-instance", "auto",
            "--zenoh-listen", f"tcp/127.0.0.1:{free_tcp_port()}", "--log-dir", str(tmp_path / "logs"),
            "--report", str(tmp_path / "report"), *(extra or [])]


def run_fleet(mission: str | Path, tmp_path: Path, transport: str, count: int = 3, speedup: float = 0.0,
              seed: int = 0, extra: list[str] | None = None, timeout_s: float = 1500.0) -> tuple[int, str, dict | None]:
    """(exit code, stdout + stderr, summary or None)."""
    proc = subprocess.run(fleet_argv(mission, tmp_path, transport, count, speedup, seed, extra), cwd=ROOT,
                          stdin=subprocess.DEVNULL, capture_output=True, text=True, timeout=timeout_s)
    path = tmp_path / "report" / "summary.json"
    summary = json.loads(path.read_text()) if path.exists() else None
    return proc.returncode, proc.stdout + proc.stderr, summary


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


def skip_unless_runslow(config) -> None:
    """Skip a ``slow`` case unless ``--runslow`` (if the suite registers it) or XCELL_RUNSLOW=1."""
    import pytest

    try:
        on = bool(config.getoption("--runslow", default=False))
    except ValueError:
        on = False
    if not (on or os.environ.get("XCELL_RUNSLOW") == "1"):
        pytest.skip("slow fleet case: run with --runslow (or XCELL_RUNSLOW=1)")
