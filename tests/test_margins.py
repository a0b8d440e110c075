"""Closed-loop checks (autopilot/control/margins.py, xcell-margins): margins of known loops,
the loop model against the LQR design, and what the checks say about the nominal design."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy.optimize import brentq
from scipy.signal import tf2ss

from autopilot.cli import margins as cli
from autopilot.control.design import LqrWeights, NominalDesignModel, design
from autopilot.control.margins import (
    IDEAL_ACTUATORS,
    ActuatorModel,
    LoopSystem,
    check_design,
    loop_margin,
    loop_system,
)
from autopilot.process import DEFAULT_WEIGHTS

#: the default weights before these checks (R_col 300, R_ped 50): the SITL limit-cycled in yaw
OLD_WEIGHTS = LqrWeights(DEFAULT_WEIGHTS.q_state, DEFAULT_WEIGHTS.q_integral, (3000.0, 3000.0, 300.0, 50.0))


@pytest.fixture(scope="module")
def nominal():
    return NominalDesignModel()


@pytest.fixture(scope="module")
def schedule(nominal):
    return design(nominal, weights=DEFAULT_WEIGHTS)


@pytest.fixture(scope="module")
def old_schedule(nominal):
    return design(nominal, weights=OLD_WEIGHTS)


def _siso(k: float) -> LoopSystem:
    """L(s) = k / (s (s+1) (s+2)) as a one-channel LoopSystem (loop_margin returns -C(sI-A)^-1 B)."""
    a, b, c, _ = tf2ss([k], [1.0, 3.0, 2.0, 0.0])
    return LoopSystem(a, b, -c)


def test_margins_of_a_known_loop():
    k = 2.0
    m = loop_margin(_siso(k), 0)
    # phase crossover at sqrt(2) rad/s where |L| = k/6
    assert m.gm_freq_rad_s == pytest.approx(math.sqrt(2.0), rel=2e-3)
    assert m.gm_db == pytest.approx(20 * math.log10(6.0 / k), abs=0.02)
    wc = brentq(lambda w: k / (w * math.hypot(w, 1) * math.hypot(w, 2)) - 1.0, 0.01, 10)
    pm = 180.0 - math.degrees(math.pi / 2 + math.atan(wc) + math.atan(wc / 2))
    assert m.crossover_rad_s == pytest.approx(wc, rel=2e-3)
    assert m.pm_deg == pytest.approx(pm, abs=0.2)
    # beyond k = 6 the loop is unstable: the margin says the gain must come down
    assert loop_margin(_siso(12.0), 0).gm_db == pytest.approx(20 * math.log10(2.0), abs=0.02)


def test_ideal_loop_has_the_lqr_eigenvalues(schedule):
    """Plant = design model, no servos: the closed loop is the LQR's plus the rotor-estimate
    error (decoupled, eigenvalues of A[9:11, 9:11])."""
    for g in schedule:
        eigs = np.linalg.eigvals(loop_system(g, actuators=IDEAL_ACTUATORS).closed())
        expected = np.concatenate([g.closed_loop_eigs, np.linalg.eigvals(g.A[9:11, 9:11])])
        for e in expected:
            assert np.min(np.abs(eigs - e)) < 1e-6 * max(1.0, abs(e))


def test_old_design_fails_with_the_servos_in_the_loop_as_the_sitl_did(old_schedule):
    """The checks with the airframe's servos and the one-step delay find the old yaw loop
    unstable near 31 rad/s: a hover in the SITL limit-cycles in yaw rate at 31.4 rad/s
    (r std 0.63 rad/s, pedal rate-limited; measured, see the rfc note). The design was off,
    not the criterion: with R_ped 1000 (now the default) the SITL's r std is 0.009 rad/s."""
    res = check_design(old_schedule)
    assert not res.ok
    for p in res.points:
        i = int(np.argmax(p.eigs.real))
        assert p.eigs[i].real > 0.0
        assert 28.0 < abs(p.eigs[i].imag) < 36.0
        assert any("ped: phase margin" in r for r in p.reasons)


def test_default_design_is_stable_at_every_point_with_servos(schedule):
    """Stable everywhere with the servos in the loop; collective margins met up to 15 m/s; the
    yaw loop's (R_ped 500: 28-43 deg, 5.6-8.3 dB) and the cyclic phase margins (34-43 deg at
    0-10 m/s) miss §5.5: reported (see the rfc note), not hidden."""
    res = check_design(schedule)
    for p in res.points:
        assert p.max_real_eig < 0.0
        ped = p.loops[3]
        assert ped.pm_deg > 25.0 and ped.gm_db > 5.0  # the old design: 8-26 deg, 1.3-4.7 dB
        if p.speed_m_s <= 15.0:
            assert p.loops[2].pm_deg > 45.0 and p.loops[2].gm_db > 6.0
        assert p.att_bw_roll_rad_s >= 2.0 and p.att_bw_pitch_rad_s >= 2.0
        assert all(m.crossover_rad_s <= 10.0 for m in p.loops[:2]) or p.speed_m_s == 20.0
    assert not res.ok and any("lat: phase margin" in r for r in res.reasons)


def test_bad_plant_and_baseline(nominal, schedule, old_schedule):
    sched = schedule

    class NanPlant:
        def trim_at(self, v):
            return nominal.trim_at(v)

        def linear_at(self, v):
            a, b = nominal.linear_at(v)
            a = a.copy()
            a[7, 9] = math.nan
            return a, b

    res = check_design(sched, NanPlant())
    assert not res.ok and all("not finite" in r for r in res.reasons)
    # relative to itself (the controller flying now) a stable design passes
    own = check_design(sched)
    assert check_design(sched, baseline=own).ok
    # an unstable one never does, whatever the baseline
    assert not check_design(old_schedule, baseline=check_design(old_schedule)).ok


def test_cli_json_and_estimates(tmp_path, capsys, nominal):
    a, b = nominal.linear_at(0.0)
    est = {"t_s": 30.0, "method": "mdm", "window": 150, "speed_m_s": 0.0, "derivatives": {
        "A_lon": {"value": 0.5 * b[9, 0], "ci95": 0.01 * abs(b[9, 0]), "n_neurons": 8, "status": "valid"},
        "B_lat": {"value": None, "ci95": None, "n_neurons": 0, "status": "learning"},
        "M_a1": {"value": a[7, 9], "ci95": abs(a[7, 9]), "n_neurons": 8, "status": "valid"},
    }}
    path = tmp_path / "est.json"
    path.write_text(json.dumps(est))
    rc = cli.main(["--json", "--estimates", str(path)])
    out = json.loads(capsys.readouterr().out)
    assert rc in (0, 1)
    titles = [c["title"] for c in out["checks"]]
    assert len(titles) == 3
    assert "1 accepted (A_lon)" in titles[1] and "B_lat (not finite)" in titles[1]
    assert "M_a1 (confidence too wide)" in titles[1]
    assert all(p["max_real_eig"] < 0 for c in out["checks"] for p in c["points"])
    (tmp_path / "bad.json").write_text("{not json")
    assert cli.main(["--estimates", str(tmp_path / "bad.json")]) == 2
    assert cli.main(["--lqr", "XC_LQR_R_PED=-5"]) == 2
    assert cli.main(["--speeds", "0,50"]) == 2


def test_actuator_model_dc_gain_is_one():
    for ch in range(4):
        num, den = ActuatorModel().channel_tf(ch)
        assert np.polyval(num, 0.0) / np.polyval(den, 0.0) == pytest.approx(1.0)
