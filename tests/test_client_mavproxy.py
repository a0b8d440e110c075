"""Acceptance: the real, unmodified MAVProxy drives a real ``xcell-vehicle`` (ARCHITECTURE §7).

MAVProxy (``mavproxy.py --master tcp:127.0.0.1:PORT``, no console, no map, no logs) is typed
at through its shell on a pipe; what it prints is one half of each check, the other half is
the vehicle's own state read over a second pymavlink TCP client (``tests.clients.SideLink``):
the mode in HEARTBEAT, the parameter value, the mission downloaded item by item, the local
position.  The tests share one vehicle and one MAVProxy and run in file order (the flight
comes last).  Lockstep sim at ``--speedup 0`` (as fast as the pair can; MAVProxy copes).
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import pytest

from sitl.common.geodesy import LocalFrame
from tests.clients import MavProxy, SideLink, mavproxy_executable, read_wpl

pytest.importorskip("MAVProxy", reason="MAVProxy is not installed (the project's test extra lists it)")
if mavproxy_executable() is None:
    pytest.skip("mavproxy.py is not on this environment's PATH", allow_module_level=True)

SPEEDUP = 0.0
WAYPOINTS = Path(__file__).parent / "data" / "xcell_demo.waypoints"
COPTER_MODES = {"STABILIZE": 0, "ALT_HOLD": 2, "AUTO": 3, "GUIDED": 4, "LOITER": 5, "RTL": 6, "LAND": 9}


@pytest.fixture(scope="module")
def session(tmp_path_factory):
    """One vehicle and one MAVProxy connected to it, both stopped at the end of the module."""
    tmp = tmp_path_factory.mktemp("mavproxy")
    link = SideLink(tmp / "vehicle", speedup=SPEEDUP, wall_timeout_s=300.0)
    mp = None
    try:
        mp = MavProxy(link.port, tmp / "mavproxy")
        # connected and the full parameter download done (MAVProxy fetches all on connect)
        mp.expect(link, r"Received \d+ parameters", 0, sim_timeout_s=60.0)
        yield link, mp
    finally:
        if mp is not None:
            mp.stop()
        link.stop()


def test_mavproxy_detects_the_vehicle_and_downloads_every_parameter(session):
    link, mp = session
    assert mp.find(rf"Detected vehicle {link.sysid}:1"), mp.output()
    received = int(mp.find(r"Received (\d+) parameters").group(1))
    assert received == link.param("WPNAV_SPEED").param_count


def test_mode_command_lists_copter_modes_and_switches_the_vehicle_by_name(session):
    link, mp = session
    mark = mp.send("mode")
    listed = mp.expect(link, r"Available modes:\s*(.*)", mark).group(1)
    assert set(COPTER_MODES) <= {m.strip() for m in listed.split(",")}, listed
    for name in ("LOITER", "GUIDED"):
        mark = mp.send(f"mode {name}")
        mp.expect(link, r"DO_SET_MODE: ACCEPTED", mark)
        link.wait(lambda n=name: link.custom_mode() == COPTER_MODES[n], 5.0, f"HEARTBEAT in {name}")
        mp.expect(link, rf"^(?:\S+> )*Mode {name}$", mark)  # MAVProxy names the mode from HEARTBEAT


def test_param_set_then_show_changes_the_vehicle_parameter(session):
    link, mp = session
    before = link.param("WPNAV_SPEED").param_value
    assert before != 700.0
    mp.send("param set WPNAV_SPEED 700")
    link.wait(lambda: link.param("WPNAV_SPEED").param_value == 700.0, 10.0, "WPNAV_SPEED = 700 on the vehicle")
    mark = mp.send("param show WPNAV_SPEED")
    mp.expect(link, r"WPNAV_SPEED\s+700(\.0*)?\b", mark)


def _same_item(vehicle_item, file_item) -> bool:
    _seq, _cur, frame, cmd, p1, p2, p3, p4, lat, lon, alt, auto = file_item
    return (vehicle_item.command == cmd and vehicle_item.frame == frame and vehicle_item.autocontinue == auto
            and all(math.isclose(a, b, abs_tol=1e-4) for a, b in zip(
                (vehicle_item.param1, vehicle_item.param2, vehicle_item.param3, vehicle_item.param4),
                (p1, p2, p3, p4)))
            and vehicle_item.x == round(lat * 1e7) and vehicle_item.y == round(lon * 1e7)
            and math.isclose(vehicle_item.z, alt, abs_tol=1e-3))


def test_wp_load_uploads_the_file_and_wp_list_reads_it_back(session):
    link, mp = session
    planned = read_wpl(WAYPOINTS)
    mark = mp.send(f"wp load {WAYPOINTS}")
    mp.expect(link, rf"Sent all {len(planned)} waypoints", mark)
    mp.expect(link, r"MISSION_ACK: TYPE_MISSION: ACCEPTED", mark)
    # the vehicle's stored mission, downloaded independently
    stored = link.download_mission()
    assert len(stored) == len(planned)
    for got, want in zip(stored[1:], planned[1:]):
        assert _same_item(got, want), (got, want)
    home = link.home()
    assert (stored[0].x, stored[0].y) == (home.latitude, home.longitude)  # slot 0 is the home (ArduPilot)
    # MAVProxy's own download: one line per item, "CMD FRAME LAT LON ALT p1=.. p2=.. p3=.. p4=.. cur=.. auto=.."
    mark = mp.send("wp list")
    mp.expect(link, rf"Requesting {len(planned)} waypoints", mark)
    row = r"^(?:\S+> )*(\d+) (\d+) (-?[\d.]+) (-?[\d.]+) (-?[\d.]+) p1="

    def rows():
        out = [re.search(row, line) for line in mp.lines[mark:]]
        out = [m for m in out if m]
        return out if len(out) >= len(planned) else None

    listed = link.wait(rows, 30.0, "wp list rows")[:len(planned)]
    for m, want in zip(listed[1:], planned[1:]):
        cmd, frame, lat, lon, alt = int(m.group(1)), int(m.group(2)), *(float(m.group(k)) for k in (3, 4, 5))
        assert (cmd, frame) == (want[3], want[2]), m.group(0)
        assert math.isclose(lat, want[8], abs_tol=1e-7) and math.isclose(lon, want[9], abs_tol=1e-7), m.group(0)
        assert math.isclose(alt, want[10], abs_tol=1e-3), m.group(0)


def test_arm_throttle_takeoff_rtl_and_land_fly_the_vehicle(session):
    link, mp = session
    mp.send("mode GUIDED")
    link.wait(lambda: link.custom_mode() == COPTER_MODES["GUIDED"], 5.0, "GUIDED")
    n_home, e_home, z_ground = link.position_ned()  # home is set where it arms
    mark = mp.send("arm throttle")
    mp.expect(link, r"COMPONENT_ARM_DISARM: ACCEPTED", mark)
    link.wait(link.armed, 5.0, "armed in HEARTBEAT")
    mp.expect(link, r"\bARMED\b", mark)
    # "takeoff 10" at once, while the rotor runs up (~10 s of sim time): accepted, IN_PROGRESS
    # until the rotor is at speed and the climb done, then the final ACK at the height
    mark = mp.send("takeoff 10")
    ack = mp.expect(link, r"NAV_TAKEOFF: (\w+)", mark).group(1)
    assert ack == "IN_PROGRESS", mp.output(mark)
    # the vehicle took it during the run-up (its STATUSTEXT says the climb waits for the rotor)
    link.wait(lambda: any("when the rotor is at speed" in m.text for m in link.msgs("STATUSTEXT")), 5.0,
              "the take-off accepted during the rotor run-up")
    link.wait(lambda: link.position_ned()[2] < z_ground - 9.5, 60.0, "10 m above the take-off point")
    mp.expect(link, r"Takeoff complete", mark)
    mp.expect(link, r"NAV_TAKEOFF: ACCEPTED", mark)
    assert not mp.find(r"NAV_TAKEOFF: (?!IN_PROGRESS|ACCEPTED)", mark), mp.output(mark)
    # fly 20 m north with MAVProxy's "guided LAT LON ALT" (a MISSION_ITEM_INT with current=2)
    gp = link.last("GLOBAL_POSITION_INT")
    here = LocalFrame(gp.lat * 1e-7, gp.lon * 1e-7, 0.0)
    lat, lon, _ = here.ned_to_lla(20.0, 0.0, 0.0)
    n0, e0, _ = link.position_ned()
    mp.send(f"guided {lat:.7f} {lon:.7f} 10")
    link.wait(lambda: math.hypot(link.position_ned()[0] - (n0 + 20.0), link.position_ned()[1] - e0) < 2.0,
              30.0, "the guided point 20 m north")
    # then RTL by the mode name typed as a command
    mark = mp.send("rtl")
    mp.expect(link, r"DO_SET_MODE: ACCEPTED", mark)
    link.wait(lambda: link.custom_mode() == COPTER_MODES["RTL"], 5.0, "RTL in HEARTBEAT")
    mp.expect(link, r"^(?:\S+> )*Mode RTL$", mark)
    # RTL climbs to RTL_ALT (15 m) and flies home; once over home, mode LAND: down and disarmed.
    # (MAVProxy's bare "land" command is MAV_CMD_DO_LAND_START, a jump to a mission landing
    # sequence, not a mode change: on a copter the LAND mode is what lands.)
    def over_home_at_rtl_alt():
        n, e, z = link.position_ned()
        return math.hypot(n - n_home, e - e_home) < 2.0 and z < z_ground - 12.0

    link.wait(over_home_at_rtl_alt, 40.0, "RTL back over home at RTL_ALT")
    mark = mp.send("mode LAND")
    mp.expect(link, r"DO_SET_MODE: ACCEPTED", mark)
    link.wait(lambda: link.custom_mode() == COPTER_MODES["LAND"], 5.0, "LAND in HEARTBEAT")
    link.wait(lambda: not link.armed(), 90.0, "landed and disarmed")
    mp.expect(link, r"\bDISARMED\b", mark)
    n, e, z = link.position_ned()
    assert abs(z - z_ground) < 0.5 and math.hypot(n - n_home, e - e_home) < 3.0
