"""All emulated sensors of one vehicle behind one seed, shaped for HIL_SENSOR / HIL_GPS.

Schedule (sim time; a sensor is due when t >= its next time - 1 us, first on the first call):

* IMU: every :meth:`SensorSuite.imu_sample` call (call it at 400 Hz, every physics step).
* magnetometer: ``MagConfig.rate_hz`` (100 Hz = every 4th IMU sample), held in between.
* barometer: ``BaroConfig.rate_hz`` (50 Hz = every 8th IMU sample), held in between.
* GPS: ``GpsConfig.rate_hz`` (4 Hz), polled with :meth:`gps_due` / :meth:`gps_sample`.
  Its truth history is fed by every :meth:`imu_sample`, so call :meth:`imu_sample` for a
  step before :meth:`gps_sample` for the same step.

``fields_updated`` (MAVLink HIL_SENSOR_UPDATED_FLAGS): bits 0-5 (accel, gyro) on every
sample; bits 6-8 when the magnetometer updated; bits 9 (abs pressure), 11 (pressure alt)
and 12 (temperature) when the barometer updated. Bit 10 (diff pressure) is never set: no
airspeed sensor (diff_pressure is 0). ``temperature`` is the IMU's constant die temperature
(``ImuConfig.temperature_degC``); the barometer's air temperature is in :attr:`last_baro`.

Randomness: ``SeedSequence(seed).spawn(4)`` gives the IMU, GPS, baro and mag generators in
that (fixed) order, so one sensor's config or call pattern never changes another's noise.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from sitl.common.geodesy import HomeLike, as_frame
from sitl.sensors.baro import Baro
from sitl.sensors.config import SensorSuiteConfig
from sitl.sensors.gps import Gps, GpsFix
from sitl.sensors.imu import Imu
from sitl.sensors.mag import Mag

#: HIL_SENSOR fields_updated bits (MAVLink HIL_SENSOR_UPDATED_FLAGS)
HIL_SENSOR_UPDATED_ACCEL = 0x007  # bits 0-2
HIL_SENSOR_UPDATED_GYRO = 0x038  # bits 3-5
HIL_SENSOR_UPDATED_MAG = 0x1C0  # bits 6-8
HIL_SENSOR_UPDATED_ABS_PRESSURE = 0x200  # bit 9
HIL_SENSOR_UPDATED_DIFF_PRESSURE = 0x400  # bit 10
HIL_SENSOR_UPDATED_PRESSURE_ALT = 0x800  # bit 11
HIL_SENSOR_UPDATED_TEMPERATURE = 0x1000  # bit 12
HIL_SENSOR_UPDATED_BARO = (
    HIL_SENSOR_UPDATED_ABS_PRESSURE
    | HIL_SENSOR_UPDATED_PRESSURE_ALT
    | HIL_SENSOR_UPDATED_TEMPERATURE
)
_IMU_BITS = HIL_SENSOR_UPDATED_ACCEL | HIL_SENSOR_UPDATED_GYRO
_SCHEDULE_EPS_S = 1e-6
_tuple_new = tuple.__new__


class HilSensorSample(NamedTuple):
    """One HIL_SENSOR message's fields, in pymavlink ``hil_sensor_send`` order
    (``mav.hil_sensor_send(*sample)`` works). Units: m/s^2, rad/s, gauss, hPa, m, degC."""

    time_usec: int
    xacc: float
    yacc: float
    zacc: float
    xgyro: float
    ygyro: float
    zgyro: float
    xmag: float
    ymag: float
    zmag: float
    abs_pressure: float
    diff_pressure: float
    pressure_alt: float
    temperature: float
    fields_updated: int
    id: int


class SensorSuite:
    """IMU, GPS, barometer and magnetometer of one vehicle.

    Parameters
    ----------
    home:
        the NED origin: a :class:`sitl.common.geodesy.LocalFrame` or (lat_deg, lon_deg, alt_m).
    config:
        :class:`SensorSuiteConfig` (defaults: realistic small-UAV sensors).
    seed:
        int or SeedSequence; children are spawned per sensor (see module doc).
    """

    def __init__(
        self,
        home: HomeLike,
        config: SensorSuiteConfig | None = None,
        seed: int | np.random.SeedSequence = 0,
    ) -> None:
        cfg = SensorSuiteConfig() if config is None else config
        self.config = cfg
        self.frame = as_frame(home)
        ss = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
        s_imu, s_gps, s_baro, s_mag = ss.spawn(4)
        self.imu = Imu(cfg.imu, np.random.default_rng(s_imu))
        self.gps = Gps(
            self.frame, cfg.gps, np.random.default_rng(s_gps), truth_rate_hz=cfg.imu.rate_hz
        )
        self.baro = Baro(cfg.baro, np.random.default_rng(s_baro))
        self.mag = Mag(cfg.mag, np.random.default_rng(s_mag))
        self._home_alt_m = self.frame.alt_m
        self._mag_period_s = 1.0 / cfg.mag.rate_hz
        self._baro_period_s = 1.0 / cfg.baro.rate_hz
        self._mag_next_t = -math.inf
        self._baro_next_t = -math.inf
        #: last magnetometer reading (body, gauss)
        self.last_mag: tuple[float, float, float] = (0.0, 0.0, 0.0)
        #: last barometer reading (abs_pressure_hPa, pressure_alt_m, air temperature degC)
        self.last_baro: tuple[float, float, float] = (0.0, 0.0, 0.0)
        # bound methods for the hot path
        self._imu_sample = self.imu.sample
        self._record = self.gps.record_truth
        self._mag_sample = self.mag.sample
        self._baro_sample = self.baro.sample
        self._temperature_degC = self.imu.temperature_degC

    def imu_sample(
        self,
        t_s: float,
        p_rad_s: float, q_rad_s: float, r_rad_s: float,
        fx_m_s2: float, fy_m_s2: float, fz_m_s2: float,
        phi_rad: float, theta_rad: float, psi_rad: float,
        n_m: float, e_m: float, d_m: float,
        vn_m_s: float, ve_m_s: float, vd_m_s: float,
        omega_rad_s: float = 0.0,
    ) -> HilSensorSample:
        """One HIL_SENSOR sample at sim time t_s from the truth.

        Truth: body rates (rad/s); specific force in body axes (m/s^2, non-gravitational
        force / mass); 3-2-1 Euler attitude NED -> body (rad); NED position from home (m);
        NED velocity (m/s); main-rotor speed (rad/s, for vibration). The magnetometer and
        barometer update when due (see module doc); the GPS truth history is fed.
        """
        self._record(t_s, n_m, e_m, d_m, vn_m_s, ve_m_s, vd_m_s)
        ax, ay, az, gx, gy, gz = self._imu_sample(
            t_s, p_rad_s, q_rad_s, r_rad_s, fx_m_s2, fy_m_s2, fz_m_s2, omega_rad_s
        )
        flags = _IMU_BITS
        if t_s >= self._mag_next_t - _SCHEDULE_EPS_S:
            self.last_mag = self._mag_sample(t_s, phi_rad, theta_rad, psi_rad)
            nt = self._mag_next_t + self._mag_period_s
            self._mag_next_t = nt if nt > t_s else t_s + self._mag_period_s
            flags |= HIL_SENSOR_UPDATED_MAG
        if t_s >= self._baro_next_t - _SCHEDULE_EPS_S:
            self.last_baro = self._baro_sample(t_s, self._home_alt_m - d_m)
            nt = self._baro_next_t + self._baro_period_s
            self._baro_next_t = nt if nt > t_s else t_s + self._baro_period_s
            flags |= HIL_SENSOR_UPDATED_BARO
        mx, my, mz = self.last_mag
        pres_hpa, pres_alt_m, _ = self.last_baro
        return _tuple_new(HilSensorSample, (
            int(round(t_s * 1e6)), ax, ay, az, gx, gy, gz, mx, my, mz,
            pres_hpa, 0.0, pres_alt_m, self._temperature_degC, flags, 0,
        ))

    def gps_due(self, t_s: float) -> bool:
        """True when a GPS fix is due at sim time t_s."""
        return self.gps.due(t_s)

    def gps_sample(self, t_s: float) -> GpsFix:
        """The GPS fix delivered at t_s (truth of ``latency_s`` ago, from the fed history)."""
        return self.gps.sample(t_s)

    def set_gps_available(self, available: bool) -> None:
        """Fault hook: GPS dropout (False) or recovery (True)."""
        self.gps.set_available(available)
