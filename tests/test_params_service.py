"""Parameter protocol core: full list, read, set, rejections, persistence.

Every message crosses a real MAVLink 2 byte stream: the client encodes and packs, the
vehicle side parses the bytes before the service sees them, and the replies are packed by
the vehicle's MAVLink instance and parsed again on the client side.
"""

from __future__ import annotations

import json
import logging
import math
import random

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from autopilot.mavlink.params import (
    PARAM_TYPE_INT8,
    PARAM_TYPE_INT16,
    PARAM_TYPE_INT32,
    PARAM_TYPE_REAL32,
    PARAM_TYPE_UINT8,
    ParamDef,
    ParamFile,
    ParamRegistry,
    ParamService,
    standard_param_defs,
    standard_registry,
)
from autopilot.mavlink.wire import float32, join_statustexts

VEHICLE_SYSID = 3
GCS = (255, 190)
MAV_COMP_ID_ALL = 0


class Wire:
    """GCS <-> vehicle through packed MAVLink 2 bytes and fresh parsers on each side."""

    def __init__(self, vehicle_mav: mavlink2.MAVLink, gcs: tuple[int, int] = GCS) -> None:
        self.gcs = mavlink2.MAVLink(None, srcSystem=gcs[0], srcComponent=gcs[1])
        self.vehicle = vehicle_mav
        self._at_vehicle = mavlink2.MAVLink(None)
        self._at_gcs = mavlink2.MAVLink(None)

    def up(self, msg):
        out = self._at_vehicle.parse_buffer(msg.pack(self.gcs)) or []
        assert len(out) == 1
        return out[0]

    def down(self, msgs):
        out = []
        for m in msgs:
            out.extend(self._at_gcs.parse_buffer(m.pack(self.vehicle)) or [])
        return out


@pytest.fixture
def registry() -> ParamRegistry:
    return standard_registry(system_id=VEHICLE_SYSID)


@pytest.fixture
def service(registry) -> ParamService:
    return ParamService(registry, system_id=VEHICLE_SYSID, component_id=1)


@pytest.fixture
def wire(service) -> Wire:
    return Wire(service.mav)


def of_type(msgs, mtype):
    return [m for m in msgs if m.get_type() == mtype]


def run_stream(service, wire, t0=0.0, dt=0.0025, drop=None, limit_s=5.0):
    """Tick until the stream ends; returns (PARAM_VALUE list, end time)."""
    got = []
    t = t0
    while service.streaming and t - t0 < limit_s:
        t += dt
        for m in wire.down(service.tick(t)):
            if drop is not None and drop(m):
                continue
            got.append(m)
    return of_type(got, "PARAM_VALUE"), t


def request_list(service, wire, t=0.0, target_component=MAV_COMP_ID_ALL):
    return wire.down(service.handle(
        wire.up(wire.gcs.param_request_list_encode(VEHICLE_SYSID, target_component)), t))


def param_set(service, wire, name, value, ptype=PARAM_TYPE_REAL32, t=0.0):
    msg = wire.gcs.param_set_encode(VEHICLE_SYSID, 1, name.encode(), value, ptype)
    return wire.down(service.handle(wire.up(msg), t))


def param_read(service, wire, name="", index=-1, t=0.0):
    msg = wire.gcs.param_request_read_encode(VEHICLE_SYSID, 1, name.encode(), index)
    return wire.down(service.handle(wire.up(msg), t))


# ------------------------------------------------------------------------------------------
# registry and table
# ------------------------------------------------------------------------------------------


REQUIRED_ARDUPILOT_NAMES = (
    "SYSID_THISMAV", "FS_GCS_ENABLE", "FS_GCS_TIMEOUT", "FENCE_ENABLE",
    "FENCE_TYPE", "FENCE_ACTION", "FENCE_ALT_MAX", "FENCE_RADIUS", "RTL_ALT",
    "RTL_SPEED", "WPNAV_SPEED", "WPNAV_SPEED_UP", "WPNAV_SPEED_DN", "WPNAV_RADIUS",
    "WPNAV_ACCEL", "LAND_SPEED", "PILOT_TKOFF_ALT", "ANGLE_MAX", "FS_EKF_ACTION",
    "FS_EKF_THRESH", "ARMING_CHECK", "DISARM_DELAY")


