"""The compiled kernels of the navigation filter agree with the Python reference.

``autopilot.navigation._ekf_c`` transcribes ``strapdown_step`` and the covariance steps of
:class:`autopilot.navigation.ekf.NavFilter` (propagation, the scalar baro/mag updates, the GPS
block update). Stated agreement:

* ``strapdown_step``, the scalar covariance update and its correction: the same doubles
  (the same operations in the same order, no fused multiply-add);
* the covariance propagation and the GPS block update: numpy's BLAS sums the matrix products
  in its own order, so 1e-12 relative (of the largest entry) per call;
* a whole 50 s manoeuvre through both filters: the solutions agree to 1e-7 (m, m/s, rad) and
  the standard deviations to 1e-9 relative -- rounding differences, not a different filter.
"""

from __future__ import annotations

import math
import random

import numpy as np
import pytest

from autopilot.navigation import NavConfig, NavFilter, strapdown_step
from autopilot.navigation import ekf as ekf_mod

try:  # tests/ on sys.path (rootdir-relative imports) or tests as a package
    import nav_synth as ns
except ImportError:  # pragma: no cover
    from tests import nav_synth as ns

needs_c = pytest.mark.skipif(not ekf_mod.compiled_kernels_available(),
                             reason="autopilot.navigation._ekf_c is not built")
SPEC = ns.SensorSpec()


def nav_config(**kw) -> NavConfig:
    return NavConfig(mag_declination_rad=SPEC.mag_declination_rad,
                     mag_inclination_rad=SPEC.mag_inclination_rad,
                     mag_field_gauss=SPEC.mag_field_gauss, **kw)


def _random_spd(rng: np.random.Generator, n: int = 16) -> np.ndarray:
    a = rng.normal(size=(n, n)) * np.exp(rng.uniform(-6, 1, size=n))[:, None]
    return a @ a.T + np.diag(rng.uniform(1e-6, 1e-2, size=n))


def test_extension_is_built():
    """The install compiles the kernels (setup.py); without a compiler this test says so."""
    assert ekf_mod.compiled_kernels_available(), "autopilot.navigation._ekf_c is not built"
    assert NavFilter().backend == "c"


def test_backend_choice(monkeypatch):
    assert NavFilter(backend="python").backend == "python"
    monkeypatch.setenv(ekf_mod.PURE_PYTHON_ENV, "1")
    assert NavFilter().backend == "python"
    with pytest.raises(ValueError):
        NavFilter(backend="fortran")


@needs_c
def test_strapdown_same_doubles():
    rnd = random.Random(3)
    c_step = ekf_mod._ekf_c.strapdown_step
    for _ in range(2000):
        q = [rnd.uniform(-1, 1) for _ in range(4)]
        nq = math.sqrt(sum(v * v for v in q))
        args = ([v / nq for v in q] + [rnd.uniform(-30, 30) for _ in range(6)]
                + [rnd.uniform(-5, 5) for _ in range(3)] + [rnd.uniform(-40, 40) for _ in range(3)]
                + [rnd.choice((0.0025, 0.01, rnd.uniform(1e-4, 0.05))), 9.81])
        assert c_step(*args) == strapdown_step(*args)
    with pytest.raises(TypeError):
        c_step(1.0, 2.0)


def _pair(**kw):
    return NavFilter(nav_config(**kw), backend="c"), NavFilter(nav_config(**kw), backend="python")


@needs_c
def test_covariance_propagation_agrees():
    rng = np.random.default_rng(5)
    fc, fp = _pair()
    for _ in range(50):
        P = _random_spd(rng)
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        nav = tuple(q) + tuple(rng.normal(size=9))
        T = float(rng.choice([0.0025, 0.01, 0.05]))
        dv = rng.normal(size=3) * 0.1
        for f in (fc, fp):
            f._P[:] = P
            f._nav = nav
            f._cov_T, (f._cov_dvn, f._cov_dve, f._cov_dvd), f._cov_n = T, dv, 4
            f._propagate_cov()
        scale = np.max(np.abs(fp._P))
        np.testing.assert_allclose(fc._P, fp._P, rtol=0, atol=1e-12 * scale)
        assert np.array_equal(fc._P, fc._P.T)


