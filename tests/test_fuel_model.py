"""The fuel model end to end, without processes: tank units and endurance, the airframe's burn
and engine stop, the fuel-flow sensor on the HIL codec and in the SITL's frame order, the
scenario's ``[fuel]`` table, the autopilot's gauge, failsafe, arming check and telemetry.

The hover endurance band is the model's own: the physical profile's hover trim gives the
engine shaft power P = Q_e * Omega (~1.19 kW); with the default tank (500 ml, BSFC 1.8 kg/kWh,
0.80 kg/L) that is 0.745 ml/s and 672 s -- inside the design's 10-12 min, stated in
:mod:`sitl.world.fuel`.
"""

from __future__ import annotations

import math
import random

import numpy as np
import pytest

from autopilot.failsafe import FailsafeParams, Failsafes
from autopilot.fuel import FUEL_CRITICAL, FUEL_EMPTY, FUEL_LOW, FUEL_OK, FuelGauge
from autopilot.mavlink import telemetry as tm
from sitl.common.hil.codec import (
    DIALECT,
    HilFuelFlow,
    HilGpsFix,
    HilSensorSample,
    SensorReceiver,
    sitl_encoder,
    sitl_identity,
)
from sitl.model.options import PHYSICAL
from sitl.model.params import XCELL_60
from sitl.model.state import OMEGA
from sitl.model.trim import trim
from sitl.model.xcell import OUTPUT_NAMES
from sitl.scenario import FuelLeak, ScenarioError, fault_bit_legend, parse_scenario
from sitl.world.airframe import STEP_S, TRUTH_EXTRAS, SimulatedAirframe
from sitl.world.fuel import FuelTank, fuel_ml_per_joule
from tests.test_gcs_harness import healthy_status
from tests.test_sitl_airframe import hovering as hovering_airframe

M = DIALECT
HOVER = trim(PHYSICAL, 0.0)
HOVER_POWER_W = HOVER.outputs["Q_e"] * HOVER.state[OMEGA]
LIMITS = PHYSICAL.limits.ranges()
_QE = OUTPUT_NAMES.index("Q_e")


def hover_hil() -> tuple[float, ...]:
    """The hover trim as HIL controls (-1..1 over each channel's range, governor setpoint)."""
    return tuple(2.0 * (HOVER.controls[ch] - lo) / (hi - lo) - 1.0
                 for ch, (lo, hi) in enumerate(LIMITS)) + (HOVER.engine_command,)


def hovering(fuel: str = "", fault: str | None = None) -> SimulatedAirframe:
    """An airframe in the hover trim 20 m up, with a ``[fuel]`` table body."""
    return hovering_airframe(fault=fault, scenario=parse_scenario(f"[fuel]\n{fuel}") if fuel else None)


def fly(af: SimulatedAirframe, seconds: float, armed: bool = True) -> dict:
    """Fly the hover controls; per step the engine torque sense() saw and the rotor speed."""
    controls = hover_hil()
    qe, omega = [], []
    for _ in range(round(seconds / STEP_S)):
        af.sense()
        qe.append(af._out[_QE])
        omega.append(af.x[OMEGA])
        af.advance(controls, armed)
    return {"qe": np.array(qe), "omega": np.array(omega)}


# --- the tank --------------------------------------------------------------------------------

def test_fuel_per_joule_follows_from_bsfc_and_density():
    # 1.8 kg/kWh at 0.80 kg/L: 1 kWh burns 1.8 kg = 2.25 L
    assert fuel_ml_per_joule(1.8, 0.80) * 3.6e6 == pytest.approx(2250.0)
    assert fuel_ml_per_joule(0.9, 0.80) == pytest.approx(0.5 * fuel_ml_per_joule(1.8, 0.80))
    assert fuel_ml_per_joule(1.8, 1.6) == pytest.approx(0.5 * fuel_ml_per_joule(1.8, 0.80))
    tank = FuelTank(capacity_ml=5000.0)
    for _ in range(3600):  # 1 kW for an hour in 1 s steps
        tank.step(1000.0, 1.0)
    assert tank.consumed_ml == pytest.approx(2250.0, rel=1e-9)
    assert tank.remaining_ml == pytest.approx(5000.0 - 2250.0, rel=1e-9)
    assert tank.flow_ml_s == pytest.approx(2250.0 / 3600.0)
    tank.step(-50.0, 1.0)  # no negative burn
    assert tank.flow_ml_s == 0.0 and tank.consumed_ml == pytest.approx(2250.0, rel=1e-9)


