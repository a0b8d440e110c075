"""Identification core (autopilot/identification): spec §7.2 T1-T4, T8, the RBF/OLS network,
RLS, decimation, references and bad input. Linear-model data, no processes (~15 s)."""

import math

import numpy as np
import pytest

from autopilot.identification import (
    DERIVATIVES,
    INPUT_NAMES,
    OUTPUT_NAMES,
    Decimator,
    DerivativeTable,
    IdentifierConfig,
    OnlineIdentifier,
)
from autopilot.identification.delta import clip_stats
from autopilot.identification.offline import score
from autopilot.identification.rbf import squared_distances, train_rbf
from autopilot.identification.reference import derivatives_from_matrices, reference_derivatives
from tests.appendix_a import PRINTED
from tests.ident_data import linear_run

HOVER_A, HOVER_B = PRINTED[0.0]
REF = derivatives_from_matrices(HOVER_A, HOVER_B)
LON = ["X_u", "X_th", "X_a1", "A_a1", "A_lon", "M_a1"]
COL = ["Z_w", "Z_col"]


def proto(**kw) -> IdentifierConfig:
    """The spec §3.3 prototype: the thesis' networks (raw inputs, absolute goal, up to L
    neurons) validated against a threshold relative to the goal instead of the absolute 1e-5
    that freezes estimates (spec §2.6)."""
    return IdentifierConfig.thesis(retrain_mse=None, **kw)


def _sweep(cfg: IdentifierConfig, control: int, names: list[str], every: int = 5):
    """Relative errors of ``names`` at every ``every``-th step once the window is full."""
    t, u, y = linear_run(HOVER_A, HOVER_B, control)
    ident = OnlineIdentifier(cfg)
    errs = {n: [] for n in names}
    for k in range(t.size):
        ident.add_sample(t[k], u[k], y[k])
        tab = ident.update()
        if k >= cfg.window and k % every == 0:
            for n in names:
                errs[n].append(abs(tab[n].value / REF[n] - 1.0))
    return {n: np.array(v) for n, v in errs.items()}, ident


@pytest.fixture(scope="module")
def mdm150():
    lon, ident = _sweep(proto(method="mdm", window=150), 0, LON)
    col, _ = _sweep(proto(method="mdm", window=150), 2, COL)
    return {**lon, **col}, ident


def test_t1_appendix_a_eigenvalues_match_tables_3_4_to_3_6():
    want = {0.0: (complex(-4.172, 19.687), complex(-4.175, 14.035)),
            10.0: (complex(-4.171, 19.673), complex(-4.104, 13.847)),
            20.0: (complex(-4.155, 19.441), complex(-4.227, 13.633))}
    for v, (lat, lon) in want.items():
        ev = np.linalg.eigvals(PRINTED[v][0])
        for w in (lat, lon):
            assert np.min(np.abs(ev - w)) < 0.01, (v, w, ev)


def test_t2_rbf_ols_fits_the_benchmark_function_and_generalises():
    # Kar & Behera's function on x1 = x2 in [0.01, 50) step 0.1, 500 samples split 250/250.
    # The thesis' contiguous split (train 1-250, test 251-500) is an extrapolation a Gaussian
    # network cannot do; its 1e-6 prediction error implies interleaved samples, used here.
    x = np.arange(0.01, 50.0, 0.1)[:500]
    f = 4.0 * np.sin(4 * x) / x * (np.sin(x) / x) ** 2
    xin = np.c_[x, x]
    net = train_rbf(xin[::2], f[::2], goal=1e-12)
    assert np.mean((net.predict(xin[1::2]) - f[1::2]) ** 2) < 1e-5
    rng = np.random.default_rng(1)
    noisy = train_rbf(xin[::2] * (1.0 + 0.1 * rng.uniform(-1, 1, (250, 2))), f[::2], goal=1e-12)
    # 10 % noise on the states: still a fit far below the signal power (~2)
    assert np.mean((noisy.predict(xin[1::2]) - f[1::2]) ** 2) < 0.1 * np.mean(f**2)