@needs_c
def test_scalar_updates_same_doubles():
    rng = np.random.default_rng(9)
    fc, fp = _pair()
    for _ in range(50):
        P = _random_spd(rng)
        nav = (1.0, 0.0, 0.0, 0.0) + tuple(rng.normal(size=9))
        for f in (fc, fp):
            f._P[:] = P
            f._nav = nav
            f._bias = (0.0,) * 6
            f._baro_offset_m = 0.0
        pht = rng.normal(size=16)
        s, y = float(rng.uniform(0.5, 2.0)), float(rng.normal())
        for f in (fc, fp):
            f._vn[:] = pht
            f._scalar_update(f._vn, s, y)
        assert np.array_equal(fc._P, fp._P)
        assert fc._nav == fp._nav and fc._bias == fp._bias and fc._baro_offset_m == fp._baro_offset_m


@needs_c
@pytest.mark.parametrize("alt_m", [0.3, 40.0])  # accepted, rejected by the gate
def test_baro_and_mag_fusion_agree(alt_m):
    rng = np.random.default_rng(11)
    fc, fp = _pair()
    P = _random_spd(rng) * 0.01
    nav = (0.9, 0.1, -0.2, 0.3) + tuple(rng.normal(size=9) * 0.1)
    for f in (fc, fp):
        f._initialised = True
        f._P[:] = P
        n = np.array(nav[:4]) / np.linalg.norm(nav[:4])
        f._nav = tuple(n) + nav[4:]
        f._fuse_baro((0.0, alt_m))
        f._fuse_mag((0.0, 0.2, 0.01, 0.4))
    np.testing.assert_allclose(fc._P, fp._P, rtol=0, atol=1e-14)
    np.testing.assert_allclose(fc._nav, fp._nav, rtol=0, atol=1e-14)
    for a, b in ((fc._baro, fp._baro), (fc._mag, fp._mag)):
        assert (a.fused, a.rejected) == (b.fused, b.rejected)
        assert a.ratio == pytest.approx(b.ratio, rel=1e-12)


@needs_c
@pytest.mark.parametrize("i0,m", [(3, 6), (3, 3), (6, 3)])
def test_block_update_agrees(i0, m):
    rng = np.random.default_rng(13 + m)
    fc, fp = _pair()
    P = _random_spd(rng)
    y = list(rng.normal(size=m))
    r = list(rng.uniform(0.01, 4.0, size=m))
    for f in (fc, fp):
        f._P[:] = P
        f._nav = (1.0, 0.0, 0.0, 0.0) + (0.0,) * 9
        f._block_update(i0, y, r)
    scale = np.max(np.abs(P))
    np.testing.assert_allclose(fc._P, fp._P, rtol=0, atol=1e-11 * scale)
    np.testing.assert_allclose(fc._nav, fp._nav, rtol=0, atol=1e-11)
    np.testing.assert_allclose(fc._bias, fp._bias, rtol=0, atol=1e-11)


@needs_c
def test_manoeuvre_same_solution():
    """A 50 s manoeuvre (alignment, climb, turns, GPS/baro/mag fusion) through both filters."""
    truth = ns.build_truth(ns.manoeuvre_plan())
    sens = ns.make_sensors(truth, np.random.default_rng(7), SPEC)
    rc = ns.run_filter(NavFilter(nav_config(), backend="c"), truth, sens)
    rp = ns.run_filter(NavFilter(nav_config(), backend="python"), truth, sens)
    assert rc.aligned.any()
    assert np.array_equal(rc.aligned, rp.aligned)
    np.testing.assert_allclose(rc.pos, rp.pos, rtol=0, atol=1e-7)
    np.testing.assert_allclose(rc.vel, rp.vel, rtol=0, atol=1e-7)
    np.testing.assert_allclose(rc.q, rp.q, rtol=0, atol=1e-7)
    for a, b in ((rc.att_std, rp.att_std), (rc.pos_std, rp.pos_std), (rc.vel_std, rp.vel_std)):
        np.testing.assert_allclose(a, b, rtol=1e-9)
    sc, sp = rc.final_status, rp.final_status
    assert (sc.gps, sc.baro, sc.mag) == (sp.gps, sp.baro, sp.mag)