def test_hover_endurance_of_the_model_is_about_11_minutes():
    assert HOVER.outputs["delta_t"] * XCELL_60.P_max == pytest.approx(HOVER_POWER_W, rel=1e-9)
    assert 1000.0 < HOVER_POWER_W < 1400.0  # ~1.1-1.2 kW in hover
    tank = FuelTank()
    flow = tank.flow_ml_s_at(HOVER_POWER_W)
    endurance = tank.endurance_s(HOVER_POWER_W)
    print(f"hover: P = {HOVER_POWER_W:.0f} W, flow {flow:.3f} ml/s ({flow * 3.6:.2f} L/h), "
          f"endurance {endurance:.0f} s = {endurance / 60:.1f} min with 500 ml")
    assert flow == pytest.approx(0.745, abs=0.005)  # the figure in sitl/world/fuel.py
    assert endurance == pytest.approx(672.0, abs=3.0)
    assert 600.0 <= endurance <= 720.0  # the design's 10-12 min


def test_the_last_drop_empties_the_tank_once():
    tank = FuelTank(capacity_ml=10.0, initial_ml=1.0)
    tank.leak_ml_s = 0.5
    ran_dry = [tank.step(1000.0, 0.5) for _ in range(4)]  # 0.3125 + 0.25 ml per step
    assert ran_dry == [False, True, False, False] and tank.exhausted
    assert tank.remaining_ml == 0.0
    assert tank.consumed_ml + tank.leaked_ml == pytest.approx(1.0, rel=1e-12)
    assert tank.consumed_ml / tank.leaked_ml == pytest.approx(0.3125 / 0.25)
    with pytest.raises(ValueError):
        FuelTank(capacity_ml=10.0, initial_ml=11.0)
    with pytest.raises(ValueError):
        FuelTank(capacity_ml=0.0)


# --- the airframe ------------------------------------------------------------------------------

def test_the_airframe_burns_fuel_at_the_engine_shaft_power():
    af = hovering()
    tr = fly(af, 2.0)
    expected = float(np.sum(tr["qe"] * tr["omega"])) * af.fuel.ml_per_joule * STEP_S
    assert af.fuel.consumed_ml == pytest.approx(expected, rel=1e-12)
    assert af.fuel.consumed_ml == pytest.approx(2.0 * 0.745, rel=0.05)  # the hover rate
    assert af.fuel.remaining_ml == pytest.approx(500.0 - af.fuel.consumed_ml, rel=1e-12)
    assert af.extras()[TRUTH_EXTRAS.index("fuel_ml")] == af.fuel.remaining_ml
    parked = SimulatedAirframe()
    fly(parked, 1.0, armed=False)  # engine off: nothing burnt
    assert parked.fuel.consumed_ml == 0.0


def test_an_empty_tank_stops_the_engine_like_a_total_power_loss():
    af = hovering("capacity_ml = 100\ninitial_ml = 1.0")
    before = fly(af, 1.0)
    assert af.fuel_exhausted_t_s is None and np.all(before["qe"][1:] > 0.0)
    after = fly(af, 1.5)
    t_dry = af.fuel_exhausted_t_s
    assert t_dry == pytest.approx(1.0 / 0.745, rel=0.05)
    assert af.fuel.exhausted and af.fuel.remaining_ml == 0.0
    assert af.model.faults.engine_power_factor == 0.0
    n_dry = round((t_dry - 1.0) / STEP_S) + 1
    assert np.all(after["qe"][n_dry:] == 0.0)  # zero engine torque with the governor asking
    assert after["omega"][-1] < after["omega"][n_dry] - 5.0  # the rotor runs down
    af.command_fault("fault tail_rotor factor=0.9")  # a later fault rebuild keeps it stopped
    fly(af, 0.01)
    assert af.model.faults.engine_power_factor == 0.0


def test_a_dry_start_is_bit_identical_to_an_engine_power_fault_of_zero():
    dry = hovering("initial_ml = 0")
    assert dry.fuel_exhausted_t_s == 0.0
    fault = hovering(fault="fault engine_power factor=0")
    a, b = fly(dry, 0.5), fly(fault, 0.5)
    assert dry.x == fault.x
    assert np.array_equal(a["qe"], b["qe"]) and np.all(a["qe"] == 0.0)


