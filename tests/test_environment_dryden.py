"""Dryden turbulence (spec §5.15, V9): parameters, variances, spectra, rotary gusts, seeding.

PSD convention under test: the analytic spectra are one-sided in angular frequency
(integral over w in [0, inf) = sigma^2); scipy.signal.welch returns one-sided per-Hz values,
so the reference is P(f) = 2 pi Phi(2 pi f), aliased at the sample rate (the filter output is
the exactly sampled continuous process, whose discrete PSD is the folded continuous PSD).

The statistical runs use custom short scale lengths so the correlation times are ~1 s and a
few thousand seconds of sim time give tight estimates; the filter mathematics is the same as
for the altitude presets, whose parameters are checked against V9 separately (and one preset
run is checked spectrally).
"""

import math

import numpy as np
import pytest
from scipy import integrate, signal

from sitl.environment.dryden import (
    DrydenIntensity,
    DrydenTurbulence,
    dryden_parameters,
    dryden_psd_u,
    dryden_psd_vw,
)

FT = 0.3048
KT = 1852.0 / 3600.0
B_ROTARY = 1.55  # default rotary-gust span used by DrydenTurbulence (rotor diameter)

CUSTOM = DrydenIntensity.custom(1.5, 1.0, 0.7, L_u_m=10.0, L_v_m=12.0, L_w_m=6.0)


# ---------------------------------------------------------------- reference spectra (spec)


def phi_u(w, sigma, L, V):
    """Spec (2.81): Phi_u(w) = 2 s^2 L/(pi V) / (1 + (L w/V)^2), one-sided, rad/s."""
    return 2 * sigma**2 * L / (math.pi * V) / (1 + (L * w / V) ** 2)


def phi_vw(w, sigma, L, V):
    """Standard Dryden (AMBIG-16): s^2 L/(pi V) (1 + 3 (Lw/V)^2) / (1 + (Lw/V)^2)^2."""
    x2 = (L * w / V) ** 2
    return sigma**2 * L / (math.pi * V) * (1 + 3 * x2) / (1 + x2) ** 2


def per_hz_aliased(phi, f, fs, n_fold=400):
    """One-sided per-Hz PSD of the sampled process: sum_k 2 pi Phi(2 pi |f + k fs|)."""
    k = np.arange(-n_fold, n_fold + 1)[:, None]
    return (2 * math.pi * phi(2 * math.pi * np.abs(f[None, :] + k * fs))).sum(axis=0)


def band_ratios(f, p_est, p_ref, f_lo, f_hi, min_bins=24):
    """Ratios of band-averaged estimated/reference PSD over roughly octave bands."""
    ratios = []
    lo = f_lo
    while lo < f_hi:
        hi = max(2 * lo, lo + min_bins * (f[1] - f[0]))
        sel = (f >= lo) & (f < min(hi, f_hi))
        if sel.sum() >= min_bins // 2:
            ratios.append((lo, p_est[sel].mean() / p_ref[sel].mean()))
        lo = hi
    return ratios


# ---------------------------------------------------------------- runs (cached per module)


def run(turb, n, airspeed, alt_m=50.0):
    out = np.empty((n, 5))
    step = turb.step
    for i in range(n):
        step(airspeed, alt_m)
        out[i, 0] = turb.u_g
        out[i, 1] = turb.v_g
        out[i, 2] = turb.w_g
        out[i, 3] = turb.q_g
        out[i, 4] = turb.r_g
    return out


CASES = [(10.0, 1 / 400), (10.0, 1 / 100), (25.0, 1 / 400), (25.0, 1 / 100)]
SIM_TIME_S = {1 / 400: 2000.0, 1 / 100: 4000.0}


@pytest.fixture(scope="module")
def custom_runs():
    runs = {}
    for i, (v, dt) in enumerate(CASES):
        turb = DrydenTurbulence(CUSTOM, dt, seed=100 + i, airspeed_m_s=v)
        runs[(v, dt)] = run(turb, round(SIM_TIME_S[dt] / dt), v)
    return runs


# ---------------------------------------------------------------- parameters (V9)


