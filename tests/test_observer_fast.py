"""The compiled step of the rotor-state observer (``autopilot.observer._observer_c``) agrees
with the numpy reference of :meth:`RotorStateObserver.update`: the matrix-vector products sum
in index order (numpy's BLAS in its own), so the estimates agree to 1e-12 (rad, m/s) over
4000 steps that cross the gain schedule, a time gap and a non-finite input."""

from __future__ import annotations

import numpy as np
import pytest

from autopilot.observer import design_schedule
from autopilot.observer import observer as obs_mod

needs_c = pytest.mark.skipif(obs_mod._observer_c is None, reason="autopilot.observer._observer_c is not built")


@pytest.fixture(scope="module")
def schedule():
    return design_schedule("physical")


def test_extension_is_built():
    assert obs_mod._observer_c is not None, "autopilot.observer._observer_c is not built"


def test_backend_choice(schedule, monkeypatch):
    assert obs_mod.RotorStateObserver(schedule, backend="python").backend == "python"
    monkeypatch.setenv(obs_mod.PURE_PYTHON_ENV, "1")
    assert obs_mod.RotorStateObserver(schedule).backend == "python"
    with pytest.raises(ValueError):
        obs_mod.RotorStateObserver(schedule, backend="gpu")


@needs_c
def test_same_estimates(schedule):
    rng = np.random.default_rng(1)
    c = obs_mod.RotorStateObserver(schedule, backend="c")
    p = obs_mod.RotorStateObserver(schedule, backend="python")
    resets = 0
    for k in range(4000):
        gyro = rng.normal(size=3) * 0.3
        acc = rng.normal(size=3) + (0.0, 0.0, -9.81)
        delta = rng.normal(size=4) * 0.05
        speed = float(rng.uniform(-1.0, 22.0)) if k % 50 == 0 else (k // 50) * 0.4
        euler = rng.normal(size=3) * 0.1
        vel = rng.normal(size=3) + (speed, 0.0, 0.0)
        dt = 0.1 if k % 997 == 0 else 0.0025  # a gap: both reset
        if k == 1500:
            acc[0] = np.nan  # a non-finite input: both reset
        ec = c.update(gyro, acc, delta, speed, dt, euler, None if k % 7 == 0 else vel)
        ep = p.update(gyro, acc, delta, speed, dt, euler, None if k % 7 == 0 else vel)
        assert ec.a1_rad == pytest.approx(ep.a1_rad, abs=1e-12), k
        assert ec.b1_rad == pytest.approx(ep.b1_rad, abs=1e-12), k
        np.testing.assert_allclose(c._x, p._x, rtol=0, atol=1e-12)
        np.testing.assert_allclose(ec.blade_pitch_rad, ep.blade_pitch_rad, rtol=0, atol=1e-12)
        resets += not np.any(p._x)
    assert c.steps == p.steps and resets >= 4
    with pytest.raises(ValueError):
        obs_mod._observer_c.obs_step(c._A, c._B, c._C1, c._L, c._x, c._xp, c._nu, c._y, c._y_trim,
                                     np.zeros(3))


@pytest.mark.parametrize("backend", ["python", pytest.param("c", marks=needs_c)])
def test_repeated_reset_is_a_no_op_and_trim_changes_are_not_lost(schedule, backend):
    """reset() on every ground step does its work once; a new trim (speed) in between is kept."""
    o = obs_mod.RotorStateObserver(schedule, backend=backend)
    trim0 = (o.est.a1_rad, o.est.b1_rad)
    o.update((0.1, 0.0, 0.0), (0.0, 0.0, -9.81), (0.01, 0.0, 0.05, 0.0), 0.0, 0.0025)
    assert np.any(o._x)
    o.reset()
    assert not np.any(o._x) and not np.any(o._nu) and (o.est.a1_rad, o.est.b1_rad) == trim0
    o.reset()
    assert (o.est.a1_rad, o.est.b1_rad) == trim0
    # at rest, a sample at another speed with a time gap: the new trim, then a real reset
    o.update((0.0, 0.0, 0.0), (0.0, 0.0, -9.81), (0.0, 0.0, 0.05, 0.0), 10.0, 1.0)
    assert o.est.speed_m_s == pytest.approx(10.0) and not np.any(o._x)
    fresh = obs_mod.RotorStateObserver(schedule, backend=backend)
    fresh.update((0.0, 0.0, 0.0), (0.0, 0.0, -9.81), (0.0, 0.0, 0.05, 0.0), 10.0, 1.0)
    assert (o.est.a1_rad, o.est.b1_rad) == (fresh.est.a1_rad, fresh.est.b1_rad)