def test_a_fuel_leak_drains_the_tank_but_not_the_flow_count():
    af = SimulatedAirframe()
    af.command_fault("fault fuel_leak rate_ml_s=2 duration=1")
    fly(af, 2.0, armed=False)
    assert af.fuel.leaked_ml == pytest.approx(2.0, rel=1e-9)
    assert af.fuel.consumed_ml == 0.0 and af.fuel.remaining_ml == pytest.approx(498.0)
    af2 = SimulatedAirframe()
    af2.command_fault("fault fuel_leak rate_ml_s=2")
    af2.sense()
    assert af2.faults_mask() == 1 << fault_bit_legend()["fuel_leak"]


# --- the SITL shell: the sensor's frames -------------------------------------------------------

def test_the_sitl_sends_the_fuel_flow_at_4_hz_before_the_step_tick():
    from sitl.process import SitlProcess

    logs: list[str] = []
    af = SimulatedAirframe(parse_scenario("[fuel]\ncapacity_ml = 50\ninitial_ml = 0.2"))
    proc = SitlProcess(af, instance=176, port=0, control_port=0, log=logs.append)
    rx = SensorReceiver(*sitl_identity(176))
    try:
        seen = []
        for k in range(401):  # 1 s of flight with the engine on (rotor spinning up)
            imu, gps = af.sense()
            kinds = [type(m) for f in proc._frames(imu, gps) for m in rx.feed(f)]
            assert kinds[-1] is HilSensorSample  # the tick stays last
            if HilFuelFlow in kinds:
                seen.append(k)
                assert kinds.index(HilFuelFlow) < kinds.index(HilSensorSample)
                if HilGpsFix in kinds:
                    assert kinds.index(HilGpsFix) < kinds.index(HilFuelFlow)
            af.advance((0.0, 0.0, -1.0, 0.0, 1.0), True)
            proc.steps += 1
            proc._pending = (af.time_s, af.x, af.loads(), af.applied_cmd(), af.wind_ned,
                             af.faults_mask(), af.extras())
            proc._after_step()
        assert seen == [0, 100, 200, 300, 400]
        st = proc.status()["fuel"]
    finally:
        proc.close()
    assert st["capacity_ml"] == 50.0 and st["initial_ml"] == 0.2
    # the run-up burns ~0.7 ml in its first second: the tank ran dry, reported once
    assert 0.0 < st["exhausted_t_s"] < 1.0 and st["remaining_ml"] == 0.0 and st["exhausted"]
    assert sum("fuel: exhausted" in line for line in logs) == 1


# --- the codec --------------------------------------------------------------------------------

def _pm_decode(frame: bytes):
    mav = M.MAVLink(None)
    (msg,) = mav.parse_buffer(frame)
    return msg


def test_fuel_flow_battery_status_round_trips_in_the_fuel_flow_convention():
    enc = sitl_encoder(3)
    rx = SensorReceiver(*sitl_identity(3))
    frame = enc.fuel_flow(123.4, 2680.0)
    m = _pm_decode(frame)
    assert m.get_type() == "BATTERY_STATUS" and m.id == 0
    assert (m.current_consumed, m.current_battery) == (123, 268)  # ml, cA = 10 ml/h
    assert m.battery_function == M.MAV_BATTERY_FUNCTION_PROPULSION
    assert m.type == M.MAV_BATTERY_TYPE_UNKNOWN and m.temperature == 32767
    assert list(m.voltages) == [65535] * 10
    assert (m.energy_consumed, m.battery_remaining) == (-1, -1)
    assert m.get_srcSystem() == 4 and m.get_srcComponent() == 200
    (f,) = rx.feed(frame)
    assert f == HilFuelFlow(123.0, 2680.0, 0, 4, 200)
    (z,) = rx.feed(enc.fuel_flow(0.0, 0.0))  # MAVLink 2 zero-truncated payload
    assert (z.consumed_ml, z.flow_ml_h) == (0.0, 0.0)
    (big,) = rx.feed(enc.fuel_flow(1e12, 1e9))
    assert (big.consumed_ml, big.flow_ml_h) == (2**31 - 1, 327670.0)  # saturated
    with pytest.raises(ValueError, match="current_consumed"):
        enc.fuel_flow(math.nan, 0.0)
    assert rx.stats.accepted == 3 and rx.stats.invalid == 0


