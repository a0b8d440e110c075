"""The estimated design model (autopilot/control/estimated_model.py): gating of synthetic
DerivativeTables (NaN, wide CI, saturated, sign flip, jumping values), rate limit, last good
value, speed scheduling."""

from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot.control.design import NominalDesignModel
from autopilot.control.estimated_model import EstimatedDesignModel, GateConfig
from autopilot.identification import DerivativeTable, Estimate


@pytest.fixture(scope="module")
def nominal():
    return NominalDesignModel()


def table(t_s, values: dict, ci_rel=0.01, status="valid", n_neurons=8, window=150):
    est = {k: Estimate(v, abs(v) * ci_rel if math.isfinite(v) else math.nan, n_neurons, status, 100)
           for k, v in values.items()}
    return DerivativeTable(t_s, est, "mdm", window)


def a_lon(model, speed=0.0):
    return model.linear_at(speed)[1][9, 0]


def feed(model, values, n, t0=0.0, dt=0.02, speed=0.0, **kw):
    t = t0
    for _ in range(n):
        t += dt
        model.update(table(t, values, **kw), speed)
    return t


def test_stable_estimate_is_accepted_rate_limited_and_kept(nominal):
    m = EstimatedDesignModel(nominal)
    nom = a_lon(nominal)
    half = 0.5 * nom
    t = feed(m, {"A_lon": half}, 24)
    assert a_lon(m) == nom  # not yet stable for 25 steps
    t = feed(m, {"A_lon": half}, 1, t0=t)
    # accepted now; the applied value moves at <= 0.5 |nominal| per second
    t = feed(m, {"A_lon": half}, 10, t0=t)  # 0.22 s since the acceptance step's start
    moved = nom - a_lon(m)
    assert moved == pytest.approx(0.5 * abs(nom) * 0.22)
    t = feed(m, {"A_lon": half}, 60, t0=t)  # > 1 s: arrived
    assert a_lon(m) == pytest.approx(half)
    # last good value kept through NaN, wide CI, saturated networks and lost excitation
    for kw, vals in (({}, {"A_lon": math.nan}), ({"ci_rel": 0.2}, {"A_lon": 0.8 * nom}),
                     ({"n_neurons": 150}, {"A_lon": 0.8 * nom}), ({"status": "unexcited"}, {"A_lon": 0.8 * nom})):
        t = feed(m, vals, 40, t0=t, **kw)
        assert a_lon(m) == pytest.approx(half)
    assert m.status(0.0)["A_lon"] == "unexcited" or m.status(0.0)["A_lon"].startswith("status")
    # the other scheduled speeds use the hover point's relative correction
    assert a_lon(m, 10.0) == pytest.approx(0.5 * a_lon(nominal, 10.0))


@pytest.mark.parametrize("kw,vals,why", [
    ({}, {"A_lon": math.nan}, "not finite"),
    ({"ci_rel": 0.06}, {"A_lon": 0.7}, "confidence too wide"),
    ({"n_neurons": 150}, {"A_lon": 0.7}, "network saturated"),
    ({"status": "learning"}, {"A_lon": 0.7}, "status learning"),
    ({}, {"A_lon": -0.7}, "sign differs from the nominal"),
    ({}, {"A_lon": 0.05}, "ratio"),
])
def test_rejected_estimates_never_reach_the_model(nominal, kw, vals, why):
    m = EstimatedDesignModel(nominal)
    nom = a_lon(nominal)
    vals = {k: (v * nom if math.isfinite(v) else v) for k, v in vals.items()}
    feed(m, vals, 100, **kw)
    assert a_lon(m) == nom
    assert m.status(0.0)["A_lon"].startswith(why)
    assert m.version == 0


def test_jumping_estimates_are_never_stable(nominal):
    m = EstimatedDesignModel(nominal)
    nom = a_lon(nominal)
    t = 0.0
    for i in range(200):
        t += 0.02
        m.update(table(t, {"A_lon": (0.5 if i % 2 else 0.8) * nom}), 0.0)
    assert a_lon(m) == nom
    assert m.status(0.0)["A_lon"].startswith("stable for 1/")


def test_speed_attribution_and_frozen_copy(nominal):
    m = EstimatedDesignModel(nominal, cfg=GateConfig(stable_steps=3, rate_rel_per_s=100.0))
    nom10 = a_lon(nominal, 10.0)
    feed(m, {"A_lon": 0.6 * nom10}, 10, speed=9.0)       # belongs to the 10 m/s point
    feed(m, {"A_lon": 0.6 * nom10}, 10, speed=12.6)      # 2.6 m/s from any point: ignored
    assert a_lon(m, 10.0) == pytest.approx(0.6 * nom10)
    assert a_lon(m, 0.0) == pytest.approx(0.6 * a_lon(nominal, 0.0))  # nearest corrected point
    frozen = m.frozen()
    feed(m, {"A_lon": 0.9 * nom10}, 10, t0=1.0, speed=10.0)
    assert frozen.linear_at(10.0)[1][9, 0] == pytest.approx(0.6 * nom10)
    assert m.max_relative_change(frozen) == pytest.approx(0.5, rel=1e-6)  # 0.9 / 0.6 - 1
    m.reset()
    assert np.array_equal(m.linear_at(0.0)[1], nominal.linear_at(0.0)[1])


def test_the_zenoh_estimates_payload_is_read(nominal):
    """xcell-margins --estimates reads what the autopilot publishes on xcell/<sysid>/estimates."""
    import json

    from autopilot.control.estimated_model import table_from_json
    from autopilot.identification_live import estimates_json

    t = DerivativeTable(3.0, {"A_lon": Estimate(17.5, 0.1, 8, "valid", 50),
                              "M_a1": Estimate(math.nan, math.nan, 0, "learning")}, "mdm", 150)
    est, speed = table_from_json(json.loads(json.dumps(estimates_json(t, 5.0, None))))
    assert speed == 5.0
    assert est["A_lon"].value == 17.5 and est["A_lon"].status == "valid"
    assert math.isnan(est["M_a1"].value)
    with pytest.raises(ValueError):
        table_from_json({"derivatives": {"A_lon": "x"}})
