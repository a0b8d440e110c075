"""Warm start after an autopilot crash in flight: the in-flight record, the decision to resume,
and the navigation alignment in motion (pure functions and small classes, no I/O, no clock).

An autopilot that dies in the air (kill -9, an exception) is restarted by ``xcell-vehicle``.
Like ArduPilot after a watchdog reset, the new process must not start over as a disarmed
vehicle on the ground: it restores the armed state and holds where it is (LOITER). What it
knows comes from two places:

* the **in-flight record** (:class:`InFlightRecord`), written by the running autopilot at a
  low rate (2 Hz of sim time) while armed: sim time, armed/flying, mode, the navigation origin,
  home, the filter's own bias and baro-datum estimates, the controller's integrators and a
  low-passed copy of the controls (the trim). Nothing in it comes from the simulator's truth;
* the **sensors** after the restart: the barometric height above home must say airborne
  (:func:`resume_decision`), and the accelerometer says whether the rotor carries the weight.

The navigation filter is then initialised **in motion** (:class:`MotionAlignment`), never from
truth and never with the static alignment (which assumes rest: in accelerated flight the mean
specific force is not gravity). Over a short window between two GPS fixes (validity times
``tau_a`` < ``tau_b``, 0.5 s apart by default):

* the gyro (minus the recorded bias) integrates the relative rotation ``C_k`` of every body
  frame into the body frame at ``tau_a``;
* the mean specific force in that frame, ``mean(C_k f_k)``, must equal the mean NED specific
  force over the window, ``(v_b - v_a) / (tau_b - tau_a) - g`` (GPS velocity difference: the
  exact mean acceleration, no constant-acceleration assumption), and the mean magnetometer
  vector ``mean(C_k m_k)`` the reference field (declination, dip) of the filter's config;
* TRIAD on those two vector pairs (specific force primary) gives the attitude at ``tau_a``,
  carried to ``tau_b`` through ``C``; velocity at ``tau_b`` is the GPS velocity, horizontal
  position the GPS position, height the barometer with the recorded datum.

The tilt error is about ``sqrt(2) sigma_v / (g (tau_b - tau_a))``: 1.6 deg for 0.1 m/s GPS
velocity noise over 0.5 s; the filter then refines it from the GPS as in any flight. While the
window fills (about 0.6 to 0.85 s of sim time) the autopilot sends the recorded trim controls
with the rotor at its governor setpoint; in lockstep the SITL held sim time while no autopilot
answered, so the helicopter flies those last fractions of a second on the trim.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

RECORD_VERSION = 1
#: a record older than this (s of sim time) is not trusted (free-run: the helicopter has flown
#: on for that long without an autopilot)
RECORD_MAX_AGE_S = 10.0
#: airborne: barometric height above home at least this (m)
AIRBORNE_MIN_HEIGHT_M = 1.0
#: the rotor carries the weight when the mean specific force is within this band of g
LIFT_BAND_G = (0.6, 1.4)


@dataclass(frozen=True)
class InFlightRecord:
    """What the running autopilot persists while armed (see the module docstring).

    ``t_s``: sim time of the record (s); ``origin``: navigation origin (lat deg, lon deg,
    alt m MSL, barometric); ``home_ned_m``: home in that frame (m); ``gyro_bias_rad_s`` /
    ``accel_bias_m_s2``: the filter's bias estimates (body axes); ``baro_datum_m``: its baro
    datum (baro altitude above the origin that is the origin's height, m); ``trim``: the 5 HIL
    controls low-passed (tau 1 s); ``integrators``: the LQR integrators (u, v, w, yaw)."""

    t_s: float
    armed: bool
    flying: bool
    mode: str
    origin: tuple[float, float, float]
    home_ned_m: tuple[float, float, float]
    gyro_bias_rad_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    accel_bias_m_s2: tuple[float, float, float] = (0.0, 0.0, 0.0)
    baro_datum_m: float = 0.0
    trim: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 1.0)
    integrators: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    version: int = RECORD_VERSION

    def to_json(self) -> dict:
        return {"version": self.version, "t_s": self.t_s, "armed": self.armed, "flying": self.flying,
                "mode": self.mode, "origin": list(self.origin), "home_ned_m": list(self.home_ned_m),
                "gyro_bias_rad_s": list(self.gyro_bias_rad_s), "accel_bias_m_s2": list(self.accel_bias_m_s2),
                "baro_datum_m": self.baro_datum_m, "trim": list(self.trim),
                "integrators": list(self.integrators)}

    @classmethod
    def from_json(cls, d) -> InFlightRecord:
        """Parse and check a record; raises ValueError on anything malformed."""
        if not isinstance(d, dict) or d.get("version") != RECORD_VERSION:
            raise ValueError(f"not an in-flight record of version {RECORD_VERSION}")

        def vec(name: str, n: int) -> tuple[float, ...]:
            v = d.get(name)
            if not isinstance(v, list) or len(v) != n:
                raise ValueError(f"{name}: expected {n} numbers")
            out = tuple(float(x) for x in v)
            if not all(math.isfinite(x) for x in out):
                raise ValueError(f"{name}: not finite")
            return out

        t = float(d.get("t_s", math.nan))
        datum = float(d.get("baro_datum_m", math.nan))
        if not (math.isfinite(t) and math.isfinite(datum)):
            raise ValueError("t_s / baro_datum_m not finite")
        mode = d.get("mode")
        if not isinstance(mode, str) or not isinstance(d.get("armed"), bool) or not isinstance(d.get("flying"), bool):
            raise ValueError("mode / armed / flying missing")
        origin = vec("origin", 3)
        if not (-90.0 <= origin[0] <= 90.0 and -180.0 <= origin[1] <= 180.0):
            raise ValueError("origin out of range")
        trim = vec("trim", 5)
        if not all(-1.0 <= x <= 1.0 for x in trim[:4]) or not 0.0 <= trim[4] <= 1.5:
            raise ValueError("trim controls out of range")
        return cls(t, d["armed"], d["flying"], mode, origin, vec("home_ned_m", 3), vec("gyro_bias_rad_s", 3),
                   vec("accel_bias_m_s2", 3), datum, trim, vec("integrators", 4))


@dataclass(frozen=True)
class Decision:
    """Whether a restarted autopilot resumes the flight, and why (for the log)."""

    resume: bool
    reason: str


def record_usable(rec: InFlightRecord | None, t_s: float) -> Decision:
    """First check, at the first sensor sample ``t_s`` (s): a record of this flight."""
    if rec is None:
        return Decision(False, "no in-flight record")
    if not (rec.armed and rec.flying):
        return Decision(False, "the record says not flying")
    if t_s < rec.t_s - 0.01:
        return Decision(False, f"sim time {t_s:.3f} s is before the record's {rec.t_s:.3f} s (a new simulation)")
    if t_s - rec.t_s > RECORD_MAX_AGE_S:
        return Decision(False, f"the record is {t_s - rec.t_s:.1f} s old")
    return Decision(True, f"record of {rec.t_s:.3f} s, {rec.mode}")


def resume_decision(rec: InFlightRecord, height_above_home_m: float, gps_fix_type: int) -> Decision:
    """Second check, after the alignment window: do the sensors say airborne? ``height_above_home_m``
    from the barometer with the recorded datum (m, up)."""
    if gps_fix_type < 3:
        return Decision(False, "no 3-D GPS fix")
    if not height_above_home_m > AIRBORNE_MIN_HEIGHT_M:
        return Decision(False, f"barometric height {height_above_home_m:.2f} m above home: on the ground")
    return Decision(True, f"airborne at {height_above_home_m:.1f} m above home")


def rotor_lifting(specific_force_norm_m_s2: float, g: float = 9.81) -> bool:
    """True when the mean specific force magnitude (m/s^2) says the rotor carries the weight
    (in the air: about 1 g; a falling helicopter reads about 0)."""
    lo, hi = LIFT_BAND_G
    return lo * g <= specific_force_norm_m_s2 <= hi * g


# --- rotations -------------------------------------------------------------------------------------

def _rodrigues(w: np.ndarray) -> np.ndarray:
    """exp([w]x) for a rotation vector w (rad)."""
    a = float(np.linalg.norm(w))
    k = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    if a < 1e-9:
        return np.eye(3) + k
    return np.eye(3) + math.sin(a) / a * k + (1.0 - math.cos(a)) / (a * a) * (k @ k)


def triad(v1_body: np.ndarray, v2_body: np.ndarray, v1_ned: np.ndarray, v2_ned: np.ndarray) -> np.ndarray:
    """Body -> NED rotation matrix that maps ``v1_body`` exactly onto the direction of
    ``v1_ned`` and ``v2_body`` as closely as possible onto ``v2_ned`` (TRIAD)."""
    def frame(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        t1 = a / np.linalg.norm(a)
        t2 = np.cross(a, b)
        n2 = np.linalg.norm(t2)
        if n2 < 1e-9:
            raise ValueError("vectors are parallel: no attitude")
        t2 = t2 / n2
        return np.column_stack([t1, t2, np.cross(t1, t2)])

    return frame(v1_ned, v2_ned) @ frame(v1_body, v2_body).T


def dcm_to_quaternion(r: np.ndarray) -> tuple[float, float, float, float]:
    """Unit quaternion [w, x, y, z] of a body -> NED rotation matrix."""
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(r).as_quat()
    if w < 0:
        w, x, y, z = -w, -x, -y, -z
    return float(w), float(x), float(y), float(z)


def reference_field_ned(declination_rad: float, inclination_rad: float) -> np.ndarray:
    """Unit NED direction of the Earth's field (declination east +, dip down +)."""
    ci = math.cos(inclination_rad)
    return np.array([ci * math.cos(declination_rad), ci * math.sin(declination_rad), math.sin(inclination_rad)])


# --- the alignment in motion ------------------------------------------------------------------------

@dataclass
class AlignmentResult:
    """Initial navigation state at ``t_s`` (an IMU sample time, s): attitude (body -> NED
    quaternion), NED velocity (m/s) and position (m, height from the baro), and 1-sigma
    figures for the filter's covariance."""

    t_s: float
    q_wxyz: tuple[float, float, float, float]
    vel_ned_m_s: tuple[float, float, float]
    pos_ned_m: tuple[float, float, float]
    tilt_std_rad: float
    heading_std_rad: float
    mean_accel_ned_m_s2: tuple[float, float, float]
    specific_force_norm_m_s2: float
    window_s: float


@dataclass
class MotionAlignment:
    """Collects IMU, magnetometer, baro and GPS samples after a restart and solves for the
    attitude in motion (see the module docstring). Feed :meth:`imu` for every sample (with the
    mag/baro values when the sample carries them) and :meth:`gps` for every fix; :meth:`solve`
    returns the state once two fixes ``span_s`` apart lie inside the IMU data, else None.

    ``gyro_bias`` / ``accel_bias``: the recorded filter estimates (body, rad/s and m/s^2);
    ``gps_latency_s``: validity time of a fix = its time stamp minus this; ``mag_ref_ned``:
    unit reference field direction; ``gps_vel_std_m_s``: for the tilt 1-sigma;
    ``baro_datum_m``: the recorded baro datum (height = baro altitude above the origin minus it)."""

    gyro_bias: tuple[float, float, float]
    accel_bias: tuple[float, float, float]
    gps_latency_s: float
    mag_ref_ned: np.ndarray
    gps_vel_std_m_s: float = 0.1
    baro_datum_m: float = 0.0
    span_s: float = 0.5
    g: float = 9.81
    _t: list[float] = field(default_factory=list)
    _gyro: list[tuple] = field(default_factory=list)
    _acc: list[tuple] = field(default_factory=list)
    _mag: list[tuple | None] = field(default_factory=list)
    _baro: list[tuple[float, float]] = field(default_factory=list)  # (t, baro altitude above origin, m)
    _fixes: list[tuple[float, tuple, tuple]] = field(default_factory=list)  # (t_valid, pos_ned, vel_ned)

    def imu(self, t_s: float, gyro_body_rad_s, accel_body_m_s2, mag_body_gauss=None) -> None:
        self._t.append(t_s)
        self._gyro.append(tuple(gyro_body_rad_s))
        self._acc.append(tuple(accel_body_m_s2))
        self._mag.append(tuple(mag_body_gauss) if mag_body_gauss is not None else None)

    def baro(self, t_s: float, alt_above_origin_m: float) -> None:
        """Barometric altitude above the origin's (barometric) altitude, m, up (what the filter's
        ``update_baro`` takes)."""
        self._baro.append((t_s, alt_above_origin_m))

    def gps(self, t_stamp_s: float, pos_ned_m, vel_ned_m_s) -> None:
        self._fixes.append((t_stamp_s - self.gps_latency_s, tuple(pos_ned_m), tuple(vel_ned_m_s)))

    @property
    def elapsed_s(self) -> float:
        return self._t[-1] - self._t[0] if self._t else 0.0

    def _pair(self) -> tuple[tuple, tuple] | None:
        if not self._t:
            return None
        t0 = self._t[0]
        usable = [f for f in self._fixes if f[0] >= t0]
        if len(usable) < 2:
            return None
        first = usable[0]
        for last in usable[1:]:
            if last[0] - first[0] >= self.span_s - 1e-6:
                return first, last
        return None

    def solve(self) -> AlignmentResult | None:
        """The initial state at the validity time of the window's last fix, or None while the
        window is not complete. Raises ValueError if the vectors give no attitude."""
        pair = self._pair()
        if pair is None:
            return None
        (ta, _pa, va), (tb, pb, vb) = pair
        t = np.array(self._t)
        ia = int(np.searchsorted(t, ta))
        ib = int(np.searchsorted(t, tb))
        ib = min(ib, len(t) - 1)
        bg = np.array(self.gyro_bias)
        ba = np.array(self.accel_bias)
        c = np.eye(3)  # body_k -> body_a
        f_sum = np.zeros(3)
        m_sum = np.zeros(3)
        n_m = 0
        n = 0
        for k in range(ia, ib + 1):
            if k > ia:
                dt = t[k] - t[k - 1]
                c = c @ _rodrigues((np.array(self._gyro[k]) - bg) * dt)
            f_sum += c @ (np.array(self._acc[k]) - ba)
            n += 1
            if self._mag[k] is not None:
                m_sum += c @ np.array(self._mag[k])
                n_m += 1
        if n_m == 0:
            raise ValueError("no magnetometer sample in the alignment window")
        window = tb - ta
        a_ned = (np.array(vb) - np.array(va)) / window
        f_ned = a_ned - np.array([0.0, 0.0, self.g])
        f_body = f_sum / n
        r_a = triad(f_body, m_sum / n_m, f_ned, self.mag_ref_ned)
        r_b = r_a @ c  # c is now body_b -> body_a
        # height at tb: the baro samples within 50 ms of tb
        near = [h for (tt, h) in self._baro if abs(tt - tb) <= 0.05]
        if not near:
            near = [min(self._baro, key=lambda s: abs(s[0] - tb))[1]] if self._baro else [self.baro_datum_m - pb[2]]
        pos = (pb[0], pb[1], self.baro_datum_m - float(np.mean(near)))
        tilt_std = math.sqrt(2.0) * self.gps_vel_std_m_s / (self.g * window) + math.radians(0.3)
        return AlignmentResult(float(t[ib]), dcm_to_quaternion(r_b), tuple(float(x) for x in vb), pos,
                               tilt_std, math.radians(3.0), tuple(float(x) for x in a_ned),
                               float(np.linalg.norm(f_body)), window)

    def samples_after(self, t_s: float) -> list[int]:
        """Indices of the IMU samples after ``t_s`` (to replay into the filter)."""
        return [k for k, tk in enumerate(self._t) if tk > t_s + 1e-9]

    def sample(self, k: int) -> tuple[float, tuple, tuple, tuple | None]:
        return self._t[k], self._gyro[k], self._acc[k], self._mag[k]

    def baro_after(self, t_s: float) -> list[tuple[float, float]]:
        return [(tt, h) for (tt, h) in self._baro if tt > t_s + 1e-9]
