"""Dryden continuous turbulence (spec §5.15, MIL-F-8785C low-altitude model).

Frames and units
----------------
The gust velocities ``u_g, v_g, w_g`` (m/s) are air-mass velocities along the body axes
(x forward, y starboard, z down), which the low-altitude model treats as the flight-path axes
(spec §7 step 3). They add to the body-axis wind: ``u_wind = (L_BI v_wind_ned)_x + u_g`` etc.,
and the air-relative velocity is ``u_a = u - u_wind``. The rotary gusts ``q_g, r_g`` (rad/s)
are body-axis angular velocities of the air; apply them as ``q_a = q - q_g``, ``r_a = r - r_g``
in the aero models, or ignore them (spec AMBIG-17). Altitudes are heights above ground (AGL)
in metres; the formulas use feet internally.

Spectra and the PSD convention (spec AMBIG-16)
----------------------------------------------
The standard Dryden spectra in temporal form, with V0 the airspeed, are used::

    Phi_u(w)   = 2 s_u^2 L_u / (pi V0) / (1 + (L_u w/V0)^2)
    Phi_v,w(w) =   s^2 L   / (pi V0) * (1 + 3 (L w/V0)^2) / (1 + (L w/V0)^2)^2

They are **one-sided in angular frequency**: ``integral_0^inf Phi(w) dw = sigma^2``, w in rad/s.
The spec's filters ``G_u = sqrt(K_u)/(s + lambda_u)``,
``G_v,w = sqrt(K) (s + beta)/(s + lambda)^2`` with ``lambda = V0/L``, ``beta = V0/(sqrt(3) L)``,
``K_u = 2 V0 s_u^2/(pi L_u)``, ``K_v,w = 3 V0 s^2/(pi L)`` give exactly ``Phi = |G(jw)|^2``
(spec (2.82)-(2.86)) when the driving white noise eta has ``Phi_eta = 1`` in the same one-sided
rad/s convention, i.e. autocorrelation ``E[eta(t) eta(t+tau)] = pi delta(tau)``. (Check:
``integral_0^inf K_u/(w^2 + lambda^2) dw = pi K_u/(2 lambda) = s_u^2``.) Equivalently, with
unit-intensity white noise xi (``E[xi xi'] = delta``), the filters are ``sqrt(pi) G``. In the
form scipy.signal.welch returns (one-sided, per Hz, ``integral_0^inf P df = sigma^2``) the
spectrum is ``P(f) = 2 pi Phi(2 pi f)``; :func:`dryden_psd_u`/:func:`dryden_psd_vw` return
Phi (rad/s) and :func:`psd_per_hz` converts.

Realisation and exact discretisation
------------------------------------
Each filter is realised with *normalised* states whose stationary covariance does not depend
on V0, L or sigma, so re-discretising for a new airspeed or altitude never causes a transient:

* u: ``s' = -lambda s + sqrt(2 lambda) xi``, ``u_g = sigma_u s`` (var s = 1).
* v, w: ``s1' = -lambda s1 + sqrt(3 lambda) xi``, ``s2' = lambda (s1 - s2)``, gust
  ``y = sigma (s1 + c s2)`` with ``c = 1/sqrt(3) - 1``; this is ``sqrt(pi) G_v,w`` exactly and
  ``cov(s1, s2) = [[1.5, 0.75], [0.75, 0.75]]``, ``var y = sigma^2``.
* The rotary gust filter state z (below) is appended to the v and w systems.

The linear systems ``x' = A x + B xi`` are discretised exactly over the step dt (Van Loan
1978): ``x[k+1] = Phi x[k] + S n[k]`` with ``Phi = e^{A dt}``, ``S S^T = Qd =
integral_0^dt e^{A t} B B^T e^{A^T t} dt`` and n[k] independent standard normals. This is the
exact sampled version of the continuous process, not an approximation: the samples have the
continuous variance and autocorrelation for any dt, and their PSD is the continuous Dryden PSD
aliased at the sample rate (indistinguishable from it well below Nyquist). The gains have no
direct feed-through (G has relative degree >= 1), so no zero-order hold on the noise is
involved. The states start from the stationary distribution (option), so there is no warm-up.

Rotary gusts (spec (2.91)-(2.92), AMBIG-17)
-------------------------------------------
``q_g = (1/V0) dw_g/dt`` and ``r_g = -(1/V0) dv_g/dt`` (MIL-F-8785C sign) cannot be used
literally: G_v,w has relative degree one, so dv_g/dt contains the white noise itself and a
finite difference has a variance growing like 1/dt. MIL-F-8785C itself band-limits them::

    q_g(s) =  (s/V0) / (1 + (4 b/(pi V0)) s) * w_g(s)
    r_g(s) = -(s/V0) / (1 + (3 b/(pi V0)) s) * v_g(s)

with b a span (here the main-rotor diameter, 1.55 m, by default; ``rotary_length_m``). For
frequencies below ``pi V0/(4 b)`` this is ``(1/V0) dw_g/dt``. It stays finite in hover: as
V0 -> 0 the filter ``s/(V0 + (4 b/pi) s)`` tends to ``pi/(4 b)``, a gust difference across the
rotor span rather than a 1/V0 blow-up. It is realised as
``q_g = (w_g - w_lp)/(V0 tau)`` with ``w_lp`` the first-order lag (time constant tau) of w_g,
which is one more state of the exact discretisation.

Airspeed and altitude dependence
--------------------------------
V0 is floored at :data:`MIN_AIRSPEED_M_S` (0.5 m/s) so hover works (the frozen-turbulence
picture then degenerates into a slowly wandering wind, which is what the Dryden model gives
there). The height is clamped to [10, 1000] ft (:data:`MIN_HEIGHT_FT`, :data:`MAX_HEIGHT_FT`);
above 1000 ft the low-altitude formulas give L_u = L_v = L_w = 1000 ft and sigma_u = sigma_w,
which this module keeps (the medium/high-altitude model is not implemented). To keep the
per-step cost small, V0 and h are snapped to geometric grids with ratio ``1 + grid_step``
(default 1 %, so parameters are within +-0.5 % of exact); the discretisation is recomputed
only when the snapped grid point changes, and every grid point's discretisation is cached.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg

#: one international knot, m/s
KNOT_M_S = 1852.0 / 3600.0
#: one foot, m
FT_M = 0.3048
#: W_20 (wind speed at 20 ft) of the intensity presets, knots (spec §5.15)
W20_KNOTS = {"light": 15.0, "moderate": 30.0, "severe": 45.0}
#: height clamp of the low-altitude model, ft
MIN_HEIGHT_FT = 10.0
MAX_HEIGHT_FT = 1000.0
#: airspeed floor used in the filters, m/s (hover)
MIN_AIRSPEED_M_S = 0.5
#: default filter step, s (the 400 Hz model loop)
DEFAULT_DT_S = 1.0 / 400.0
#: default span b of the rotary-gust filters: X-Cell main-rotor diameter 2 * 0.775 m
DEFAULT_ROTARY_LENGTH_M = 1.55
#: random normals drawn per block from the Generator
NOISE_BLOCK_STEPS = 4096

_SQRT3 = math.sqrt(3.0)
_C_VW = 1.0 / _SQRT3 - 1.0  # output weight of s2 in the v/w realisation
_N_NOISE = 7  # standard normals per step: u 1, v 3, w 3
_MAX_CACHE = 4096


# --------------------------------------------------------------------------------------------
# Low-altitude scale lengths and intensities (spec (2.93)-(2.96))
# --------------------------------------------------------------------------------------------


def clamp_height_ft(alt_agl_m: float) -> float:
    """Height above ground in ft, clamped to [MIN_HEIGHT_FT, MAX_HEIGHT_FT] = [10, 1000] ft."""
    h_ft = alt_agl_m / FT_M
    if h_ft < MIN_HEIGHT_FT:
        return MIN_HEIGHT_FT
    if h_ft > MAX_HEIGHT_FT:
        return MAX_HEIGHT_FT
    return h_ft


def low_altitude_scale_lengths_ft(h_ft: float) -> tuple[float, float, float]:
    """(L_u, L_v, L_w) in ft for a height h in ft (not clamped here): L_w = h (2.93),
    L_u = L_v = h / (0.177 + 0.000823 h)^1.2 (2.94)."""
    l_uv = h_ft / (0.177 + 0.000823 * h_ft) ** 1.2
    return l_uv, l_uv, h_ft


def low_altitude_sigma_ratio(h_ft: float) -> float:
    """sigma_u / sigma_w = sigma_v / sigma_w = 1 / (0.177 + 0.000823 h)^0.4 (2.96), h in ft."""
    return 1.0 / (0.177 + 0.000823 * h_ft) ** 0.4


def sigma_w_from_w20(w20_m_s: float) -> float:
    """Vertical gust intensity sigma_w = 0.1 W_20 (2.95), both in m/s."""
    return 0.1 * w20_m_s


@dataclass(frozen=True)
class DrydenIntensity:
    """Turbulence intensity setting. Build with :meth:`preset` or :meth:`custom`.

    Attributes:
        name: "light", "moderate", "severe" or "custom".
        sigma_w_m_s: vertical gust RMS, m/s.
        sigma_u_m_s, sigma_v_m_s: horizontal gust RMS, m/s; None -> sigma_w times
            :func:`low_altitude_sigma_ratio` at the current height.
        L_u_m, L_v_m, L_w_m: scale lengths, m; None -> :func:`low_altitude_scale_lengths_ft`
            at the current height.
    """

    name: str
    sigma_w_m_s: float
    sigma_u_m_s: float | None = None
    sigma_v_m_s: float | None = None
    L_u_m: float | None = None
    L_v_m: float | None = None
    L_w_m: float | None = None

    @classmethod
    def preset(cls, name: str) -> DrydenIntensity:
        """MIL-F-8785C low-altitude preset: W_20 = 15/30/45 kt converted to m/s, sigma_w =
        0.1 W_20 (light 0.772, moderate 1.543, severe 2.315 m/s); the rest from the height."""
        try:
            w20_kt = W20_KNOTS[name]
        except KeyError:
            raise ValueError(f"unknown turbulence preset {name!r}; use {sorted(W20_KNOTS)}"
                             " or DrydenIntensity.custom(...)") from None
        return cls(name=name, sigma_w_m_s=sigma_w_from_w20(w20_kt * KNOT_M_S))

    @classmethod
    def custom(cls, sigma_u_m_s: float, sigma_v_m_s: float, sigma_w_m_s: float,
               L_u_m: float | None = None, L_v_m: float | None = None,
               L_w_m: float | None = None) -> DrydenIntensity:
        """Fixed gust RMS values (m/s) and optional fixed scale lengths (m); a scale length
        left None follows the low-altitude formula at the current height."""
        for s in (sigma_u_m_s, sigma_v_m_s, sigma_w_m_s):
            if not s >= 0.0:
                raise ValueError("gust RMS values must be >= 0")
        for length in (L_u_m, L_v_m, L_w_m):
            if length is not None and not length > 0.0:
                raise ValueError("scale lengths must be > 0")
        return cls("custom", float(sigma_w_m_s), float(sigma_u_m_s), float(sigma_v_m_s),
                   L_u_m, L_v_m, L_w_m)

    @property
    def depends_on_height(self) -> bool:
        """True when some sigma or scale length follows the height formulas."""
        return None in (self.sigma_u_m_s, self.sigma_v_m_s, self.L_u_m, self.L_v_m, self.L_w_m)


@dataclass(frozen=True)
class DrydenParameters:
    """Resolved filter parameters at one height: RMS in m/s, scale lengths in m."""

    sigma_u_m_s: float
    sigma_v_m_s: float
    sigma_w_m_s: float
    L_u_m: float
    L_v_m: float
    L_w_m: float


def as_intensity(intensity: str | DrydenIntensity) -> DrydenIntensity:
    """Accept a preset name or a :class:`DrydenIntensity`."""
    if isinstance(intensity, DrydenIntensity):
        return intensity
    return DrydenIntensity.preset(intensity)


def parameters_at_height_ft(intensity: str | DrydenIntensity, h_ft: float) -> DrydenParameters:
    """Resolve an intensity at a height in ft (no clamping; see :func:`dryden_parameters`)."""
    it = as_intensity(intensity)
    l_u_ft, l_v_ft, l_w_ft = low_altitude_scale_lengths_ft(h_ft)
    ratio = low_altitude_sigma_ratio(h_ft)
    return DrydenParameters(
        sigma_u_m_s=it.sigma_u_m_s if it.sigma_u_m_s is not None else it.sigma_w_m_s * ratio,
        sigma_v_m_s=it.sigma_v_m_s if it.sigma_v_m_s is not None else it.sigma_w_m_s * ratio,
        sigma_w_m_s=it.sigma_w_m_s,
        L_u_m=it.L_u_m if it.L_u_m is not None else l_u_ft * FT_M,
        L_v_m=it.L_v_m if it.L_v_m is not None else l_v_ft * FT_M,
        L_w_m=it.L_w_m if it.L_w_m is not None else l_w_ft * FT_M,
    )


def dryden_parameters(intensity: str | DrydenIntensity, alt_agl_m: float) -> DrydenParameters:
    """Sigmas (m/s) and scale lengths (m) at a height above ground in m, clamped to
    [10, 1000] ft. Example (V9): 50 m -> L_w = 164.04 ft, L_u = L_v = 663.7 ft,
    sigma_u/sigma_w = 1.593."""
    return parameters_at_height_ft(intensity, clamp_height_ft(alt_agl_m))


# --------------------------------------------------------------------------------------------
# Analytic spectra (one-sided, rad/s; see the module docstring)
# --------------------------------------------------------------------------------------------


def dryden_psd_u(omega_rad_s, sigma_m_s: float, L_m: float, airspeed_m_s: float):
    """Longitudinal Dryden PSD Phi_u(w), (m/s)^2/(rad/s), one-sided in w (integral over
    w in [0, inf) = sigma^2). Works on floats or numpy arrays."""
    x = L_m * np.asarray(omega_rad_s) / airspeed_m_s
    return 2.0 * sigma_m_s**2 * L_m / (math.pi * airspeed_m_s) / (1.0 + x * x)


def dryden_psd_vw(omega_rad_s, sigma_m_s: float, L_m: float, airspeed_m_s: float):
    """Lateral/vertical Dryden PSD Phi_v,w(w), (m/s)^2/(rad/s), one-sided in w (standard
    form, AMBIG-16)."""
    x2 = (L_m * np.asarray(omega_rad_s) / airspeed_m_s) ** 2
    return sigma_m_s**2 * L_m / (math.pi * airspeed_m_s) * (1.0 + 3.0 * x2) / (1.0 + x2) ** 2


def psd_per_hz(phi_rad_s, f_hz):
    """Convert a one-sided per-rad/s PSD function ``phi_rad_s(omega)`` into the one-sided
    per-Hz values P(f) = 2 pi Phi(2 pi f) (the scipy.signal.welch 'density' convention)."""
    return 2.0 * math.pi * phi_rad_s(2.0 * math.pi * np.asarray(f_hz))


# --------------------------------------------------------------------------------------------
# Exact discretisation
# --------------------------------------------------------------------------------------------


def _lower_sqrt(q: np.ndarray) -> np.ndarray:
    """Lower-triangular S with S S^T = q for a symmetric PSD q, robust when q is (nearly)
    singular: eigen square root (negative round-off eigenvalues clipped), then QR."""
    q = 0.5 * (q + q.T)
    e, u = np.linalg.eigh(q)
    f = u * np.sqrt(np.clip(e, 0.0, None))
    r = np.linalg.qr(f.T, mode="r")
    s = r.T
    signs = np.where(np.diag(s) < 0.0, -1.0, 1.0)
    return np.tril(s * signs)


def _van_loan(a: np.ndarray, b: np.ndarray, dt_s: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact discretisation of x' = a x + b xi (xi unit-intensity white noise): Phi and Qd."""
    n = a.shape[0]
    m = np.zeros((2 * n, 2 * n))
    m[:n, :n] = -a
    m[:n, n:] = b @ b.T
    m[n:, n:] = a.T
    e = scipy.linalg.expm(m * dt_s)
    phi = e[n:, n:].T
    qd = phi @ e[:n, n:]
    return phi, 0.5 * (qd + qd.T)