def test_malformed_fuel_flow_values_are_counted_and_ignored():
    sysid, compid = sitl_identity(0)
    mav = M.MAVLink(None, srcSystem=sysid, srcComponent=compid)

    def bs(consumed: int, current: int, system: int = sysid) -> bytes:
        mav.srcSystem = system
        return mav.battery_status_encode(0, M.MAV_BATTERY_FUNCTION_PROPULSION,
                                         M.MAV_BATTERY_TYPE_UNKNOWN, 32767, [65535] * 10,
                                         current, consumed, -1, -1).pack(mav)

    rx = SensorReceiver(sysid, compid)
    assert rx.feed(bs(-1, 100)) == []  # consumed 'not provided'
    assert rx.feed(bs(5, -2)) == []
    assert rx.stats.invalid == 2
    (unknown_flow,) = rx.feed(bs(5, -1))
    assert unknown_flow.consumed_ml == 5.0 and math.isnan(unknown_flow.flow_ml_h)
    assert rx.feed(bs(5, 100, system=9)) == [] and rx.stats.wrong_system == 1
    good = sitl_encoder(0).fuel_flow(7.0, 100.0)
    assert rx.feed(good[:-3]) == [] and rx.stats.malformed == 1  # truncated
    rng = random.Random(5)
    for _ in range(300):  # corrupted bytes never raise; what passes the CRC is sane
        frame = bytearray(good)
        for _ in range(rng.randrange(1, 4)):
            frame[rng.randrange(len(frame))] = rng.randrange(256)
        for msg in rx.feed(bytes(frame)):
            assert msg.consumed_ml >= 0.0


# --- the scenario --------------------------------------------------------------------------

def test_the_fuel_table_parses_with_defaults_and_a_full_tank():
    s = parse_scenario("")
    assert (s.fuel.capacity_ml, s.fuel.initial_ml) == (500.0, None)
    f = parse_scenario("[fuel]\ncapacity_ml = 60\ninitial_ml = 45\nbsfc_kg_per_kwh = 2\n"
                       "density_kg_per_l = 0.82").fuel
    assert (f.capacity_ml, f.initial_ml, f.bsfc_kg_per_kwh, f.density_kg_per_l) == (
        60.0, 45.0, 2.0, 0.82)
    af = SimulatedAirframe(parse_scenario("[fuel]\ncapacity_ml = 60"))
    assert af.fuel.remaining_ml == 60.0 and af.fuel.capacity_ml == 60.0
    leak = parse_scenario('[[fault]]\nt = 3\nkind = "fuel_leak"\nrate_ml_s = 0.5').faults[0]
    assert leak == FuelLeak(id="fault1", t_s=3.0, rate_ml_s=0.5)


@pytest.mark.parametrize(("text", "key", "words"), [
    ("[fuel]\ncapacity = 60", "capacity", "unknown key"),
    ("[fuel]\ncapacity_ml = 0", "capacity_ml", "> 0"),
    ("[fuel]\ncapacity_ml = 60\ninitial_ml = 61", "initial_ml", "<= capacity_ml"),
    ("[fuel]\ninitial_ml = -1", "initial_ml", ">= 0"),
    ('[fuel]\nbsfc_kg_per_kwh = "high"', "bsfc_kg_per_kwh", "expected a number"),
    ("[fuel]\ndensity_kg_per_l = 0", "density_kg_per_l", "> 0"),
    ("[fuel]\ncapacity_ml = nan", "capacity_ml", "finite"),
    ("fuel = 3", "fuel", "expected a table"),
    ('[[fault]]\nt = 1\nkind = "fuel_leak"\nrate_ml_s = 0', "rate_ml_s", "> 0"),
    ('[[fault]]\nt = 1\nkind = "fuel_leak"', "rate_ml_s", "missing"),
])
def test_bad_fuel_tables_give_clear_errors(text, key, words):
    with pytest.raises(ScenarioError) as ei:
        parse_scenario(text, path="bad.toml")
    e = ei.value
    assert e.file == "bad.toml" and e.key == key and words in str(e), str(e)


# --- the autopilot's gauge, failsafe, arming check and telemetry --------------------------------

