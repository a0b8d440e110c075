"""``xcell-mission`` against a real vehicle (``xcell-vehicle`` subprocess, real time).

One vehicle serves the module (instance 150..159, the first whose ports are free; state and
logs in a temporary directory).  Every test that talks to it starts from a known state (it
uploads or clears first).  The file and argument tests need no vehicle: they must fail before
anything is sent.
"""

from __future__ import annotations

import dataclasses
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from autopilot.cli.mission import main, open_link
from autopilot.mavlink.mission import FENCE, MISSION, RALLY
from autopilot.mavlink.missionfiles import load_mission_file, load_plan, load_wpl
from autopilot.mavlink.wire import MAV

DATA = Path(__file__).resolve().parent / "data"
DEMO_PLAN = DATA / "xcell_demo.plan"
DEMO_WPL = DATA / "xcell_demo.waypoints"
ROOT = Path(__file__).resolve().parents[1]
INSTANCES = range(150, 160)


def _bindable(kind: int, port: int) -> bool:
    with socket.socket(socket.AF_INET, kind) as s:
        if kind == socket.SOCK_STREAM:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def _instance_free(n: int) -> bool:
    return (_bindable(socket.SOCK_STREAM, 5760 + 10 * n) and _bindable(socket.SOCK_DGRAM, 4560 + n)
            and _bindable(socket.SOCK_DGRAM, 4660 + n) and _bindable(socket.SOCK_DGRAM, 14540 + n))


def _free_tcp_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def vehicle(tmp_path_factory):
    """(instance, URL) of a started vehicle; stopped (SIGTERM, then SIGKILL) at the end."""
    n = next((k for k in INSTANCES if _instance_free(k)), None)
    if n is None:
        pytest.skip("no free vehicle instance in 150..159")
    tmp = tmp_path_factory.mktemp("vehicle")
    err = open(tmp / "vehicle.err", "w")  # noqa: SIM115 (closed below)
    proc = subprocess.Popen([sys.executable, "-m", "autopilot.cli.vehicle", "--instance", str(n),
                             "--speedup", "1", "--state-dir", str(tmp / "state"),
                             "--log-dir", str(tmp / "logs")],
                            cwd=tmp, stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=err)
    url = f"tcp:127.0.0.1:{5760 + 10 * n}"
    try:
        conn, hb = open_link(url, 60.0)
        # wait until the vehicle knows its home (a download then reports it at seq 0)
        deadline = time.monotonic() + 60.0
        while True:
            conn.mav.command_long_send(hb.get_srcSystem(), hb.get_srcComponent(),
                                       MAV.MAV_CMD_REQUEST_MESSAGE, 0,
                                       MAV.MAVLINK_MSG_ID_HOME_POSITION, 0, 0, 0, 0, 0, 0)
            if conn.recv_match(type="HOME_POSITION", blocking=True, timeout=1.0) is not None:
                break
            assert time.monotonic() < deadline, "no HOME_POSITION"
            assert proc.poll() is None, (tmp / "vehicle.err").read_text()
        conn.close()
        yield n, url
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(15)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        err.close()
    assert proc.poll() is not None


def _no_current(items):
    return [dataclasses.replace(it, current=0) for it in items]


def _run(capsys, *argv: str) -> tuple[int, str, str]:
    rc = main(list(argv))
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


# ------------------------------------------------------------------------------------------
# against the vehicle
# ------------------------------------------------------------------------------------------


def test_demo_plan_uploads_and_downloads_to_plan_and_waypoints_unchanged(vehicle, tmp_path, capsys):
    n, _url = vehicle
    rc, out, err = _run(capsys, "upload", str(DEMO_PLAN), "--instance", str(n))
    assert rc == 0, err
    assert "mission: uploaded 10 items (home + 9)" in out
    assert "fence: uploaded 6 items" in out and "rally: uploaded 2 items" in out
    sent = load_plan(DEMO_PLAN)

    plan_path, wpl_path = tmp_path / "back.plan", tmp_path / "back.waypoints"
    assert _run(capsys, "download", str(plan_path), "-I", str(n))[0] == 0
    rc, out, err = _run(capsys, "download", str(wpl_path), "-I", str(n))
    assert rc == 0, err
    assert f"saved {wpl_path}" in out

    got = load_plan(plan_path)
    # seq 0 is the vehicle's own home (it replaces the planned home), the mission follows
    assert len(got.mission) == len(sent.mission)
    assert _no_current(got.mission[1:]) == _no_current(sent.mission[1:])
    assert got.fence == sent.fence and got.rally == sent.rally
    home_lat, home_lon, _alt = got.home
    assert (home_lat, home_lon) != (0.0, 0.0)
    assert abs(home_lat - sent.home[0]) < 0.05 and abs(home_lon - sent.home[1]) < 0.05

    wpl = load_wpl(wpl_path)
    assert _no_current(wpl) == _no_current(got.mission)
    assert [it.current for it in wpl] == [0, 1] + [0] * (len(wpl) - 2)  # current item 1