def test_v9_scale_lengths_and_intensity_ratio_at_50_m():
    p = dryden_parameters("light", 50.0)
    assert p.L_w_m / FT == pytest.approx(164.04, abs=0.01)
    assert p.L_u_m / FT == pytest.approx(663.7, abs=0.1)
    assert p.L_v_m == p.L_u_m
    assert p.sigma_u_m_s / p.sigma_w_m_s == pytest.approx(1.593, abs=1e-3)
    assert p.sigma_v_m_s == p.sigma_u_m_s


@pytest.mark.parametrize(("name", "w20_kt"), [("light", 15), ("moderate", 30), ("severe", 45)])
def test_presets_use_w20_in_knots_converted_to_m_s(name, w20_kt):
    p = dryden_parameters(name, 50.0)
    assert p.sigma_w_m_s == pytest.approx(0.1 * w20_kt * 0.514444, rel=1e-5)


def test_light_sigma_w_is_0_772_m_s():
    assert dryden_parameters("light", 100.0).sigma_w_m_s == pytest.approx(0.7717, abs=1e-4)


def test_unknown_preset_is_rejected():
    with pytest.raises(ValueError):
        DrydenTurbulence("hurricane", 0.01, seed=1)


def test_height_is_clamped_to_10_and_1000_ft():
    low = dryden_parameters("moderate", 10 * FT)
    assert dryden_parameters("moderate", 0.5) == low
    assert dryden_parameters("moderate", -3.0) == low
    assert low.L_w_m == pytest.approx(10 * FT)
    high = dryden_parameters("moderate", 1000 * FT)
    assert dryden_parameters("moderate", 2000.0) == high
    # at 1000 ft the low-altitude formulas give L_u = L_v = L_w = 1000 ft, sigma_u = sigma_w
    assert high.L_u_m == pytest.approx(1000 * FT, rel=1e-9)
    assert high.L_w_m == pytest.approx(1000 * FT, rel=1e-9)
    assert high.sigma_u_m_s == pytest.approx(high.sigma_w_m_s, rel=1e-9)


def test_custom_intensity_ignores_height_except_for_missing_scale_lengths():
    it = DrydenIntensity.custom(2.0, 1.5, 1.0, L_u_m=100.0)
    a = dryden_parameters(it, 20.0)
    b = dryden_parameters(it, 200.0)
    assert (a.sigma_u_m_s, a.sigma_v_m_s, a.sigma_w_m_s) == (2.0, 1.5, 1.0)
    assert a.L_u_m == b.L_u_m == 100.0
    assert a.L_w_m == pytest.approx(20.0) and b.L_w_m == pytest.approx(200.0)
    assert not CUSTOM.depends_on_height and it.depends_on_height


@pytest.mark.parametrize("psd", [dryden_psd_u, dryden_psd_vw])
def test_library_spectra_are_one_sided_in_rad_s_and_integrate_to_sigma_squared(psd):
    sigma, L, V = 1.3, 80.0, 12.0
    total, _ = integrate.quad(lambda w: psd(w, sigma, L, V), 0.0, np.inf, limit=200)
    assert total == pytest.approx(sigma**2, rel=1e-6)
    ref = phi_u if psd is dryden_psd_u else phi_vw
    w = np.array([0.0, 0.05, 0.3, 2.0, 15.0])
    np.testing.assert_allclose(psd(w, sigma, L, V), ref(w, sigma, L, V), rtol=1e-12)


# ---------------------------------------------------------------- variances


@pytest.mark.parametrize(("v", "dt"), CASES)
def test_output_std_matches_sigma_settings(custom_runs, v, dt):
    std = custom_runs[(v, dt)][:, :3].std(axis=0)
    np.testing.assert_allclose(std, [1.5, 1.0, 0.7], rtol=0.05)
    mean = custom_runs[(v, dt)][:, :3].mean(axis=0)
    assert np.all(np.abs(mean) < 0.1 * np.array([1.5, 1.0, 0.7]))


def test_preset_run_std_matches_height_formulas():
    # low height and a fast airspeed keep L_u/V0 ~ 2 s, so 4000 s of sim time suffice
    alt, v = 10.0, 30.0
    p = dryden_parameters("severe", alt)
    turb = DrydenTurbulence("severe", 1 / 50, seed=5, alt_m=alt, airspeed_m_s=v)
    out = run(turb, 200_000, v, alt)
    np.testing.assert_allclose(out[:, :3].std(axis=0),
                               [p.sigma_u_m_s, p.sigma_v_m_s, p.sigma_w_m_s], rtol=0.06)


