"""The fault campaign's pure parts (autopilot/reconfig/campaign.py): every scenario is a valid
SITL scenario file; the metrics from synthetic truth records."""

from __future__ import annotations

import numpy as np
import pytest

from autopilot.reconfig.campaign import (
    FlightPlan,
    distance_to_path,
    flight_metrics,
    path_segments,
    scaled,
    scenario_toml,
    scenarios,
)
from sitl.scenario import parse_scenario


def test_every_scenario_parses_with_its_fault_at_mid_hover():
    plan = FlightPlan()
    scs = scenarios()
    assert len(scs) == 24 and len({s.name for s in scs}) == 24
    for sc in scs + [scaled("engine", 0.4), scaled("lon_loe", 0.75)]:
        parsed = parse_scenario(scenario_toml(sc, plan))
        assert len(parsed.faults) == len(sc.faults)
        assert all(f.t_s == plan.t_fault_s for f in parsed.faults)
    with pytest.raises(ValueError):
        scaled("wings", 0.5)


def _truth(t, n, e, d, phi=None):
    names = ("t_s", "x_n", "y_e", "z_d", "phi", "theta", "on_ground")
    rec = np.zeros(len(t), dtype=[(k, "<f8") for k in names])
    rec["t_s"], rec["x_n"], rec["y_e"], rec["z_d"] = t, n, e, d
    if phi is not None:
        rec["phi"] = phi
    return rec


def test_metrics_from_truth():
    plan = FlightPlan(t_fault_s=10.0, t_leg_s=20.0)
    t = np.arange(0.0, 40.0, 0.01)
    n = np.where(t < 20.0, 0.0, np.minimum((t - 20.0) * 10.0, 100.0))
    e = np.where((t > 12.0) & (t < 14.0), 2.0, 0.0)  # a 2 m excursion after the fault
    tr = _truth(t, n, e, np.full_like(t, -10.0), phi=0.01 * np.sin(2 * np.pi * t))
    m = flight_metrics(tr, plan, t_takeoff_done_s=5.0, t_land_start_s=35.0, t_detect_msg_s=11.5)
    assert m["survived"] and not m["crashed"]
    assert m["max_pos_error_m"] == pytest.approx(2.0)
    assert m["t_recover_s"] == pytest.approx(4.0, abs=0.02)  # back under 1 m at 14 s
    assert m["t_detect_s"] == pytest.approx(1.5)
    # RMS over roll and pitch together: sqrt((0.01^2/2 + 0) / 2) rad
    assert m["rms_att_error_deg"] == pytest.approx(np.degrees(0.005), rel=0.05)
    e2 = np.where(t > 12.0, 6.0, 0.0)  # leaves the 5 m tube: not survived
    m2 = flight_metrics(_truth(t, n, e2, np.full_like(t, -10.0)), plan, 5.0, 35.0, None)
    assert not m2["survived"] and m2["t_recover_s"] is None and m2["t_detect_s"] is None


def test_distance_to_path():
    segs = path_segments((0.0, 0.0, -10.0), FlightPlan(leg_m=100.0))
    d = distance_to_path(np.array([[50.0, 3.0, -10.0], [0.0, 0.0, -6.0], [120.0, 0.0, -10.0]]), segs)
    assert d == pytest.approx([3.0, 4.0, 20.0])