def test_standard_table_has_the_ardupilot_names_and_our_groups(registry):
    for name in REQUIRED_ARDUPILOT_NAMES:
        assert name in registry, name
    names = registry.names()
    for prefix in ("XC_GOV_", "EK_", "XC_LQR_"):
        assert any(n.startswith(prefix) for n in names), prefix
    assert all(len(n) <= 16 for n in names)
    assert registry.get("SYSID_THISMAV") == VEHICLE_SYSID
    assert registry.definition("SYSID_THISMAV").reboot_required
    # ArduPilot units where the names are ArduPilot's
    assert registry.definition("RTL_ALT").units == "cm"
    assert registry.definition("WPNAV_SPEED").units == "cm/s"
    assert registry.definition("ANGLE_MAX").units == "cdeg"
    assert registry.definition("ANGLE_MAX").param_type == PARAM_TYPE_INT16
    assert registry.definition("WPNAV_SPEED").param_type == PARAM_TYPE_REAL32


def test_index_order_is_deterministic_whatever_the_registration_order():
    defs = standard_param_defs()
    shuffled = list(defs)
    random.Random(7).shuffle(shuffled)
    a, b = ParamRegistry(defs), ParamRegistry(shuffled)
    assert a.names() == b.names() == tuple(sorted(d.name for d in defs))
    for i, name in enumerate(a.names()):
        assert a.index_of(name) == i
        assert a.by_index(i).name == name


@pytest.mark.parametrize("kwargs, match", [
    ({"name": "THIS_NAME_IS_TOO_LONG"}, "1-16 chars"),
    ({"name": "lower"}, "1-16 chars"),
    ({"default": 300}, "outside the type's range"),
    ({"default": 50, "max": 40}, "outside"),
    ({"param_type": PARAM_TYPE_INT32, "max": 2**25, "default": 1}, "2\\*\\*24"),
    ({"param_type": 8}, "unsupported MAV_PARAM_TYPE"),
    ({"default": 1.5}, "not an integer"),
])
def test_param_def_rejects_bad_definitions(kwargs, match):
    base = {"name": "XC_TEST", "param_type": PARAM_TYPE_UINT8, "default": 1, "min": 0,
            "max": 255}
    base.update(kwargs)
    with pytest.raises(ValueError, match=match):
        ParamDef(**base)


def test_duplicate_names_are_refused():
    d = ParamDef("XC_A", PARAM_TYPE_REAL32, 1.0, 0.0, 2.0)
    with pytest.raises(ValueError, match="duplicate"):
        ParamRegistry([d, d])


# ------------------------------------------------------------------------------------------
# PARAM_REQUEST_LIST
# ------------------------------------------------------------------------------------------


def test_request_list_streams_every_param_once_with_consistent_count_and_index(
        registry, service, wire):
    assert request_list(service, wire) == []  # streamed from tick(), not in one burst
    values, t_end = run_stream(service, wire)
    n = len(registry)
    assert len(values) == n
    assert sorted(v.param_index for v in values) == list(range(n))
    assert {v.param_count for v in values} == {n}
    for v in values:
        d = registry.by_index(v.param_index)
        assert v.param_id == d.name
        assert v.param_type == d.param_type
        assert v.param_value == pytest.approx(float(registry.get(d.name)), rel=1e-7)
        assert v.get_srcSystem() == VEHICLE_SYSID
    assert t_end < 0.5