def test_variance_is_kept_while_airspeed_varies_and_filters_are_rediscretised():
    turb = DrydenTurbulence(CUSTOM, 1 / 100, seed=11, airspeed_m_s=15.0)
    n = 400_000
    out = np.empty((n, 3))
    used = set()
    for i in range(n):
        v = 15.0 + 10.0 * math.sin(2 * math.pi * i / 6000.0)  # 60 s period, 5..25 m/s
        out[i] = turb.step(v, 50.0)
        if i % 97 == 0:
            used.add(turb.airspeed_used_m_s)
            assert turb.airspeed_used_m_s == pytest.approx(v, rel=0.006)
    assert len(used) > 50  # the grid was really walked
    np.testing.assert_allclose(out.std(axis=0), [1.5, 1.0, 0.7], rtol=0.05)


def test_speed_change_causes_no_jump_in_the_gusts():
    turb = DrydenTurbulence(CUSTOM, 1 / 400, seed=3, airspeed_m_s=8.0)
    prev = run(turb, 4000, 8.0)
    after = run(turb, 4000, 30.0)
    jump = np.abs(after[0, :3] - prev[-1, :3])
    typical = np.abs(np.diff(after[:, :3], axis=0)).max(axis=0)
    assert np.all(jump <= typical)


def test_height_change_rescales_sigmas_on_the_grid():
    turb = DrydenTurbulence("moderate", 1 / 400, seed=2, alt_m=5.0, airspeed_m_s=10.0)
    for alt in (5.0, 50.0, 150.0, 400.0):
        turb.step(10.0, alt)
        exact = dryden_parameters("moderate", alt)
        assert turb.params.sigma_u_m_s == pytest.approx(exact.sigma_u_m_s, rel=0.005)
        assert turb.params.L_u_m == pytest.approx(exact.L_u_m, rel=0.01)
        assert turb.params.L_w_m == pytest.approx(exact.L_w_m, rel=0.006)


# ---------------------------------------------------------------- spectra


def _welch(x, dt):
    nperseg = round(40.96 / dt)  # 0.0244 Hz resolution for both sample rates
    return signal.welch(x, fs=1 / dt, nperseg=nperseg, scaling="density")


@pytest.mark.parametrize(("v", "dt"), CASES)
def test_welch_psd_matches_dryden_psd(custom_runs, v, dt):
    out = custom_runs[(v, dt)]
    fs = 1 / dt
    refs = [
        lambda w: phi_u(w, 1.5, 10.0, v),
        lambda w: phi_vw(w, 1.0, 12.0, v),
        lambda w: phi_vw(w, 0.7, 6.0, v),
    ]
    for comp, ref in enumerate(refs):
        f, p = _welch(out[:, comp], dt)
        p_ref = per_hz_aliased(ref, f, fs)
        ratios = band_ratios(f, p, p_ref, 0.1, 0.45 * fs)
        assert len(ratios) >= 6
        for f_band, r in ratios:
            assert r == pytest.approx(1.0, abs=0.15), (comp, f_band, r)


def test_welch_psd_of_moderate_preset_at_50_m():
    v, dt, alt = 25.0, 1 / 100, 50.0
    p = dryden_parameters("moderate", alt)
    turb = DrydenTurbulence("moderate", dt, seed=21, alt_m=alt, airspeed_m_s=v)
    out = run(turb, 300_000, v, alt)
    refs = [
        lambda w: phi_u(w, p.sigma_u_m_s, p.L_u_m, v),
        lambda w: phi_vw(w, p.sigma_v_m_s, p.L_v_m, v),
        lambda w: phi_vw(w, p.sigma_w_m_s, p.L_w_m, v),
    ]
    for comp, ref in enumerate(refs):
        f, pxx = signal.welch(out[:, comp], fs=1 / dt, nperseg=2**13, scaling="density")
        ratios = band_ratios(f, pxx, per_hz_aliased(ref, f, 1 / dt), 0.1, 45.0)
        for f_band, r in ratios:
            assert r == pytest.approx(1.0, abs=0.15), (comp, f_band, r)