def test_the_gauge_states_follow_the_thresholds():
    g = FuelGauge(capacity_ml=500.0, low_ml=100.0, critical_ml=50.0)
    assert (g.remaining_ml, g.fraction, g.state) == (500.0, 1.0, FUEL_OK)  # full at start
    expect = {390.0: FUEL_OK, 400.0: FUEL_LOW, 449.0: FUEL_LOW, 450.0: FUEL_CRITICAL,
              499.0: FUEL_CRITICAL, 500.0: FUEL_EMPTY, 650.0: FUEL_EMPTY}
    for consumed, state in expect.items():
        g.on_sensor(1.0, consumed, 2680.0)
        assert g.state == state, consumed
    assert g.remaining_ml == 0.0 and g.fraction == 0.0
    g.on_sensor(1.0, 140.0, 3600.0)  # 1 ml/s
    assert g.remaining_ml == 360.0 and g.fraction == pytest.approx(0.72)
    assert g.time_remaining_s == pytest.approx(360.0)
    g.on_sensor(1.0, -1.0, 3600.0)  # ignored
    g.on_sensor(1.0, math.nan, 3600.0)
    assert g.consumed_ml == 140.0
    g.on_sensor(1.0, 140.0, math.nan)
    assert math.isnan(g.time_remaining_s)
    g.configure(500.0, 0.0, 0.0)  # thresholds off
    g.on_sensor(1.0, 480.0, 0.0)
    assert g.state == FUEL_OK and g.prearm_failure() is None
    g.configure(500.0, 100.0, 50.0)
    assert "fuel low" in g.prearm_failure() and "20 ml" in g.prearm_failure()


def test_the_gauge_is_unhealthy_without_the_sensor_while_the_engine_runs():
    g = FuelGauge()
    assert g.update(10.0, engine_running=False)  # never heard, engine off: nothing to say
    assert not g.update(10.0, engine_running=True)  # armed and never heard
    g.on_sensor(10.0, 1.0, 2000.0)
    assert g.update(12.0, True) and not g.update(12.01, True)
    assert g.update(12.01, False)
    g.on_sensor(12.5, 2.0, 2000.0)
    assert g.update(13.0, True)
    assert g.update(1.0, True)  # sim time restarted: counted from the new time


def _fs_eval(fs: Failsafes, t: float, remaining_ml: float, **kw):
    fs.fuel_remaining_ml = remaining_ml
    args = dict(flying=True, mode="GUIDED", nav_healthy=True, last_gcs_heartbeat_s=t,
                height_above_home_m=10.0, distance_from_home_m=0.0)
    args.update(kw)
    return fs.evaluate(t, **args)


def test_low_fuel_then_critical_each_act_once_while_flying():
    fs = Failsafes()  # defaults: low 100 ml -> RTL, critical 50 ml -> LAND
    assert _fs_eval(fs, 1.0, 101.0) == []
    assert _fs_eval(fs, 2.0, 95.2) == [("RTL", "Low fuel: 95 ml remaining, RTL")]
    assert _fs_eval(fs, 3.0, 80.0, mode="RTL") == []  # once
    assert _fs_eval(fs, 4.0, 49.0, mode="RTL") == [("LAND", "Critical fuel: 49 ml remaining, LAND")]
    assert _fs_eval(fs, 5.0, 10.0, mode="LAND") == []
    assert fs.active >= {"fuel_low", "fuel_critical"}  # latched: the vehicle is in failsafe
    ground = Failsafes()
    assert _fs_eval(ground, 1.0, 20.0, flying=False) == []
    landing = Failsafes()
    assert _fs_eval(landing, 1.0, 90.0, mode="LAND") == [(None, "Low fuel: 90 ml remaining, landing")]
    both = Failsafes()  # critical reached before low was seen: critical's action only
    assert [a for a, _ in _fs_eval(both, 1.0, 40.0)] == [None, "LAND"]
    warn = Failsafes(FailsafeParams(batt_fs_low_act=0, batt_fs_crt_act=2))
    assert _fs_eval(warn, 1.0, 90.0) == [(None, "Low fuel: 90 ml remaining")]
    assert _fs_eval(warn, 2.0, 40.0) == [("RTL", "Critical fuel: 40 ml remaining, RTL")]
    off = Failsafes(FailsafeParams(batt_low_ml=0.0, batt_crt_ml=0.0))
    assert _fs_eval(off, 1.0, 1.0) == []
    assert _fs_eval(Failsafes(), 1.0, None) == []  # no gauge


