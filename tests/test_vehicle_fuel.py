"""Process-level fuel test: a real xcell-sitl + xcell-autopilot pair flies until the fuel runs low.

The SITL simulates a small 60 ml tank (scenario ``[fuel]``); the autopilot is told the same
capacity over MAVLink (BATT_CAPACITY) with a low-fuel threshold of 38 ml (RTL) and a critical
one of 32 ml (LAND). The vehicle takes off in GUIDED and hovers. What must happen, judged on
what a ground station receives and on the SITL's truth log:

* BATTERY_STATUS current_consumed rises at the rate the model's hover power gives
  (Q_e * Omega of the hover trim through the default BSFC and density), within 20 %;
* at 38 ml remaining: "Low fuel" STATUSTEXT and the switch to RTL; at 32 ml: "Critical fuel"
  and LAND; the vehicle lands and disarms;
* the gauge's count agrees with the truth tank (the flow sensor sees every ml burnt), and
  arming is refused below BATT_LOW_MAH.
"""

from __future__ import annotations

import numpy as np
import pytest

from sitl.model.options import PHYSICAL
from sitl.model.trim import trim
from sitl.world.fuel import FuelTank
from tests.vehicle_harness import MAV, Vehicle

INSTANCE = 175
CAPACITY_ML, LOW_ML, CRT_ML = 60.0, 38.0, 32.0
RTL, LAND = 6, 9


def hover_flow_ml_s() -> float:
    """The fuel flow of the model's hover trim (physical profile) with the default tank."""
    tr = trim(PHYSICAL, 0.0)
    return FuelTank().flow_ml_s_at(tr.outputs["Q_e"] * tr.state[14])


class FuelVehicle(Vehicle):
    """The harness, keeping each BATTERY_STATUS with the sim time it arrived at (the message
    has no time field; the harness' sim time comes from the 20 Hz position messages)."""

    def __init__(self, *a, **kw) -> None:
        self.batt_t: list[tuple[float, object]] = []
        super().__init__(*a, **kw)

    def pump(self, timeout: float = 0.2):
        msg = super().pump(timeout)
        if msg is not None and msg.get_type() == "BATTERY_STATUS":
            self.batt_t.append((self.sim_s, msg))
        return msg


def set_param(v: Vehicle, name: str, value: float, ptype: int, tries: int = 3) -> None:
    """PARAM_SET until its PARAM_VALUE echo arrives (a busy link may drop a frame)."""
    for attempt in range(tries):
        v.m.mav.param_set_send(v.m.target_system, 1, name.encode(), value, ptype)
        try:
            echo = v.wait_until(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == name,
                                3.0, f"{name} echo")
        except TimeoutError:
            if attempt == tries - 1:
                raise
            continue
        assert echo.param_value == pytest.approx(value)
        return


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("fuel")
    scenario = f"[fuel]\ncapacity_ml = {CAPACITY_ML}\ninitial_ml = {CAPACITY_ML}\n"
    rec = {}
    with FuelVehicle(INSTANCE, tmp, scenario=scenario) as v:
        v.keep |= {"BATTERY_STATUS", "SYS_STATUS"}
        v.wait_sim(1.0)
        set_param(v, "BATT_CAPACITY", CAPACITY_ML, MAV.MAV_PARAM_TYPE_INT32)
        set_param(v, "BATT_LOW_MAH", LOW_ML, MAV.MAV_PARAM_TYPE_REAL32)
        set_param(v, "BATT_CRT_MAH", CRT_ML, MAV.MAV_PARAM_TYPE_REAL32)
        # shorter waits that do not change what is tested: rotor run-up, auto-disarm
        set_param(v, "XC_GOV_RAMP_S", 4.0, MAV.MAV_PARAM_TYPE_REAL32)
        set_param(v, "DISARM_DELAY", 2, MAV.MAV_PARAM_TYPE_INT8)
        v.take_off(10.0)
        rec["t_hover"] = v.sim_s + 3.0  # settled at height
        low = v.wait_until(lambda m: m.get_type() == "STATUSTEXT" and "Low fuel" in m.text,
                           120.0, "low-fuel STATUSTEXT")
        rec["t_low"] = v.sim_s
        rec["low_text"] = low.text
        rec["mode_after_low"] = v.wait_until(
            lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == RTL, 3.0, "RTL").custom_mode
        crit = v.wait_until(lambda m: m.get_type() == "STATUSTEXT" and "Critical fuel" in m.text,
                            60.0, "critical-fuel STATUSTEXT")
        rec["crit_text"] = crit.text
        rec["t_crit"] = v.sim_s
        rec["mode_after_crit"] = v.wait_until(
            lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == LAND, 3.0,
            "LAND").custom_mode
        v.wait_until(lambda m: m.get_type() == "HEARTBEAT"
                     and not m.base_mode & MAV.MAV_MODE_FLAG_SAFETY_ARMED, 90.0, "landed, disarmed")
        v.wait_sim(v.sim_s + 1.0)
        assert v.set_mode("GUIDED") == 0
        rec["rearm"] = v.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        v.wait_sim(v.sim_s + 1.0)
        rec["batt"] = list(v.msgs["BATTERY_STATUS"])
        rec["batt_t"] = list(v.batt_t)
        rec["texts"] = [m.text for m in v.msgs.get("STATUSTEXT", [])]
        rec["sys"] = list(v.msgs["SYS_STATUS"])
        _, truth = v.stop()
        rec["truth"] = truth
        rec["stderr"] = v.errors()
    return rec