def test_waypoint_file_replaces_only_the_mission_list(vehicle, tmp_path, capsys):
    n, _url = vehicle
    assert _run(capsys, "upload", str(DEMO_PLAN), "-I", str(n))[0] == 0
    rc, out, err = _run(capsys, "upload", str(DEMO_WPL), "-I", str(n))
    assert rc == 0, err
    assert out.strip() == f"mission: uploaded 8 items (home + 7) to vehicle {n + 1}"
    back = tmp_path / "mixed.plan"
    assert _run(capsys, "download", str(back), "-I", str(n))[0] == 0
    got = load_plan(back)
    assert _no_current(got.mission[1:]) == _no_current(load_wpl(DEMO_WPL)[1:])
    demo = load_plan(DEMO_PLAN)
    assert got.fence == demo.fence and got.rally == demo.rally


def test_clear_empties_the_chosen_list_and_keeps_the_others(vehicle, tmp_path, capsys):
    n, _url = vehicle
    assert _run(capsys, "upload", str(DEMO_PLAN), "-I", str(n))[0] == 0
    rc, out, err = _run(capsys, "clear", "--type", "fence", "-I", str(n))
    assert rc == 0, err
    assert "fence: cleared" in out
    back = tmp_path / "a.plan"
    assert _run(capsys, "download", str(back), "-I", str(n))[0] == 0
    got = load_plan(back)
    assert got.fence == [] and len(got.rally) == 2 and len(got.mission) == 10

    assert _run(capsys, "clear", "-I", str(n))[0] == 0  # default: the mission
    assert _run(capsys, "download", str(back), "-I", str(n))[0] == 0
    got = load_plan(back)
    assert len(got.mission) == 1 and len(got.rally) == 2  # home only

    assert _run(capsys, "clear", "--type", "all", "-I", str(n))[0] == 0
    assert _run(capsys, "download", str(back), "-I", str(n))[0] == 0
    got = load_plan(back)
    assert len(got.mission) == 1 and got.fence == [] and got.rally == []


def test_vehicle_refusal_exits_3_with_the_ack_result_and_its_reason(vehicle, tmp_path, capsys):
    n, _url = vehicle
    assert _run(capsys, "upload", str(DEMO_PLAN), "-I", str(n))[0] == 0
    # 51 rally points: a valid file, but the vehicle holds at most 50
    lines = ["QGC WPL 110"] + [f"{i}\t0\t3\t5100\t0\t0\t0\t0\t42.36{i:02d}\t-71.09\t20\t1"
                               for i in range(51)]
    path = tmp_path / "rally51.waypoints"
    path.write_text("\n".join(lines) + "\n")
    rc, out, err = _run(capsys, "upload", str(path), "-I", str(n))
    assert rc == 3
    assert "MAV_MISSION_NO_SPACE" in err and "50" in err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1
    back = tmp_path / "after.plan"
    assert _run(capsys, "download", str(back), "-I", str(n))[0] == 0
    assert load_plan(back).rally == load_plan(DEMO_PLAN).rally  # unchanged


def test_udp_link_downloads_the_same_lists(vehicle, tmp_path, capsys):
    n, _url = vehicle
    assert _run(capsys, "upload", str(DEMO_PLAN), "-I", str(n))[0] == 0
    back = tmp_path / "udp.plan"
    # the vehicle's udpout link to 14540+N: listen there and answer its sender
    rc, _out, err = _run(capsys, "download", str(back), "--connect", f"udpin:127.0.0.1:{14540 + n}")
    assert rc == 0, err
    got, demo = load_plan(back), load_plan(DEMO_PLAN)
    assert _no_current(got.mission[1:]) == _no_current(demo.mission[1:])
    assert got.fence == demo.fence and got.rally == demo.rally


