"""``xcell-mission run``: the shipped example missions fly to the end with a report; a mission
with an item it cannot reach times out on sim time (exit 1, the summary says why); a broken
file exits 2 before any vehicle is started.

Each run is the console script as a user types it, in a temporary directory, on a lockstep
vehicle (``--speedup 0``) at a free instance.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from autopilot.harness.children import console_script
from sitl.common.geodesy import LocalFrame

DATA = Path(__file__).resolve().parent / "data"
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def mission_run(tmp_path: Path, *args: str, timeout_s: float = 900.0) -> tuple[subprocess.CompletedProcess, Path]:
    report = tmp_path / "report"
    argv = [*console_script("xcell-mission", "autopilot.cli.mission"), "run", *args, "--report", str(report)]
    r = subprocess.run(argv, cwd=tmp_path, capture_output=True, text=True, timeout=timeout_s)
    return r, report


def _check_report(r: subprocess.CompletedProcess, report: Path, nav_seqs: list[int]) -> dict:
    out = r.stdout + r.stderr
    assert r.returncode == 0, out[-4000:]
    s = json.loads((report / "summary.json").read_text())
    assert s["completed"] is True and s["failsafes"] == [], s["reason"]
    reached = [it["seq"] for it in s["items_reached"]]
    assert set(nav_seqs) <= set(reached), (nav_seqs, reached)
    times = [it["t_s"] for it in s["items_reached"]]
    assert times == sorted(times) and times[0] > 0 and times[-1] <= s["sim_s"]
    assert s["t_disarmed_s"] is not None and s["t_disarmed_s"] > times[-1]
    assert s["sim_s"] > 0 and s["wall_s"] > 0
    assert s["cross_track_source"] == "SITL truth log"
    assert math.isfinite(s["max_cross_track_m"]) and 0.0 < s["max_cross_track_m"] < 6.0, s["legs"]
    assert s["legs"] and max(lg["max_cross_track_m"] for lg in s["legs"]) == s["max_cross_track_m"]
    for name in ("track.png", "height_speed.png"):
        data = (report / name).read_bytes()
        assert data[:8] == PNG_MAGIC and len(data) > 20_000, name
    assert Path(s["truth_log"]).is_file() and all(Path(t).is_file() for t in s["tlogs"])
    # progress on the terminal while it flew
    assert "reached item #" in r.stdout and "COMPLETED" in r.stdout, r.stdout[-2000:]
    return s


def test_shipped_waypoint_file_flies_to_the_end_with_a_report(tmp_path):
    r, report = mission_run(tmp_path, str(DATA / "xcell_demo.waypoints"))
    # the navigation items of the file: TAKEOFF, WAYPOINT x2, LOITER_TURNS, WAYPOINT, LAND
    s = _check_report(r, report, [1, 2, 3, 4, 6, 7])
    assert s["max_height_m"] == pytest.approx(30.0, abs=1.5)  # the loiter item's altitude


@pytest.mark.slow  # ~65-80 s of wall time on a quiet machine: --runslow
def test_shipped_plan_flies_to_the_end_with_a_report(tmp_path):
    plan = json.loads((DATA / "xcell_demo.plan").read_text())
    items = plan["mission"]["items"]
    nav = [k + 1 for k, it in enumerate(items) if 16 <= it["command"] <= 99]  # seq 0 is home
    s = _check_report(*mission_run(tmp_path, str(DATA / "xcell_demo.plan")), nav)
    assert s["landed_by_runner"] is False  # the plan ends with its own landing


def test_an_unreachable_item_times_out_on_sim_time_with_exit_1_and_says_why(tmp_path):
    home = (42.3601, -71.0942, 6.5)
    far_lat, far_lon, _ = LocalFrame(*home).ned_to_lla(20_000.0, 0.0, 0.0)  # 20 km north
    wpl = tmp_path / "far.waypoints"
    wpl.write_text("QGC WPL 110\n"
                   f"0\t1\t0\t16\t0\t0\t0\t0\t{home[0]}\t{home[1]}\t{home[2]}\t1\n"
                   "1\t0\t3\t22\t0\t0\t0\t0\t0\t0\t10\t1\n"
                   f"2\t0\t3\t16\t0\t0\t0\t0\t{far_lat:.7f}\t{far_lon:.7f}\t10\t1\n"
                   f"3\t0\t3\t21\t0\t0\t0\t0\t{home[0]}\t{home[1]}\t0\t1\n")
    r, report = mission_run(tmp_path, str(wpl), "--timeout-sim", "40", timeout_s=400.0)
    assert r.returncode == 1, (r.stdout + r.stderr)[-3000:]
    s = json.loads((report / "summary.json").read_text())
    assert s["completed"] is False
    assert s["reason"].startswith("timeout") and "[2, 3]" in s["reason"], s["reason"]
    assert [it["seq"] for it in s["items_reached"]] == [1]  # the take-off, then the long leg
    assert 40.0 <= s["sim_s"] < 45.0, s["sim_s"]  # stopped on sim time, not later
    assert (report / "track.png").read_bytes()[:8] == PNG_MAGIC
    assert "NOT COMPLETED" in r.stdout


HOME_LINE = "0\t1\t0\t16\t0\t0\t0\t0\t42.36\t-71.09\t6\t1\n"


@pytest.mark.parametrize("name, text, says", [
    ("broken.waypoints", "QGC WPL 110\n" + HOME_LINE + "1\t0\t3\tXX\n", "broken.waypoints"),
    ("broken.plan", '{"fileType": "Plan", "mission": {"items": [', "broken.plan"),
    ("only_home.waypoints", "QGC WPL 110\n" + HOME_LINE, "no navigation item"),
    ("missing.plan", None, "file not found"),
])
def test_a_broken_mission_file_exits_2_with_a_clear_message_and_starts_nothing(tmp_path, name, text, says):
    path = tmp_path / name
    if text is not None:
        path.write_text(text)
    r, report = mission_run(tmp_path, str(path), timeout_s=60.0)
    assert r.returncode == 2, r.stdout + r.stderr
    assert says in r.stderr and "Traceback" not in r.stderr, r.stderr
    assert len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert not report.exists()  # refused before a vehicle or a report


def test_run_is_listed_beside_the_existing_subcommands():
    r = subprocess.run([sys.executable, "-m", "autopilot.cli.mission", "--help"], capture_output=True, text=True,
                       timeout=60)
    assert r.returncode == 0 and "{upload,download,clear,run}" in r.stdout, r.stdout


def test_connect_flies_a_vehicle_started_elsewhere_and_says_there_is_no_truth_log(tmp_path):
    from autopilot.harness.launch import VehicleConfig, VehicleProcess, free_instances

    (n,) = free_instances(1)
    home = (42.3572, -71.0963, 5.0)  # the SITL's default home, where this vehicle starts
    wpl = tmp_path / "hop.waypoints"
    wpl.write_text("QGC WPL 110\n"
                   f"0\t1\t0\t16\t0\t0\t0\t0\t{home[0]}\t{home[1]}\t{home[2]}\t1\n"
                   "1\t0\t3\t22\t0\t0\t0\t0\t0\t0\t4\t1\n"
                   "2\t0\t3\t21\t0\t0\t0\t0\t0\t0\t0\t1\n")
    with VehicleProcess(VehicleConfig(instance=n, log_dir=str(tmp_path / "logs"), state_dir=str(tmp_path / "st"))) as v:
        r, report = mission_run(tmp_path, str(wpl), "--connect", f"tcp:127.0.0.1:{v.tcp_port}",
                                "--timeout-sim", "120", timeout_s=600.0)
        assert v.alive()  # not ours to stop
    assert r.returncode == 0, (r.stdout + r.stderr)[-3000:]
    s = json.loads((report / "summary.json").read_text())
    assert s["completed"] and [it["seq"] for it in s["items_reached"]] == [1, 2]
    assert s["max_cross_track_m"] is None and s["cross_track_source"].startswith("none")
    assert (report / "track.png").read_bytes()[:8] == PNG_MAGIC  # from the vehicle's own positions
