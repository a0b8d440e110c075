"""Slow process test (real SITL + autopilot, lockstep, the campaign's plan; truth from the SITL
log): with the lon cyclic 20 % effective from mid-hover, the fixed gains' hover error grows
(a lightly damped loop: docs/reconfiguration.md), while XC_RFC_MODE 1 with the periodic
excitation (XC_RFC_EXCITE 2, every 10 s) measures the effectiveness by instrumental variables,
announces the fault, swaps in the effectiveness-normalised redesign and flies the rest of the
plan with a lower maximum and RMS error. Two 120-s flights: ~4-8 min wall; --runslow."""

from __future__ import annotations

import re

import pytest

from autopilot.cli.faults import run_one
from autopilot.reconfig.campaign import FlightPlan, scenarios

pytestmark = pytest.mark.slow


def test_lon_loe80_reconfiguration_beats_fixed_gains(tmp_path):
    plan = FlightPlan()
    sc = next(s for s in scenarios(turbulence=False) if s.name == "lon_loe80")
    fixed = run_one(sc, 0, plan, str(tmp_path), 3, 900.0)
    rfc = run_one(sc, 1, plan, str(tmp_path), 3, 900.0, {"XC_RFC_EXCITE": 2, "XC_RFC_EXC_PER": 10})
    assert "error" not in fixed and "error" not in rfc, (fixed.get("error"), rfc.get("error"))
    texts = [x for _, x in rfc["statustexts"]]
    est = [float(m.group(1)) for x in texts if (m := re.match(r"RFC: A_lon ([0-9.]+)x", x))]
    assert any(abs(k - 0.2) < 0.05 for k in est), texts  # the true effectiveness is 0.2
    assert any(x.startswith("RFC: fault detected (A_lon") for x in texts), texts
    assert rfc["swaps"] >= 1 and rfc["t_detect_s"] is not None and rfc["t_detect_s"] < 20.0
    assert rfc["survived"]
    assert rfc["max_pos_error_m"] < 0.8 * fixed["max_pos_error_m"], (rfc, fixed)
    assert rfc["rms_pos_error_m"] < 0.7 * fixed["rms_pos_error_m"], (rfc, fixed)