def test_console_entry_point_runs_as_a_process(vehicle, tmp_path):
    n, url = vehicle
    out = tmp_path / "fence.waypoints"
    proc = subprocess.run([sys.executable, "-m", "autopilot.cli.mission", "download", str(out),
                           "--type", "fence", "--connect", url], capture_output=True, text=True,
                          timeout=60, cwd=ROOT)
    assert proc.returncode == 0, proc.stderr
    items = load_mission_file(out).fence
    assert items and all(it.mission_type == FENCE for it in items)


# ------------------------------------------------------------------------------------------
# no vehicle needed
# ------------------------------------------------------------------------------------------


def test_broken_files_exit_2_with_file_and_line_before_connecting(tmp_path, capsys):
    nowhere = f"tcp:127.0.0.1:{_free_tcp_port()}"
    broken = tmp_path / "broken.plan"
    broken.write_text('{\n  "fileType": "Plan",\n  "version": 1,\n  "mission": {\n    "items": [\n}\n')
    t0 = time.monotonic()
    rc, _out, err = _run(capsys, "upload", str(broken), "--connect", nowhere, "--timeout", "5")
    assert rc == 2 and time.monotonic() - t0 < 2.0  # refused without waiting for a vehicle
    assert f"{broken}:6: invalid JSON" in err and "Traceback" not in err

    bad_lat = tmp_path / "bad_lat.waypoints"
    bad_lat.write_text("QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t42.36\t-71.09\t6\t1\n"
                       "1\t0\t3\t16\t0\t0\t0\t0\t95.0\t-71.09\t20\t1\n")
    rc, _out, err = _run(capsys, "upload", str(bad_lat), "--connect", nowhere)
    assert rc == 2 and f"{bad_lat}:3:" in err and "latitude" in err

    rc, _out, err = _run(capsys, "upload", str(tmp_path / "missing.plan"), "--connect", nowhere)
    assert rc == 2 and "file not found" in err

    rc, _out, err = _run(capsys, "upload", str(DEMO_WPL), "--type", "rally", "--connect", nowhere)
    assert rc == 2 and "unsupported rally command" in err


def test_bad_arguments_exit_2(tmp_path, capsys):
    cases = [
        (["upload", str(DEMO_PLAN), "--type", "everything"], "invalid choice"),
        (["download", str(tmp_path / "x.waypoints"), "--type", "all"], "--type all"),
        (["upload", str(DEMO_WPL), "--type", "all"], "--type all"),
        (["clear", "--timeout", "0"], "--timeout"),
        (["clear", "--connect", "/dev/ttyUSB0"], "--connect"),
        (["clear", "--instance", "500"], "--instance"),
        (["download", str(tmp_path / "no" / "such" / "dir.plan")], "does not exist"),
        ([], "required"),
    ]
    for argv, text in cases:
        rc, _out, err = _run(capsys, *argv)
        assert rc == 2, argv
        assert text in err and err.startswith("xcell-mission: "), (argv, err)


def test_no_vehicle_exits_3_after_the_timeout(capsys):
    url = f"tcp:127.0.0.1:{_free_tcp_port()}"
    t0 = time.monotonic()
    rc, _out, err = _run(capsys, "clear", "--connect", url, "--timeout", "1.0")
    elapsed = time.monotonic() - t0
    assert rc == 3
    assert 1.0 <= elapsed < 5.0
    assert f"no vehicle at {url} within 1 s" in err and "Traceback" not in err


def test_silent_udp_link_exits_3_after_the_timeout(capsys):
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    t0 = time.monotonic()
    rc, _out, err = _run(capsys, "upload", str(DEMO_PLAN), "--connect", f"udpin:127.0.0.1:{port}",
                         "--timeout", "1.0")
    assert rc == 3 and time.monotonic() - t0 >= 1.0
    assert "no vehicle HEARTBEAT within 1 s" in err


def test_mission_types_of_the_demo_files_are_what_the_cli_sends():
    # the upload defaults: a .plan sends all three lists, a waypoint file its own list
    from autopilot.cli.mission import read_plan_file

    assert read_plan_file(str(DEMO_PLAN), None)[1] == (MISSION, FENCE, RALLY)
    assert read_plan_file(str(DEMO_WPL), None)[1] == (MISSION,)
    assert read_plan_file(str(DEMO_PLAN), "rally")[1] == (RALLY,)