def test_ols_selection_is_exact_on_a_linear_quasi_linear_map():
    rng = np.random.default_rng(0)
    x = 1e-3 * rng.standard_normal((149, 4))
    d = x @ np.array([2.0, -3.0, 0.5, 10.0]) + 0.1
    net = train_rbf(x, d, goal=1e-14)
    assert net.train_mse < 1e-12
    assert net.n_neurons < 20
    assert np.allclose(squared_distances(x, x), ((x[:, None] - x[None]) ** 2).sum(-1))


def test_t3_mdm_on_linear_hover_data_l150(mdm150):
    errs, ident = mdm150
    for n, e in errs.items():
        assert np.median(e) < 0.01, (n, np.median(e))
        assert np.mean(e < 0.05) >= 0.70, (n, np.mean(e < 0.05))


def test_t3_mdm_degrades_at_l50(mdm150):
    errs150, _ = mdm150
    errs50, _ = _sweep(proto(method="mdm", window=50), 0, LON)
    med50 = np.nanmedian(errs50["X_u"])
    assert med50 > 10 * np.median(errs150["X_u"])
    assert med50 > 0.05


def test_t4_dm_on_linear_hover_data_l150(mdm150):
    lon, _ = _sweep(proto(method="dm", window=150), 0, LON)
    col, _ = _sweep(proto(method="dm", window=150), 2, COL)
    errs = {**lon, **col}
    for n in ("Z_w", "Z_col", "M_a1"):
        assert np.median(errs[n]) < 0.01, (n, np.median(errs[n]))
    for n in ("X_th", "A_a1", "A_lon"):
        assert np.median(errs[n]) < 0.05, (n, np.median(errs[n]))
    # worse than MDM, as in the thesis (summed median error over the set)
    mdm_errs, _ = mdm150
    assert sum(np.median(errs[n]) for n in errs) > sum(np.median(mdm_errs[n]) for n in errs)


def test_rls_is_exact_on_noise_free_linear_data():
    errs, _ = _sweep(IdentifierConfig(method="rls", window=150), 0, LON)
    for n, e in errs.items():
        assert np.median(e) < 1e-3, n


def test_default_config_identifies_the_flapping_set_on_linear_data():
    errs, ident = _sweep(IdentifierConfig(method="mdm", window=150), 0, ["A_a1", "A_lon", "M_a1", "X_th"])
    for n, e in errs.items():
        assert np.median(e) < 0.01, (n, np.median(e))
    # T7: the ideal networks stay small
    assert max(ident._table().networks.values()) <= 40


def test_t8_and_score_counts_bands():
    ref = -8.35
    vals = np.array([np.nan, -8.35, -8.0, -6.0, -5.0, 0.0, -8.35 * 1.049])
    n95, n60 = score(vals, ref)
    assert (n95, n60) == (3, 4)
    assert n95 <= n60
    assert score(vals, 0.0) == (0, 0)


def test_clip_stats_mean_ci_and_outliers():
    r = np.r_[np.full(50, 2.0) + np.linspace(-0.01, 0.01, 50), 100.0, -50.0, np.inf, np.nan]
    m, ci, n = clip_stats(r)
    assert m == pytest.approx(2.0, abs=1e-3)
    assert 0 < ci < 0.01
    assert n < 52
    assert clip_stats(np.array([np.nan]))[2] == 0


def test_table_api_and_json():
    t, u, y = linear_run(HOVER_A, HOVER_B, 0, n=60)
    ident = OnlineIdentifier(IdentifierConfig(method="mdm", window=50))
    tab = None
    for k in range(t.size):
        ident.add_sample(t[k], u[k], y[k])
        tab = ident.update()
    assert isinstance(tab, DerivativeTable)
    assert list(tab) == [d.name for d in DERIVATIVES]
    assert tab.t_s == pytest.approx(t[-1])
    assert tab["M_a1"].status == "valid"
    assert tab["Y_v"].status in ("learning", "unexcited")
    js = tab.to_json_dict()
    assert set(js["derivatives"]) == {d.name for d in DERIVATIVES}
    assert js["derivatives"]["M_a1"]["value"] == pytest.approx(tab["M_a1"].value)
    assert len(INPUT_NAMES) == 15 and len(OUTPUT_NAMES) == 8


