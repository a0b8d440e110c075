"""XC_RFC_MODE 1: the redesign job (LQR + checks) and the reconfiguration manager in a real
AutopilotProcess (no sockets used): accepted swaps are bumpless and land at a deterministic
sim time; NaN models, CARE failures and designs that would be unstable are rejected with a
STATUSTEXT and the flying controller kept; mode 2 is refused."""

from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot.control.design import DEFAULT_SPEEDS, NominalDesignModel, design
from autopilot.control.estimated_model import FrozenDesignModel
from autopilot.identification import DerivativeTable, Estimate
from autopilot.process import DEFAULT_WEIGHTS, AutopilotProcess
from autopilot.reconfig.redesign import RedesignOutcome, redesign_job


@pytest.fixture(scope="module")
def nominal():
    return NominalDesignModel()


@pytest.fixture(scope="module")
def current(nominal):
    return design(nominal, weights=DEFAULT_WEIGHTS)


def frozen_with(nominal, change):
    pts = {}
    for v in DEFAULT_SPEEDS:
        x0, d0 = nominal.trim_at(v)
        a, b = (m.copy() for m in nominal.linear_at(v))
        change(a, b)
        pts[v] = (x0, d0, a, b)
    return FrozenDesignModel(pts)


def test_redesign_job_accepts_and_rejects(nominal, current):
    def half_lon(a, b):
        b[9, 0] *= 0.5

    ok = redesign_job(frozen_with(nominal, half_lon), DEFAULT_WEIGHTS, DEFAULT_SPEEDS, current)
    assert ok.schedule is not None and ok.check.ok
    assert not np.allclose(ok.schedule[0].K, current[0].K)  # the gains did change

    def nan(a, b):
        a[7, 9] = math.nan

    r = redesign_job(frozen_with(nominal, nan), DEFAULT_WEIGHTS, DEFAULT_SPEEDS, current)
    assert r.schedule is None and "not finite" in r.reason

    def uncontrollable(a, b):
        b[:, :] = 0.0
        a[0, 0] = 1.0  # an unstable mode no input reaches: CARE has no stabilising solution

    r = redesign_job(frozen_with(nominal, uncontrollable), DEFAULT_WEIGHTS, DEFAULT_SPEEDS, current)
    assert r.schedule is None and r.reason.startswith("LQR failed")

    def pedal_x4(a, b):  # the LQR on this model puts the yaw loop on the servo bandwidth
        b[8, 3] *= 4.0

    r = redesign_job(frozen_with(nominal, pedal_x4), DEFAULT_WEIGHTS, DEFAULT_SPEEDS, current)
    assert r.schedule is None and "closed loop unstable" in r.reason


def _table(t_s, values):
    return DerivativeTable(t_s, {k: Estimate(v, 0.01 * abs(v), 8, "valid", 100) for k, v in values.items()},
                           "mdm", 150)


@pytest.fixture()
def proc():
    p = AutopilotProcess(0, gcs_factory=None)
    p.reconfig.worker_kind = "thread"  # the jobs below are lambdas (the process worker: own test)
    yield p
    p.close()


def _run(proc, t0, t1, dt=0.0025):
    t = t0
    while t < t1:
        t += dt
        proc.reconfig.step(t, proc)
    return t


def _texts(proc):
    return [t for _, t in proc.flight.status.statustexts]


def test_mode1_swaps_bumpless_at_a_deterministic_time_and_mode0_swaps_back(proc, nominal):
    rc = proc.reconfig
    ctl = proc.flight.ctl
    nominal_sched = ctl.schedule
    # a hover error state so the bumpless transfer has something to preserve
    ctl.z[:] = [0.2, -0.1, 0.3, 0.05]
    ctl.update(0.0025, (0.3, -0.2, 0.1), (0.1, 0.05, 0.2), (0.02, -0.01, 0.03), (0.0, 0.0, 0.0), 0.1,
               integrate=False)
    b_lon = nominal.linear_at(0.0)[1][9, 0]
    for i in range(40):  # 0.8 s of stable, tight estimates: A_lon at half its nominal
        rc.on_table(_table(0.02 * (i + 1), {"A_lon": 0.5 * b_lon}), 0.0)
    proc.flight_params.rfc_mode = 1
    t = _run(proc, 0.0, 6.5)  # the gate's rate limit takes 1 s to reach 0.5
    submits = [e for e in rc.events if e[1] == "submit"]
    swaps = [e for e in rc.events if e[1] == "swap"]
    assert submits and swaps
    # applied exactly apply_delay_s (5 s) after the submission, at the first step past it
    assert swaps[0][0] - submits[0][0] == pytest.approx(rc.apply_delay_s, abs=0.003)
    assert ctl.schedule is not nominal_sched
    assert rc.last_bump_rad < 1e-9
    assert any("redesign" in x and "swapped in" in x for x in _texts(proc))
    # back to fixed gains: the nominal schedule, bumpless again
    proc.flight_params.rfc_mode = 0
    _run(proc, t, t + 0.01)
    assert [g.K.tolist() for g in ctl.schedule] == [g.K.tolist() for g in nominal_sched]
    assert rc.last_bump_rad < 1e-9
    assert any("mode 0" in x for x in _texts(proc))


def test_rejections_keep_the_controller_and_say_so(proc, nominal):
    rc = proc.reconfig
    ctl = proc.flight.ctl
    before = ctl.schedule

    def broken(a, b):
        b[:, :] = 0.0
        a[0, 0] = 1.0

    bad = frozen_with(nominal, broken)
    rc.job = lambda model, *args: redesign_job(bad, *args)  # the worker meets a CARE failure
    b_lon = nominal.linear_at(0.0)[1][9, 0]
    for i in range(40):
        rc.on_table(_table(0.02 * (i + 1), {"A_lon": 0.5 * b_lon}), 0.0)
    proc.flight_params.rfc_mode = 1
    _run(proc, 0.0, 6.5)
    assert ctl.schedule is before
    assert any(x.startswith("RFC: redesign rejected: LQR failed") for x in _texts(proc))
    # NaN estimates never reach the model: nothing to redesign
    rc.job = redesign_job
    n_events = len(rc.events)
    for i in range(40):
        rc.on_table(_table(4.0 + 0.02 * i, {"M_a1": math.nan, "B_lat": math.nan}), 0.0)
    assert rc.estimated.corrections(0.0).keys() == {"A_lon"}
    assert not [e for e in rc.events[n_events:] if e[1] in ("submit", "swap")]


def test_mode2_is_refused(proc):
    proc.flight_params.rfc_mode = 2
    _run(proc, 0.0, 0.05)
    assert proc.reconfig.mode == 0
    assert sum("mode 2 (NN-RFC) not available" in x for x in _texts(proc)) == 1


def _crash():
    return 1 / 0


def _fine():
    return RedesignOutcome(None, "fine")


@pytest.mark.parametrize("kind", ["thread", "process"])
def test_worker_survives_a_crashing_job(kind):
    from autopilot.reconfig.redesign import RedesignWorker

    w = RedesignWorker(kind)
    w.submit(1, _crash)
    w.submit(2, _fine)
    assert "ZeroDivisionError" in w.result(1, 60.0).reason
    assert w.result(2, 60.0).reason == "fine"
    w.close()
