"""Parameters and missions persist across restarts (process level, real sockets).

The vehicle keeps its parameters and its mission, fence and rally lists in
``--state-dir/instance-N/`` (autopilot/vehicle_services.py).  Proven here with real processes
over the MAVLink TCP link (pymavlink, ``--speedup 0``: nothing here depends on wall-clock
timeouts):

* after a SIGTERM and a new start with the same state dir, the whole parameter list (names,
  types, values, including one float and one integer set over PARAM_SET) and the three lists
  (items compared field by field, NaN "unchanged yaw" included) come back identical;
* PREFLIGHT_REBOOT_SHUTDOWN (param1 = 1) while disarmed is accepted and restarts the
  autopilot software (the flight core starts over in STABILIZE, the navigation filter
  re-initialises), values intact; while armed it is refused (FAILED, with a STATUSTEXT) and
  nothing changes;
* a corrupt parameter file (and a corrupt mission file) never stops the vehicle from starting:
  defaults are used, stderr says so, the corrupt file is kept aside unchanged, and the next
  PARAM_SET writes a valid file again.
"""

from __future__ import annotations

import json
import math
import struct

from autopilot.mavlink.params import standard_registry
from tests.vehicle_harness import MAV, Vehicle, home_frame, upload_items

INSTANCE_RESTART, INSTANCE_REBOOT, INSTANCE_CORRUPT = 131, 132, 133
MISSION, FENCE, RALLY = MAV.MAV_MISSION_TYPE_MISSION, MAV.MAV_MISSION_TYPE_FENCE, MAV.MAV_MISSION_TYPE_RALLY
FLOAT_PARAM, FLOAT_VALUE = "WPNAV_SPEED", 733.5  # REAL32, default 500
INT_PARAM, INT_VALUE = "RTL_ALT", 2345  # INT32, default 1500


def f32(x: float) -> float:
    return struct.unpack("<f", struct.pack("<f", x))[0]


def same(a: float, b: float) -> bool:
    return (math.isnan(a) and math.isnan(b)) or a == b


# --------------------------------------------------------------------------------------------
# MAVLink helpers on the harness's pymavlink link
# --------------------------------------------------------------------------------------------

def set_param(v: Vehicle, name: str, value: float):
    v.m.mav.param_set_send(v.m.target_system, 1, name.encode(), value, MAV.MAV_PARAM_TYPE_REAL32)
    return v.wait_until(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == name, 3.0, f"{name} echo")


def read_param(v: Vehicle, name: str):
    v.m.mav.param_request_read_send(v.m.target_system, 1, name.encode(), -1)
    return v.wait_until(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == name, 3.0, f"{name} read")


def all_params(v: Vehicle) -> dict[str, tuple[float, int, int]]:
    """name -> (value, type, index) of the full list (PARAM_REQUEST_LIST, then by index for
    any the busy link lost)."""
    got: dict[int, object] = {}
    count: list[int] = []

    def collect(m) -> bool:
        if m.get_type() == "PARAM_VALUE":
            got.setdefault(m.param_index, m)
            count.append(m.param_count)
        return bool(count) and len(got) >= count[-1]

    v.m.mav.param_request_list_send(v.m.target_system, 1)
    try:
        v.wait_until(collect, 3.0, "parameter list")
    except TimeoutError:
        for i in sorted(set(range(count[-1])) - set(got)):
            v.m.mav.param_request_read_send(v.m.target_system, 1, b"", i)
        v.wait_until(collect, 3.0, "missing parameters")
    assert set(count) == {len(got)}
    return {m.param_id: (m.param_value, m.param_type, i) for i, m in got.items()}


def download(v: Vehicle, mission_type: int) -> list[tuple]:
    """The list as (frame, command, param1..4, x, y, z) per item."""
    m = v.m
    m.mav.mission_request_list_send(m.target_system, 1, mission_type)
    cnt = v.wait_until(lambda x: x.get_type() == "MISSION_COUNT" and x.mission_type == mission_type, 3.0,
                       "MISSION_COUNT")
    out = []
    for seq in range(cnt.count):
        for attempt in range(3):
            m.mav.mission_request_int_send(m.target_system, 1, seq, mission_type)
            try:
                it = v.wait_until(lambda x, seq=seq: x.get_type() == "MISSION_ITEM_INT" and x.seq == seq
                                  and x.mission_type == mission_type, 2.0, f"item {seq}")
                break
            except TimeoutError:
                if attempt == 2:
                    raise
        out.append((it.frame, it.command, it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z))
    m.mav.mission_ack_send(m.target_system, 1, MAV.MAV_MISSION_ACCEPTED, mission_type)
    return out


def stderr_text(v: Vehicle) -> str:
    """The vehicle's whole stderr (also after the harness closed its file)."""
    with open(v.stderr.name) as f:
        return f.read()


def ahrs(healthy: bool):
    bit = MAV.MAV_SYS_STATUS_AHRS
    return lambda m: m.get_type() == "SYS_STATUS" and bool(m.onboard_control_sensors_health & bit) == healthy


