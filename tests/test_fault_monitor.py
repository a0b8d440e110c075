"""The residual fault monitor (autopilot/reconfig/monitor.py) on synthetic residual streams."""

from __future__ import annotations

import math

import numpy as np

from autopilot.reconfig.monitor import FaultMonitor, MonitorConfig


def run(mon, t0, t1, fn, dt=0.0025, rng=None):
    events = []
    t = t0
    while t < t1:
        t += dt
        ev = mon.update(t, fn(t, rng))
        if ev:
            events.append((round(t, 3), ev))
    return events


def noise(rng, bias=(0, 0, 0, 0, 0, 0)):
    return lambda t, _: np.array(bias) + rng.normal(0.0, [0.02, 0.02, 0.02, 0.1, 0.1, 0.1])


def test_healthy_flight_never_alarms_and_a_step_is_detected_then_accommodated():
    rng = np.random.default_rng(1)
    mon = FaultMonitor()
    assert run(mon, 0.0, 1.0, noise(rng), rng=rng) == []  # idle: not monitoring yet
    mon.start(1.0)
    assert run(mon, 1.0, 60.0, noise(rng), rng=rng) == []  # a minute of healthy noise
    assert mon.state == "healthy"
    # a fault: the pitch-rate innovation takes a bias of 0.1 rad/s (10 sigma of its noise)
    ev = run(mon, 60.0, 80.0, noise(rng, (0, 0.1, 0, 0, 0, 0)), rng=rng)
    assert ev[0][1] == "fault"
    t_detect = ev[0][0] - 60.0
    cfg = mon.cfg
    assert cfg.t_on_s <= t_detect <= cfg.t_on_s + 3 * cfg.tau_s
    assert mon.fault_channel % 6 == 1  # q (its bias, or the power of the step while the filter lags)
    # the residual settles at its new level: accommodated, and that level is the new band
    assert ev[1][1] == "accommodated" and ev[1][0] - ev[0][0] >= cfg.t_settle_s
    assert run(mon, 80.0, 100.0, noise(rng, (0, 0.1, 0, 0, 0, 0)), rng=rng) == []


def test_a_larger_prediction_error_without_bias_is_a_fault():
    """A loss of effectiveness: the innovations stay zero-mean but grow."""
    rng = np.random.default_rng(4)
    mon = FaultMonitor()
    mon.start(0.0)
    run(mon, 0.0, 20.0, noise(rng), rng=rng)
    ev = run(mon, 20.0, 25.0, lambda t, _: 4.0 * rng.normal(0.0, [0.02, 0.02, 0.02, 0.1, 0.1, 0.1]))
    assert ev and ev[0][1] == "fault"
    assert mon.fault_channel >= 6  # a power feature


def test_a_fault_that_goes_away_is_cleared():
    rng = np.random.default_rng(2)
    mon = FaultMonitor(MonitorConfig(t_settle_s=1e9))  # no accommodation: only a return clears
    mon.start(0.0)
    run(mon, 0.0, 10.0, noise(rng), rng=rng)
    assert run(mon, 10.0, 12.0, noise(rng, (0, 0, 0, 0.8, 0, 0)), rng=rng)[0][1] == "fault"
    ev = run(mon, 12.0, 20.0, noise(rng), rng=rng)
    assert ev and ev[0][1] == "cleared"
    assert ev[0][0] - 12.0 >= mon.cfg.t_off_s


def test_bad_samples_and_landing():
    mon = FaultMonitor()
    mon.start(0.0)
    rng = np.random.default_rng(3)
    run(mon, 0.0, 6.0, noise(rng), rng=rng)
    nan = np.full(6, math.nan)
    assert run(mon, 6.0, 8.0, lambda t, _: nan) == []  # NaN samples are ignored, not alarms
    assert mon.state == "healthy"
    mon.stop()
    assert mon.state == "idle" and run(mon, 8.0, 9.0, lambda t, _: np.ones(6)) == []
