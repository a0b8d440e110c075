"""The automatic excitation (autopilot/reconfig/excitation.py), the effectiveness-normalised
redesign (redesign.normalised_weights) and the linear loss-of-effectiveness study
(reconfig/loe_study.py): pure, no processes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot.control.design import NominalDesignModel
from autopilot.control.estimated_model import EstimatedDesignModel
from autopilot.identification import DerivativeTable, Estimate
from autopilot.identification.reference import reference_derivatives
from autopilot.process import DEFAULT_WEIGHTS
from autopilot.reconfig.excitation import AutoExcitation, ExcitationConfig, axes_for_channel
from autopilot.reconfig.loe_study import loe_rows
from autopilot.reconfig.redesign import normalised_weights

DT = 0.0025
LEVEL = (0.0, 0.0, 0.0)


def run(ex: AutoExcitation, t0: float, t1: float, steady=lambda t: True, euler=lambda t: LEVEL):
    """Step the excitation like the manager does; returns (t, injection on each axis)."""
    ts = np.arange(t0, t1, DT)
    inj = np.zeros((len(ts), 4))
    for i, t in enumerate(ts):
        ex.update(float(t), steady(t), euler(t))
        inj[i] = ex.apply(float(t), [0.0, 0.0, 0.0, 0.0])
    return ts, inj


def test_policy_0_never_injects_and_a_request_runs_one_bounded_3211_per_axis():
    off = AutoExcitation(ExcitationConfig(policy=0))
    off.request((1, 2), "fault")
    _, inj = run(off, 0.0, 10.0)
    assert not off.busy and np.all(inj == 0.0)

    ex = AutoExcitation(ExcitationConfig(policy=1, magnitude_rad=0.01, t_unit_s=0.3))  # SYSTEMID-like
    ex.request((1, 2), "fault q")
    ex.request((1,), "again")  # queued once only
    ts, inj = run(ex, 0.0, 12.0)
    assert [e[1:3] for e in ex.events] == [("start", "lon"), ("done", "lon"), ("start", "lat"), ("done", "lat")]
    assert np.max(np.abs(inj)) == pytest.approx(0.01)
    assert np.all(inj[:, 2:] == 0.0)
    lon = inj[:, 0]
    # 1 s settling, then +1 for 3 units, -1 for 2, +1, -1 (unit 0.3 s), then nothing
    for t_s, want in ((0.5, 0.0), (1.45, 0.01), (2.2, -0.01), (2.65, 0.01), (2.95, -0.01), (3.5, 0.0)):
        assert lon[int(round(t_s / DT))] == pytest.approx(want), t_s
    assert not np.any((inj[:, 0] != 0.0) & (inj[:, 1] != 0.0))  # one axis at a time
    assert not ex.busy


def test_the_excitation_waits_for_a_steady_hover_and_stops_at_once():
    ex = AutoExcitation(ExcitationConfig(policy=1))
    ex.request((1,), "fault")
    ts, inj = run(ex, 0.0, 3.0, steady=lambda t: t >= 2.0)  # a leg until 2 s: nothing before
    assert np.all(inj[ts < 2.0] == 0.0) and ex.active
    ts, inj = run(ex, 3.0, 6.0, steady=lambda t: t < 3.5)  # the hover ends at 3.5 s
    assert np.all(inj[ts >= 3.5] == 0.0) and not ex.busy
    assert ex.events[-1][1:] == ("abort", "lon", "hover ended")

    ex.request((2,), "fault")
    _, inj = run(ex, 10.0, 20.0, euler=lambda t: (0.4, 0.0, 0.0) if t > 12.5 else LEVEL)
    assert ex.events[-1][1:] == ("abort", "lat", "attitude limit") and not ex.busy


def test_policy_2_excites_both_cyclic_axes_periodically_in_hover_only():
    ex = AutoExcitation(ExcitationConfig(policy=2, period_s=10.0))
    run(ex, 0.0, 35.0)
    starts = [(round(t, 2), axis) for t, what, axis, _ in ex.events if what == "start"]
    assert [a for _, a in starts] == ["lon", "lat", "lon", "lat", "lon", "lat"]
    assert starts[0][0] == pytest.approx(10.0, abs=DT)
    ex2 = AutoExcitation(ExcitationConfig(policy=2, period_s=10.0))
    run(ex2, 0.0, 35.0, steady=lambda t: False)
    assert ex2.events == []
    assert axes_for_channel(1) == (1,) and axes_for_channel(6 + 4) == (2,) and axes_for_channel(-1) == (1, 2)
    assert ExcitationConfig(policy=1, magnitude_rad=0.5).problems()


def test_normalised_weights_scale_the_cyclic_input_weights_only():
    w = normalised_weights(DEFAULT_WEIGHTS, {"A_lon": 0.2, "B_lat": 1.3, "N_dr": 0.19}, alpha=1.0)
    r0 = DEFAULT_WEIGHTS.r_input
    assert w.r_input == pytest.approx((r0[0] * 0.04, r0[1], r0[2], r0[3]))  # an increase: left alone
    assert normalised_weights(DEFAULT_WEIGHTS, {"A_lon": 0.2}, alpha=0.0) == DEFAULT_WEIGHTS
    assert normalised_weights(DEFAULT_WEIGHTS, {"A_lon": 0.2}, alpha=0.5).r_input[0] == pytest.approx(r0[0] * 0.2)
    assert normalised_weights(DEFAULT_WEIGHTS, {"A_lon": 0.01}).r_input[0] == pytest.approx(r0[0] * 0.01)  # floor 0.1
    assert normalised_weights(DEFAULT_WEIGHTS, {"A_lon": math.nan}) == DEFAULT_WEIGHTS


def test_linear_study_fixed_gains_lose_their_margin_the_normalised_redesign_restores_it():
    rows = {(r.factor, r.strategy): r for r in loe_rows(NominalDesignModel(), DEFAULT_WEIGHTS, 0, 0.0,
                                                         (1.0, 0.2, 0.1))}
    nom = rows[(1.0, "fixed")]
    fixed, plain, norm = rows[(0.2, "fixed")], rows[(0.2, "redesign")], rows[(0.2, "normalised")]
    assert fixed.pm_deg < 0.5 * nom.pm_deg and fixed.settle_s > 3.0 * nom.settle_s
    assert rows[(0.1, "fixed")].max_re > 0.0  # 90 % lost: the fixed gains are unstable
    # the plain redesign is stable with margin, but slower than nominal (gains rise only partly)
    assert plain.pm_deg > nom.pm_deg and plain.crossover_rad_s < 0.7 * nom.crossover_rad_s
    assert 1.2 < plain.gain_ratio < 3.0
    # R k^2: the nominal loop again, for 1/k the command
    assert norm.pm_deg == pytest.approx(nom.pm_deg, abs=0.1)
    assert norm.crossover_rad_s == pytest.approx(nom.crossover_rad_s, rel=0.01)
    assert norm.peak_cmd_rad == pytest.approx(5.0 * nom.peak_cmd_rad, rel=0.01)


def test_the_gate_lets_a_cyclic_effectiveness_down_to_a_tenth_through():
    nominal = NominalDesignModel()
    ref = reference_derivatives("physical", 0.0)
    est = EstimatedDesignModel(nominal)
    for i in range(40):
        table = DerivativeTable(1.0 + 0.02 * i, {
            "A_lon": Estimate(0.15 * ref["A_lon"], 0.01 * 0.15 * abs(ref["A_lon"]), 10, "valid", 150),
            "M_a1": Estimate(0.15 * ref["M_a1"], 0.01 * 0.15 * abs(ref["M_a1"]), 10, "valid", 150)}, "rls", 150)
        est.update(table, 0.0)
    st = est.status(0.0)
    assert st["A_lon"] == "accepted" and st["M_a1"].startswith("ratio")


def _closed_loop_run(k_lon: float, axis: int, seed: int, gust: float = 0.05, rate_noise: float = 0.002):
    """The linear hover loop (servos, delay, the nominal gains) with input ``axis`` k_lon
    effective, process noise on the body accelerations and white noise on the measured rates,
    a 0.005 rad / 0.2 s 3211 injected on ``axis``; the IV estimate from the measured signals."""
    from scipy.linalg import expm

    from autopilot.control.design import design
    from autopilot.control.margins import ActuatorModel, loop_system
    from autopilot.reconfig.effectiveness import EffectivenessIV

    nominal = NominalDesignModel()
    g = design(nominal, speeds=(0.0,), weights=DEFAULT_WEIGHTS)[0]
    a, b = nominal.linear_at(0.0)
    j = axis - 1
    bk = np.array(b, float)
    bk[:, j] *= k_lon
    act = ActuatorModel()
    sys_ = loop_system(g, a, bk, act)
    n = sys_.A.shape[0]
    aug = np.zeros((n + 1, n + 1))
    aug[:n, :n] = sys_.closed()
    aug[:n, n] = sys_.B[:, j]
    phi = expm(aug * DT)
    rng = np.random.default_rng(seed)
    ex = AutoExcitation(ExcitationConfig(policy=1))
    ex.request((axis,), "test")
    est = EffectivenessIV(axis, a, b, g.x0, g.delta0, act)
    xs = np.zeros(n)
    for i in range(int(4.0 / DT)):
        t = i * DT
        ex.update(t, True, LEVEL)
        inj = ex.apply(t, [0.0] * 4)[j]
        meas = xs[:9] + rng.normal(0.0, rate_noise, 9) * (np.arange(9) >= 6)
        cmd = sys_.C @ xs
        cmd[j] += inj
        est.step(DT, g.x0[:9] + meas, g.delta0 + cmd, inj)
        xs = phi[:n, :n] @ xs + phi[:n, n] * inj
        xs[[0, 1, 2, 6, 7]] += rng.normal(0.0, gust, 5) * math.sqrt(DT) * np.array([1, 1, 1, 3, 3])
    return est.result()


@pytest.mark.parametrize("axis", [1, 2])
def test_the_instrumental_variable_estimate_finds_the_loss_of_effectiveness_in_closed_loop(axis):
    for k in (1.0, 0.5, 0.2):
        r = _closed_loop_run(k, axis, seed=int(10 * k) + axis)
        assert r is not None
        assert r.ratio == pytest.approx(k, abs=max(0.06, 2.0 * r.ci95)), (k, r)
        assert r.ci95 < 0.15, r