def same_items(a: list[tuple], b: list[tuple]) -> bool:
    return len(a) == len(b) and all(len(x) == len(y) and all(same(p, q) for p, q in zip(x, y))
                                    for x, y in zip(a, b))


def plan() -> dict[int, list[tuple]]:
    home = home_frame()

    def at(n: float, e: float) -> tuple[int, int]:
        lat, lon, _ = home.ned_to_lla(n, e, 0.0)
        return round(lat * 1e7), round(lon * 1e7)

    rel, glob, mis = MAV.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, MAV.MAV_FRAME_GLOBAL, MAV.MAV_FRAME_MISSION
    h = at(0.0, 0.0)
    mission = [(glob, MAV.MAV_CMD_NAV_WAYPOINT, 0, 0, 0, 0, *h, 8.0),
               (rel, MAV.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 10.0),
               (rel, MAV.MAV_CMD_NAV_WAYPOINT, 3.0, 2.5, 0, math.nan, *at(40.0, 5.0), 12.25),
               (mis, MAV.MAV_CMD_DO_CHANGE_SPEED, 1, 3.5, -1, 0, 0, 0, 0.0),
               (rel, MAV.MAV_CMD_NAV_LOITER_TURNS, 2.0, 0, 8.0, 0, *at(-20.0, 30.0), 15.0),
               (mis, MAV.MAV_CMD_DO_JUMP, 2, 1, 0, 0, 0, 0, 0.0),
               (rel, MAV.MAV_CMD_NAV_RETURN_TO_LAUNCH, 0, 0, 0, 0, 0, 0, 0.0)]
    fence = [(glob, MAV.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, 3, 0, 0, 0, *at(n, e), 0.0)
             for n, e in ((200, 0), (-100, 170), (-100, -170))]
    fence += [(glob, MAV.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION, 12.5, 0, 0, 0, *at(30, -30), 0.0)]
    rally = [(rel, MAV.MAV_CMD_NAV_RALLY_POINT, 0, 0, 0, 0, *at(n, e), 25.0) for n, e in ((50, 50), (-50, 10))]
    return {MISSION: mission, FENCE: fence, RALLY: rally}


def as_sent(items: list[tuple]) -> list[tuple]:
    """What a download returns for an uploaded list: floats at float32."""
    return [(fr, cmd, f32(p1), f32(p2), f32(p3), f32(p4), x, y, f32(z)) for fr, cmd, p1, p2, p3, p4, x, y, z in items]


def snapshot(v: Vehicle) -> dict:
    return {"params": all_params(v), "lists": {t: download(v, t) for t in (MISSION, FENCE, RALLY)}}


# --------------------------------------------------------------------------------------------

def test_parameters_and_plan_survive_sigterm_and_restart(tmp_path):
    with Vehicle(INSTANCE_RESTART, tmp_path) as v:
        v.wait_sim(2.0)
        pf, pi = set_param(v, FLOAT_PARAM, FLOAT_VALUE), set_param(v, INT_PARAM, INT_VALUE)
        assert (pf.param_value, pf.param_type) == (FLOAT_VALUE, MAV.MAV_PARAM_TYPE_REAL32)
        assert (pi.param_value, pi.param_type) == (INT_VALUE, MAV.MAV_PARAM_TYPE_INT32)
        for t, items in plan().items():
            assert upload_items(v, t, items) == MAV.MAV_MISSION_ACCEPTED, t
        before = snapshot(v)
        v.stop()
        assert v.proc.returncode == 0, v.errors()
    first_stderr = stderr_text(v)
    assert (tmp_path / "state" / f"instance-{INSTANCE_RESTART}").is_dir()

    with Vehicle(INSTANCE_RESTART, tmp_path) as v:  # same --state-dir
        v.wait_sim(2.0)
        after = snapshot(v)
        v.stop()
    assert "Traceback" not in stderr_text(v) + first_stderr
    assert after["params"] == before["params"]
    assert after["params"][FLOAT_PARAM][:2] == (FLOAT_VALUE, MAV.MAV_PARAM_TYPE_REAL32)
    assert after["params"][INT_PARAM][:2] == (INT_VALUE, MAV.MAV_PARAM_TYPE_INT32)
    sent = {t: as_sent(items) for t, items in plan().items()}
    for t in (FENCE, RALLY):
        assert same_items(before["lists"][t], sent[t]), t
        assert same_items(after["lists"][t], before["lists"][t]), t
    # mission: seq 0 is the vehicle's home (same start point both times), the rest as uploaded
    for snap in (before, after):
        assert same_items(snap["lists"][MISSION][1:], sent[MISSION][1:])
        home0 = snap["lists"][MISSION][0]
        assert home0[1] == MAV.MAV_CMD_NAV_WAYPOINT
        assert abs(home0[6] - sent[MISSION][0][6]) < 500 and abs(home0[7] - sent[MISSION][0][7]) < 500  # < 6 m
    assert math.isnan(after["lists"][MISSION][2][5])  # NaN (unchanged yaw) stayed NaN


