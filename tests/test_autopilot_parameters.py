"""Parameters reach the flight code: LQR weights redesign the controller, EK_* the filter."""

import math

import numpy as np

from autopilot.mavlink.params import standard_registry
from autopilot.navigation.config import NavConfig
from autopilot.process import DEFAULT_WEIGHTS, AutopilotProcess
from autopilot.vehicle_services import apply_flight_params, lqr_weights, nav_config


def test_default_lqr_parameters_are_the_default_design():
    reg = standard_registry()
    w = lqr_weights(reg, DEFAULT_WEIGHTS)
    for field in ("q_state", "q_integral", "r_input"):  # parameters are float32 on the wire
        assert np.allclose(getattr(w, field), getattr(DEFAULT_WEIGHTS, field), rtol=1e-6)


def test_changing_an_lqr_weight_redesigns_the_gains_in_place():
    reg = standard_registry()
    proc = AutopilotProcess(0, gcs_factory=None)
    try:
        k_before = np.array(proc.flight.ctl.schedule[0].K)
        proc.flight.ctl.z[:] = [0.1, 0.2, 0.3, 0.4]
        reg.set("XC_LQR_R_COL", 3000.0)
        proc.set_weights(lqr_weights(reg, proc.weights))
        k_after = np.array(proc.flight.ctl.schedule[0].K)
        assert proc.weights.r_input[2] == 3000.0
        # a dearer collective: smaller collective gains, the other rows barely move
        assert np.abs(k_after[2]).sum() < 0.8 * np.abs(k_before[2]).sum()
        assert proc.flight.ctl.z == [0.1, 0.2, 0.3, 0.4]  # integrators kept across the redesign
        assert any("redesigned" in t for _, t in proc.flight.status.statustexts)
    finally:
        proc.close()


def test_navigation_and_flight_parameters_map_with_units():
    reg = standard_registry()
    reg.set("EK_GPS_DELAY", 150)
    reg.set("EK_MAG_DEC", -14.0)
    cfg = nav_config(reg, NavConfig())
    assert cfg.gps_latency_s == 0.15 and cfg.fusion_delay_s >= 0.16
    assert math.isclose(cfg.mag_declination_rad, math.radians(-14.0), rel_tol=1e-6)
    from autopilot.flight import FlightParams

    fp = FlightParams()
    reg.set("WPNAV_SPEED", 1200.0)
    reg.set("XC_GOV_RPM", 1500.0)
    reg.set("XC_YAWRATE_MAX", 90.0)
    apply_flight_params(reg, fp)
    assert fp.wp_speed == 12.0
    assert math.isclose(fp.rotor_setpoint, 1500.0 * 2 * math.pi / 60 / 167.0)
    assert math.isclose(fp.yaw_rate_max, math.radians(90.0))
