"""The paper's metrics (spec §3): J_rms (eq. 9), d1 (eq. 10), d1_bar (eq. 11), the CIFER J_f
(eq. 12, standard definition), the error response eps(omega) (eq. 22) and the equivalent delay.
Pure numpy/scipy."""

from __future__ import annotations

import numpy as np
from scipy import signal


def jrms(measured: np.ndarray, simulated: np.ndarray) -> float:
    """sqrt(1/(N n_y) sum_k ||y_m,k - y_k||^2); arrays (N,) or (N, n_y)."""
    e = np.asarray(measured, dtype=float) - np.asarray(simulated, dtype=float)
    return float(np.sqrt(np.mean(np.square(e))))


def d1(measured: np.ndarray, simulated: np.ndarray) -> float:
    """Willmott's index of agreement of one output, with y_bar the measurement mean; 1 is a
    perfect match, a constant prediction at the mean gives 0."""
    ym = np.asarray(measured, dtype=float)
    y = np.asarray(simulated, dtype=float)
    mean = ym.mean()
    den = np.sum(np.abs(ym - mean) + np.abs(y - mean))
    if den == 0.0:
        return 1.0 if np.all(ym == y) else 0.0
    return float(1.0 - np.sum(np.abs(ym - y)) / den)


def d1_overall(values) -> float:
    """Geometric mean of the per-output d1 (0 if any is 0)."""
    v = np.asarray(list(values), dtype=float)
    if np.any(v <= 0.0):
        return 0.0
    return float(np.exp(np.mean(np.log(v))))


def w_gamma(coherence: np.ndarray) -> np.ndarray:
    """CIFER coherence weight [1.58 (1 - exp(-gamma^2))]^2."""
    return np.square(1.58 * (1.0 - np.exp(-np.asarray(coherence, dtype=float))))


def jf(mag_db_model, phase_deg_model, mag_db_data, phase_deg_data, coherence) -> float:
    """CIFER cost 20/n_w sum W_gamma [(dmag_dB)^2 + 0.01745 (dphase_deg)^2]."""
    dm = np.asarray(mag_db_model, dtype=float) - np.asarray(mag_db_data, dtype=float)
    dp = np.asarray(phase_deg_model, dtype=float) - np.asarray(phase_deg_data, dtype=float)
    wg = w_gamma(coherence)
    return float(20.0 / len(dm) * np.sum(wg * (dm * dm + 0.01745 * dp * dp)))


def error_response(z: np.ndarray, z_hat: np.ndarray, fs_hz: float, nperseg: int | None = None):
    """eps(omega) = z_hat/z as the H1 estimate G_{z zhat}/G_{zz}, with the coherence.
    Returns (omega rad/s, eps complex, coherence); Hann windows, 50 % overlap."""
    z = np.asarray(z, dtype=float) - np.mean(z)
    zh = np.asarray(z_hat, dtype=float) - np.mean(z_hat)
    n = nperseg or min(len(z), int(fs_hz * 8))
    f, gxy = signal.csd(z, zh, fs=fs_hz, window="hann", nperseg=n, noverlap=n // 2)
    _, gxx = signal.welch(z, fs=fs_hz, window="hann", nperseg=n, noverlap=n // 2)
    _, gyy = signal.welch(zh, fs=fs_hz, window="hann", nperseg=n, noverlap=n // 2)
    with np.errstate(divide="ignore", invalid="ignore"):
        eps = gxy / gxx
        coh = np.abs(gxy) ** 2 / (gxx * gyy)
    return 2.0 * np.pi * f, eps, coh


def equivalent_delay_s(omega: np.ndarray, eps: np.ndarray) -> np.ndarray:
    """tau(omega) = -unwrap(angle eps)/omega (s); NaN at omega = 0."""
    ph = np.unwrap(np.angle(eps))
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(omega > 0, -ph / omega, np.nan)


def on_axis_summary(z, z_hat, fs_hz: float, band_rad_s=(1.0, 20.0), min_coherence: float = 0.6,
                    nperseg: int | None = None) -> dict:
    """eps(omega) over ``band_rad_s`` where the coherence is >= ``min_coherence``: magnitude
    range (dB), the equivalent delay (median and max, s) and the number of frequencies used."""
    w, eps, coh = error_response(z, z_hat, fs_hz, nperseg)
    sel = (w >= band_rad_s[0]) & (w <= band_rad_s[1]) & (coh >= min_coherence)
    if not np.any(sel):
        return {"n": 0, "mag_db_min": float("nan"), "mag_db_max": float("nan"),
                "delay_median_s": float("nan"), "delay_max_s": float("nan")}
    tau = equivalent_delay_s(w, eps)[sel]
    mag = 20.0 * np.log10(np.abs(eps[sel]))
    return {"n": int(sel.sum()), "mag_db_min": float(mag.min()), "mag_db_max": float(mag.max()),
            "delay_median_s": float(np.median(tau)), "delay_max_s": float(np.max(tau))}