def _synthetic_registry(n: int) -> ParamRegistry:
    extra = [ParamDef(f"XC_T{i:03d}", PARAM_TYPE_REAL32, 0.5, 0.0, 1.0) for i in range(n)]
    return ParamRegistry([*standard_param_defs(), *extra])


@pytest.mark.parametrize("tick_hz", [400.0, 50.0, 10.0])
def test_150_params_stream_paced_but_done_well_under_a_second(tick_hz):
    reg = _synthetic_registry(150 - len(standard_param_defs()))
    assert len(reg) == 150
    svc = ParamService(reg, system_id=VEHICLE_SYSID)
    w = Wire(svc.mav)
    request_list(svc, w)
    first = w.down(svc.tick(1.0 / tick_hz))
    assert 1 <= len(first) < 150  # paced: several per tick, not all at once
    values, t_end = run_stream(svc, w, t0=1.0 / tick_hz, dt=1.0 / tick_hz)
    assert len(first) + len(values) == 150
    assert sorted(v.param_index for v in first + values) == list(range(150))
    assert t_end < 0.5


def test_new_request_list_restarts_the_stream_from_index_zero(service, wire):
    request_list(service, wire)
    part = of_type(wire.down(service.tick(0.01)), "PARAM_VALUE")
    assert part and part[0].param_index == 0
    request_list(service, wire, t=0.02)
    again = of_type(wire.down(service.tick(0.03)), "PARAM_VALUE")
    assert again[0].param_index == 0


def test_qgc_style_download_with_losses_completes_by_index_requests(registry, service, wire):
    """QGC: PARAM_REQUEST_LIST to MAV_COMP_ID_ALL, then re-requests missing indices."""
    request_list(service, wire, target_component=MAV_COMP_ID_ALL)
    values, t = run_stream(service, wire, drop=lambda m: m.param_index % 7 == 3)
    have = {v.param_index: v for v in values}
    n = values[0].param_count
    missing = sorted(set(range(n)) - set(have))
    assert missing  # the drop did bite
    for idx in missing:
        reply = of_type(param_read(service, wire, index=idx, t=t), "PARAM_VALUE")
        assert len(reply) == 1 and reply[0].param_index == idx
        have[idx] = reply[0]
    assert sorted(have) == list(range(len(registry)))


def test_request_list_for_another_system_is_ignored(service, wire):
    msg = wire.gcs.param_request_list_encode(VEHICLE_SYSID + 1, 1)
    assert service.handle(wire.up(msg), 0.0) == []
    assert not service.streaming


# ------------------------------------------------------------------------------------------
# PARAM_REQUEST_READ
# ------------------------------------------------------------------------------------------


def test_read_by_name_when_index_is_minus_one(registry, service, wire):
    reply = param_read(service, wire, name="RTL_ALT", index=-1)
    assert [m.get_type() for m in reply] == ["PARAM_VALUE"]
    assert reply[0].param_id == "RTL_ALT"
    assert reply[0].param_value == 1500.0
    assert reply[0].param_index == registry.index_of("RTL_ALT")
    assert reply[0].param_count == len(registry)


def test_read_by_index_ignores_the_name(registry, service, wire):
    idx = registry.index_of("WPNAV_SPEED")
    reply = param_read(service, wire, name="RTL_ALT", index=idx)
    assert reply[0].param_id == "WPNAV_SPEED" and reply[0].param_index == idx


def test_read_of_a_sixteen_char_name_works():
    d = ParamDef("XC_SIXTEEN_CHARS", PARAM_TYPE_REAL32, 0.25, 0.0, 1.0)
    assert len(d.name) == 16
    svc = ParamService(ParamRegistry([d]), system_id=VEHICLE_SYSID)
    w = Wire(svc.mav)
    reply = param_read(svc, w, name="XC_SIXTEEN_CHARS")
    assert reply[0].param_id == "XC_SIXTEEN_CHARS" and reply[0].param_value == 0.25


