"""The offline harness ``xcell-identify`` on our nonlinear model (thesis profile): one short
CLI smoke run, the flapping targets T5, network sizes T7 and T8 on one simulated run (~30 s);
the whole grid against the thesis is ``slow`` (--runslow / XCELL_RUNSLOW=1, ~15 min)."""

import json
import subprocess
import sys

import numpy as np
import pytest

from autopilot.harness.children import console_script
from autopilot.identification import IdentifierConfig
from autopilot.identification.offline import ExperimentSettings, identify_run, score, simulate_run
from autopilot.identification.reference import reference_derivatives
from tests.fleet_run import skip_unless_runslow


@pytest.fixture(scope="module")
def hover_lon_run():
    return simulate_run("hover", "ideal", "delta_lon", seed=0)


def test_recorded_run_is_a_50hz_10s_single_axis_3211(hover_lon_run):
    r = hover_lon_run
    assert r.U.shape == (501, 15) and r.Y.shape == (501, 8)
    assert np.allclose(np.diff(r.t_s), 0.02)
    exc = r.U[:, 10] - r.U[0, 10]
    # the recorded command went through the anti-alias filter like every signal (Butterworth
    # overshoot on the steps)
    assert 4e-4 <= np.max(exc) < 1.25 * 4e-4 and -1.25 * 4e-4 < np.min(exc) <= -4e-4 * 0.95
    assert abs(np.median(exc[(r.t_s > 1.0) & (r.t_s < 3.4)]) - 4e-4) < 1e-6
    assert np.ptp(r.U[:, 11]) < 1e-15 and np.ptp(r.U[:, 12]) < 1e-15  # the other cyclic, collective held
    assert np.all(np.isfinite(r.U)) and np.all(np.isfinite(r.Y))


def test_t5_t7_flapping_derivatives_ideal_stack_150(hover_lon_run):
    ref = reference_derivatives("thesis", 0.0)
    hist = identify_run(hover_lon_run, IdentifierConfig(method="mdm", window=150))
    for name in ("A_a1", "A_lon", "M_a1"):
        n95, n60 = score(hist[name].value, ref[name])
        assert n95 >= 250, (name, n95)  # thesis hover MDM ideal: 265 each
        assert n95 <= n60  # T8
    # T7: networks stay small in the ideal case (thesis 5-18 neurons)
    for name in ("X_u", "M_a1", "A_a1"):
        assert 1 <= int(hist[name].n_neurons.max()) <= 20, name


def test_cli_single_run_prints_one_json_object():
    cmd = console_script("xcell-identify", "autopilot.cli.identify")
    out = subprocess.run(cmd + ["--condition", "hover", "--case", "ideal", "--method", "rls", "--window", "50",
                                "--json"], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    lines = out.stdout.strip().splitlines()
    assert len(lines) == 1
    res = json.loads(lines[0])
    assert (res["condition"], res["case"], res["method"], res["window"]) == ("hover", "ideal", "rls", 50)
    d = res["derivatives"]
    assert {"X_u", "Z_col", "L_b1", "M_a1", "N_dr", "A_lon", "B_lat"} <= set(d)
    assert "M_col" not in d  # only tabled in forward flight
    for v in d.values():
        assert set(v) == {"reference", "final", "n95", "n60", "n_steps"}
        assert 0 <= v["n95"] <= v["n60"] <= v["n_steps"] == 501
    assert d["A_lon"]["n95"] > 300
    bad = subprocess.run(cmd + ["--condition", "hover", "--case", "ideal", "--method", "xx", "--window", "50"],
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2


def test_turbulence_runs_are_seeded():
    short = ExperimentSettings(duration_s=2.0)
    a = simulate_run("hover", "turbulence", "delta_col", seed=3, settings=short)
    b = simulate_run("hover", "turbulence", "delta_col", seed=3, settings=short)
    c = simulate_run("hover", "turbulence", "delta_col", seed=4, settings=short)
    assert a.U.shape == (101, 15)
    assert np.array_equal(a.U, b.U) and np.array_equal(a.Y, b.Y)
    assert not np.array_equal(a.U, c.U)


@pytest.mark.slow
def test_grid_against_the_thesis(request, tmp_path):
    """Issue 10: ours >= thesis in >= 90 % of the surviving cells, summed n95 >= 1.5x; in
    turbulence both our MDM and our DM beat the thesis' MDM (our DM is not worse than our MDM:
    see the closing note ident-core.md for why)."""
    skip_unless_runslow(request.config)
    from autopilot.cli.identify import run_grid
    from autopilot.cli.identify_report import compare, write_report

    results = run_grid(seed=0, jobs=2)
    c = compare(results)
    write_report(results, str(tmp_path), plots=False)
    assert c["fraction"] >= 0.90, c["fraction"]
    assert c["sum_ours"] >= 1.5 * c["sum_thesis"]
    assert c["turbulence"]["mdm"][0] > c["turbulence"]["mdm"][1]
    assert c["turbulence"]["dm"][0] > c["turbulence"]["mdm"][1]
    for r in results:
        for v in r["derivatives"].values():
            assert v["n95"] <= v["n60"]


if __name__ == "__main__":
    sys.exit(pytest.main([__file__, "-q"]))
