"""Error-state (multiplicative) EKF for attitude, NED velocity/position and IMU biases.

Design
======

*Nominal state* (plain floats, integrated every IMU sample): attitude quaternion
``q = [w, x, y, z]`` rotating body vectors into NED, NED velocity (m/s), NED position
relative to the origin (m), gyro bias (rad/s, body) and accelerometer bias (m/s^2, body).

*Error state* (16, covariance ``P`` in numpy)::

    0-2  dtheta  attitude error, a small rotation in the NED frame:  R_true = (I + [dtheta]x) R
    3-5  dv      NED velocity error, m/s
    6-8  dp      NED position error, m
    9-11 dbg     gyro bias error, rad/s (body)
    12-14 dba    accelerometer bias error, m/s^2 (body)
    15   dh0     baro datum error, m (baro altitude that corresponds to the origin's height)

The baro datum is a state (a slow random walk) because a datum fixed from a few GPS fixes
during alignment would be wrong by ~GPS_v/sqrt(n) and the filter would be confidently biased in
height; as a state, GPS heights keep calibrating the baro and the height covariance stays honest.

With the error expressed in NED ("global" multiplicative error) the attitude error only moves
through the gyro bias (dtheta' = -R dbg), the heading error is the down component, and an
attitude correction found at one time is the same rotation at a later time.

*Strapdown*: quaternion increment from the bias-corrected gyro (second order), specific force
rotated with the mid-interval attitude, trapezoidal position. The covariance is propagated with
``Phi = I + A T + (A T)^2/2 + ...`` (the terms that are non-zero for this A) every
``cov_decimation`` IMU samples with the accumulated interval ``T`` and velocity increment
(the nominal state is integrated every sample). GPS fusion first propagates the covariance to
the fusion time; the frequent scalar updates (baro, mag) use the covariance of the last
covariance step, at most ``cov_decimation - 1`` samples old (<= 7.5 ms at 400 Hz / 4), which
only omits that short stretch of process noise.

*Delayed measurements: fusion time horizon plus output predictor.* The EKF does not run at the
newest IMU time. IMU samples are queued and the EKF processes them ``fusion_delay_s`` behind
the newest one; every measurement is queued with its validity time ``t_meas = t_rx - latency``
and fused when the EKF reaches that time, so a 0.1 s old GPS fix is compared with the state of
0.1 s ago and every sensor is fused in time order with the exact EKF equations. An *output
predictor* integrates each IMU sample immediately (with the EKF's current bias estimates) to
give the current-time solution the controller needs; after the EKF fuses a measurement the
output state at the EKF time is compared with the EKF state and the whole difference
(position, velocity, NED rotation) is applied to the current output and to its stored history
(through an O(1) running correction, not a loop); between fusions both integrate the same
samples with the same biases and stay together. The current-time solution is therefore the
delayed EKF estimate carried forward by the IMU. Covariances reported belong to the
EKF time (``t_ekf_s`` in the solution). A measurement older than the horizon is fused at the
horizon and counted as ``late``.

*Magnetometer*: heading-only update. The measured body field is rotated into NED with the
current attitude; its horizontal direction is compared with the declination. The Jacobian keeps
the tilt coupling through the dip, ``(-m_d m_n/H^2, -m_d m_e/H^2, 1)``, evaluated on the
configured reference field: built from the noisy sample itself it would correlate with the
innovation and walk the tilt off by degrees. Field strength and dip are not fused, so a
disturbed vertical field component does not pull the tilt.

*Gates*: NIS per measurement group (GPS position 3-D, GPS velocity 3-D, baro 1-D, mag heading
1-D) against a chi-square threshold from the config; rejected groups are counted and reported.

*Static alignment*: the first ``align_time_s`` of IMU data (at rest, checked) give roll/pitch
from the mean specific force, heading from the tilt-compensated mean field, the gyro bias
from the mean rate, the accelerometer bias along gravity from the specific-force magnitude, the
position from the mean GPS fix and the baro datum. The initial covariance carries the exact
correlation of tilt (and, through the dip, heading) with the unobservable horizontal
accelerometer bias. ``aligned`` turns true once the covariance is below the configured bounds.

*Compiled kernels* (:mod:`autopilot.navigation._ekf_c`, optional, ``backend`` of
:class:`NavFilter`): the strapdown step, the covariance propagation and the baro, mag and GPS
covariance updates in C; everything else, and the reference of those, is the Python below
(tests/test_navigation_fast.py states the agreement).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from sitl.common.fastpath import PURE_PYTHON_ENV, choose_backend  # noqa: F401 (re-exported)
from sitl.common.frames import euler_to_quaternion, quaternion_to_euler

from .config import NavConfig
from .status import NavStatus, SensorCounters

try:
    from . import _ekf_c
except ImportError:  # not built (no compiler at install time): the Python reference runs
    _ekf_c = None

def compiled_kernels_available() -> bool:
    """True if the compiled kernels (:mod:`autopilot.navigation._ekf_c`) are importable."""
    return _ekf_c is not None

#: error-state layout
ATT, VEL, POS, BG, BA, BARO = 0, 3, 6, 9, 12, 15
N_ERR = 16

_TWO_PI = 2.0 * math.pi


def strapdown_step(
    qw: float, qx: float, qy: float, qz: float,
    vn: float, ve: float, vd: float,
    pn: float, pe: float, pd: float,
    wx: float, wy: float, wz: float,
    fx: float, fy: float, fz: float,
    dt: float, g: float,
) -> tuple[float, ...]:
    """One strapdown integration step over ``dt`` s.

    Inputs: attitude quaternion (body -> NED), NED velocity m/s and position m, bias-corrected
    body rate (rad/s) and specific force (m/s^2), gravity magnitude ``g`` (NED +down).
    Returns ``(qw, qx, qy, qz, vn, ve, vd, pn, pe, pd, dvn, dve, dvd)``: the new state and the
    specific-force velocity increment in NED (without gravity), m/s.
    """
    rx = wx * dt
    ry = wy * dt
    rz = wz * dt
    # rotation increment [cos(a/2), sin(a/2) r/a] to third order in a = |r| (normalised below)
    a2 = rx * rx + ry * ry + rz * rz
    dw = 1.0 - 0.125 * a2
    sh = 0.5 - a2 / 48.0
    hx = sh * rx
    hy = sh * ry
    hz = sh * rz
    nw = qw * dw - qx * hx - qy * hy - qz * hz
    nx = qw * hx + qx * dw + qy * hz - qz * hy
    ny = qw * hy + qy * dw + qz * hx - qx * hz
    nz = qw * hz + qz * dw + qx * hy - qy * hx
    s = 1.0 / math.sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
    nw *= s
    nx *= s
    ny *= s
    nz *= s
    # specific force at mid-interval, in the new body axes: f - (r x f)/2
    cx = fx - 0.5 * (ry * fz - rz * fy)
    cy = fy - 0.5 * (rz * fx - rx * fz)
    cz = fz - 0.5 * (rx * fy - ry * fx)
    xx = nx * nx
    yy = ny * ny
    zz = nz * nz
    xy = nx * ny
    xz = nx * nz
    yz = ny * nz
    wx_ = nw * nx
    wy_ = nw * ny
    wz_ = nw * nz
    dvn = ((1.0 - 2.0 * (yy + zz)) * cx + 2.0 * (xy - wz_) * cy + 2.0 * (xz + wy_) * cz) * dt
    dve = (2.0 * (xy + wz_) * cx + (1.0 - 2.0 * (xx + zz)) * cy + 2.0 * (yz - wx_) * cz) * dt
    dvd = (2.0 * (xz - wy_) * cx + 2.0 * (yz + wx_) * cy + (1.0 - 2.0 * (xx + yy)) * cz) * dt
    vn2 = vn + dvn
    ve2 = ve + dve
    vd2 = vd + dvd + g * dt
    hdt = 0.5 * dt
    return (
        nw, nx, ny, nz,
        vn2, ve2, vd2,
        pn + (vn + vn2) * hdt, pe + (ve + ve2) * hdt, pd + (vd + vd2) * hdt,
        dvn, dve, dvd,
    )


def quaternion_to_dcm(qw: float, qx: float, qy: float, qz: float) -> tuple[float, ...]:
    """Row-major body -> NED rotation matrix (9 floats) of a unit quaternion [w, x, y, z]."""
    xx, yy, zz = qx * qx, qy * qy, qz * qz
    xy, xz, yz = qx * qy, qx * qz, qy * qz
    wx, wy, wz = qw * qx, qw * qy, qw * qz
    return (
        1.0 - 2.0 * (yy + zz), 2.0 * (xy - wz), 2.0 * (xz + wy),
        2.0 * (xy + wz), 1.0 - 2.0 * (xx + zz), 2.0 * (yz - wx),
        2.0 * (xz - wy), 2.0 * (yz + wx), 1.0 - 2.0 * (xx + yy),
    )


def _qmul(aw: float, ax: float, ay: float, az: float,
          bw: float, bx: float, by: float, bz: float) -> tuple[float, float, float, float]:
    """Hamilton product a (x) b of quaternions [w, x, y, z]."""
    return (
        aw * bw - ax * bx - ay * by - az * bz,
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by + ay * bw + az * bx - ax * bz,
        aw * bz + az * bw + ax * by - ay * bx,
    )


def _nis3(s: list, r, y0: float, y1: float, y2: float) -> float:
    """y^T (S + diag(r))^-1 y for a 3x3 covariance block ``s`` (nested lists), in floats."""
    a = s[0][0] + r[0]
    b = s[0][1]
    c = s[0][2]
    d = s[1][1] + r[1]
    e = s[1][2]
    f = s[2][2] + r[2]
    # adjugate of the symmetric matrix [[a b c] [b d e] [c e f]]
    A = d * f - e * e
    B = c * e - b * f
    C = b * e - c * d
    D = a * f - c * c
    E = b * c - a * e
    F = a * d - b * b
    det = a * A + b * B + c * C
    if det <= 0.0:
        return math.inf
    q = (A * y0 * y0 + D * y1 * y1 + F * y2 * y2
         + 2.0 * (B * y0 * y1 + C * y0 * y2 + E * y1 * y2))
    return q / det


def _wrap_pi(a: float) -> float:
    """Angle wrapped to [-pi, pi)."""
    return (a + math.pi) % _TWO_PI - math.pi


@dataclass(frozen=True)
class NavSolution:
    """Navigation solution at ``t_s`` (newest IMU time, output predictor).

    Attitude as quaternion [w, x, y, z] (body -> NED) and 3-2-1 Euler angles (phi, theta, psi)
    in rad; NED velocity m/s; NED position m relative to the origin; biases in body axes
    (rad/s, m/s^2); baro datum (baro altitude at the origin's height, m); body rate and
    specific force of the newest IMU sample corrected for the biases. Standard deviations
    (1 sigma) come from the EKF covariance at ``t_ekf_s``: attitude as the NED-frame rotation
    error (north, east, down axis) in rad.
    """

    t_s: float
    t_ekf_s: float
    q_wxyz: tuple[float, float, float, float]
    euler_rad: tuple[float, float, float]
    vel_ned_m_s: tuple[float, float, float]
    pos_ned_m: tuple[float, float, float]
    gyro_bias_rad_s: tuple[float, float, float]
    accel_bias_m_s2: tuple[float, float, float]
    body_rate_rad_s: tuple[float, float, float]
    specific_force_body_m_s2: tuple[float, float, float]
    att_std_rad: tuple[float, float, float]
    vel_std_m_s: tuple[float, float, float]
    pos_std_m: tuple[float, float, float]
    gyro_bias_std_rad_s: tuple[float, float, float]
    accel_bias_std_m_s2: tuple[float, float, float]
    baro_datum_m: float
    baro_datum_std_m: float


class _Sensor:
    """Mutable bookkeeping of one aiding sensor (received/fused/rejected, times)."""

    __slots__ = ("received", "fused", "rejected", "late", "t_rx", "t_processed", "t_ok",
                 "t_ok2", "ratio", "ratio2")

    def __init__(self) -> None:
        self.received = 0
        self.fused = 0
        self.rejected = 0
        self.late = 0
        self.t_rx = -math.inf  # arrival time of the last message (caller's clock)
        self.t_processed = -math.inf  # validity time of the last gated measurement
        self.t_ok = -math.inf  # validity time of the last accepted measurement (group 1)
        self.t_ok2 = -math.inf  # second group (GPS velocity)
        self.ratio = 0.0  # last NIS / gate (group 1)
        self.ratio2 = 0.0

    def counters(self) -> SensorCounters:
        return SensorCounters(self.received, self.fused, self.rejected, self.late)


def _build_phi_index() -> np.ndarray:
    """Flat indices (row-major N_ERR x N_ERR) of the transition-matrix entries set every step,
    in the order :meth:`NavFilter._propagate_cov` produces their values."""
    idx: list[int] = []

    def block(r0: int, c0: int) -> None:
        for i in range(3):
            for j in range(3):
                idx.append((r0 + i) * N_ERR + c0 + j)

    block(ATT, BG)   # -R T
    block(VEL, ATT)  # -[dV]x
    block(VEL, BG)   # [dV]x R T/2
    block(VEL, BA)   # -R T
    block(POS, ATT)  # -[dV]x T/2
    block(POS, BG)   # [dV]x R T^2/6
    block(POS, BA)   # -R T^2/2
    for i in range(3):  # I T
        idx.append((POS + i) * N_ERR + VEL + i)
    return np.array(idx, dtype=np.intp)


_PHI_INDEX = _build_phi_index()


class NavFilter:
    """16-state error-state EKF with a delayed fusion horizon (see the module docstring).

    Call :meth:`predict` for every IMU sample and the ``update_*`` methods as measurements
    arrive, all with the same (simulated) clock in seconds. Measurements are queued and fused
    when the EKF horizon reaches their validity time, inside a later :meth:`predict` (or
    immediately when they are already due). The object does no I/O and reads no clock.
    """

    def __init__(self, config: NavConfig | None = None, backend: str = "auto") -> None:
        """``backend``: ``"c"`` the compiled kernels (strapdown, covariance propagation, the
        baro/mag/GPS updates; ValueError when not built), ``"python"`` the reference
        implementation below, ``"auto"`` (default) the compiled kernels when built and
        ``XCELL_PURE_PYTHON`` is not set. The strapdown is the same doubles either way; the
        covariance products sum in another order than numpy's BLAS (agreement to rounding,
        tests/test_navigation_fast.py)."""
        cfg = config if config is not None else NavConfig()
        self.config = cfg
        backend = choose_backend(backend, _ekf_c, "autopilot.navigation._ekf_c")
        #: the implementation in use, "c" or "python"
        self.backend = backend
        self._k = _ekf_c if backend == "c" else None
        self._strap = _ekf_c.strapdown_step if backend == "c" else strapdown_step
        self._dt_nom = 1.0 / cfg.imu_rate_hz
        self._half_dt = 0.5 * self._dt_nom
        self._g = cfg.gravity_m_s2
        self._delay = cfg.fusion_delay_s
        self._cov_decim = cfg.cov_decimation
        qg = cfg.gyro_noise_rad_s ** 2 * self._dt_nom
        qa = cfg.accel_noise_m_s2 ** 2 * self._dt_nom
        qbg = cfg.gyro_bias_rw_rad_s_sqrt_s ** 2
        qba = cfg.accel_bias_rw_m_s2_sqrt_s ** 2
        # process-noise variance per second on the diagonal of P
        qh0 = cfg.baro_datum_rw_m_sqrt_s ** 2 if cfg.use_baro else 0.0
        self._q_rate = np.array([qg] * 3 + [qa] * 3 + [0.0] * 3 + [qbg] * 3 + [qba] * 3 + [qh0])
        self._P = np.zeros((N_ERR, N_ERR))
        self._Pdiag = self._P.reshape(-1)[:: N_ERR + 1]  # writable strided view
        self._Phi = np.eye(N_ERR)
        self._Phi_flat = self._Phi.reshape(-1)
        self._Phi_T = self._Phi.T
        self._tmp = np.empty((N_ERR, N_ERR))
        self._qT = np.empty(N_ERR)
        self._vn = np.empty(N_ERR)  # P H^T of a scalar update
        self._kn = np.empty(N_ERR)  # its gain
        self._vn_col = self._vn.reshape(N_ERR, 1)
        self._kn_row = self._kn.reshape(1, N_ERR)
        self._gps_pos_r = [cfg.gps_pos_h_std_m ** 2] * 2 + [cfg.gps_pos_v_std_m ** 2]
        inc = cfg.mag_inclination_rad
        dec = cfg.mag_declination_rad
        b = cfg.mag_field_gauss
        m_n, m_e, m_d = (b * math.cos(inc) * math.cos(dec), b * math.cos(inc) * math.sin(dec),
                         b * math.sin(inc))
        h2 = m_n * m_n + m_e * m_e
        if h2 <= 0.0:
            raise ValueError("magnetic field with no horizontal component gives no heading")
        #: heading-update Jacobian on the attitude error, and heading noise variance (rad^2)
        self._mag_h3 = np.array([-m_d * m_n / h2, -m_d * m_e / h2, 1.0])
        self._mag_h3_t = tuple(self._mag_h3.tolist())
        self._mag_r = cfg.mag_std_gauss ** 2 / h2
        #: samples whose horizontal part is below a quarter of the reference are not fused
        self._mag_h2_min = h2 / 16.0
        self._baro_var = cfg.baro_std_m ** 2
        self.reset()

    # ------------------------------------------------------------------ lifecycle
    def reset(self) -> None:
        """Forget everything and start a new static alignment."""
        self._initialised = False
        self._aligned = False
        self._t_imu: float | None = None
        self._t_first_imu: float | None = None
        self._t_ekf = -math.inf
        self._last_gyro = (0.0, 0.0, 0.0)
        self._last_accel = (0.0, 0.0, 0.0)
        # nominal EKF state at the horizon: 13-tuple (q, v, p, last dv) and biases
        self._nav: tuple[float, ...] = (1.0, 0.0, 0.0, 0.0) + (0.0,) * 9
        self._bias: tuple[float, ...] = (0.0,) * 6
        # output predictor (current time) and its running correction
        self._out: tuple[float, ...] = self._nav
        self._acc: tuple[float, ...] = (1.0, 0.0, 0.0, 0.0) + (0.0,) * 6
        self._imu_buf: deque[tuple] = deque()
        # measurement queues, bounded so a stalled IMU stream cannot grow them without limit
        # (the oldest entries are dropped first)
        self._gps_q: deque[tuple] = deque(maxlen=64)
        self._baro_q: deque[tuple] = deque(maxlen=512)
        self._mag_q: deque[tuple] = deque(maxlen=1024)
        self._cov_T = 0.0
        self._cov_dvn = 0.0
        self._cov_dve = 0.0
        self._cov_dvd = 0.0
        self._cov_n = 0
        self._P.fill(0.0)
        self._baro_offset_m = 0.0
        self._t_init = 0.0
        self._last_entry: tuple | None = None
        self._gps = _Sensor()
        self._baro = _Sensor()
        self._mag = _Sensor()
        self._gps_resets = 0
        self._imu_samples = 0
        self._imu_dropped = 0
        self._imu_gaps = 0
        self._align_restarts = 0
        self._align_clear()

    def _align_clear(self) -> None:
        self._al_n = 0
        self._al_t0 = 0.0
        self._al_sum = [0.0] * 12  # gyro, gyro^2, accel, accel^2
        self._al_mag = [0.0, 0.0, 0.0]
        self._al_nmag = 0
        self._al_baro = 0.0
        self._al_nbaro = 0
        self._al_gps = [0.0, 0.0, 0.0]
        self._al_ngps = 0

    # ------------------------------------------------------------------ inputs
    def predict(self, t_s: float, gyro_body_rad_s: Sequence[float],
                accel_body_m_s2: Sequence[float]) -> None:
        """Take one IMU sample at time ``t_s`` (s): body rate rad/s and specific force m/s^2
        (body axes; at rest about (0, 0, -g)). Integrates the output predictor and advances
        the EKF horizon, fusing any measurement that has become due."""
        gx, gy, gz = gyro_body_rad_s
        ax, ay, az = accel_body_m_s2
        if (gx + gy + gz + ax + ay + az) * 0.0 != 0.0:  # NaN or inf somewhere
            self._imu_dropped += 1
            return
        t_last = self._t_imu
        if t_last is None:
            dt = self._dt_nom
            self._t_first_imu = t_s
        else:
            dt = t_s - t_last
            if dt <= 0.0:
                self._imu_dropped += 1
                return
            if dt > self.config.imu_max_dt_s:
                dt = self.config.imu_max_dt_s
                self._imu_gaps += 1
        self._t_imu = t_s
        self._imu_samples += 1
        self._last_gyro = (gx, gy, gz)
        self._last_accel = (ax, ay, az)
        if self._initialised:
            o = self._out
            b = self._bias
            o = self._strap(o[0], o[1], o[2], o[3], o[4], o[5], o[6], o[7], o[8], o[9],
                               gx - b[0], gy - b[1], gz - b[2], ax - b[3], ay - b[4], az - b[5],
                               dt, self._g)
            self._out = o
            self._imu_buf.append((t_s, dt, gx, gy, gz, ax, ay, az, o, self._acc))
        else:
            self._imu_buf.append((t_s, dt, gx, gy, gz, ax, ay, az, None, None))
        t_h = t_s - self._delay + 1e-9
        buf = self._imu_buf
        while buf and buf[0][0] <= t_h:
            self._ekf_step(buf.popleft())

    def update_gps(
        self,
        t_s: float,
        pos_ned_m: Sequence[float],
        vel_ned_m_s: Sequence[float],
        pos_std_m: float | tuple[float, float] | None = None,
        vel_std_m_s: float | None = None,
        latency_s: float | None = None,
    ) -> None:
        """Queue a GPS fix received at ``t_s`` (s) that is valid at ``t_s - latency_s``.

        ``pos_ned_m``: NED position relative to the filter origin (m), ``vel_ned_m_s``: NED
        velocity (m/s). ``pos_std_m``: 1 sigma, one value or (horizontal, vertical); defaults
        and ``latency_s`` default from the config. A fix with a non-finite value is counted
        as received and rejected, and not used.
        """
        cfg = self.config
        if pos_std_m is None:
            r_p = self._gps_pos_r
        elif isinstance(pos_std_m, int | float):
            r_p = [float(pos_std_m) ** 2] * 3
        else:
            sh, sv_ = float(pos_std_m[0]), float(pos_std_m[1])
            r_p = [sh * sh, sh * sh, sv_ * sv_]
        sv = cfg.gps_vel_std_m_s if vel_std_m_s is None else float(vel_std_m_s)
        lat = cfg.gps_latency_s if latency_s is None else latency_s
        self._gps.received += 1
        self._gps.t_rx = t_s
        zp = tuple(float(v) for v in pos_ned_m)
        zv = tuple(float(v) for v in vel_ned_m_s)
        if not all(math.isfinite(v) for v in zp + zv + tuple(r_p) + (sv,)):
            self._gps.rejected += 1
            return
        self._gps_q.append((t_s - lat, zp, zv, r_p, [sv * sv] * 3))
        self._fuse_due_now()

    def update_baro(self, t_s: float, alt_m: float, latency_s: float = 0.0) -> None:
        """Queue a barometric altitude (m, up, any constant datum) received at ``t_s``, valid
        ``latency_s`` earlier. Ignored when the config does not use the baro."""
        if not self.config.use_baro:
            return
        self._baro.received += 1
        self._baro.t_rx = t_s
        if not math.isfinite(alt_m):
            self._baro.rejected += 1
            return
        self._baro_q.append((t_s - latency_s, float(alt_m)))
        self._fuse_due_now()

    def update_mag(self, t_s: float, mag_body_gauss: Sequence[float],
                   latency_s: float = 0.0) -> None:
        """Queue a magnetometer sample (body axes, gauss) received at ``t_s``, valid
        ``latency_s`` earlier. Ignored when the config does not use the magnetometer."""
        if not self.config.use_mag:
            return
        mx, my, mz = mag_body_gauss
        self._mag.received += 1
        self._mag.t_rx = t_s
        if (mx + my + mz) * 0.0 != 0.0:
            self._mag.rejected += 1
            return
        self._mag_q.append((t_s - latency_s, float(mx), float(my), float(mz)))
        self._fuse_due_now()

    # ------------------------------------------------------------------ EKF at the horizon
    def _ekf_step(self, e: tuple) -> None:
        """Advance the EKF over one queued IMU sample, then fuse what has become due."""
        if not self._initialised:
            self._align_step(e)
            return
        n = self._nav
        b = self._bias
        dt = e[1]
        n = self._strap(n[0], n[1], n[2], n[3], n[4], n[5], n[6], n[7], n[8], n[9],
                           e[2] - b[0], e[3] - b[1], e[4] - b[2],
                           e[5] - b[3], e[6] - b[4], e[7] - b[5], dt, self._g)
        self._nav = n
        self._cov_T += dt
        self._cov_dvn += n[10]
        self._cov_dve += n[11]
        self._cov_dvd += n[12]
        self._cov_n += 1
        cov_step = self._cov_n >= self._cov_decim
        if cov_step:
            self._propagate_cov()
        self._t_ekf = e[0]
        self._last_entry = e
        if self._fuse_due():
            # the output predictor and the EKF only part ways when a fusion moves the EKF
            self._correct_output(e)
            if not self._aligned:
                self._check_aligned()
        elif cov_step and not self._aligned:
            self._check_aligned()

    def _fuse_due_now(self) -> None:
        """Fuse a just-queued measurement that is already due (zero horizon, or late)."""
        if self._fuse_due() and self._last_entry is not None:
            self._correct_output(self._last_entry)

    def _fuse_due(self) -> bool:
        """Fuse every queued measurement whose validity time the EKF has reached."""
        if not self._initialised:
            return False
        lim = self._t_ekf + self._half_dt
        fused = False
        gq = self._gps_q
        while gq and gq[0][0] <= lim:
            self._fuse_gps(gq.popleft())
            fused = True
        bq = self._baro_q
        while bq and bq[0][0] <= lim:
            self._fuse_baro(bq.popleft())
            fused = True
        mq = self._mag_q
        while mq and mq[0][0] <= lim:
            self._fuse_mag(mq.popleft())
            fused = True
        return fused

    def _propagate_cov(self) -> None:
        """P <- Phi P Phi^T + Q over the accumulated interval."""
        T = self._cov_T
        if T <= 0.0:
            return
        a1 = self._cov_dvn
        a2 = self._cov_dve
        a3 = self._cov_dvd
        self._cov_T = 0.0
        self._cov_dvn = 0.0
        self._cov_dve = 0.0
        self._cov_dvd = 0.0
        self._cov_n = 0
        n = self._nav
        if self._k is not None:
            self._k.propagate_cov(self._P, self._q_rate, n[0], n[1], n[2], n[3], T, a1, a2, a3)
            return
        r00, r01, r02, r10, r11, r12, r20, r21, r22 = quaternion_to_dcm(n[0], n[1], n[2], n[3])
        # S R with S = [dV]x = [[0,-a3,a2],[a3,0,-a1],[-a2,a1,0]]
        s00 = -a3 * r10 + a2 * r20
        s01 = -a3 * r11 + a2 * r21
        s02 = -a3 * r12 + a2 * r22
        s10 = a3 * r00 - a1 * r20
        s11 = a3 * r01 - a1 * r21
        s12 = a3 * r02 - a1 * r22
        s20 = -a2 * r00 + a1 * r10
        s21 = -a2 * r01 + a1 * r11
        s22 = -a2 * r02 + a1 * r12
        mT = -T
        h = 0.5 * T
        c3 = T * T / 6.0
        mh2 = -0.5 * T * T
        rm = (r00 * mT, r01 * mT, r02 * mT, r10 * mT, r11 * mT, r12 * mT,
              r20 * mT, r21 * mT, r22 * mT)
        vals = rm + (
            # vel <- att : -[dV]x
            0.0, a3, -a2, -a3, 0.0, a1, a2, -a1, 0.0,
            # vel <- bg : [dV]x R T/2
            s00 * h, s01 * h, s02 * h, s10 * h, s11 * h, s12 * h, s20 * h, s21 * h, s22 * h,
        ) + rm + (
            # vel <- ba : -R T (rm above); pos <- att : -[dV]x T/2
            0.0, a3 * h, -a2 * h, -a3 * h, 0.0, a1 * h, a2 * h, -a1 * h, 0.0,
            # pos <- bg : [dV]x R T^2/6
            s00 * c3, s01 * c3, s02 * c3, s10 * c3, s11 * c3, s12 * c3, s20 * c3, s21 * c3,
            s22 * c3,
            # pos <- ba : -R T^2/2
            r00 * mh2, r01 * mh2, r02 * mh2, r10 * mh2, r11 * mh2, r12 * mh2,
            r20 * mh2, r21 * mh2, r22 * mh2,
            # pos <- vel : I T
            T, T, T,
        )
        self._Phi_flat[_PHI_INDEX] = vals
        P = self._P
        tmp = self._tmp
        np.dot(self._Phi, P, out=tmp)
        np.dot(tmp, self._Phi_T, out=P)
        np.multiply(self._q_rate, T, out=self._qT)
        self._Pdiag += self._qT
        # keep P symmetric
        np.add(P, P.T, out=tmp)
        np.multiply(tmp, 0.5, out=P)

    def _flush_cov(self) -> None:
        if self._cov_n:
            self._propagate_cov()

    def _scalar_update(self, pht: np.ndarray, s: float, y: float) -> None:
        """Kalman update for one scalar measurement with P H^T = ``pht``, innovation
        variance ``s`` and innovation ``y``."""
        if self._k is not None:
            self._inject(self._k.scalar_update(self._P, pht, s, y))
            return
        k = self._kn
        np.multiply(pht, 1.0 / s, out=k)
        tmp = self._tmp
        np.multiply(self._vn_col, self._kn_row, out=tmp)  # (P H^T)(P H^T)^T / s
        np.subtract(self._P, tmp, out=self._P)
        self._inject([v * y for v in k.tolist()])

    def _inject(self, d) -> None:
        """Add an error-state correction (N_ERR floats) to the nominal EKF state."""
        n = self._nav
        hx = 0.5 * d[0]
        hy = 0.5 * d[1]
        hz = 0.5 * d[2]
        qw, qx, qy, qz = n[0], n[1], n[2], n[3]
        nw = qw - hx * qx - hy * qy - hz * qz
        nx = qx + qw * hx + hy * qz - hz * qy
        ny = qy + qw * hy + hz * qx - hx * qz
        nz = qz + qw * hz + hx * qy - hy * qx
        s = 1.0 / math.sqrt(nw * nw + nx * nx + ny * ny + nz * nz)
        self._nav = (nw * s, nx * s, ny * s, nz * s,
                     n[4] + d[3], n[5] + d[4], n[6] + d[5],
                     n[7] + d[6], n[8] + d[7], n[9] + d[8],
                     n[10], n[11], n[12])
        b = self._bias
        self._bias = (b[0] + d[9], b[1] + d[10], b[2] + d[11],
                      b[3] + d[12], b[4] + d[13], b[5] + d[14])
        self._baro_offset_m += d[15]

    # ------------------------------------------------------------------ measurements
    def _fuse_gps(self, item: tuple) -> None:
        t_meas, zp, zv, r_p, r_v = item
        g = self._gps
        if t_meas < self._t_ekf - self._half_dt:
            g.late += 1
        self._flush_cov()
        cfg = self.config
        n = self._nav
        P = self._P
        y = [zv[0] - n[4], zv[1] - n[5], zv[2] - n[6], zp[0] - n[7], zp[1] - n[8], zp[2] - n[9]]
        nis_v = _nis3(P[VEL:VEL + 3, VEL:VEL + 3].tolist(), r_v, y[0], y[1], y[2])
        nis_p = _nis3(P[POS:POS + 3, POS:POS + 3].tolist(), r_p, y[3], y[4], y[5])
        g.ratio = nis_p / cfg.gps_pos_gate_chi2
        g.ratio2 = nis_v / cfg.gps_vel_gate_chi2
        ok_p = g.ratio <= 1.0
        ok_v = g.ratio2 <= 1.0
        g.t_processed = t_meas
        if not (ok_p and ok_v):
            g.rejected += 1
        if ok_p:
            g.t_ok = t_meas
        if ok_v:
            g.t_ok2 = t_meas
        if not ok_p and t_meas - max(g.t_ok, self._t_init) >= cfg.gps_reset_after_s:
            self._reset_to_gps(zp, zv, r_p, r_v)
            g.t_ok = g.t_ok2 = t_meas
            return
        if ok_v and ok_p:
            self._block_update(VEL, y, list(r_v) + list(r_p))
        elif ok_v:
            self._block_update(VEL, y[:3], r_v)
        elif ok_p:
            self._block_update(POS, y[3:], r_p)
        else:
            return
        g.fused += 1

    def _block_update(self, i0: int, y: list[float], r) -> None:
        """Kalman update for a measurement of the contiguous error states i0..i0+m-1 (H is a
        selection), innovation ``y`` and diagonal noise variances ``r``."""
        if self._k is not None:
            self._inject(self._k.block_update(self._P, i0, y, r))
            return
        m = len(y)
        P = self._P
        rows = P[i0:i0 + m, :]  # = H P
        s = rows[:, i0:i0 + m].copy()
        s.reshape(-1)[:: m + 1] += r
        k_t = np.linalg.solve(s, rows)  # = K^T (S symmetric)
        dx = np.dot(y, k_t)
        np.dot(k_t.T, rows, out=self._tmp)
        np.subtract(P, self._tmp, out=P)
        self._inject(dx.tolist())

    def _reset_to_gps(self, zp, zv, r_p, r_v) -> None:
        """Position and velocity jump to the GPS fix after a long run of rejections."""
        n = self._nav
        self._nav = n[:4] + tuple(zv) + tuple(zp) + n[10:]
        P = self._P
        for i0 in (VEL, POS):
            P[i0:i0 + 3, :] = 0.0
            P[:, i0:i0 + 3] = 0.0
        for i in range(3):
            P[VEL + i, VEL + i] = r_v[i]
            P[POS + i, POS + i] = r_p[i]
        self._gps_resets += 1

    def _fuse_baro(self, item: tuple) -> None:
        t_meas, alt = item
        bs = self._baro
        if t_meas < self._t_ekf - self._half_dt:
            bs.late += 1
        y = (alt - self._baro_offset_m) + self._nav[9]
        if self._k is not None:
            bs.ratio, d = self._k.baro_update(self._P, y, self._baro_var, self.config.baro_gate_chi2)
            bs.t_processed = t_meas
            if d is None:
                bs.rejected += 1
                return
            bs.t_ok = t_meas
            self._inject(d)
            bs.fused += 1
            return
        P = self._P
        # y = -dpd + dh0: H has -1 at pd and +1 at the datum
        s = float(P[POS + 2, POS + 2] - 2.0 * P[POS + 2, BARO] + P[BARO, BARO]) + self._baro_var
        bs.ratio = y * y / s / self.config.baro_gate_chi2
        bs.t_processed = t_meas
        if bs.ratio > 1.0:
            bs.rejected += 1
            return
        bs.t_ok = t_meas
        pht = self._vn
        np.subtract(P[:, BARO], P[:, POS + 2], out=pht)
        self._scalar_update(pht, s, y)
        bs.fused += 1

    def _fuse_mag(self, item: tuple) -> None:
        t_meas, mx, my, mz = item
        ms = self._mag
        if t_meas < self._t_ekf - self._half_dt:
            ms.late += 1
        n = self._nav
        r = quaternion_to_dcm(n[0], n[1], n[2], n[3])
        m_n = r[0] * mx + r[1] * my + r[2] * mz
        m_e = r[3] * mx + r[4] * my + r[5] * mz
        h2 = m_n * m_n + m_e * m_e
        if h2 < self._mag_h2_min:  # field (nearly) vertical or sensor dead: no heading information
            return
        y = _wrap_pi(self.config.mag_declination_rad - math.atan2(m_e, m_n))
        if self._k is not None:
            h = self._mag_h3_t
            ms.ratio, d = self._k.mag_update(self._P, h[0], h[1], h[2], y, self._mag_r,
                                             self.config.mag_gate_chi2)
            ms.t_processed = t_meas
            if d is None:
                ms.rejected += 1
                return
            ms.t_ok = t_meas
            self._inject(d)
            ms.fused += 1
            return
        # Jacobian and noise from the reference field, not from the noisy sample: a gain
        # built from the same noise as the innovation would bias the tilt
        P = self._P
        pht = self._vn
        np.dot(P[:, ATT:ATT + 3], self._mag_h3, out=pht)
        s = float(self._mag_h3 @ pht[ATT:ATT + 3]) + self._mag_r
        ms.ratio = y * y / s / self.config.mag_gate_chi2
        ms.t_processed = t_meas
        if ms.ratio > 1.0:
            ms.rejected += 1
            return
        ms.t_ok = t_meas
        self._scalar_update(pht, s, y)
        ms.fused += 1

    # ------------------------------------------------------------------ output predictor
    def _correct_output(self, e: tuple) -> None:
        """Move the output predictor (and its history) onto the EKF at the sample ``e``."""
        o_then = e[8]
        a_then = e[9]
        a = self._acc
        if a_then is a:
            ew, ex, ey, ez = o_then[0], o_then[1], o_then[2], o_then[3]
            evn, eve, evd = o_then[4], o_then[5], o_then[6]
            epn, epe, epd = o_then[7], o_then[8], o_then[9]
        else:
            # history entry as corrected since it was stored: (A_now A_then^-1) q_then
            dw, dx, dy, dz = _qmul(a[0], a[1], a[2], a[3],
                                   a_then[0], -a_then[1], -a_then[2], -a_then[3])
            ew, ex, ey, ez = _qmul(dw, dx, dy, dz, o_then[0], o_then[1], o_then[2], o_then[3])
            evn = o_then[4] + a[4] - a_then[4]
            eve = o_then[5] + a[5] - a_then[5]
            evd = o_then[6] + a[6] - a_then[6]
            epn = o_then[7] + a[7] - a_then[7]
            epe = o_then[8] + a[8] - a_then[8]
            epd = o_then[9] + a[9] - a_then[9]
        n = self._nav
        # rotation (NED frame) taking the output attitude onto the EKF attitude
        cw, cx, cy, cz = _qmul(n[0], n[1], n[2], n[3], ew, -ex, -ey, -ez)
        cvn = n[4] - evn
        cve = n[5] - eve
        cvd = n[6] - evd
        cpn = n[7] - epn
        cpe = n[8] - epe
        cpd = n[9] - epd
        o = self._out
        qw, qx, qy, qz = _qmul(cw, cx, cy, cz, o[0], o[1], o[2], o[3])
        s = 1.0 / math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        self._out = (qw * s, qx * s, qy * s, qz * s,
                     o[4] + cvn, o[5] + cve, o[6] + cvd,
                     o[7] + cpn, o[8] + cpe, o[9] + cpd,
                     o[10], o[11], o[12])
        aw, ax, ay, az = _qmul(cw, cx, cy, cz, a[0], a[1], a[2], a[3])
        s = 1.0 / math.sqrt(aw * aw + ax * ax + ay * ay + az * az)
        self._acc = (aw * s, ax * s, ay * s, az * s,
                     a[4] + cvn, a[5] + cve, a[6] + cvd,
                     a[7] + cpn, a[8] + cpe, a[9] + cpd)

    # ------------------------------------------------------------------ alignment
    def _align_step(self, e: tuple) -> None:
        t = e[0]
        cfg = self.config
        if self._al_n == 0:
            self._al_t0 = t
        self._al_n += 1
        s = self._al_sum
        for i in range(3):
            gi = e[2 + i]
            fi = e[5 + i]
            s[i] += gi
            s[3 + i] += gi * gi
            s[6 + i] += fi
            s[9 + i] += fi * fi
        lim = t + self._half_dt
        gq = self._gps_q
        while gq and gq[0][0] <= lim:
            _, zp, _, _, _ = gq.popleft()
            for i in range(3):
                self._al_gps[i] += zp[i]
            self._al_ngps += 1
        bq = self._baro_q
        while bq and bq[0][0] <= lim:
            self._al_baro += bq.popleft()[1]
            self._al_nbaro += 1
        mq = self._mag_q
        while mq and mq[0][0] <= lim:
            m = mq.popleft()
            for i in range(3):
                self._al_mag[i] += m[1 + i]
            self._al_nmag += 1
        if t - self._al_t0 < cfg.align_time_s - 1e-9:
            return
        if (self._al_ngps < cfg.align_min_gps_fixes
                or (cfg.use_mag and self._al_nmag < 1)
                or (cfg.use_baro and self._al_nbaro < 1)):
            return
        nn = self._al_n
        var_g = max(s[3 + i] / nn - (s[i] / nn) ** 2 for i in range(3))
        var_f = max(s[9 + i] / nn - (s[6 + i] / nn) ** 2 for i in range(3))
        if var_g > cfg.align_max_gyro_std_rad_s ** 2 or var_f > cfg.align_max_accel_std_m_s2 ** 2:
            self._align_restarts += 1
            self._align_clear()
            return
        self._initialise(e)

    def _initialise(self, e0: tuple) -> None:
        cfg = self.config
        t = e0[0]
        nn = self._al_n
        s = self._al_sum
        fx, fy, fz = s[6] / nn, s[7] / nn, s[8] / nn
        fnorm = math.sqrt(fx * fx + fy * fy + fz * fz)
        phi = math.atan2(-fy, -fz)
        theta = math.atan2(fx, math.hypot(fy, fz))
        if cfg.use_mag:
            nm = self._al_nmag
            mb = [v / nm for v in self._al_mag]
            q0 = euler_to_quaternion(phi, theta, 0.0)
            r = quaternion_to_dcm(*q0)
            m0n = r[0] * mb[0] + r[1] * mb[1] + r[2] * mb[2]
            m0e = r[3] * mb[0] + r[4] * mb[1] + r[5] * mb[2]
            psi = _wrap_pi(cfg.mag_declination_rad - math.atan2(m0e, m0n))
        else:
            nm = 0
            psi = 0.0
        q = euler_to_quaternion(phi, theta, psi)
        ng = self._al_ngps
        p0 = [v / ng for v in self._al_gps]
        baro_height = cfg.use_baro and cfg.height_source == "baro" and self._al_nbaro > 0
        if baro_height:
            p0[2] = -self._al_baro / self._al_nbaro
            self._baro_offset_m = 0.0
        elif cfg.use_baro:
            self._baro_offset_m = self._al_baro / self._al_nbaro + p0[2]
        bg = [s[i] / nn for i in range(3)] if cfg.gyro_bias_from_rest else [0.0, 0.0, 0.0]
        # accelerometer bias along gravity from the specific-force magnitude
        u = (-fx / fnorm, -fy / fnorm, -fz / fnorm)  # body 'down'
        beta = self._g - fnorm  # bias component along u
        ba = [beta * u[i] for i in range(3)]
        self._nav = tuple(q) + (0.0, 0.0, 0.0) + tuple(p0) + (0.0, 0.0, 0.0)
        self._bias = tuple(bg) + tuple(ba)
        self._init_covariance(q, u, nn, nm, ng, self._al_nbaro)
        self._initialised = True
        self._t_init = t
        self._t_ekf = t
        self._cov_T = self._cov_dvn = self._cov_dve = self._cov_dvd = 0.0
        self._cov_n = 0
        # output predictor: carry the EKF state over the samples still queued
        out = self._nav
        acc = self._acc = (1.0, 0.0, 0.0, 0.0) + (0.0,) * 6
        b = self._bias
        rebuilt: list[tuple] = []
        for e in self._imu_buf:
            out = self._strap(out[0], out[1], out[2], out[3], out[4], out[5], out[6],
                                 out[7], out[8], out[9], e[2] - b[0], e[3] - b[1],
                                 e[4] - b[2], e[5] - b[3], e[6] - b[4], e[7] - b[5],
                                 e[1], self._g)
            rebuilt.append(e[:8] + (out, acc))
        # same deque object: predict() may be iterating over it
        self._imu_buf.clear()
        self._imu_buf.extend(rebuilt)
        self._out = out
        self._last_entry = e0[:8] + (self._nav, acc)
        self._fuse_due_now()

    def initialise_in_flight(self, t_s: float, q_wxyz: Sequence[float], vel_ned_m_s: Sequence[float],
                             pos_ned_m: Sequence[float], gyro_bias_rad_s: Sequence[float],
                             accel_bias_m_s2: Sequence[float], baro_datum_m: float,
                             std: dict[str, float]) -> None:
        """Start the filter at ``t_s`` (s) from a state found in flight instead of the static
        alignment (an autopilot restarted in the air, :mod:`autopilot.warmstart`): attitude
        (body -> NED quaternion), NED velocity (m/s) and position (m), biases (body) and baro
        datum (m). ``std``: 1-sigma of ``tilt``, ``heading`` (rad), ``vel`` (m/s), ``pos_h``,
        ``pos_v`` (m), ``gyro_bias`` (rad/s), ``accel_bias`` (m/s^2), ``baro`` (m); the
        covariance is diagonal. Feed the IMU samples after ``t_s`` with :meth:`predict` as
        usual. ``aligned`` is set at once when these figures are within the aligned bounds."""
        self.reset()
        q = tuple(float(v) for v in q_wxyz)
        self._nav = q + tuple(float(v) for v in vel_ned_m_s) + tuple(float(v) for v in pos_ned_m) + (0.0, 0.0, 0.0)
        self._bias = tuple(float(v) for v in gyro_bias_rad_s) + tuple(float(v) for v in accel_bias_m_s2)
        self._baro_offset_m = float(baro_datum_m)
        d = self._Pdiag
        d[ATT:ATT + 2] = std["tilt"] ** 2
        d[ATT + 2] = std["heading"] ** 2
        d[VEL:VEL + 3] = std["vel"] ** 2
        d[POS:POS + 2] = std["pos_h"] ** 2
        d[POS + 2] = std["pos_v"] ** 2
        d[BG:BG + 3] = std["gyro_bias"] ** 2
        d[BA:BA + 3] = std["accel_bias"] ** 2
        d[BARO] = std["baro"] ** 2
        self._initialised = True
        self._t_init = self._t_ekf = float(t_s)
        self._t_imu = self._t_first_imu = float(t_s)
        self._out = self._nav
        acc = self._acc = (1.0, 0.0, 0.0, 0.0) + (0.0,) * 6
        self._last_entry = (float(t_s), self._dt_nom, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, self._nav, acc)
        cfg = self.config
        self._aligned = (std["tilt"] <= cfg.aligned_max_tilt_std_rad
                         and std["heading"] <= cfg.aligned_max_heading_std_rad
                         and std["vel"] <= cfg.aligned_max_vel_std_m_s
                         and max(std["pos_h"], std["pos_v"]) <= cfg.aligned_max_pos_std_m)

    def _init_covariance(self, q, u, n_imu: int, n_mag: int, n_gps: int, n_baro: int) -> None:
        """Initial P with the tilt/heading errors tied to the horizontal accel bias."""
        cfg = self.config
        g = self._g
        P = self._P
        P.fill(0.0)
        r = np.array(quaternion_to_dcm(*q)).reshape(3, 3)
        uu = np.outer(u, u)
        sb = cfg.accel_bias_init_std_m_s2
        s_along = max(cfg.accel_noise_m_s2 / math.sqrt(n_imu), 0.02)
        p_bb = sb * sb * (np.eye(3) - uu) + s_along * s_along * uu
        # tilt error from bias: dtheta_n = (R b)_e / g, dtheta_e = -(R b)_n / g
        m = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]]) @ r / g
        # heading error coupled to tilt through the dip (the mag heading was zeroed)
        if cfg.use_mag:
            inc = cfg.mag_inclination_rad
            dec = cfg.mag_declination_rad
            mn, me, md = math.cos(inc) * math.cos(dec), math.cos(inc) * math.sin(dec), math.sin(inc)
            h2 = mn * mn + me * me
            c = np.array([md * mn / h2, md * me / h2])
            hor = cfg.mag_field_gauss * math.sqrt(h2)
            s_head = max(cfg.mag_std_gauss / (hor * math.sqrt(max(n_mag, 1))), 2e-3)
        else:
            c = np.zeros(2)
            s_head = math.pi
        s_tilt = max(cfg.accel_noise_m_s2 / (g * math.sqrt(n_imu)), 1e-3)
        # dtheta = L [b; n_tilt(2); n_head]
        lmap = np.zeros((3, 6))
        lmap[0:2, 0:3] = m
        lmap[0:2, 3:5] = np.eye(2)
        lmap[2, :] = c @ lmap[0:2, :]
        lmap[2, 5] = 1.0
        cov_src = np.zeros((6, 6))
        cov_src[0:3, 0:3] = p_bb
        cov_src[3, 3] = cov_src[4, 4] = s_tilt * s_tilt
        cov_src[5, 5] = s_head * s_head
        P[ATT:ATT + 3, ATT:ATT + 3] = lmap @ cov_src @ lmap.T
        cross = lmap[:, 0:3] @ p_bb
        P[ATT:ATT + 3, BA:BA + 3] = cross
        P[BA:BA + 3, ATT:ATT + 3] = cross.T
        P[BA:BA + 3, BA:BA + 3] = p_bb
        sv = cfg.gps_vel_std_m_s
        for i in range(3):
            P[VEL + i, VEL + i] = sv * sv
        for i, v in enumerate(self._gps_pos_r):
            P[POS + i, POS + i] = v / n_gps
        if cfg.use_baro and cfg.height_source == "baro" and n_baro > 0:
            # height from the mean baro, datum zero: both as certain as the baro mean
            var_pd = self._baro_var / n_baro
            P[POS + 2, POS + 2] = var_pd
            P[BARO, BARO] = var_pd
            P[BARO, POS + 2] = P[POS + 2, BARO] = -var_pd
        elif cfg.use_baro:
            # datum = mean baro + initial pd: its error is the pd error minus the baro mean noise
            var_pd = self._gps_pos_r[2] / n_gps
            P[BARO, BARO] = var_pd + self._baro_var / max(n_baro, 1)
            P[BARO, POS + 2] = P[POS + 2, BARO] = var_pd
        if cfg.gyro_bias_from_rest:
            sg = cfg.gyro_bias_rest_std_rad_s
        else:
            sg = cfg.gyro_bias_init_std_rad_s
        for i in range(3):
            P[BG + i, BG + i] = sg * sg

    def _check_aligned(self) -> None:
        cfg = self.config
        d = self._Pdiag
        if self._gps.fused < cfg.aligned_min_gps_fused:
            return
        if max(d[0], d[1]) > cfg.aligned_max_tilt_std_rad ** 2:
            return
        if d[2] > cfg.aligned_max_heading_std_rad ** 2:
            return
        if max(d[3], d[4], d[5]) > cfg.aligned_max_vel_std_m_s ** 2:
            return
        if max(d[6], d[7], d[8]) > cfg.aligned_max_pos_std_m ** 2:
            return
        self._aligned = True

    # ------------------------------------------------------------------ outputs
    @property
    def initialised(self) -> bool:
        """True once the static alignment has set the initial state."""
        return self._initialised

    @property
    def aligned(self) -> bool:
        """True once the covariance has converged below the configured bounds (latched)."""
        return self._aligned

    @property
    def q_wxyz(self) -> tuple[float, float, float, float]:
        """Current attitude quaternion [w, x, y, z], body -> NED."""
        o = self._out
        return (o[0], o[1], o[2], o[3])

    @property
    def vel_ned_m_s(self) -> tuple[float, float, float]:
        """Current NED velocity, m/s."""
        o = self._out
        return (o[4], o[5], o[6])

    @property
    def pos_ned_m(self) -> tuple[float, float, float]:
        """Current NED position relative to the origin, m."""
        o = self._out
        return (o[7], o[8], o[9])

    @property
    def body_rate_rad_s(self) -> tuple[float, float, float]:
        """Newest gyro sample minus the estimated bias, body axes, rad/s."""
        g = self._last_gyro
        b = self._bias
        return (g[0] - b[0], g[1] - b[1], g[2] - b[2])

    @property
    def baro_offset_m(self) -> float:
        """Baro datum: baro altitude that corresponds to the origin's height, m."""
        return self._baro_offset_m

    def covariance(self) -> np.ndarray:
        """Copy of the N_ERR x N_ERR error-state covariance at the EKF time (layout: ATT, VEL,
        POS, BG, BA, BARO; attitude in rad about NED axes)."""
        return self._P.copy()

    def solution(self) -> NavSolution:
        """Full navigation solution at the newest IMU time (see :class:`NavSolution`)."""
        o = self._out
        b = self._bias
        g = self._last_gyro
        f = self._last_accel
        d = [math.sqrt(max(v, 0.0)) for v in self._Pdiag.tolist()]
        q = (o[0], o[1], o[2], o[3])
        return NavSolution(
            t_s=self._t_imu if self._t_imu is not None else 0.0,
            t_ekf_s=self._t_ekf,
            q_wxyz=q,
            euler_rad=quaternion_to_euler(q),
            vel_ned_m_s=(o[4], o[5], o[6]),
            pos_ned_m=(o[7], o[8], o[9]),
            gyro_bias_rad_s=(b[0], b[1], b[2]),
            accel_bias_m_s2=(b[3], b[4], b[5]),
            body_rate_rad_s=(g[0] - b[0], g[1] - b[1], g[2] - b[2]),
            specific_force_body_m_s2=(f[0] - b[3], f[1] - b[4], f[2] - b[5]),
            att_std_rad=(d[0], d[1], d[2]),
            vel_std_m_s=(d[3], d[4], d[5]),
            pos_std_m=(d[6], d[7], d[8]),
            gyro_bias_std_rad_s=(d[9], d[10], d[11]),
            accel_bias_std_m_s2=(d[12], d[13], d[14]),
            baro_datum_m=self._baro_offset_m,
            baro_datum_std_m=d[15],
        )

    def status(self, t_s: float | None = None) -> NavStatus:
        """Health at ``t_s`` (s; default: the newest IMU time). Timeouts compare ``t_s`` with
        the arrival time of each sensor's last message (or with the first IMU sample when
        none arrived yet)."""
        cfg = self.config
        now = t_s if t_s is not None else (self._t_imu if self._t_imu is not None else 0.0)
        t0 = self._t_first_imu if self._t_first_imu is not None else now
        reasons: list[str] = []
        if not self._aligned:
            reasons.append("not_aligned")

        def check(name: str, sens: _Sensor, used: bool, timeout: float, rej_timeout: float,
                  second: bool = False) -> bool:
            if not used:
                return False
            ok = True
            if now - max(sens.t_rx, t0) > timeout:
                reasons.append(name + "_timeout")
                ok = False
            if self._initialised and sens.t_processed > -math.inf:
                t_ok = min(sens.t_ok, sens.t_ok2) if second else sens.t_ok
                if sens.t_processed - max(t_ok, self._t_init) >= rej_timeout:
                    reasons.append(name + "_rejected")
                    ok = False
            if sens.t_rx == -math.inf:
                ok = False
            return ok

        gps_ok = check("gps", self._gps, True, cfg.gps_timeout_s, cfg.gps_reject_timeout_s, True)
        baro_ok = check("baro", self._baro, cfg.use_baro, cfg.baro_timeout_s,
                        cfg.baro_reject_timeout_s)
        mag_ok = check("mag", self._mag, cfg.use_mag, cfg.mag_timeout_s,
                       cfg.mag_reject_timeout_s)
        d = [math.sqrt(max(v, 0.0)) for v in self._Pdiag.tolist()]
        tilt = max(d[0], d[1])
        vel = max(d[3], d[4], d[5])
        pos_h = max(d[6], d[7])
        if self._initialised and (max(tilt, d[2]) > cfg.max_att_std_rad
                                  or vel > cfg.max_vel_std_m_s
                                  or max(pos_h, d[8]) > cfg.max_pos_std_m):
            reasons.append("covariance_large")
        if cfg.use_baro:
            pos_vert_ratio = self._baro.ratio
        else:
            pos_vert_ratio = self._gps.ratio
        return NavStatus(
            t_s=now,
            initialised=self._initialised,
            aligned=self._aligned,
            healthy=self._aligned and not reasons,
            reasons=tuple(reasons),
            gps_ok=gps_ok,
            baro_ok=baro_ok,
            mag_ok=mag_ok or not cfg.use_mag,
            vel_test_ratio=self._gps.ratio2,
            pos_horiz_test_ratio=self._gps.ratio,
            pos_vert_test_ratio=pos_vert_ratio,
            mag_test_ratio=self._mag.ratio,
            tilt_std_rad=tilt,
            heading_std_rad=d[2],
            vel_std_m_s=vel,
            pos_horiz_std_m=pos_h,
            pos_vert_std_m=d[8],
            gps=self._gps.counters(),
            baro=self._baro.counters(),
            mag=self._mag.counters(),
            gps_resets=self._gps_resets,
            imu_samples=self._imu_samples,
            imu_dropped=self._imu_dropped,
            imu_gaps=self._imu_gaps,
            align_restarts=self._align_restarts,
        )