def test_reboot_command_restarts_software_keeps_values_refused_when_armed(tmp_path):
    with Vehicle(INSTANCE_REBOOT, tmp_path) as v:
        v.keep.add("SYS_STATUS")
        v.wait_sim(2.0)
        set_param(v, FLOAT_PARAM, FLOAT_VALUE)
        set_param(v, INT_PARAM, INT_VALUE)
        assert upload_items(v, MISSION, plan()[MISSION]) == MAV.MAV_MISSION_ACCEPTED
        v.wait_until(ahrs(True), 30, "AHRS healthy")
        assert v.set_mode("LOITER") == 0
        v.wait_until(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == 5, 3.0, "LOITER")
        before = snapshot(v)

        # disarmed: accepted, the software restarts
        assert v.command(MAV.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 1) == MAV.MAV_RESULT_ACCEPTED
        t_reboot = v.sim_s
        v.wait_until(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == 0, 3.0,
                     "flight core restarted (STABILIZE)")
        v.wait_until(ahrs(False), 3.0, "navigation filter restarted (AHRS not yet healthy)")
        assert "reboot: restarting" in stderr_text(v)
        v.wait_until(ahrs(True), 30, "AHRS healthy again")
        assert _same_values(snapshot(v), before)
        assert v.sim_s > t_reboot  # sim time is the SITL's: it went on

        # armed: refused, nothing changes
        assert v.set_mode("GUIDED") == 0
        t0 = v.sim_s
        while v.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1) != 0:
            v.wait_sim(v.sim_s + 1.0)
            assert v.sim_s - t0 < 30, "arming refused for 30 s\n" + v.errors()
        v.wait_until(lambda m: m.get_type() == "HEARTBEAT" and m.base_mode & MAV.MAV_MODE_FLAG_SAFETY_ARMED, 3.0,
                     "armed")
        n_text = len(v.msgs.get("STATUSTEXT", []))
        assert v.command(MAV.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 1) == MAV.MAV_RESULT_FAILED
        v.wait_sim(v.sim_s + 1.5)
        texts = [m.text for m in v.msgs.get("STATUSTEXT", [])[n_text:]]
        assert any("Reboot refused" in t for t in texts), texts
        hb = v.msgs["HEARTBEAT"][-1]
        assert hb.base_mode & MAV.MAV_MODE_FLAG_SAFETY_ARMED and hb.custom_mode == 4
        assert stderr_text(v).count("reboot: restarting") == 1
        assert v.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 0) == 0
        assert read_param(v, FLOAT_PARAM).param_value == FLOAT_VALUE
        v.stop()
    assert "Traceback" not in stderr_text(v)


def _same_values(a: dict, b: dict) -> bool:
    """Same parameters and lists (mission seq 0, the home, is re-set after a reboot)."""
    return a["params"] == b["params"] and same_items(a["lists"][MISSION][1:], b["lists"][MISSION][1:]) \
        and all(same_items(a["lists"][t], b["lists"][t]) for t in (FENCE, RALLY))


def test_corrupt_parameter_file_gives_defaults_and_vehicle_starts(tmp_path):
    inst_dir = tmp_path / "state" / f"instance-{INSTANCE_CORRUPT}"
    (inst_dir / "missions").mkdir(parents=True)
    garbage = b'{"format": "xcell-params", "version": 1, "values": {"WPNAV_SPEED": 9'  # cut mid-write
    (inst_dir / "params.json").write_bytes(garbage)
    (inst_dir / "missions" / "mission.json").write_bytes(b"\x89PNG not a mission at all")
    with Vehicle(INSTANCE_CORRUPT, tmp_path) as v:
        v.wait_sim(2.0)
        params = all_params(v)
        reg = standard_registry(system_id=INSTANCE_CORRUPT + 1)
        assert {n: p[0] for n, p in params.items()} == {d.name: f32(float(d.default)) for d in reg.definitions()}
        v.m.mav.mission_request_list_send(v.m.target_system, 1, MISSION)
        cnt = v.wait_until(lambda m: m.get_type() == "MISSION_COUNT", 3.0, "MISSION_COUNT")
        assert cnt.count <= 1  # empty (home only)
        err = v.errors()
        assert "parameter file" in err and "corrupt" in err, err
        assert "mission file" in err, err
        # kept aside for inspection, unchanged
        assert (inst_dir / "params.json.corrupt-1").read_bytes() == garbage
        # the next change writes a valid file again, and it is used
        assert set_param(v, FLOAT_PARAM, FLOAT_VALUE).param_value == FLOAT_VALUE
        saved = json.loads((inst_dir / "params.json").read_text())
        assert saved["values"][FLOAT_PARAM] == FLOAT_VALUE
        assert v.proc.poll() is None
        v.stop()
    assert "Traceback" not in stderr_text(v)
