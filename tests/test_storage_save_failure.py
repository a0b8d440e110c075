"""A parameter or mission save that fails (disk full, state directory removed) is reported,
keeps the value in memory, and is made good by the next save once the disk is back."""

from __future__ import annotations

import json
import shutil

from pymavlink.dialects.v20 import common as mavlink2

from autopilot.mavlink.mission import MISSION, MissionItem
from autopilot.vehicle_services import VehicleServices


def _waypoints(n: int) -> list[MissionItem]:
    return [MissionItem(k, mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mavlink2.MAV_CMD_NAV_WAYPOINT,
                        x=int(423000000 + 1000 * k), y=-710000000, z=10.0) for k in range(n)]


def _break(services: VehicleServices) -> None:
    """A plain file where the state directory was: every write fails (even for root)."""
    shutil.rmtree(services.dir)
    services.dir.write_text("not a directory")


def _repair(services: VehicleServices) -> None:
    services.dir.unlink()
    services.dir.mkdir()


def test_failed_parameter_save_is_reported_and_saved_when_the_disk_is_back(tmp_path):
    services = VehicleServices(0, tmp_path)
    texts: list[str] = []
    services.on_save_error = texts.append
    _break(services)
    services.registry.set("WPNAV_SPEED", 700.0)
    assert services.save_errors == 1
    assert texts and texts[0].startswith("Param save failed")
    assert services.registry.get("WPNAV_SPEED") == 700.0  # kept in memory
    _repair(services)
    services.registry.set("WPNAV_ACCEL", 300.0)  # the next save writes every non-default value
    saved = json.loads((services.dir / "params.json").read_text())["values"]
    assert saved["WPNAV_SPEED"] == 700.0 and saved["WPNAV_ACCEL"] == 300.0
    assert VehicleServices(0, tmp_path).registry.get("WPNAV_SPEED") == 700.0


def test_failed_mission_save_is_reported_and_the_list_kept(tmp_path):
    services = VehicleServices(1, tmp_path)
    texts: list[str] = []
    services.on_save_error = texts.append
    _break(services)
    services.missions.commit(MISSION, _waypoints(3))
    assert services.save_errors == 1 and texts[0].startswith("Mission save failed")
    assert len(services.missions.items(MISSION)) == 3
    _repair(services)
    services.missions.commit(MISSION, _waypoints(4))
    assert len(VehicleServices(1, tmp_path).missions.items(MISSION)) == 4