def _vw_system(lam: float, mu: float) -> tuple[np.ndarray, np.ndarray]:
    """Normalised v/w filter plus rotary lag: states (s1, s2, z); y = s1 + c s2,
    z' = mu (y - z). lam = V0/L, mu = 1/tau (1/s)."""
    a = np.array([[-lam, 0.0, 0.0],
                  [lam, -lam, 0.0],
                  [mu, mu * _C_VW, -mu]])
    b = np.array([[math.sqrt(3.0 * lam)], [0.0], [0.0]])
    return a, b


def _vw_coefficients(lam: float, mu: float, dt_s: float) -> tuple[float, ...]:
    """(p11, p21, p22, p31, p32, p33, l11, l21, l22, l31, l32, l33) of the exact step."""
    phi, qd = _van_loan(*_vw_system(lam, mu), dt_s)
    s = _lower_sqrt(qd)
    return (float(phi[0, 0]), float(phi[1, 0]), float(phi[1, 1]),
            float(phi[2, 0]), float(phi[2, 1]), float(phi[2, 2]),
            float(s[0, 0]), float(s[1, 0]), float(s[1, 1]),
            float(s[2, 0]), float(s[2, 1]), float(s[2, 2]))


def _vw_stationary_sqrt(lam: float, mu: float) -> np.ndarray:
    """Lower square root of the stationary covariance of (s1, s2, z)."""
    a, b = _vw_system(lam, mu)
    p = scipy.linalg.solve_continuous_lyapunov(a, -(b @ b.T))
    return _lower_sqrt(p)