@pytest.mark.parametrize("name, index, text", [
    ("NO_SUCH_PARAM", -1, "unknown parameter NO_SUCH_PARAM"),
    ("", 9999, "param index 9999 out of range"),
])
def test_read_of_unknown_param_answers_statustext_only(service, wire, name, index, text):
    reply = param_read(service, wire, name=name, index=index)
    assert of_type(reply, "PARAM_VALUE") == []
    st = of_type(reply, "STATUSTEXT")
    assert len(st) == 1 and st[0].text.startswith(text)


# ------------------------------------------------------------------------------------------
# PARAM_SET
# ------------------------------------------------------------------------------------------


def test_set_changes_value_echoes_it_and_tells_listeners(registry, service, wire):
    seen = []
    registry.add_listener(seen.append, prefix="XC_GOV_")
    reply = param_set(service, wire, "XC_GOV_RPM", 1700.0)
    assert [m.get_type() for m in reply] == ["PARAM_VALUE"]
    assert reply[0].param_id == "XC_GOV_RPM" and reply[0].param_value == 1700.0
    assert reply[0].param_index == registry.index_of("XC_GOV_RPM")
    assert registry.get("XC_GOV_RPM") == 1700.0
    assert [(c.name, c.old, c.new) for c in seen] == [("XC_GOV_RPM", 1595.0, 1700.0)]
    param_set(service, wire, "RTL_ALT", 2000.0, PARAM_TYPE_INT32)
    assert len(seen) == 1  # prefix filter


def test_integer_params_use_c_cast_encoding(registry, service, wire):
    # MAVProxy/pymavlink send integers as plain floats with param_type REAL32
    reply = param_set(service, wire, "RTL_ALT", 2500.0, PARAM_TYPE_REAL32)
    assert reply[0].param_value == 2500.0 and reply[0].param_type == PARAM_TYPE_INT32
    assert registry.get("RTL_ALT") == 2500 and isinstance(registry.get("RTL_ALT"), int)
    reply = param_set(service, wire, "FENCE_ACTION", 2.0, PARAM_TYPE_INT8)
    assert reply[0].param_value == 2.0 and registry.get("FENCE_ACTION") == 2


def test_real32_value_is_stored_at_wire_precision(registry, service, wire):
    reply = param_set(service, wire, "EK_MAG_NSE", 0.0031)
    assert registry.get("EK_MAG_NSE") == float32(0.0031)
    assert reply[0].param_value == registry.get("EK_MAG_NSE")


def test_value_equal_to_float32_of_max_is_accepted(registry, service, wire):
    param_set(service, wire, "FS_EKF_THRESH", 1.0)
    reply = param_set(service, wire, "FS_EKF_THRESH", 0.8)  # 0.8 is not exact in float32
    assert of_type(reply, "STATUSTEXT") == []
    assert registry.get("FS_EKF_THRESH") == float32(0.8)


@pytest.mark.parametrize("name, value, ptype, severity, text", [
    ("FENCE_RADIUS", 5.0, PARAM_TYPE_REAL32, mavlink2.MAV_SEVERITY_WARNING,
     "FENCE_RADIUS: 5 out of range 30..10000"),
    ("ANGLE_MAX", 9000.0, PARAM_TYPE_INT16, mavlink2.MAV_SEVERITY_WARNING,
     "ANGLE_MAX: 9000 out of range 1000..8000"),
    ("XC_GOV_RPM", math.nan, PARAM_TYPE_REAL32, mavlink2.MAV_SEVERITY_ERROR,
     "XC_GOV_RPM: value nan rejected"),
    ("XC_GOV_RPM", math.inf, PARAM_TYPE_REAL32, mavlink2.MAV_SEVERITY_ERROR,
     "XC_GOV_RPM: value inf rejected"),
    ("FENCE_ACTION", 1.5, PARAM_TYPE_REAL32, mavlink2.MAV_SEVERITY_ERROR,
     "FENCE_ACTION: 1.5 is not an integer"),
    ("FENCE_ACTION", 2.8e-45, PARAM_TYPE_INT8, mavlink2.MAV_SEVERITY_ERROR,
     "FENCE_ACTION: 2.8e-45 looks bytewise"),
    ("RTL_ALT", 2000.0, 0, mavlink2.MAV_SEVERITY_ERROR, "RTL_ALT: invalid param_type 0"),
])
def test_invalid_set_is_rejected_current_value_resent_with_statustext(
        registry, service, wire, name, value, ptype, severity, text):
    before = registry.as_dict()
    seen = []
    registry.add_listener(seen.append)
    reply = param_set(service, wire, name, value, ptype)
    pv = of_type(reply, "PARAM_VALUE")
    assert len(pv) == 1 and pv[0].param_id == name
    assert pv[0].param_value == float(before[name])  # the unchanged current value
    said = join_statustexts(reply)
    assert len(said) == 1 and said[0][0] == severity and said[0][1].startswith(text)
    assert registry.as_dict() == before and seen == []


