"""Process tests of the fleet as a system: a vehicle lost mid-formation, the same result at
any speed-up (one fleet clock), bad input refused before anything starts, no child left."""

from __future__ import annotations

import os
import signal
import subprocess
import time

import pytest

from groundstation.report import comparable
from tests.fleet_run import ROOT, SHORT_MISSION, children_of, fleet_argv, fly_watching, pids_below, vehicle_errors

#: the kill test's mission: S-H1's field and first two steps (groundstation/missions/
#: s_h1_line_to_triangle_moving.toml), shorter - line abreast at 8 m, then the line flies 15 m
#: north at 3 m/s (S-H1: 15 m up, 30 m and then 45 m more as a triangle). What the test proves
#: needs only a formation that stands and a step after the loss in which the leader moves away
#: from the lost vehicle's last position; the lower, shorter flight saves ~40 s of sim time.
LOSS_MISSION = """
[mission]
name = "line flying on after a loss"
vehicles = 3

[field]
f_vl_max = 10.0
k_sav = 2.0
sav_speed = "closing"

[[step]]
formation = "line"
leader = [0.0, 0.0, 8.0]
heading_deg = 90.0

[[step]]
formation = "line"
leader = [15.0, 0.0, 8.0]
heading_deg = 90.0
leader_speed = 3.0
"""


def test_vehicle_killed_mid_formation_is_reported_lost_and_the_others_finish(tmp_path):
    """3 vehicles over Zenoh (LOSS_MISSION); once the first formation stands, one vehicle (SITL
    and autopilot) is killed with SIGKILL: its liveliness token goes, it is declared lost, the
    other two fly the rest of the mission (the leader moves on, away from the lost vehicle's last
    position, which is an obstacle for them) and land; the summary says who was lost and when."""
    mission = tmp_path / "loss.toml"
    mission.write_text(LOSS_MISSION)
    argv = fleet_argv(mission, tmp_path, "zenoh")
    killed: dict[str, int] = {}

    def on_line(line: str, fleet_pid: int) -> None:
        if "step_reached step=0" in line and not killed:
            pids = pids_below(fleet_pid, b"autopilot.cli.vehicle")
            inst = max(pids)
            os.killpg(pids[inst], signal.SIGKILL)
            killed["sysid"] = inst + 1

    rc, out = fly_watching(argv, on_line, 1500)
    assert killed, f"the first step was never reached:\n{out[-3000:]}\n{vehicle_errors(tmp_path)}"
    import json

    summary = json.loads((tmp_path / "report" / "summary.json").read_text())
    assert [v["sysid"] for v in summary["vehicles_lost"]] == [killed["sysid"]], summary["vehicles_lost"]
    assert "liveliness" in summary["vehicles_lost"][0]["reason"] or "exited" in summary["vehicles_lost"][0]["reason"]
    assert summary["result"] == "completed", out[-3000:]
    assert all(s["reached"] for s in summary["steps"]), summary["steps"]
    assert rc == 0, out[-2000:]


def test_same_summary_at_speedup_0_and_1(head_on_runs):
    """A fixed-seed fleet (2 vehicles, the head-on swap, UDP, seed 7) gives the same summary -
    step times, slot errors, truth separation, sim time - in lockstep as fast as possible and
    paced at real time: the one fleet clock makes the run independent of the wall clock. The
    two runs fly at the same time (``head_on_runs``, shared with the head-on test in
    tests/test_fleet_scenarios.py), so each also runs beside a CPU-hungry neighbour."""
    results = {}
    for speedup in (0.0, 1.0):
        rc, out, summary, d = head_on_runs[speedup]
        assert rc == 0 and summary is not None, f"{out[-3000:]}\n{vehicle_errors(d)}"
        results[speedup] = summary
    a, b = (_in_sysid_order(comparable(results[s])) for s in (0.0, 1.0))
    assert a == b
    assert results[1.0]["wall_s"] > 0.8 * results[1.0]["sim_s"] - 30  # really paced (startup aside)


def _in_sysid_order(summary: dict) -> dict:
    """The summary without its system ids, which differ between the two runs (each fleet has its
    own free instance numbers): the ``vehicles`` list and the closest pair dropped, every table
    keyed by system id (e.g. ``autopilot_restarts``) as a list in system-id order."""
    s = dict(summary)
    ids = sorted(str(v) for v in s.pop("vehicles"))
    s.pop("min_separation_pair")
    for key, value in s.items():
        if isinstance(value, dict) and value and sorted(value) == ids:
            s[key] = [value[k] for k in sorted(value, key=int)]
    return s


BAD = {
    "syntax": ("[[step]]\nformation = circle\n", "bad.toml:2:"),
    "unknown_formation": ("[[step]]\nformation = \"hexagon\"\n", "formation"),
    "nan_coordinate": ("[[step]]\nformation = \"line\"\nleader = [nan, 0.0, 15.0]\n", "leader"),
    "unknown_key": ("[field]\nr_save = 11.0\n[[step]]\nformation = \"line\"\n", "r_save"),
    "slot_on_obstacle": ("[[step]]\nformation = \"circle\"\nleader = [0.0, 0.0, 15.0]\n"
                         "[[obstacle]]\npoints = [[6.35, -5.0, 15.0], [6.35, 5.0, 15.0]]\n", "step"),
    "rate_not_whole_steps": ("[field]\nrate_hz = 7.0\n[[step]]\nformation = \"line\"\n", "rate_hz"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_mission_exits_2_and_starts_nothing(tmp_path, case):
    text, key = BAD[case]
    mission = tmp_path / "bad.toml"
    mission.write_text(text)
    t0 = time.monotonic()
    proc = subprocess.run(fleet_argv(mission, tmp_path, "zenoh"), cwd=ROOT, capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert "bad mission" in proc.stderr and key in proc.stderr, proc.stderr
    assert str(mission) in proc.stderr
    assert not (tmp_path / "logs").exists()  # no vehicle was started, nothing written
    assert time.monotonic() - t0 < 30


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_signal_stops_every_process_and_still_reports(tmp_path, sig):
    """SIGTERM / Ctrl-C while the fleet takes off: xcell-fleet stops every vehicle (no SITL
    or autopilot left), writes the report of what flew, and exits 128 + signal."""
    mission = tmp_path / "short.toml"
    mission.write_text(SHORT_MISSION)
    argv = fleet_argv(mission, tmp_path, "udp" if sig == signal.SIGTERM else "zenoh", count=2)
    proc = subprocess.Popen(argv, cwd=ROOT, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, bufsize=1)
    lines = []
    try:
        for line in proc.stdout:
            lines.append(line)
            if "phase takeoff" in line:
                break
        descendants = children_of(proc.pid)
        assert len([p for p in descendants if _is_vehicle(p)]) == 2, "".join(lines)
        proc.send_signal(sig)
        rest, _ = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    out = "".join(lines) + rest
    assert proc.returncode == 128 + sig, out[-2000:]
    time.sleep(0.5)
    left = [p for p in descendants if os.path.exists(f"/proc/{p}") and not _is_zombie(p)]
    assert not left, f"processes left: {left}"
    assert (tmp_path / "report" / "summary.json").exists()


def _is_vehicle(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            return b"autopilot.cli.vehicle" in f.read()
    except OSError:
        return False


def _is_zombie(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] == "Z"
    except OSError:
        return True