def test_arming_is_refused_below_the_low_fuel_threshold():
    from autopilot.control.controller import ControlLimits
    from autopilot.control.design import NominalDesignModel, design
    from autopilot.flight import FlightCore
    from autopilot.process import DEFAULT_WEIGHTS

    fc = FlightCore(design(NominalDesignModel(), weights=DEFAULT_WEIGHTS),
                    ControlLimits.from_actuators(PHYSICAL.limits))
    fc.nav_ok, fc.fix_type = True, 3
    g = FuelGauge(capacity_ml=500.0, low_ml=100.0)
    g.on_sensor(1.0, 420.0, 0.0)
    fc.fuel_prearm = g.prearm_failure()
    fc._fill_status()
    assert fc.status.prearm_ok is False
    r = fc.arm()
    assert r.result != 0 and "fuel low: 80 ml left" in r.text and not fc.armed
    assert len(fc.status.statustexts[-1][1]) <= 50  # one STATUSTEXT
    g.on_sensor(2.0, 300.0, 0.0)
    fc.fuel_prearm = g.prearm_failure()
    assert fc.arm().result == 0 and fc.armed


def _roundtrip(msg):
    enc = M.MAVLink(None, 7, 1)
    (back,) = M.MAVLink(None).parse_buffer(bytes(msg.pack(enc)))
    return back


def test_battery_status_and_sys_status_report_the_gauge():
    telem = tm.Telemetry(7)
    st = healthy_status(fuel_fraction=0.19, fuel_consumed_ml=405.4, fuel_flow_ml_h=2680.0,
                        fuel_remaining_ml=94.6, fuel_time_remaining_s=127.1, fuel_state="LOW")
    b = _roundtrip(telem.battery_status(st))
    assert (b.current_consumed, b.current_battery, b.battery_remaining) == (405, 268, 19)
    assert b.time_remaining == 127 and b.charge_state == M.MAV_BATTERY_CHARGE_STATE_LOW
    assert (b.energy_consumed, b.id, b.battery_function) == (-1, 0, M.MAV_BATTERY_FUNCTION_PROPULSION)
    for state, mav in (("OK", M.MAV_BATTERY_CHARGE_STATE_OK),
                       ("CRITICAL", M.MAV_BATTERY_CHARGE_STATE_CRITICAL)):
        st.fuel_state = state
        assert _roundtrip(telem.battery_status(st)).charge_state == mav
    st.fuel_fraction, st.fuel_state = 0.0, "EMPTY"
    assert _roundtrip(telem.battery_status(st)).charge_state == M.MAV_BATTERY_CHARGE_STATE_EMERGENCY
    st.fuel_fraction = 0.5
    ss = _roundtrip(telem.sys_status(st))
    assert ss.battery_remaining == 50 and ss.current_battery == 268
    assert ss.onboard_control_sensors_health & M.MAV_SYS_STATUS_SENSOR_BATTERY
    st.fuel_healthy = False  # no fuel-flow sensor data while the engine runs
    ss = _roundtrip(telem.sys_status(st))
    assert ss.onboard_control_sensors_present & M.MAV_SYS_STATUS_SENSOR_BATTERY
    assert not ss.onboard_control_sensors_health & M.MAV_SYS_STATUS_SENSOR_BATTERY
    unknown = _roundtrip(telem.battery_status(healthy_status()))  # no gauge values: unknown
    assert (unknown.current_consumed, unknown.current_battery, unknown.time_remaining) == (-1, -1, 0)


def test_parameters_configure_the_gauge_and_failsafe():
    from autopilot.mavlink.params import standard_registry
    from autopilot.vehicle_services import apply_failsafe_params

    reg = standard_registry()
    fp = FailsafeParams()
    apply_failsafe_params(reg, fp)
    assert (fp.batt_capacity_ml, fp.batt_low_ml, fp.batt_crt_ml, fp.batt_fs_low_act,
            fp.batt_fs_crt_act) == (500.0, 100.0, 50.0, 2, 1)
    reg.set("BATT_CAPACITY", 60)
    reg.set("BATT_LOW_MAH", 38.0)
    reg.set("BATT_CRT_MAH", 20.0)
    reg.set("BATT_FS_LOW_ACT", 1)
    apply_failsafe_params(reg, fp)
    assert (fp.batt_capacity_ml, fp.batt_low_ml, fp.batt_crt_ml, fp.batt_fs_low_act) == (
        60.0, 38.0, 20.0, 1)
    with pytest.raises(ValueError):
        reg.set("BATT_FS_CRT_ACT", 3)  # 0..2 only
    assert _fs_eval(Failsafes(fp), 1.0, 30.0) == [("LAND", "Low fuel: 30 ml remaining, LAND")]