def test_set_of_unknown_name_changes_nothing_and_warns(registry, service, wire):
    before = registry.as_dict()
    reply = param_set(service, wire, "NOPE_PARAM", 1.0)
    assert of_type(reply, "PARAM_VALUE") == []
    st = of_type(reply, "STATUSTEXT")
    assert st[0].severity == mavlink2.MAV_SEVERITY_WARNING
    assert st[0].text == "PARAM_SET: unknown parameter NOPE_PARAM"
    assert registry.as_dict() == before


def test_read_only_param_is_not_set():
    reg = ParamRegistry([ParamDef("XC_VERSION", PARAM_TYPE_INT32, 3, 0, 100, read_only=True)])
    svc = ParamService(reg, system_id=VEHICLE_SYSID)
    w = Wire(svc.mav)
    reply = param_set(svc, w, "XC_VERSION", 4.0)
    assert of_type(reply, "PARAM_VALUE")[0].param_value == 3.0
    assert "read-only" in of_type(reply, "STATUSTEXT")[0].text
    assert reg.get("XC_VERSION") == 3


def test_reboot_required_param_says_so(registry, service, wire):
    reply = param_set(service, wire, "SYSID_THISMAV", 7.0)
    assert of_type(reply, "PARAM_VALUE")[0].param_value == 7.0
    assert of_type(reply, "STATUSTEXT")[0].text == "SYSID_THISMAV set; reboot to apply"


def test_set_addressed_to_another_system_is_ignored(registry, service, wire):
    msg = wire.gcs.param_set_encode(VEHICLE_SYSID + 1, 1, b"XC_GOV_RPM", 1700.0,
                                    PARAM_TYPE_REAL32)
    assert service.handle(wire.up(msg), 0.0) == []
    assert registry.get("XC_GOV_RPM") == 1595.0


def test_change_by_another_source_is_broadcast_on_next_tick(registry, service, wire):
    registry.set("XC_LQR_Q_UV", 2.0, source="controller")
    out = of_type(wire.down(service.tick(0.1)), "PARAM_VALUE")
    assert [(m.param_id, m.param_value) for m in out] == [("XC_LQR_Q_UV", 2.0)]
    assert wire.down(service.tick(0.2)) == []


def test_set_during_a_stream_is_answered_immediately(registry, service, wire):
    request_list(service, wire)
    wire.down(service.tick(0.0025))
    reply = param_set(service, wire, "WPNAV_SPEED", 800.0, t=0.003)
    assert of_type(reply, "PARAM_VALUE")[0].param_value == 800.0
    values, _ = run_stream(service, wire, t0=0.003)
    streamed = {v.param_id: v.param_value for v in values}
    if "WPNAV_SPEED" in streamed:
        assert streamed["WPNAV_SPEED"] == 800.0


# ------------------------------------------------------------------------------------------
# persistence
# ------------------------------------------------------------------------------------------