# --------------------------------------------------------------------------------------------
# The stepping filter bank
# --------------------------------------------------------------------------------------------


class DrydenTurbulence:
    """Dryden gusts u_g, v_g, w_g (m/s, body axes) and rotary gusts q_g, r_g (rad/s).

    Args:
        intensity: "light", "moderate", "severe" or a :class:`DrydenIntensity`.
        dt_s: fixed step, s (default 1/400). Call :meth:`step` once per dt.
        seed: int seed or a numpy Generator (shared generators interleave draws). Same seed,
            same inputs -> bit-identical output. The default 0 gives the same turbulence to
            every instance: seed several vehicles differently.
        alt_m: initial height above ground, m.
        airspeed_m_s: initial airspeed V0, m/s.
        rotary_length_m: span b of the MIL-F-8785C rotary-gust filters, m (rotor diameter).
        grid_step: relative spacing of the V0 and height grids the discretisation is computed
            on (0.01 = 1 %).
        start_stationary: draw the initial filter states from their stationary distribution
            (True) or start from rest (False, gusts ramp up over L/V0).

    After each :meth:`step` the attributes ``u_g, v_g, w_g`` (m/s) and ``q_g, r_g`` (rad/s) hold
    the current sample; ``params`` holds the :class:`DrydenParameters` in use and
    ``airspeed_used_m_s``/``height_used_ft`` the grid point they were computed at.
    """

    def __init__(self, intensity: str | DrydenIntensity = "light",
                 dt_s: float = DEFAULT_DT_S,
                 seed: int | np.random.Generator = 0,
                 alt_m: float = 50.0,
                 airspeed_m_s: float = MIN_AIRSPEED_M_S,
                 *,
                 rotary_length_m: float = DEFAULT_ROTARY_LENGTH_M,
                 grid_step: float = 0.01,
                 start_stationary: bool = True) -> None:
        if not dt_s > 0.0:
            raise ValueError("dt_s must be > 0")
        if not rotary_length_m > 0.0:
            raise ValueError("rotary_length_m must be > 0")
        if not 0.0 < grid_step <= 0.2:
            raise ValueError("grid_step must be in (0, 0.2]")
        self.intensity = as_intensity(intensity)
        self.dt_s = float(dt_s)
        self.rotary_length_m = float(rotary_length_m)
        self._rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
        self._log_ratio = math.log1p(grid_step)
        self._ratio_half = math.sqrt(1.0 + grid_step)
        self._height_dependent = self.intensity.depends_on_height
        self._cache: dict[tuple[int, int], tuple] = {}
        self._buf: list[float] = []
        self._j = 0
        self._buf_len = 0
        self.u_g = self.v_g = self.w_g = 0.0
        self.q_g = self.r_g = 0.0
        self._select(airspeed_m_s, alt_m)
        # filter states (normalised): u; v: s1, s2, z; w: s1, s2, z
        if start_stationary:
            n = self._rng.standard_normal(_N_NOISE)
            self._xu = float(n[0])
            lam_v, mu_v, lam_w, mu_w = self._rates
            xv = _vw_stationary_sqrt(lam_v, mu_v) @ n[1:4]
            xw = _vw_stationary_sqrt(lam_w, mu_w) @ n[4:7]
            self._xv1, self._xv2, self._xvz = (float(x) for x in xv)
            self._xw1, self._xw2, self._xwz = (float(x) for x in xw)
        else:
            self._xu = 0.0
            self._xv1 = self._xv2 = self._xvz = 0.0
            self._xw1 = self._xw2 = self._xwz = 0.0
        self._output()

    # -- discretisation on the (V0, h) grid ---------------------------------------------------

    def _select(self, airspeed_m_s: float, alt_m: float) -> None:
        """Bind the coefficients of the grid point nearest to (V0, h) and its validity band."""
        if math.isnan(airspeed_m_s) or math.isnan(alt_m):
            raise ValueError("airspeed and altitude must not be NaN")
        lr = self._log_ratio
        v_eff = max(airspeed_m_s, MIN_AIRSPEED_M_S)
        kv = round(math.log(v_eff / MIN_AIRSPEED_M_S) / lr)
        v_grid = MIN_AIRSPEED_M_S * math.exp(kv * lr)
        v_lo = -math.inf if kv == 0 else v_grid / self._ratio_half
        v_hi = v_grid * self._ratio_half
        if self._height_dependent:
            h_ft = clamp_height_ft(alt_m)
            k_max = round(math.log(MAX_HEIGHT_FT / MIN_HEIGHT_FT) / lr)
            kh = min(round(math.log(h_ft / MIN_HEIGHT_FT) / lr), k_max)
            h_grid = MAX_HEIGHT_FT if kh == k_max else MIN_HEIGHT_FT * math.exp(kh * lr)
            # band = the heights that round to kh (the top point also takes all above it)
            h_lo = -math.inf if kh == 0 else MIN_HEIGHT_FT * math.exp((kh - 0.5) * lr) * FT_M
            h_hi = math.inf if kh == k_max else MIN_HEIGHT_FT * math.exp((kh + 0.5) * lr) * FT_M
        else:
            kh, h_grid, h_lo, h_hi = 0, MIN_HEIGHT_FT, -math.inf, math.inf
        entry = self._cache.get((kv, kh))
        if entry is None:
            entry = self._discretise(v_grid, h_grid)
            if len(self._cache) >= _MAX_CACHE:
                self._cache.clear()
            self._cache[(kv, kh)] = entry
        self._coef, self._rates, self.params = entry
        self._v_lo, self._v_hi, self._h_lo, self._h_hi = v_lo, v_hi, h_lo, h_hi
        self.airspeed_used_m_s = v_grid
        self.height_used_ft = h_grid

    def _discretise(self, v_m_s: float, h_ft: float) -> tuple:
        prm = parameters_at_height_ft(self.intensity, h_ft)
        dt = self.dt_s
        b = self.rotary_length_m
        lam_u = v_m_s / prm.L_u_m
        lam_v = v_m_s / prm.L_v_m
        lam_w = v_m_s / prm.L_w_m
        mu_r = math.pi * v_m_s / (3.0 * b)  # 1/tau of r_g (acts on v_g)
        mu_q = math.pi * v_m_s / (4.0 * b)  # 1/tau of q_g (acts on w_g)
        a_u = math.exp(-lam_u * dt)
        g_u = math.sqrt(-math.expm1(-2.0 * lam_u * dt))
        # rotary gains: sigma / (V0 tau) = sigma * mu / V0
        k_r = -prm.sigma_v_m_s * mu_r / v_m_s
        k_q = prm.sigma_w_m_s * mu_q / v_m_s
        coef = ((a_u, g_u, prm.sigma_u_m_s)
                + _vw_coefficients(lam_v, mu_r, dt) + (prm.sigma_v_m_s, k_r)
                + _vw_coefficients(lam_w, mu_q, dt) + (prm.sigma_w_m_s, k_q))
        return coef, (lam_v, mu_r, lam_w, mu_q), prm

    def _refill(self) -> list[float]:
        self._buf = self._rng.standard_normal(NOISE_BLOCK_STEPS * _N_NOISE).tolist()
        self._buf_len = len(self._buf)
        self._j = 0
        return self._buf

    def _output(self) -> None:
        (_, _, su, _, _, _, _, _, _, _, _, _, _, _, _, sv, kr,
         _, _, _, _, _, _, _, _, _, _, _, _, sw, kq) = self._coef
        c = _C_VW
        yv = self._xv1 + c * self._xv2
        yw = self._xw1 + c * self._xw2
        self.u_g = su * self._xu
        self.v_g = sv * yv
        self.w_g = sw * yw
        self.r_g = kr * (yv - self._xvz)
        self.q_g = kq * (yw - self._xwz)

    # -- per-step path --------------------------------------------------------------------------

    def step(self, airspeed_m_s: float, alt_m: float) -> tuple[float, float, float]:
        """Advance one dt and return (u_g, v_g, w_g), m/s, body axes.

        Args:
            airspeed_m_s: current airspeed V0, m/s (floored at 0.5 m/s).
            alt_m: current height above ground, m (clamped to [10, 1000] ft).

        The rotary gusts of the same sample are in ``self.q_g``, ``self.r_g`` (rad/s).
        """
        if not (self._v_lo <= airspeed_m_s <= self._v_hi and self._h_lo <= alt_m <= self._h_hi):
            self._select(airspeed_m_s, alt_m)
        j = self._j
        if j >= self._buf_len:
            buf = self._refill()
            j = 0
        else:
            buf = self._buf
        self._j = j + 7
        (au, gu, su,
         v11, v21, v22, v31, v32, v33, m11, m21, m22, m31, m32, m33, sv, kr,
         w11, w21, w22, w31, w32, w33, n11, n21, n22, n31, n32, n33, sw, kq) = self._coef
        c = _C_VW
        xu = au * self._xu + gu * buf[j]
        e1 = buf[j + 1]
        e2 = buf[j + 2]
        e3 = buf[j + 3]
        a1 = self._xv1
        a2 = self._xv2
        xv1 = v11 * a1 + m11 * e1
        xv2 = v21 * a1 + v22 * a2 + m21 * e1 + m22 * e2
        xvz = v31 * a1 + v32 * a2 + v33 * self._xvz + m31 * e1 + m32 * e2 + m33 * e3
        e1 = buf[j + 4]
        e2 = buf[j + 5]
        e3 = buf[j + 6]
        a1 = self._xw1
        a2 = self._xw2
        xw1 = w11 * a1 + n11 * e1
        xw2 = w21 * a1 + w22 * a2 + n21 * e1 + n22 * e2
        xwz = w31 * a1 + w32 * a2 + w33 * self._xwz + n31 * e1 + n32 * e2 + n33 * e3
        self._xu = xu
        self._xv1 = xv1
        self._xv2 = xv2
        self._xvz = xvz
        self._xw1 = xw1
        self._xw2 = xw2
        self._xwz = xwz
        yv = xv1 + c * xv2
        yw = xw1 + c * xw2
        u_g = su * xu
        v_g = sv * yv
        w_g = sw * yw
        self.u_g = u_g
        self.v_g = v_g
        self.w_g = w_g
        self.r_g = kr * (yv - xvz)
        self.q_g = kq * (yw - xwz)
        return u_g, v_g, w_g

    def rotary(self) -> tuple[float, float]:
        """(q_g, r_g) of the current sample, rad/s, body axes (MIL-F-8785C signs)."""
        return self.q_g, self.r_g

    @property
    def gusts(self) -> tuple[float, float, float]:
        """(u_g, v_g, w_g) of the current sample, m/s, body axes."""
        return self.u_g, self.v_g, self.w_g
