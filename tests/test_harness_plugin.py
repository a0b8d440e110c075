"""The pytest plugin as a user meets it: a test file in a directory outside the repository, run
with ``python -m pytest`` there, using only the installed package (entry point ``pytest11``).

One user test flies (arm and take off at once, hover, judge the SITL truth log while the SITL
still runs), one starts a fleet of two (indirect parametrisation); one fails on purpose, and
its report must name the truth log and the .tlog files of its vehicle, which must exist.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

USER_TESTS = '''
import pytest


def test_take_off_and_hover(xcell_vehicle):
    v = xcell_vehicle
    v.set_mode("GUIDED")
    v.arm()
    v.takeoff(10.0)                           # returns at the vehicle's final ACK, at 10 m
    v.wait_sim(5.0)                           # five seconds of simulated hover
    header, truth = v.truth()                 # the SITL truth log so far
    hover = truth[truth["t_s"] > truth["t_s"][-1] - 5.0]
    assert abs(-hover["z_d"] - 10.0).max() < 1.0
    assert v.mavlink.target_system == v.sysid == v.instance + 1


@pytest.mark.parametrize("xcell_fleet", [2], indirect=True)
def test_a_fleet_of_two(xcell_fleet):
    assert len(xcell_fleet) == 2
    assert len({v.sysid for v in xcell_fleet}) == 2 and len({v.instance for v in xcell_fleet}) == 2
    xcell_fleet.wait_sim(2.0)
    for k, v in enumerate(xcell_fleet):  # seeds 0, 1 (the truth log's name says it), each its own log
        header, truth = v.truth()
        assert f"-seed{k}-" in v.truth_path and header["instance"] == v.instance
        assert truth["t_s"][-1] >= 1.5 and v.sim_s >= 2.0


@pytest.mark.xcell_vehicle(seed=7)
def test_that_fails_on_purpose(xcell_vehicle):
    xcell_vehicle.wait_sim(1.0)
    header, truth = xcell_vehicle.truth()
    assert header["seed"] == 7 or header["instance"] == xcell_vehicle.instance
    assert truth["z_d"].min() < -100.0, "the helicopter never flew (on purpose)"
'''


def test_user_tests_in_a_foreign_directory_fly_and_a_failure_names_its_logs(tmp_path):
    (tmp_path / "test_my_mission.py").write_text(USER_TESTS)
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTEST_ADDOPTS")}
    r = subprocess.run([sys.executable, "-m", "pytest", "-p", "no:cacheprovider",
                        "--xcell-log-dir", str(tmp_path / "runs"), "test_my_mission.py"],
                       cwd=tmp_path, env=env, capture_output=True, text=True, timeout=400)
    out = r.stdout + r.stderr
    assert r.returncode == 1, out  # one test failed (the one meant to)
    assert re.search(r"1 failed, 2 passed", out), out
    assert "rootdir: " + str(tmp_path) in out, out  # not the repository's configuration
    # the failing test's report names its logs, and they exist
    assert "xcell logs" in out, out
    truth = re.findall(r"truth log: (\S+\.truth)", out)
    tlogs = re.findall(r"tlog: +(\S+\.tlog)", out)
    assert len(truth) == 1 and tlogs, out
    assert Path(truth[0]).is_file() and all(Path(t).is_file() for t in tlogs), out
    assert "test_that_fails_on_purpose" in truth[0], truth
