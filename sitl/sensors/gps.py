"""Emulated GPS receiver at 4 Hz: latency, white + Gauss-Markov position error, velocity noise.

Truth is fed with :meth:`Gps.record_truth` (NED position from home and NED velocity, every
physics step or at least several times per latency); :meth:`Gps.sample` returns the fix for
the truth of ``latency_s`` ago, linearly interpolated in the kept history (the oldest kept
sample is used while less than ``latency_s`` of history exists). Errors are added in NED
metres and converted to latitude/longitude with the home :class:`LocalFrame`.

The receiver keeps reporting during a dropout (:meth:`Gps.set_available` False): fix_type
1 (no fix), 0 satellites, unknown DOP (NaN), zero velocity, and the last good position
(stale).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from sitl.common.geodesy import LocalFrame
from sitl.sensors._util import RngLike, as_generator
from sitl.sensors.config import GpsConfig

#: MAVLink GPS_FIX_TYPE values used here
GPS_FIX_TYPE_NO_GPS = 0
GPS_FIX_TYPE_NO_FIX = 1
GPS_FIX_TYPE_3D_FIX = 3
_UINT16_MAX = 65535
_SCHEDULE_EPS_S = 1e-6


@dataclass(frozen=True, slots=True)
class GpsFix:
    """One GPS report. Floats in SI/degrees; :meth:`hil_gps_args` gives the HIL_GPS integers.

    alt_m is height above the WGS-84 ellipsoid of the local frame, used as MSL (no geoid).
    h_acc_m / v_acc_m / vel_acc_m_s are the receiver's 1-sigma accuracy claims (from the
    config); inf while there is no fix. hdop / vdop are NaN ("unknown") while there is no fix.
    """

    time_usec: int
    fix_type: int
    lat_deg: float
    lon_deg: float
    alt_m: float
    vn_m_s: float
    ve_m_s: float
    vd_m_s: float
    satellites_visible: int
    hdop: float
    vdop: float
    h_acc_m: float
    v_acc_m: float
    vel_acc_m_s: float

    @property
    def lat_e7(self) -> int:
        """Latitude, degE7."""
        return int(round(self.lat_deg * 1e7))

    @property
    def lon_e7(self) -> int:
        """Longitude, degE7."""
        return int(round(self.lon_deg * 1e7))

    @property
    def ground_speed_m_s(self) -> float:
        """Horizontal speed, m/s."""
        return math.hypot(self.vn_m_s, self.ve_m_s)

    @property
    def cog_deg(self) -> float:
        """Course over ground, deg in [0, 360) (direction of motion, not heading)."""
        c = math.degrees(math.atan2(self.ve_m_s, self.vn_m_s)) % 360.0
        return 0.0 if c >= 360.0 else c

    def hil_gps_args(self) -> tuple[int, ...]:
        """HIL_GPS fields in pymavlink ``hil_gps_send`` order (time_usec, fix_type, lat, lon,
        alt, eph, epv, vel, vn, ve, vd, cog, satellites_visible), MAVLink units: degE7, mm,
        DOP x 100, cm/s, cdeg. Unknown values are UINT16_MAX."""
        has_fix = self.fix_type >= 2

        def dop(x: float) -> int:
            return min(int(round(x * 100.0)), _UINT16_MAX - 1) if has_fix else _UINT16_MAX

        def cm16(v: float) -> int:
            return max(-32768, min(32767, int(round(v * 100.0))))

        vel = _UINT16_MAX
        if has_fix:
            vel = min(int(round(self.ground_speed_m_s * 100.0)), _UINT16_MAX - 1)
        cog = int(round(self.cog_deg * 100.0)) % 36000 if has_fix else _UINT16_MAX
        return (
            self.time_usec, self.fix_type, self.lat_e7, self.lon_e7,
            int(round(self.alt_m * 1000.0)),
            dop(self.hdop), dop(self.vdop), vel, cm16(self.vn_m_s), cm16(self.ve_m_s),
            cm16(self.vd_m_s), cog, self.satellites_visible,
        )


class Gps:
    """GPS receiver model over a home frame.

    Parameters
    ----------
    frame:
        the home :class:`LocalFrame` the NED truth is relative to.
    config:
        :class:`GpsConfig`.
    rng:
        this receiver's random source. 3 normals at construction (stationary start of the
        Gauss-Markov error), then 9 per :meth:`sample` call, available or not.
    truth_rate_hz:
        expected :meth:`record_truth` rate; sizes the history ring (``history_s`` of it).
    """

    def __init__(
        self,
        frame: LocalFrame,
        config: GpsConfig | None = None,
        rng: RngLike = 0,
        truth_rate_hz: float = 400.0,
    ) -> None:
        cfg = GpsConfig() if config is None else config
        if cfg.rate_hz <= 0.0 or cfg.latency_s < 0.0 or cfg.history_s <= cfg.latency_s:
            raise ValueError("GpsConfig needs rate_hz > 0 and 0 <= latency_s < history_s")
        self.config = cfg
        self.frame = frame
        self.period_s = 1.0 / cfg.rate_hz
        self._rng = as_generator(rng)
        self._hist: deque[tuple[float, float, float, float, float, float, float]] = deque(
            maxlen=max(4, int(math.ceil(cfg.history_s * truth_rate_hz)) + 2)
        )
        z = self._rng.standard_normal(3).tolist()
        self._gm = [cfg.horiz_gm_std_m * z[0], cfg.horiz_gm_std_m * z[1], cfg.vert_gm_std_m * z[2]]
        self._gm_std = (cfg.horiz_gm_std_m, cfg.horiz_gm_std_m, cfg.vert_gm_std_m)
        self._white_std = (cfg.horiz_white_std_m, cfg.horiz_white_std_m, cfg.vert_white_std_m)
        self._vel_std = (cfg.horiz_vel_std_m_s, cfg.horiz_vel_std_m_s, cfg.vert_vel_std_m_s)
        self._t_last_sample: float | None = None
        self._next_t: float | None = None
        self._available = True
        self._last_good: tuple[float, float, float] = (frame.lat_deg, frame.lon_deg, frame.alt_m)

    # ------------------------------------------------------------------ faults
    def set_available(self, available: bool) -> None:
        """Fault hook: False = dropout (no fix, no fresh data) until set True again."""
        self._available = bool(available)

    @property
    def available(self) -> bool:
        """True unless a dropout is injected."""
        return self._available

    @property
    def gm_error_ned_m(self) -> tuple[float, float, float]:
        """Current Gauss-Markov position error (n, e, d), m."""
        return (self._gm[0], self._gm[1], self._gm[2])

    # ------------------------------------------------------------------- truth
    def record_truth(
        self, t_s: float, n_m: float, e_m: float, d_m: float,
        vn_m_s: float, ve_m_s: float, vd_m_s: float,
    ) -> None:
        """Store the true NED position from home (m) and NED velocity (m/s) at sim time t_s.

        Times must not decrease."""
        self._hist.append((t_s, n_m, e_m, d_m, vn_m_s, ve_m_s, vd_m_s))

    def delayed_truth(self, t_s: float) -> tuple[float, float, float, float, float, float]:
        """Truth (n, e, d, vn, ve, vd) at t_s - latency_s, interpolated in the history."""
        h = self._hist
        if not h:
            raise RuntimeError("Gps.sample before any record_truth")
        tt = t_s - self.config.latency_s
        last = h[-1]
        if tt >= last[0]:
            return last[1:]
        hi = last
        for j in range(len(h) - 2, -1, -1):
            lo = h[j]
            if lo[0] <= tt:
                span = hi[0] - lo[0]
                w = (tt - lo[0]) / span if span > 0.0 else 1.0
                return tuple(lo[k] + w * (hi[k] - lo[k]) for k in range(1, 7))  # type: ignore[return-value]
            hi = lo
        return h[0][1:]

    # ---------------------------------------------------------------- schedule
    def due(self, t_s: float) -> bool:
        """True when a fix is due at sim time t_s (first call: immediately; then every period)."""
        nt = self._next_t
        return nt is None or t_s >= nt - _SCHEDULE_EPS_S

    def sample(self, t_s: float) -> GpsFix:
        """The fix delivered at sim time t_s (describing the truth at t_s - latency_s).

        Advances the 4 Hz schedule used by :meth:`due` and the Gauss-Markov error."""
        nt = self._next_t
        nt = t_s + self.period_s if nt is None else nt + self.period_s
        if nt <= t_s:  # skipped fixes (caller paused): resynchronise
            nt = t_s + self.period_s
        self._next_t = nt

        cfg = self.config
        z = self._rng.standard_normal(9).tolist()
        tl = self._t_last_sample
        self._t_last_sample = t_s
        dt = 0.0 if tl is None else max(0.0, t_s - tl)
        a = math.exp(-dt / cfg.gm_tau_s) if cfg.gm_tau_s > 0.0 else 0.0
        c = math.sqrt(max(0.0, 1.0 - a * a))
        gm = self._gm
        for k in range(3):
            gm[k] = a * gm[k] + c * self._gm_std[k] * z[3 + k]

        time_usec = int(round(t_s * 1e6))
        if not self._available:
            lat, lon, alt = self._last_good
            nan, inf = math.nan, math.inf
            return GpsFix(time_usec, GPS_FIX_TYPE_NO_FIX, lat, lon, alt, 0.0, 0.0, 0.0, 0,
                          nan, nan, inf, inf, inf)

        n, e, d, vn, ve, vd = self.delayed_truth(t_s)
        ws, vs = self._white_std, self._vel_std
        n += gm[0] + ws[0] * z[0]
        e += gm[1] + ws[1] * z[1]
        d += gm[2] + ws[2] * z[2]
        vn += vs[0] * z[6]
        ve += vs[1] * z[7]
        vd += vs[2] * z[8]
        lat, lon, alt = self.frame.ned_to_lla(n, e, d)
        self._last_good = (lat, lon, alt)
        h_acc = math.hypot(ws[0], self._gm_std[0])
        v_acc = math.hypot(ws[2], self._gm_std[2])
        return GpsFix(
            time_usec, GPS_FIX_TYPE_3D_FIX, lat, lon, alt, vn, ve, vd, cfg.satellites_visible,
            cfg.hdop, cfg.vdop, h_acc, v_acc, vs[0],
        )
