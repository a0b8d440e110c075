"""Spec rotor-state-observer §6.3 items 1-5: the paper's metrics."""

import numpy as np
import pytest

from autopilot.observer import metrics


def test_jrms_constant_error_and_normalisation():
    y = np.random.default_rng(0).standard_normal((50, 3))
    assert metrics.jrms(y + 0.7, y) == pytest.approx(0.7)
    m = np.zeros((10, 2))
    s = np.column_stack([np.full(10, 2.0), np.zeros(10)])
    assert metrics.jrms(m, s) == pytest.approx(np.sqrt(2.0))


def test_d1_properties():
    rng = np.random.default_rng(1)
    ym = rng.standard_normal(200)
    y = ym + 0.3 * rng.standard_normal(200)
    assert metrics.d1(ym, ym) == 1.0
    assert metrics.d1(ym, np.full_like(ym, ym.mean())) == pytest.approx(0.0, abs=1e-15)
    v = metrics.d1(ym, y)
    assert 0.0 < v < 1.0
    assert metrics.d1(-3.0 * ym + 5.0, -3.0 * y + 5.0) == pytest.approx(v, rel=1e-12)


def test_d1_overall_geometric_mean():
    assert metrics.d1_overall((0.9, 0.8)) == pytest.approx(0.848528, abs=1e-6)
    assert metrics.d1_overall((0.9, 0.0)) == 0.0


def test_jf_cifer_values():
    w = np.ones(20)
    assert metrics.w_gamma(1.0) == pytest.approx(0.99750, abs=1e-5)
    zero = np.zeros(20)
    assert metrics.jf(zero, zero, zero, zero, w) == 0.0
    assert metrics.jf(zero + 1.0, zero, zero, zero, w) == pytest.approx(19.95, abs=0.01)
    assert metrics.jf(zero, zero + 7.57, zero, zero, w) == pytest.approx(19.95, abs=0.05)


def test_error_response_gain_and_delay():
    rng = np.random.default_rng(2)
    fs = 50.0
    z = rng.standard_normal(20000)
    w, eps, coh = metrics.error_response(z, 0.8 * z, fs, nperseg=512)
    band = (w > 1.0) & (w < 30.0)
    assert 20 * np.log10(np.abs(eps[band])).mean() == pytest.approx(-1.94, abs=0.01)
    zd = np.concatenate([[0.0], z[:-1]])  # one sample late at 50 Hz
    w, eps, coh = metrics.error_response(z, zd, fs, nperseg=512)
    band = (w >= 1.0) & (w <= 30.0)
    tau = metrics.equivalent_delay_s(w, eps)[band]
    assert np.median(tau) == pytest.approx(0.020, abs=0.0005)
