"""Emulated strapdown IMU: 3-axis gyro (body rates, rad/s), accelerometer (specific force, m/s^2).

The accelerometer measures SPECIFIC FORCE in body axes (x fwd, y stbd, z down): the
non-gravitational force per unit mass, which the caller computes (spec §5.14 step 14,
AMBIG-19). A helicopter resting on the ground therefore reads about (0, 0, -9.81) m/s^2,
one in free fall reads (0, 0, 0).

The error chain and its defaults are documented on :class:`sitl.sensors.config.ImuConfig`.
Random numbers are pre-drawn from the IMU's own Generator in blocks of ``block_len``
samples (white noise, bias random-walk increments and multiplicative noise, 18 normals a
sample) and turned into per-sample gain/offset floats, so the per-sample path is plain float
arithmetic. The draw layout does not depend on the config (a zero sigma still consumes its
normals), so changing one error source leaves the others' sequences unchanged.

The per-sample arithmetic runs compiled when ``sitl.sensors._imu_c`` is built (setup.py,
optional; ``XCELL_PURE_PYTHON=1`` or ``Imu(..., compiled=False)`` keep the Python path): the same
operations in the same order, so the samples are bit-identical (tests/test_sensors_fast.py).
The blocks are drawn by numpy either way, in the same order.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg

from sitl.common.fastpath import pure_python_forced
from sitl.sensors._util import RngLike, as_generator
from sitl.sensors.config import ImuConfig

try:  # the compiled per-sample path (optional build)
    from sitl.sensors import _imu_c
except ImportError:  # pragma: no cover - exercised only without a C compiler
    _imu_c = None

#: normals per sample in a block: white (g3, a3), bias walk (g3, a3), multiplicative (g3, a3)
_DRAWS_PER_SAMPLE = 18
#: floats per sample in the hot-path list: gyro gain 3, gyro offset 3, accel gain 3, accel offset 3
_STRIDE = 12


def isolator_coefficients(freq_hz: float, zeta: float, dt_s: float) -> tuple[float, ...]:
    """Exact zero-order-hold discretisation of w^2 / (s^2 + 2 zeta w s + w^2), w = 2 pi freq_hz.

    State (y, y_dot); returns (a11, a12, a21, a22, b1, b2) with
    y' = a11 y + a12 y_dot + b1 u and y_dot' = a21 y + a22 y_dot + b2 u over one step dt_s
    with u held constant. DC gain is exactly 1 (b1 = 1 - a11, b2 = -a21).
    """
    w = 2.0 * math.pi * freq_hz
    a = np.array([[0.0, 1.0, 0.0], [-w * w, -2.0 * zeta * w, w * w], [0.0, 0.0, 0.0]])
    m = scipy.linalg.expm(a * dt_s)
    return (
        float(m[0, 0]), float(m[0, 1]), float(m[1, 0]), float(m[1, 1]),
        float(m[0, 2]), float(m[1, 2]),
    )


class Imu:
    """400 Hz IMU model. Call :meth:`sample` once per ``1 / config.rate_hz`` of sim time.

    Parameters
    ----------
    config:
        error model and rate (:class:`ImuConfig`).
    rng:
        this IMU's random source (Generator, int seed or SeedSequence). The turn-on biases
        and scale-factor errors are drawn from it at construction (12 normals), then the
        noise blocks.
    compiled:
        None (default): the compiled per-sample path when it is built (and ``XCELL_PURE_PYTHON``
        is not set); False: the Python reference; True: compiled or RuntimeError.
    """

    def __init__(self, config: ImuConfig | None = None, rng: RngLike = 0, compiled: bool | None = None) -> None:
        cfg = ImuConfig() if config is None else config
        if cfg.rate_hz <= 0.0 or cfg.block_len < 1:
            raise ValueError("ImuConfig.rate_hz and block_len must be positive")
        self.config = cfg
        self.dt_s = 1.0 / cfg.rate_hz
        self.temperature_degC = float(cfg.temperature_degC)
        self._rng = as_generator(rng)

        z0 = self._rng.standard_normal(12)
        gb = cfg.gyro_turn_on_bias_std_rad_s
        ab = cfg.accel_turn_on_bias_std_m_s2
        gs = cfg.gyro_scale_error_std
        as_ = cfg.accel_scale_error_std
        #: drawn once: turn-on biases (gyro rad/s, accel m/s^2) and scale-factor errors
        self.gyro_turn_on_bias_rad_s = tuple(float(gb * z0[i]) for i in range(3))
        self.accel_turn_on_bias_m_s2 = tuple(float(ab * z0[3 + i]) for i in range(3))
        self.gyro_scale_error = tuple(float(gs * z0[6 + i]) for i in range(3))
        self.accel_scale_error = tuple(float(as_ * z0[9 + i]) for i in range(3))

        sq = math.sqrt(cfg.rate_hz)
        self._white_std = np.array(
            [cfg.gyro_noise_density_rad_s_rthz * sq] * 3
            + [cfg.accel_noise_density_m_s2_rthz * sq] * 3
        )
        sdt = math.sqrt(self.dt_s)
        self._walk_std = np.array(
            [cfg.gyro_bias_rw_rad_s_rts * sdt] * 3 + [cfg.accel_bias_rw_m_s2_rts * sdt] * 3
        )
        self._mult_std = np.array([cfg.gyro_mult_noise_std] * 3 + [cfg.accel_mult_noise_std] * 3)
        self._gain0 = 1.0 + np.array(self.gyro_scale_error + self.accel_scale_error)
        #: bias (turn-on + walk) at the end of the drawn blocks, gyro 3 + accel 3
        self._bias_end = np.array(self.gyro_turn_on_bias_rad_s + self.accel_turn_on_bias_m_s2)
        self._bias_blk: np.ndarray | None = None
        self._blk: list[float] = []
        self._i = 0
        self._blk_end = 0

        # fault offsets (added after the bias, before saturation)
        self._gfx = self._gfy = self._gfz = 0.0
        self._afx = self._afy = self._afz = 0.0

        # quantisation and saturation
        self._gq = cfg.gyro_resolution_rad_s
        self._giq = 1.0 / self._gq if self._gq > 0.0 else 0.0
        self._aq = cfg.accel_resolution_m_s2
        self._aiq = 1.0 / self._aq if self._aq > 0.0 else 0.0
        self._gmax = cfg.gyro_range_rad_s
        self._amax = cfg.accel_range_m_s2

        # rotor vibration
        self._vib = any(
            v != 0.0
            for vec in (cfg.accel_vib_1p_m_s2, cfg.accel_vib_2p_m_s2, cfg.gyro_vib_1p_rad_s,
                        cfg.gyro_vib_2p_rad_s)
            for v in vec
        )
        self._av1 = tuple(float(v) for v in cfg.accel_vib_1p_m_s2)
        self._av2 = tuple(float(v) for v in cfg.accel_vib_2p_m_s2)
        self._gv1 = tuple(float(v) for v in cfg.gyro_vib_1p_rad_s)
        self._gv2 = tuple(float(v) for v in cfg.gyro_vib_2p_rad_s)
        self._rotor_phase_rad = 0.0
        self._t_prev: float | None = None

        # suspension isolator on the rates
        self._susp = bool(cfg.suspension_enabled)
        self._iso = tuple(
            isolator_coefficients(f, cfg.suspension_zeta, self.dt_s) for f in cfg.suspension_freq_hz
        )
        self._iso_started = False
        self._iso_state = [0.0] * 6  # y_p, yd_p, y_q, yd_q, y_r, yd_r

        self._core = None
        if compiled is None:
            compiled = _imu_c is not None and not pure_python_forced()
        if compiled:
            if _imu_c is None:
                raise RuntimeError("sitl.sensors._imu_c is not built (pip install -e . with a C compiler)")
            iso = self._iso if len(self._iso) == 3 else ((0.0,) * 6,) * 3
            self._core = _imu_c.ImuCore(self._gmax, self._amax, self._gq, self._giq, self._aq, self._aiq,
                                        self._vib, self._gv1, self._gv2, self._av1, self._av2,
                                        self._susp and len(self._iso) == 3, iso)
            self._core_sample = self._core.sample
            self.sample = self._sample_c  # the instance's sample() is the compiled one

    @property
    def compiled(self) -> bool:
        """True when the samples come from the compiled path."""
        return self._core is not None

    def _faults_changed(self) -> None:
        if self._core is not None:
            self._core.set_faults(self._gfx, self._gfy, self._gfz, self._afx, self._afy, self._afz)

    # ------------------------------------------------------------------ faults
    def add_gyro_bias_jump(self, dp_rad_s: float, dq_rad_s: float, dr_rad_s: float) -> None:
        """Fault: add a gyro bias step (body axes, rad/s) from the next sample on (accumulates)."""
        self._gfx += dp_rad_s
        self._gfy += dq_rad_s
        self._gfz += dr_rad_s
        self._faults_changed()

    def set_gyro_fault_bias(self, p_rad_s: float, q_rad_s: float, r_rad_s: float) -> None:
        """Fault: set the injected gyro bias (body axes, rad/s); (0, 0, 0) clears it."""
        self._gfx, self._gfy, self._gfz = float(p_rad_s), float(q_rad_s), float(r_rad_s)
        self._faults_changed()

    def set_accel_fault_bias(self, x_m_s2: float, y_m_s2: float, z_m_s2: float) -> None:
        """Fault: set an injected accelerometer bias (body axes, m/s^2); (0, 0, 0) clears it."""
        self._afx, self._afy, self._afz = float(x_m_s2), float(y_m_s2), float(z_m_s2)
        self._faults_changed()

    @property
    def gyro_fault_bias_rad_s(self) -> tuple[float, float, float]:
        """The injected gyro fault bias (rad/s), not including the natural bias."""
        return (self._gfx, self._gfy, self._gfz)

    @property
    def accel_fault_bias_m_s2(self) -> tuple[float, float, float]:
        """The injected accelerometer fault bias (m/s^2)."""
        return (self._afx, self._afy, self._afz)

    # ------------------------------------------------------------- introspection
    def _bias_now(self) -> np.ndarray:
        i = self._core.index if self._core is not None else self._i
        if self._bias_blk is None or i == 0:
            return np.array(self.gyro_turn_on_bias_rad_s + self.accel_turn_on_bias_m_s2)
        return self._bias_blk[i // _STRIDE - 1]

    @property
    def gyro_bias_rad_s(self) -> tuple[float, float, float]:
        """Natural gyro bias (turn-on + random walk) used in the last sample, rad/s."""
        b = self._bias_now()
        return (float(b[0]), float(b[1]), float(b[2]))

    @property
    def accel_bias_m_s2(self) -> tuple[float, float, float]:
        """Natural accelerometer bias (turn-on + random walk) used in the last sample, m/s^2."""
        b = self._bias_now()
        return (float(b[3]), float(b[4]), float(b[5]))

    @property
    def rotor_phase_rad(self) -> float:
        """Integrated rotor azimuth used for the vibration terms, rad."""
        return self._core.rotor_phase_rad if self._core is not None else self._rotor_phase_rad

    # ------------------------------------------------------------------ blocks
    def _refill(self) -> None:
        n = self.config.block_len
        z = self._rng.standard_normal((n, _DRAWS_PER_SAMPLE))
        bias = self._bias_end + np.cumsum(z[:, 6:12] * self._walk_std, axis=0)
        self._bias_end = bias[-1].copy()
        self._bias_blk = bias
        offset = bias + z[:, 0:6] * self._white_std
        gain = self._gain0 + z[:, 12:18] * self._mult_std
        flat = np.empty((n, _STRIDE))
        flat[:, 0:3] = gain[:, 0:3]
        flat[:, 3:6] = offset[:, 0:3]
        flat[:, 6:9] = gain[:, 3:6]
        flat[:, 9:12] = offset[:, 3:6]
        if self._core is not None:
            self._core.set_block(flat.reshape(-1))
            return
        self._blk = flat.ravel().tolist()
        self._i = 0
        self._blk_end = n * _STRIDE

    # ------------------------------------------------------------------ sample
    def _sample_c(self, t_s: float, p_rad_s: float, q_rad_s: float, r_rad_s: float, fx_m_s2: float,
                  fy_m_s2: float, fz_m_s2: float, omega_rad_s: float = 0.0) -> tuple[float, ...]:
        """:meth:`sample` on the compiled path (same arguments, same result)."""
        out = self._core_sample(t_s, p_rad_s, q_rad_s, r_rad_s, fx_m_s2, fy_m_s2, fz_m_s2, omega_rad_s)
        if out is None:  # the block is used up
            self._refill()
            out = self._core_sample(t_s, p_rad_s, q_rad_s, r_rad_s, fx_m_s2, fy_m_s2, fz_m_s2, omega_rad_s)
        return out

    def sample(
        self,
        t_s: float,
        p_rad_s: float,
        q_rad_s: float,
        r_rad_s: float,
        fx_m_s2: float,
        fy_m_s2: float,
        fz_m_s2: float,
        omega_rad_s: float = 0.0,
    ) -> tuple[float, float, float, float, float, float]:
        """One IMU sample at sim time t_s from the true body rates and specific force.

        Inputs: body rates p, q, r (rad/s); specific force fx, fy, fz in body axes (m/s^2,
        non-gravitational force / mass); main-rotor speed omega (rad/s, only used by the
        vibration terms). Returns (ax, ay, az, gx, gy, gz): measured specific force (m/s^2)
        and body rates (rad/s), the HIL_SENSOR order.
        """
        i = self._i
        if i >= self._blk_end:
            self._refill()
            i = 0
        b = self._blk
        self._i = i + _STRIDE

        if self._vib:
            tp = self._t_prev
            self._t_prev = t_s
            if tp is not None:
                self._rotor_phase_rad = (self._rotor_phase_rad + omega_rad_s * (t_s - tp)) % (
                    2.0 * math.pi
                )
            ph = self._rotor_phase_rad
            s1, c1 = math.sin(ph), math.cos(ph)
            s2, c2 = math.sin(2.0 * ph), math.cos(2.0 * ph)
            g1, g2, a1, a2 = self._gv1, self._gv2, self._av1, self._av2
            p_rad_s += g1[0] * s1 + g2[0] * s2
            q_rad_s += g1[1] * c1 + g2[1] * c2
            r_rad_s += g1[2] * s1 + g2[2] * s2
            fx_m_s2 += a1[0] * s1 + a2[0] * s2
            fy_m_s2 += a1[1] * c1 + a2[1] * c2
            fz_m_s2 += a1[2] * s1 + a2[2] * s2

        if self._susp:
            p_rad_s, q_rad_s, r_rad_s = self._isolate(p_rad_s, q_rad_s, r_rad_s)

        gx = p_rad_s * b[i] + b[i + 3] + self._gfx
        gy = q_rad_s * b[i + 1] + b[i + 4] + self._gfy
        gz = r_rad_s * b[i + 2] + b[i + 5] + self._gfz
        ax = fx_m_s2 * b[i + 6] + b[i + 9] + self._afx
        ay = fy_m_s2 * b[i + 7] + b[i + 10] + self._afy
        az = fz_m_s2 * b[i + 8] + b[i + 11] + self._afz

        m = self._gmax
        if gx > m:
            gx = m
        elif gx < -m:
            gx = -m
        if gy > m:
            gy = m
        elif gy < -m:
            gy = -m
        if gz > m:
            gz = m
        elif gz < -m:
            gz = -m
        m = self._amax
        if ax > m:
            ax = m
        elif ax < -m:
            ax = -m
        if ay > m:
            ay = m
        elif ay < -m:
            ay = -m
        if az > m:
            az = m
        elif az < -m:
            az = -m

        q = self._gq
        if q:
            iq = self._giq
            gx = round(gx * iq) * q
            gy = round(gy * iq) * q
            gz = round(gz * iq) * q
        q = self._aq
        if q:
            iq = self._aiq
            ax = round(ax * iq) * q
            ay = round(ay * iq) * q
            az = round(az * iq) * q
        return (ax, ay, az, gx, gy, gz)

    def _isolate(self, up: float, uq: float, ur: float) -> tuple[float, float, float]:
        """Advance the three isolators one step with inputs held over it; return box rates."""
        s = self._iso_state
        if not self._iso_started:
            # start in equilibrium with the first input: no start-up transient
            self._iso_started = True
            s[0], s[2], s[4] = up, uq, ur
            return up, uq, ur
        (p11, p12, p21, p22, pb1, pb2), (q11, q12, q21, q22, qb1, qb2), (
            r11, r12, r21, r22, rb1, rb2) = self._iso
        y, yd = s[0], s[1]
        s[0] = p11 * y + p12 * yd + pb1 * up
        s[1] = p21 * y + p22 * yd + pb2 * up
        y, yd = s[2], s[3]
        s[2] = q11 * y + q12 * yd + qb1 * uq
        s[3] = q21 * y + q22 * yd + qb2 * uq
        y, yd = s[4], s[5]
        s[4] = r11 * y + r12 * yd + rb1 * ur
        s[5] = r21 * y + r22 * yd + rb2 * ur
        return s[0], s[2], s[4]
