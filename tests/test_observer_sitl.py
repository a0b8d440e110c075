"""The observer against SITL truth on the nonlinear model with its sensor models (spec §5.8
criteria 4 and 6; issue 10: d1 >= 0.8 calm, >= 0.7 light turbulence, on-axis delay <= 10 ms).
Offline: airframe + sensors + LQR in one loop, no processes (autopilot.observer.offline)."""

import pytest

from autopilot.observer import offline


@pytest.mark.parametrize("speed, turbulence, floor", [(0.0, "none", 0.8), (20.0, "light", 0.7)])
def test_d1_against_truth(speed, turbulence, floor):
    r = offline.score(offline.simulate(speed, turbulence, seed=1))
    assert r["d1_a1"] >= floor and r["d1_b1"] >= floor, r
    assert r["rms_a1_deg"] > 0.1 and r["rms_b1_deg"] > 0.1  # the 3211s excited the rotor


@pytest.mark.slow
@pytest.mark.parametrize("speed", [0.0, 10.0, 20.0])
@pytest.mark.parametrize("turbulence, floor", [("none", 0.8), ("light", 0.7)])
def test_d1_grid(speed, turbulence, floor, request):
    """The whole hover/10/20 m/s x calm/light grid at another seed (slow: ~1 min)."""
    from tests.fleet_run import skip_unless_runslow

    skip_unless_runslow(request.config)
    r = offline.score(offline.simulate(speed, turbulence, seed=2))
    assert r["d1_a1"] >= floor and r["d1_b1"] >= floor, r


def test_on_axis_sweep_delay_at_hover():
    run = offline.simulate(0.0, "none", seed=1, program=offline.default_program("chirp"), duration_s=58.0)
    d = offline.sweep_delay(run)
    for name in ("a1", "b1"):
        s = d[name]
        assert s["n"] >= 10
        assert s["delay_max_s"] <= 0.010, d
        assert s["mag_db_min"] >= -4.0 and s["mag_db_max"] <= 2.0, d