def test_battery_status_counts_fuel_at_the_hover_rate(flight):
    t0, t1 = flight["t_hover"], flight["t_low"]
    assert t1 - t0 >= 10.0, "too short a hover to measure the rate"
    times = np.array([t for t, _ in flight["batt_t"]])
    batt = [m for _, m in flight["batt_t"]]
    consumed = np.array([m.current_consumed for m in batt], dtype=float)
    sel = (times >= t0) & (times <= t1)
    rate = np.polyfit(times[sel], consumed[sel], 1)[0]
    expected = hover_flow_ml_s()
    print(f"fuel flow in hover: {rate:.3f} ml/s measured, {expected:.3f} ml/s from the trim")
    assert rate == pytest.approx(expected, rel=0.20)
    # the flow field (cA = 10 ml/h) says the same
    flow = np.array([m.current_battery * 10.0 / 3600.0 for m in batt])[sel]
    assert np.median(flow) == pytest.approx(expected, rel=0.20)
    assert all(m.battery_function == MAV.MAV_BATTERY_FUNCTION_PROPULSION for m in batt)


def test_low_fuel_switches_to_rtl_then_critical_to_land(flight):
    low = flight["low_text"]
    assert low.startswith("Low fuel:") and low.endswith(", RTL")
    assert int(low.split()[2]) <= LOW_ML
    assert flight["mode_after_low"] == RTL
    crit = flight["crit_text"]
    assert crit.startswith("Critical fuel:") and crit.endswith(", LAND")
    assert int(crit.split()[2]) <= CRT_ML
    assert flight["mode_after_crit"] == LAND
    assert flight["t_crit"] > flight["t_low"]
    texts = flight["texts"]
    assert sum("Low fuel" in t for t in texts) == 1 and sum("Critical fuel" in t for t in texts) == 1
    assert "hard_landing" not in flight["stderr"]


def test_charge_state_and_remaining_follow_the_thresholds(flight):
    batt = flight["batt"]
    states = [m.charge_state for m in batt]
    assert MAV.MAV_BATTERY_CHARGE_STATE_OK in states
    assert MAV.MAV_BATTERY_CHARGE_STATE_CRITICAL in states
    for m in batt:
        remaining = CAPACITY_ML - m.current_consumed
        assert m.battery_remaining == pytest.approx(100.0 * remaining / CAPACITY_ML, abs=1.5)
        if remaining > LOW_ML + 1:
            assert m.charge_state == MAV.MAV_BATTERY_CHARGE_STATE_OK
        elif remaining < CRT_ML - 1:
            assert m.charge_state == MAV.MAV_BATTERY_CHARGE_STATE_CRITICAL


def test_gauge_agrees_with_the_truth_tank_and_arming_is_refused_when_low(flight):
    truth = flight["truth"]
    burnt_truth = CAPACITY_ML - float(truth["fuel_ml"][-1])
    last = flight["batt"][-1].current_consumed
    assert last == pytest.approx(burnt_truth, abs=1.0)
    assert float(truth["fuel_ml"][-1]) > 0.0  # landed with fuel left: the engine never stopped
    assert flight["rearm"] != 0
    assert any("PreArm" in t and "fuel low" in t for t in flight["texts"])
    ss = flight["sys"][-1]
    assert ss.battery_remaining == flight["batt"][-1].battery_remaining
    assert ss.onboard_control_sensors_health & MAV.MAV_SYS_STATUS_SENSOR_BATTERY
    assert not ss.onboard_control_sensors_health & MAV.MAV_SYS_STATUS_PREARM_CHECK