def test_same_samples_give_identical_tables():
    t, u, y = linear_run(HOVER_A, HOVER_B, 0, n=120)
    out = []
    for _ in range(2):
        ident = OnlineIdentifier(IdentifierConfig(method="mdm", window=100))
        for k in range(t.size):
            ident.add_sample(t[k], u[k], y[k])
            tab = ident.update()
        out.append(tab.values_array())
    assert np.array_equal(out[0], out[1], equal_nan=True)


@pytest.mark.parametrize("method", ["mdm", "dm", "rls"])
def test_nan_and_saturated_windows_never_poison_the_table(method):
    t, u, y = linear_run(HOVER_A, HOVER_B, 0, n=400)
    ident = OnlineIdentifier(IdentifierConfig(method=method, window=50))
    good = None
    statuses = []
    for k in range(t.size):
        uk, yk = u[k].copy(), y[k].copy()
        if k == 200:
            uk[8] = np.nan  # a1 lost
        if 260 <= k < 265:
            yk[4] = 1e9  # q_dot saturated / garbage
        if k == 300:
            uk[0] = np.inf
        ident.add_sample(t[k], uk, yk)
        tab = ident.update()
        e = tab["M_a1"]
        statuses.append(e.status)
        if k == 199:
            good = e.value
        if 200 <= k < 249:
            assert e.status == "invalid"
            assert e.value == good  # held, not poisoned
        for d in tab.values():
            assert d.status in ("learning", "valid", "hold", "unexcited", "invalid")
            assert not (d.status == "valid" and not math.isfinite(d.value))
    assert statuses[-1] in ("valid", "hold") and "valid" in statuses[-60:]
    assert abs(tab["M_a1"].value / REF["M_a1"] - 1.0) < 0.2
    assert "invalid" in statuses[260:310]


def test_bad_arguments_are_clear_errors():
    with pytest.raises(ValueError):
        IdentifierConfig(method="ls")
    with pytest.raises(ValueError):
        IdentifierConfig(window=3)
    with pytest.raises(ValueError):
        IdentifierConfig(outputs=("x_dot",))
    with pytest.raises(ValueError):
        IdentifierConfig(goal=-1.0)
    ident = OnlineIdentifier()
    with pytest.raises(ValueError):
        ident.add_sample(0.0, np.zeros(14), np.zeros(8))
    assert all(e.status == "learning" for e in ident.update().values())


def test_decimator_keeps_dc_rejects_alias_and_emits_every_8th():
    dec = Decimator(8)
    outs = []
    for k in range(1600):
        tt = k / 400.0
        r = dec.push(np.array([2.0, math.sin(2 * math.pi * 1.0 * tt), math.sin(2 * math.pi * 30.0 * tt)]))
        if r is not None:
            outs.append(r)
    o = np.array(outs)
    assert o.shape == (200, 3)
    assert np.allclose(o[:, 0], 2.0)
    assert np.max(np.abs(o[40:, 1])) > 0.95  # 1 Hz passes
    assert np.max(np.abs(o[40:, 2])) < 0.05  # 30 Hz would alias to 20 Hz: attenuated > 26 dB
    assert np.isnan(dec.push(np.array([np.nan, 0.0, 0.0]))).all()


def test_reference_derivatives_reproduce_appendix_a():
    ref = reference_derivatives("thesis", 0.0)
    for name in ("X_u", "X_th", "X_a1", "Y_phi", "Z_w", "Z_col", "L_b1", "M_a1", "N_t", "A_a1", "A_lon",
                 "B_b1", "B_lat"):
        assert ref[name] == pytest.approx(REF[name], rel=2e-3, abs=2e-4), name
    phys = reference_derivatives("physical", 0.0)
    assert set(phys) == set(ref) and phys["M_a1"] > 100.0