def test_persistence_round_trip_stores_only_non_default_values(tmp_path):
    path = tmp_path / "inst0" / "params.json"
    reg = standard_registry(1)
    pf = ParamFile(path)
    pf.attach(reg)
    reg.set("XC_GOV_RPM", 1750.0)
    reg.set("RTL_ALT", 3000)
    reg.set("FENCE_ENABLE", 1)
    reg.set("FENCE_ENABLE", 0)  # back to default: not stored
    data = json.loads(path.read_text())
    assert data["format"] == "xcell-params"
    assert data["values"] == {"RTL_ALT": 3000, "XC_GOV_RPM": 1750.0}
    assert [p.name for p in path.parent.iterdir()] == ["params.json"]  # no temp files left

    fresh = standard_registry(1)
    report = ParamFile(path).load_into(fresh)
    assert not report.corrupt and report.skipped == {}
    assert fresh.as_dict() == reg.as_dict()
    assert isinstance(fresh.get("RTL_ALT"), int)


def test_missing_file_means_defaults(tmp_path):
    reg = standard_registry(1)
    report = ParamFile(tmp_path / "absent.json").load_into(reg)
    assert not report.corrupt and report.applied == {}
    assert reg.non_default_values() == {}


@pytest.mark.parametrize("content", [
    '{"format": "xcell-params", "version": 1, "values": {"RTL_ALT": 30',  # partial write
    "\x00\x00\x00\x00",
    "[1, 2, 3]",
    '{"format": "something-else", "version": 1, "values": {}}',
    '{"format": "xcell-params", "version": 1, "values": {"RTL_ALT": "high"}}',
])
def test_corrupt_file_falls_back_to_defaults_and_is_kept_aside(tmp_path, caplog, content):
    path = tmp_path / "params.json"
    path.write_text(content)
    reg = standard_registry(1)
    with caplog.at_level(logging.WARNING):
        report = ParamFile(path).load_into(reg)
    assert report.corrupt
    assert reg.non_default_values() == {}
    assert not path.exists()
    assert report.moved_to is not None and report.moved_to.read_text() == content
    assert any("parameter file" in r.getMessage() for r in caplog.records)
    # the next save works and a second corrupt file does not overwrite the first
    ParamFile(path).save(reg)
    path.write_text("{")
    report2 = ParamFile(path).load_into(standard_registry(1))
    assert report2.moved_to != report.moved_to and report.moved_to.exists()


def test_bad_entries_are_skipped_the_rest_applied(tmp_path, caplog):
    path = tmp_path / "params.json"
    path.write_text(json.dumps({"format": "xcell-params", "version": 1, "values": {
        "RTL_ALT": 2500, "GONE_PARAM": 3, "ANGLE_MAX": 99999, "FENCE_ACTION": 1.5}}))
    reg = standard_registry(1)
    with caplog.at_level(logging.WARNING):
        report = ParamFile(path).load_into(reg)
    assert not report.corrupt
    assert report.applied == {"RTL_ALT": 2500}
    assert set(report.skipped) == {"GONE_PARAM", "ANGLE_MAX", "FENCE_ACTION"}
    assert reg.get("ANGLE_MAX") == 3000 and reg.get("RTL_ALT") == 2500
    assert path.exists()


def test_set_over_mavlink_is_persisted_via_attach(tmp_path):
    path = tmp_path / "p.json"
    reg = standard_registry(VEHICLE_SYSID)
    ParamFile(path).attach(reg)
    svc = ParamService(reg, system_id=VEHICLE_SYSID)
    w = Wire(svc.mav)
    param_set(svc, w, "FS_EKF_THRESH", 0.5)
    param_set(svc, w, "FS_EKF_THRESH", 5.0)  # rejected: not persisted
    again = standard_registry(VEHICLE_SYSID)
    ParamFile(path).load_into(again)
    assert again.get("FS_EKF_THRESH") == float32(0.5)
