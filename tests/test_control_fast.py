"""The compiled LQR step (``autopilot.control._control_c``) gives the same doubles as the
Python reference of :meth:`autopilot.control.controller.Controller.update`: blade pitches,
integrators, flapping estimates, saturation flags and error state, over random states that
cross the clipping, the anti-windup and the heading wrap, with a redesign and new limits in
between."""

from __future__ import annotations

import math
import random
from dataclasses import replace

import pytest

from autopilot.control import controller as ctl_mod
from autopilot.control.controller import Controller, ControlLimits
from autopilot.control.design import NominalDesignModel, design
from autopilot.process import DEFAULT_WEIGHTS

needs_c = pytest.mark.skipif(ctl_mod._control_c is None, reason="autopilot.control._control_c is not built")


@pytest.fixture(scope="module")
def schedule():
    return design(NominalDesignModel(), weights=DEFAULT_WEIGHTS)


def test_extension_is_built():
    assert ctl_mod._control_c is not None, "autopilot.control._control_c is not built"


def test_backend_choice(schedule, monkeypatch):
    assert Controller(schedule, backend="python").backend == "python"
    monkeypatch.setenv(ctl_mod.PURE_PYTHON_ENV, "1")
    assert Controller(schedule).backend == "python"
    with pytest.raises(ValueError):
        Controller(schedule, backend="asm")


def _state(rnd: random.Random, big: bool):
    s = 3.0 if big else 0.3
    uvw = [rnd.uniform(-8, 20) * s / 3.0, rnd.gauss(0, s), rnd.gauss(0, s)]
    euler = [rnd.gauss(0, 0.2 * s), rnd.gauss(0, 0.2 * s), rnd.uniform(-math.pi, math.pi)]
    pqr = [rnd.gauss(0, 0.5 * s) for _ in range(3)]
    ref = [uvw[0] + rnd.gauss(0, s), rnd.gauss(0, s), rnd.gauss(0, s)]
    psi_ref = rnd.uniform(-4.0, 4.0)  # crosses +-pi against psi
    ff = (rnd.gauss(0, 0.3 * s), rnd.gauss(0, 0.3 * s))
    return uvw, euler, pqr, ref, psi_ref, ff


@needs_c
def test_same_doubles(schedule):
    rnd = random.Random(4)
    limits = ControlLimits()
    c, p = Controller(schedule, limits, backend="c"), Controller(schedule, limits, backend="python")
    saturated = windup_checked = 0
    for k in range(3000):
        if k == 1000:  # a redesign in flight (bumpless) and new limits
            for x in (c, p):
                x.redesign(list(reversed(schedule)), bumpless=True)
                x.limits = replace(limits, vel_error_max=1.5)
        big = k % 7 == 0
        uvw, euler, pqr, ref, psi_ref, ff = _state(rnd, big)
        dt = rnd.choice((0.0025, 0.0025, 0.005))
        integrate = k % 5 != 0
        speed = None if k % 3 else rnd.uniform(-2.0, 25.0)
        outs = [x.update(dt, uvw, euler, pqr, ref, psi_ref, integrate, speed, ff) for x in (c, p)]
        assert outs[0] == outs[1], k
        assert c.z == p.z and c.a1_hat == p.a1_hat and c.b1_hat == p.b1_hat, k
        assert c.saturated == p.saturated and c.last_e == p.last_e, k
        saturated += any(p.saturated)
        windup_checked += integrate and not any(p.saturated)
    assert saturated > 100 and windup_checked > 1000  # both branches exercised
    with pytest.raises(TypeError):
        ctl_mod._control_c.lqr_step((1.0,), ())
