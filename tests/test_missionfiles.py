"""QGroundControl .plan and QGC WPL 110 files: loading, saving, round trips, error reports."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from autopilot.mavlink.mission import (
    DO_JUMP,
    FENCE,
    FENCE_CIRCLE_EXCLUSION,
    FENCE_POLYGON_INCLUSION,
    FENCE_RETURN_POINT,
    FRAME_GLOBAL,
    FRAME_GLOBAL_RELATIVE_ALT,
    MISSION,
    NAV_TAKEOFF,
    NAV_WAYPOINT,
    RALLY,
    RALLY_POINT,
    MissionItem,
    MissionStore,
)
from autopilot.mavlink.missionfiles import (
    MissionFileError,
    MissionPlan,
    format_wpl,
    load_mission_file,
    load_plan,
    load_wpl,
    parse_plan,
    parse_wpl,
    plan_to_dict,
    save_mission_file,
    save_plan,
    save_wpl,
)

DATA = Path(__file__).parent / "data"
DEMO_PLAN = DATA / "xcell_demo.plan"
DEMO_WPL = DATA / "xcell_demo.waypoints"


def demo_doc() -> dict:
    return json.loads(DEMO_PLAN.read_text())


def write(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text)
    return p


def line_of(text: str, needle: str, occurrence: int = 1) -> int:
    pos = -1
    for _ in range(occurrence):
        pos = text.index(needle, pos + 1)
    return text.count("\n", 0, pos) + 1


# ------------------------------------------------------------------------------------------
# loading the shipped examples
# ------------------------------------------------------------------------------------------


def test_demo_plan_loads_home_mission_fence_and_rally():
    plan = load_plan(DEMO_PLAN)
    assert plan.home == pytest.approx((42.3601, -71.0942, 6.5))
    m = plan.mission
    assert [it.seq for it in m] == list(range(10))
    assert m[0].command == NAV_WAYPOINT and m[0].frame == FRAME_GLOBAL  # home slot
    assert m[1].command == NAV_TAKEOFF and m[1].z == 20.0 and math.isnan(m[1].param4)
    assert (m[3].x, m[3].y) == (423608000, -710950000)
    jump = m[7]
    assert jump.command == DO_JUMP and jump.param1 == 3.0 and jump.param2 == 1.0
    assert all(it.mission_type == MISSION for it in m)

    fence = plan.fence
    assert [it.command for it in fence] == [FENCE_POLYGON_INCLUSION] * 4 + [
        FENCE_CIRCLE_EXCLUSION, FENCE_RETURN_POINT]
    assert all(it.param1 == 4.0 for it in fence[:4])
    assert fence[4].param1 == 15.0 and fence[5].z == 30.0
    assert all(it.mission_type == FENCE for it in fence)

    assert [(it.command, it.frame, it.z) for it in plan.rally] == [
        (RALLY_POINT, FRAME_GLOBAL_RELATIVE_ALT, 20.0), (RALLY_POINT, FRAME_GLOBAL_RELATIVE_ALT,
                                                         25.0)]


def test_demo_lists_are_accepted_by_the_vehicle_store():
    plan = load_plan(DEMO_PLAN)
    store = MissionStore()
    for t in (MISSION, FENCE, RALLY):
        store.commit(t, plan.items(t))
        assert store.items(t) == tuple(plan.items(t))
    wpl = load_wpl(DEMO_WPL)
    store.commit(MISSION, wpl)
    assert len(store.executable_items()) == len(wpl) - 1


def test_demo_waypoints_file_loads_with_home_at_line_zero():
    items = load_wpl(DEMO_WPL)
    assert len(items) == 8 and all(it.mission_type == MISSION for it in items)
    assert (items[0].x, items[0].y, items[0].z, items[0].frame) == (423601000, -710942000,
                                                                     6.5, FRAME_GLOBAL)
    assert items[4].command == mavlink2.MAV_CMD_NAV_LOITER_TURNS and items[4].param1 == 2.0
    assert items[5].command == mavlink2.MAV_CMD_DO_CHANGE_SPEED and items[5].param2 == 3.0


def test_doJumpId_is_translated_to_the_target_seq():
    doc = demo_doc()
    ids = [7, 13, 21, 30, 31, 40, 50, 51, 60]  # QGC numbering is not always seq
    for item, new_id in zip(doc["mission"]["items"], ids, strict=True):
        item["doJumpId"] = new_id
    doc["mission"]["items"][6]["params"][0] = 21  # jump to the first waypoint
    plan = parse_plan(json.dumps(doc))
    assert plan.mission[7].command == DO_JUMP and plan.mission[7].param1 == 3.0


# ------------------------------------------------------------------------------------------
# round trips
# ------------------------------------------------------------------------------------------


def test_plan_save_load_round_trip(tmp_path):
    plan = load_plan(DEMO_PLAN)
    out = tmp_path / "copy.plan"
    save_plan(out, plan)
    again = load_plan(out)
    assert again == plan
    doc = json.loads(out.read_text())
    assert doc["fileType"] == "Plan" and doc["mission"]["version"] == 2
    assert doc["mission"]["vehicleType"] == mavlink2.MAV_TYPE_HELICOPTER
    assert doc["mission"]["items"][0]["params"][3] is None  # NaN as null, like QGC
    assert len(doc["geoFence"]["polygons"][0]["polygon"]) == 4


def test_wpl_save_load_round_trip(tmp_path):
    items = load_wpl(DEMO_WPL)
    out = tmp_path / "copy.waypoints"
    save_wpl(out, items)
    assert load_wpl(out) == items
    assert out.read_text().splitlines()[0] == "QGC WPL 110"


def test_plan_mission_survives_conversion_to_wpl(tmp_path):
    plan = load_plan(DEMO_PLAN)
    text = format_wpl(plan.mission)
    assert parse_wpl(text) == plan.mission


def test_fence_and_rally_wpl_files_are_recognised(tmp_path):
    plan = load_plan(DEMO_PLAN)
    fence_file = write(tmp_path, "fence.txt", format_wpl(plan.fence))
    rally_file = write(tmp_path, "rally.txt", format_wpl(plan.rally))
    assert load_wpl(fence_file) == plan.fence
    assert load_wpl(rally_file) == plan.rally
    assert load_mission_file(fence_file).fence == plan.fence


def test_load_mission_file_detects_the_format(tmp_path):
    assert load_mission_file(DEMO_PLAN) == load_plan(DEMO_PLAN)
    from_wpl = load_mission_file(DEMO_WPL)
    assert from_wpl.mission == load_wpl(DEMO_WPL) and from_wpl.fence == []
    target = tmp_path / "x.plan"
    save_mission_file(target, load_plan(DEMO_PLAN))
    assert load_mission_file(target) == load_plan(DEMO_PLAN)


def test_plan_without_home_gets_a_placeholder_slot():
    doc = demo_doc()
    del doc["mission"]["plannedHomePosition"]
    plan = parse_plan(json.dumps(doc))
    assert (plan.mission[0].x, plan.mission[0].y) == (0, 0)
    assert plan.mission[1].command == NAV_TAKEOFF


def test_empty_plan_sections_are_allowed():
    doc = {"fileType": "Plan", "version": 1, "groundStation": "QGroundControl",
           "mission": {}, "geoFence": {"circles": [], "polygons": [], "version": 2},
           "rallyPoints": {"points": [], "version": 2}}
    assert parse_plan(json.dumps(doc)) == MissionPlan()
    assert plan_to_dict(MissionPlan())["mission"]["items"] == []


# ------------------------------------------------------------------------------------------
# errors: file, line, reason
# ------------------------------------------------------------------------------------------


def test_complex_item_is_rejected_naming_it_and_its_line(tmp_path):
    doc = demo_doc()
    doc["mission"]["items"].insert(2, {"type": "ComplexItem", "complexItemType": "survey",
                                       "version": 4, "polygon": [[42.36, -71.09]] * 3})
    text = json.dumps(doc, indent=4)
    path = write(tmp_path, "survey.plan", text)
    with pytest.raises(MissionFileError) as err:
        load_plan(path)
    e = err.value
    assert e.path == str(path)
    assert e.line == line_of(text, '"type": "ComplexItem"') - 1  # the object's opening line
    assert "ComplexItem 'survey' is not supported" in e.reason
    assert str(e).startswith(f"{path}:{e.line}: mission.items[2]")


def test_invalid_json_reports_the_line(tmp_path):
    text = DEMO_PLAN.read_text().replace('"radius": 15', '"radius": 15,,', 1)
    path = write(tmp_path, "broken.plan", text)
    with pytest.raises(MissionFileError) as err:
        load_plan(path)
    assert err.value.line == line_of(text, '"radius": 15,,')
    assert "invalid JSON" in err.value.reason


@pytest.mark.parametrize("edit, needle, reason", [
    (lambda d: d.update(fileType="Mission"), None, "fileType is 'Mission'"),
    (lambda d: d["mission"]["items"][2]["params"].pop(), '"doJumpId": 3', "must have 7"),
    (lambda d: d["mission"]["items"][2].update(params=[0, 0, 0, 0, 95.0, -71.0, 25]),
     '"doJumpId": 3', "mission item 3 (NAV_WAYPOINT): latitude 95.0000000 out of range"),
    (lambda d: d["mission"]["items"][3].update(command=183), '"doJumpId": 4',
     "unsupported mission command DO_SET_SERVO"),
    (lambda d: d["mission"]["items"][6]["params"].__setitem__(0, 99), '"doJumpId": 7',
     "no item with doJumpId 99"),
    (lambda d: d["geoFence"]["polygons"][0]["polygon"].__delitem__(slice(2, None)),
     '"inclusion": true', "at least 3 vertices"),
    (lambda d: d["rallyPoints"]["points"].append([42.0, -71.0]), '"points"',
     "rallyPoints.points[2] must be a list of 3 numbers"),
    (lambda d: d["mission"]["items"][0].update(command="22"), '"doJumpId": 1',
     "command must be int"),
])
def test_plan_errors_name_line_and_reason(tmp_path, edit, needle, reason):
    doc = demo_doc()
    edit(doc)
    text = json.dumps(doc, indent=4)
    path = write(tmp_path, "bad.plan", text)
    with pytest.raises(MissionFileError) as err:
        load_plan(path)
    assert reason in err.value.reason
    assert err.value.path == str(path)
    if needle is not None:
        obj_line = err.value.line
        assert obj_line is not None and obj_line <= line_of(text, needle)
        # the reported line is the start of the object that holds the needle
        assert "{" in text.splitlines()[obj_line - 1]


def _wpl(*rows: str) -> str:
    return "QGC WPL 110\n" + "".join(r + "\n" for r in rows)


HOME = "0\t1\t0\t16\t0\t0\t0\t0\t42.3601\t-71.0942\t6.5\t1"
TAKEOFF = "1\t0\t3\t22\t0\t0\t0\t0\t0\t0\t20\t1"


@pytest.mark.parametrize("text, line, reason", [
    ("", None, "empty file"),
    ("QGC WPL 100\n" + HOME + "\n", 1, "unsupported version 'QGC WPL 100'"),
    ("\n\n<?xml version='1.0'?>\n", 3, "not a waypoint file"),
    (_wpl(HOME, "1\t0\t3\t22\t0\t0\t0\t0\t0\t0\t20"), 3, "expected 12 fields, found 11"),
    (_wpl(HOME, "1\t0\t3\t22\tzero\t0\t0\t0\t0\t0\t20\t1"), 3, "param1 is not a number"),
    (_wpl(HOME, "2\t0\t3\t22\t0\t0\t0\t0\t0\t0\t20\t1"), 3, "item index 2 out of order"),
    (_wpl(HOME, TAKEOFF, "2\t0\t3\t16\t0\t0\t0\t0\t42.36\t-191.0\t25\t1"), 4,
     "longitude -191.0000000 out of range"),
    (_wpl(HOME, TAKEOFF, "# comment\n2\t0\t10\t16\t0\t0\t0\t0\t42.36\t-71.09\t25\t1"), 5,
     "frame 10 not supported"),
    (_wpl("0\t0\t0\t5001\t4\t0\t0\t0\t42.36\t-71.09\t0\t1",
          "1\t0\t0\t5100\t0\t0\t0\t0\t42.36\t-71.09\t20\t1"), None, "mixes mission, fence"),
    (_wpl("0\t0\t0\t5001\t4\t0\t0\t0\t42.36\t-71.09\t0\t1",
          "1\t0\t0\t5001\t4\t0\t0\t0\t42.37\t-71.09\t0\t1"), 2, "needs 4 consecutive"),
])
def test_wpl_errors_name_line_and_reason(tmp_path, text, line, reason):
    path = write(tmp_path, "bad.waypoints", text)
    with pytest.raises(MissionFileError) as err:
        load_wpl(path)
    assert err.value.path == str(path)
    assert err.value.line == line
    assert reason in err.value.reason
    expected_prefix = f"{path}:{line}: " if line is not None else f"{path}: "
    assert str(err.value).startswith(expected_prefix)


def test_validation_can_be_skipped_for_foreign_files(tmp_path):
    text = _wpl(HOME, "1\t0\t0\t183\t9\t1500\t0\t0\t0\t0\t0\t1")  # DO_SET_SERVO
    path = write(tmp_path, "servo.waypoints", text)
    with pytest.raises(MissionFileError, match="DO_SET_SERVO"):
        load_wpl(path)
    items = load_wpl(path, validate=False)
    assert items[1].command == 183 and items[1].param2 == 1500.0


def test_missing_and_binary_files_are_reported(tmp_path):
    with pytest.raises(MissionFileError, match="file not found"):
        load_plan(tmp_path / "nope.plan")
    binary = tmp_path / "bin.waypoints"
    binary.write_bytes(b"\xff\xfe\x00\x81")
    with pytest.raises(MissionFileError, match="not a text file"):
        load_wpl(binary)


def test_saved_items_keep_float32_values_exactly(tmp_path):
    items = [MissionItem.at(0, NAV_WAYPOINT, 42.3601, -71.0942, 6.5, frame=FRAME_GLOBAL),
             MissionItem.at(1, NAV_WAYPOINT, 42.36012345, -71.09421234, 25.123, param1=0.1,
                            param2=2.7)]
    path = tmp_path / "exact.waypoints"
    save_wpl(path, items)
    assert load_wpl(path) == items
    plan_path = tmp_path / "exact.plan"
    save_plan(plan_path, MissionPlan(mission=items))
    assert load_plan(plan_path).mission == items
