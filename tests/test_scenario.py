"""Scenario files: parsing, error reporting, fault schedule and run-time fault commands."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import pytest

import sitl
from sitl.scenario import (
    FAULT_KINDS,
    ActuatorBias,
    ActuatorLoss,
    ActuatorRateLimit,
    ActuatorStuck,
    CgShift,
    ClearFault,
    EnginePowerLoss,
    FaultSchedule,
    GpsLoss,
    GyroBiasJump,
    PayloadChange,
    ScenarioError,
    TailRotorLoss,
    apply_sensor_overrides,
    fault_bit_legend,
    load_scenario,
    parse_fault_command,
    parse_fault_dict,
    parse_scenario,
)

EXAMPLE = Path(sitl.__file__).parent / "scenarios" / "example.toml"


def _fault(text: str):
    (f,) = parse_scenario("[[fault]]\n" + text).faults
    return f


def _error(text: str, **kw) -> ScenarioError:
    with pytest.raises(ScenarioError) as ei:
        parse_scenario(text, path="bad.toml", **kw)
    return ei.value


# --- the example ---------------------------------------------------------------------------------

def test_example_file_parses_and_uses_every_section_and_fault_kind():
    s = load_scenario(EXAMPLE)
    assert s.name == "example" and s.duration_s == 120.0 and s.source_path == str(EXAMPLE)
    assert (s.home.lat_deg, s.home.lon_deg, s.home.alt_m, s.home.heading_deg) == (
        42.3601, -71.0942, 10.0, 90.0)
    n, e, d = s.wind.ned_m_s()  # 3 m/s from the west blows towards the east
    assert n == pytest.approx(0.0, abs=1e-12) and e == pytest.approx(3.0) and d == 0.0
    assert s.turbulence.level == "custom" and s.turbulence.sigma_w_m_s == 0.4
    assert [g.shape for g in s.gusts] == ["1-cosine", "step"]
    assert set(s.sensors) == {"imu", "gps", "baro", "mag"}
    assert {f.kind for f in s.faults} == set(FAULT_KINDS)
    assert "[[fault]]" in s.source_text


# --- every fault kind ----------------------------------------------------------------------------

@pytest.mark.parametrize(("text", "expected"), [
    ('t=1\nkind="actuator_loe"\nchannel="col"\nfactor=0.25',
     ActuatorLoss(id="fault1", t_s=1.0, channel=2, factor=0.25)),
    ('t=1\nkind="actuator_stuck"\nchannel="ped"',
     ActuatorStuck(id="fault1", t_s=1.0, channel=3, at=None)),
    ('t=1\nkind="actuator_stuck"\nchannel="throttle"\nat=0.4\nduration=2',
     ActuatorStuck(id="fault1", t_s=1.0, duration_s=2.0, channel=4, at=0.4)),
    ('t=1\nkind="actuator_bias"\nchannel=1\nbias=-0.1',
     ActuatorBias(id="fault1", t_s=1.0, channel=1, bias=-0.1)),
    ('t=1\nkind="actuator_rate_limit"\nchannel="lon"\nrate_rad_s=2',
     ActuatorRateLimit(id="fault1", t_s=1.0, channel=0, rate_rad_s=2.0)),
    ('t=2\nkind="engine_power"\nfactor=0\nuntil=5',
     EnginePowerLoss(id="fault1", t_s=2.0, until_s=5.0, factor=0.0)),
    ('t=2\nkind="tail_rotor"\nfactor=1', TailRotorLoss(id="fault1", t_s=2.0, factor=1.0)),
    ('t=3\nkind="payload"\nmass_kg=-0.5\nposition_body_m=[0, 0, 0.3]',
     PayloadChange(id="fault1", t_s=3.0, mass_kg=-0.5, position_body_m=(0.0, 0.0, 0.3))),
    ('t=3\nkind="cg_shift"\noffset_body_m=[0.01, -0.02, 0]',
     CgShift(id="fault1", t_s=3.0, offset_body_m=(0.01, -0.02, 0.0))),
    ('t=4\nkind="gps_loss"\nid="nogps"', GpsLoss(id="nogps", t_s=4.0)),
    ('t=4\nkind="gyro_bias_jump"\nbias_rad_s=[0.01, 0, 0]',
     GyroBiasJump(id="fault1", t_s=4.0, bias_rad_s=(0.01, 0.0, 0.0))),
    ('t=4\nkind="clear"\ntarget_kind="actuator_bias"\nchannel="lat"',
     ClearFault(id="fault1", t_s=4.0, target_kind="actuator_bias", channel=1)),
    ('t=4\nkind="clear"\ntarget="all"', ClearFault(id="fault1", t_s=4.0, target="all")),
])
def test_every_fault_kind_parses_into_its_dataclass(text, expected):
    f = _fault(text)
    assert f == expected and type(f) is type(expected)


def test_fault_bits_are_distinct_per_kind_and_actuator_channel():
    legend = fault_bit_legend()
    assert len(set(legend.values())) == len(legend) and max(legend.values()) < 53
    a = _fault('t=1\nkind="actuator_loe"\nchannel="col"\nfactor=0.5')
    b = _fault('t=1\nkind="actuator_loe"\nchannel="ped"\nfactor=0.5')
    c = _fault('t=1\nkind="engine_power"\nfactor=0.5')
    assert len({a.mask_bit, b.mask_bit, c.mask_bit}) == 3
    assert a.mask_bit == 1 << legend["actuator_loe.col"]
    assert _fault('t=1\nkind="clear"\ntarget="all"').mask_bit == 0


# --- error messages ------------------------------------------------------------------------------

@pytest.mark.parametrize(("text", "table", "key", "words"), [
    ('[wind]\nspeed = 2\ngust = 1', "wind", "gust", "unknown key"),
    ('[home]\nlat = "north"\nlon = 0', "home", "lat", "expected a number"),
    ('[home]\nlat = 91\nlon = 0', "home", "lat", "<= 90"),
    ('[home]\nlon = 0', "home", "lat", "missing"),
    ('[wind]\nspeed = -1', "wind", "speed", ">= 0"),
    ('[wind]\nspeed = nan', "wind", "speed", "finite"),
    ('[turbulence]\nlevel = "stormy"', "turbulence", "level", "unknown value"),
    ('[turbulence]\nlevel = "light"\nsigma_u = 1', "turbulence", "sigma_u", "custom"),
    ('[turbulence]\nlevel = "custom"\nsigma_u = 1\nsigma_v = 1', "turbulence", "sigma_w",
     "missing"),
    ('[[gust]]\nt = 1\nduration = 0\namplitude = [1, 0, 0]', "[[gust]] #1", "duration", "> 0"),
    ('[[gust]]\nt = 1\nduration = 1\namplitude = [1, 0]', "[[gust]] #1", "amplitude", "3 numbers"),
    ('[gust]\nt = 1', "(top level)", None, "[[gust]]"),
    ('[sensors.lidar]\nrate = 1', "sensors", "lidar", "unknown sensor"),
    ('[sensors.imu]\nnoise = {a = 1}', "sensors.imu", "noise", "flat array"),
    ('[[fault]]\nt = -1\nkind = "gps_loss"', "[[fault]] #1 (kind gps_loss)", "t", ">= 0"),
    ('[[fault]]\nkind = "gps_loss"', "[[fault]] #1 (kind gps_loss)", "t", "missing"),
    ('[[fault]]\nt = 1\nkind = "meteor"', "[[fault]] #1", "kind", "unknown value"),
    ('[[fault]]\nt = 1\nkind = "actuator_loe"\nchannel = "rudder"\nfactor = 0.5',
     "[[fault]] #1 (kind actuator_loe)", "channel", "unknown channel"),
    ('[[fault]]\nt = 1\nkind = "actuator_loe"\nchannel = 5\nfactor = 0.5',
     "[[fault]] #1 (kind actuator_loe)", "channel", "unknown channel"),
    ('[[fault]]\nt = 1\nkind = "engine_power"\nfactor = 1.5',
     "[[fault]] #1 (kind engine_power)", "factor", "<= 1"),
    ('[[fault]]\nt = 1\nkind = "engine_power"\nfactor = true',
     "[[fault]] #1 (kind engine_power)", "factor", "expected a number, got boolean"),
    ('[[fault]]\nt = 1\nkind = "engine_power"\nfactr = 0.5',
     "[[fault]] #1 (kind engine_power)", "factr", "unknown key"),
    ('[[fault]]\nt = 1\nkind = "actuator_stuck"\nchannel = "thr"\nat = -0.5',
     "[[fault]] #1 (kind actuator_stuck)", "at", ">= 0"),
    ('[[fault]]\nt = 1\nkind = "actuator_stuck"\nchannel = "col"\nat = "middle"',
     "[[fault]] #1 (kind actuator_stuck)", "at", "'current'"),
    ('[[fault]]\nt = 5\nkind = "gps_loss"\nuntil = 4', "[[fault]] #1 (kind gps_loss)", "until",
     "after t"),
    ('[[fault]]\nt = 5\nkind = "gps_loss"\nuntil = 9\nduration = 1',
     "[[fault]] #1 (kind gps_loss)", "until", "not both"),
    ('[[fault]]\nt = 5\nkind = "clear"\ntarget = "nope"', "[[fault]] #1 (kind clear)", "target",
     "no fault"),
    ('[[fault]]\nt = 5\nkind = "clear"', "[[fault]] #1 (kind clear)", "target", "exactly one"),
    ('[[fault]]\nt = 5\nkind = "gps_loss"\nid = "g"\n[[fault]]\nt = 6\nkind = "gps_loss"\n'
     'id = "g"', "[[fault]] #2 (kind gps_loss)", "id", "duplicate"),
    ('[[fault]]\nt = 5\nkind = "gps_loss"\nid = "g"\n[[fault]]\nt = 5\nkind = "clear"\n'
     'target = "g"', "[[fault]] #2 (kind clear)", "t", "must come after"),
    ('speed = 3', "(top level)", "speed", "unknown key"),
    ('wind = 3', "(top level)", "wind", "expected a table"),
])
def test_each_error_names_file_table_and_key(text, table, key, words):
    e = _error(text)
    assert (e.file, e.table, e.key) == ("bad.toml", table, key)
    assert words in e.reason and words in str(e) and "bad.toml" in str(e)


def test_toml_syntax_errors_and_unreadable_files_are_scenario_errors(tmp_path):
    e = _error("[wind\nspeed = 1")
    assert e.file == "bad.toml" and "line 1" in e.reason
    with pytest.raises(ScenarioError) as ei:
        load_scenario(tmp_path / "missing.toml")
    assert "cannot read" in str(ei.value)
    binary = tmp_path / "bin.toml"
    binary.write_bytes(b"\xff\xfe\x00")
    with pytest.raises(ScenarioError):
        load_scenario(binary)


# --- sensors -----------------------------------------------------------------------------------

@dataclass(frozen=True)
class _ImuConfig:
    gyro_noise_rad_s: float = 0.001
    rate_hz: int = 400
    bias_rad_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    enabled: bool = True


def test_sensor_overrides_are_checked_against_the_config_dataclass_and_applied():
    text = "[sensors.imu]\ngyro_noise_rad_s = 1\nbias_rad_s = [0.1, 0, 0]\nenabled = false"
    s = parse_scenario(text, sensor_configs={"imu": _ImuConfig})
    cfg = apply_sensor_overrides(_ImuConfig(), s.sensors["imu"])
    assert cfg == _ImuConfig(gyro_noise_rad_s=1.0, bias_rad_s=(0.1, 0.0, 0.0), enabled=False)
    assert isinstance(cfg.gyro_noise_rad_s, float) and isinstance(cfg.bias_rad_s, tuple)
    e = _error("[sensors.imu]\ngyro_noise = 1", sensor_configs={"imu": _ImuConfig})
    assert (e.table, e.key) == ("sensors.imu", "gyro_noise") and "_ImuConfig" in e.reason
    e = _error('[sensors.imu]\nrate_hz = "fast"', sensor_configs={"imu": _ImuConfig})
    assert e.key == "rate_hz" and "does not fit" in e.reason
    e = _error("[sensors.imu]\nbias_rad_s = [1, 2]", sensor_configs={"imu": _ImuConfig})
    assert e.key == "bias_rad_s"
    e = _error("[sensors.gps]\nrate_hz = 4", sensor_configs={"imu": _ImuConfig})
    assert e.key == "gps" and "unknown sensor" in e.reason
    with pytest.raises(ScenarioError):
        apply_sensor_overrides(_ImuConfig(), {"nope": 1})


# --- schedule ----------------------------------------------------------------------------------

SCHEDULE = """
[[fault]]
id = "a"
t = 1.0
kind = "engine_power"
factor = 0.5
duration = 1.0
[[fault]]
id = "b"
t = 2.0
kind = "engine_power"
factor = 0.2
[[fault]]
id = "c"
t = 1.0
kind = "gps_loss"
until = 2.0
[[fault]]
t = 3.0
kind = "clear"
target_kind = "engine_power"
[[fault]]
id = "z"
t = 0.0
kind = "tail_rotor"
factor = 0.9
"""


def _run(schedule: FaultSchedule, dt_usec: int, end_usec: int):
    out, prev = [], None
    for k in range(end_usec // dt_usec + 1):
        now = k * dt_usec / 1e6
        out += [(now, e.t_s, e.action, e.fault.id) for e in schedule.advance(prev, now)]
        prev = now
    return out


def test_schedule_orders_ends_before_starts_and_by_definition_at_equal_times():
    events = _run(parse_scenario(SCHEDULE).fault_schedule(), 2500, 4_000_000)
    assert [(t, a, i) for _, t, a, i in events] == [
        (0.0, "start", "z"),
        (1.0, "start", "a"), (1.0, "start", "c"),
        (2.0, "end", "a"), (2.0, "end", "c"), (2.0, "start", "b"),
        (3.0, "end", "b"),
    ]
    assert all(step == t for step, t, _, _ in events)  # on the grid: in the step of its time


def test_schedule_is_the_same_for_any_step_size_and_events_fall_in_their_interval():
    reference = None
    for dt_usec in (1000, 2500, 7000, 333_333):
        events = _run(parse_scenario(SCHEDULE).fault_schedule(), dt_usec, 4_000_000)
        for step, t, _, _ in events:
            assert step - dt_usec / 1e6 < t <= step or t == 0.0
        seq = [(t, a, i) for _, t, a, i in events]
        assert reference is None or seq == reference
        reference = seq


def test_schedule_reports_active_faults_and_mask():
    s = parse_scenario(SCHEDULE).fault_schedule()
    s.advance(None, 1.5)
    assert [f.id for f in s.active()] == ["z", "a", "c"]
    legend = fault_bit_legend()
    assert s.active_mask() == (1 << legend["tail_rotor"]) | (1 << legend["engine_power"]) | (
        1 << legend["gps_loss"])
    with pytest.raises(ValueError):
        s.advance(1.0, 2.0)  # does not continue from 1.5
    with pytest.raises(ValueError):
        s.advance(1.5, 1.0)  # backwards


def test_runtime_faults_start_at_the_next_step_and_can_be_cleared():
    s = FaultSchedule()
    assert s.advance(None, 0.0) == []
    f = s.add("fault engine_power factor=0.5 duration=1")
    assert f.id == "cmd1" and f.t_s is None
    (e,) = s.advance(0.0, 0.0025)
    assert (e.t_s, e.action, e.fault.factor) == (0.0025, "start", 0.5)
    g = s.add({"kind": "actuator_stuck", "channel": "col", "at": "current", "t": 0.5,
               "id": "stuck"})
    assert g.t_s == 0.5 and s.advance(0.0025, 0.4) == []
    (e,) = s.advance(0.4, 0.5)
    assert e.fault.id == "stuck" and e.action == "start"
    s.add("clear target=stuck")
    (e,) = s.advance(0.5, 0.6)
    assert (e.action, e.fault.id, e.cleared_by.target) == ("end", "stuck", "stuck")
    (e,) = s.advance(0.6, 1.1)
    assert (e.t_s, e.action, e.fault.id) == (1.0025, "end", "cmd1")
    with pytest.raises(ScenarioError, match="not after"):
        s.add("gps_loss t=1.0")
    with pytest.raises(ScenarioError, match="no fault"):
        s.add("clear target=ghost")
    with pytest.raises(ScenarioError, match="duplicate"):
        s.add("gps_loss id=stuck")


# --- run-time commands -------------------------------------------------------------------------

def test_fault_commands_parse_values_like_toml_and_bare_words_as_strings():
    assert parse_fault_command("fault engine_power factor=0.5") == EnginePowerLoss(factor=0.5)
    assert parse_fault_command("gyro_bias_jump bias_rad_s=[0.01, 0, -0.02] t=12.5") == (
        GyroBiasJump(t_s=12.5, bias_rad_s=(0.01, 0.0, -0.02)))
    assert parse_fault_command("fault actuator_stuck channel=col at=current until=9") == (
        ActuatorStuck(channel=2, at=None, until_s=9.0))
    assert parse_fault_command('FAULT clear target="engine" id=c1') == (
        ClearFault(id="c1", target="engine"))
    assert parse_fault_dict({"kind": "tail_rotor", "factor": 0}) == TailRotorLoss(factor=0.0)


@pytest.mark.parametrize(("command", "key", "words"), [
    ("fault engine_power factor=1.5", "factor", "<= 1"),
    ("fault engine_power", "factor", "missing"),
    ("fault engine_power factor", "factor", "key=value"),
    ("fault engine_power factor=0.5 factor=0.4", "factor", "twice"),
    ("fault warp_drive", "kind", "unknown value"),
    ("fault actuator_bias channel=tail bias=0.1", "channel", "unknown channel"),
    ("fault gps_loss duration=-1", "duration", "> 0"),
    ("fault", None, "empty"),
])
def test_bad_fault_commands_give_clear_errors(command, key, words):
    with pytest.raises(ScenarioError) as ei:
        parse_fault_command(command)
    e = ei.value
    assert e.file == "<command>" and e.key == key and words in str(e)


def test_gust_shape_is_a_pulse_for_1_cosine_and_constant_for_step():
    s = parse_scenario('[wind]\nspeed = 2\ndirection = 0\n'
                       '[[gust]]\nt = 1\nduration = 2\namplitude = [0, 4, 0]\n'
                       '[[gust]]\nt = 10\nduration = 1\namplitude = [0, 0, 1]\nshape = "step"')
    assert s.wind_ned_m_s(0.5) == pytest.approx((-2.0, 0.0, 0.0))
    assert s.wind_ned_m_s(2.0) == pytest.approx((-2.0, 4.0, 0.0))  # peak at mid-duration
    assert s.wind_ned_m_s(3.0)[1] == pytest.approx(0.0, abs=1e-12)
    assert s.wind_ned_m_s(10.5)[2] == 1.0 and s.wind_ned_m_s(11.5)[2] == 0.0
    assert math.isclose(s.gusts[0].velocity_ned_m_s(1.5)[1], 2.0)


def test_any_value_swapped_into_the_example_gives_a_scenario_error_or_a_scenario():
    lines = EXAMPLE.read_text().splitlines()
    replacements = ['"x"', "true", "-1", "1e400", "nan", "[]", "[1, 2, 3]", "{a = 1}", "0",
                    '"current"', '"lon"', "[[1]]"]
    n_errors = 0
    for i, line in enumerate(lines):
        if "=" not in line or line.lstrip().startswith("#"):
            continue
        key = line.split("=", 1)[0]
        for r in replacements:
            text = "\n".join(lines[:i] + [f"{key}= {r}"] + lines[i + 1:])
            try:
                parse_scenario(text, path="m.toml")
            except ScenarioError as e:
                n_errors += 1
                assert e.file == "m.toml" and e.reason
    assert n_errors > 100