@pytest.mark.parametrize(("v", "dt"), CASES)
def test_rotary_gust_psd_is_band_limited_derivative_of_the_linear_gust(custom_runs, v, dt):
    out = custom_runs[(v, dt)]
    fs = 1 / dt
    tau_q = 4 * B_ROTARY / (math.pi * v)
    tau_r = 3 * B_ROTARY / (math.pi * v)
    refs = {
        3: lambda w: (w / v) ** 2 / (1 + (tau_q * w) ** 2) * phi_vw(w, 0.7, 6.0, v),
        4: lambda w: (w / v) ** 2 / (1 + (tau_r * w) ** 2) * phi_vw(w, 1.0, 12.0, v),
    }
    for comp, ref in refs.items():
        f, p = _welch(out[:, comp], dt)
        ratios = band_ratios(f, p, per_hz_aliased(ref, f, fs), 0.1, 0.45 * fs)
        for f_band, r in ratios:
            assert r == pytest.approx(1.0, abs=0.15), (comp, f_band, r)


def test_rotary_gust_variance_does_not_depend_on_the_step(custom_runs):
    for v in (10.0, 25.0):
        fine = custom_runs[(v, 1 / 400)][:, 3:].std(axis=0)
        coarse = custom_runs[(v, 1 / 100)][:, 3:].std(axis=0)
        np.testing.assert_allclose(fine, coarse, rtol=0.06)


def test_rotary_gust_signs_follow_mil_f_8785c(custom_runs):
    """q_g ~ +(1/V) dw_g/dt and r_g ~ -(1/V) dv_g/dt (both through the same first-order lag)."""
    v, dt = 10.0, 1 / 400
    out = custom_runs[(v, dt)][:200_000]
    for comp, gust, k, sign in ((3, 2, 4.0, 1.0), (4, 1, 3.0, -1.0)):
        tau = k * B_ROTARY / (math.pi * v)
        deriv = sign * np.gradient(out[:, gust], dt) / v
        a = math.exp(-dt / tau)
        lagged = signal.lfilter([1 - a], [1, -a], deriv)
        corr = np.corrcoef(lagged[1000:], out[1000:, comp])[0, 1]
        assert corr > 0.97


def test_hover_uses_the_speed_floor_and_stays_finite():
    turb = DrydenTurbulence("light", 1 / 400, seed=9, alt_m=5.0)
    vals = run(turb, 2000, 0.0, 5.0)
    assert turb.airspeed_used_m_s == pytest.approx(0.5)
    assert np.all(np.isfinite(vals))
    # rotary gusts in hover are bounded by the rotor-span gradient, not 1/V0
    sigma_w = dryden_parameters("light", 5.0).sigma_w_m_s
    assert np.abs(vals[:, 3]).max() < 5 * math.pi * sigma_w / (4 * B_ROTARY)


def test_start_from_rest_option():
    turb = DrydenTurbulence("severe", 1 / 400, seed=4, airspeed_m_s=10.0,
                            start_stationary=False)
    u, v, w = turb.step(10.0, 50.0)
    p = dryden_parameters("severe", 50.0)
    assert abs(u) < 0.05 * p.sigma_u_m_s and abs(w) < 0.2 * p.sigma_w_m_s


def test_stationary_start_has_full_variance_at_the_first_sample():
    p = CUSTOM
    first = np.array([DrydenTurbulence(p, 1 / 400, seed=s, airspeed_m_s=10.0).step(10.0, 50.0)
                      for s in range(1000)])
    np.testing.assert_allclose(first.std(axis=0), [1.5, 1.0, 0.7], rtol=0.1)


# ---------------------------------------------------------------- determinism


def test_same_seed_gives_identical_sequences_across_noise_blocks():
    a = run(DrydenTurbulence("moderate", 1 / 400, seed=42, airspeed_m_s=12.0), 9000, 12.0)
    b = run(DrydenTurbulence("moderate", 1 / 400, seed=42, airspeed_m_s=12.0), 9000, 12.0)
    assert np.array_equal(a, b)
    g = run(DrydenTurbulence("moderate", 1 / 400, seed=np.random.default_rng(42),
                             airspeed_m_s=12.0), 9000, 12.0)
    assert np.array_equal(a, g)


def test_different_seed_gives_a_different_sequence():
    a = run(DrydenTurbulence("moderate", 1 / 400, seed=42, airspeed_m_s=12.0), 500, 12.0)
    b = run(DrydenTurbulence("moderate", 1 / 400, seed=43, airspeed_m_s=12.0), 500, 12.0)
    assert not np.allclose(a, b)
