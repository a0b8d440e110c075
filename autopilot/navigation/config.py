"""Configuration of the navigation filter (one frozen dataclass, all SI units).

Noise figures follow the sensor emulator's conventions: white noise is given as the 1-sigma
value of one sample at the stated sample rate (for the IMU at ``imu_rate_hz``), which the
filter turns into spectral densities itself. Gates are chi-square thresholds on the
normalised innovation squared (NIS) of each measurement group, with the group's degrees of
freedom noted next to the default (defaults are the 0.999 quantiles).
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class NavConfig:
    """Tuning and geometry of :class:`autopilot.navigation.ekf.NavFilter`."""

    # --- IMU (body axes: x fwd, y starboard, z down) -------------------------------------
    imu_rate_hz: float = 400.0
    #: gyro white noise, 1 sigma of one sample at imu_rate_hz, rad/s
    gyro_noise_rad_s: float = 0.005
    #: accelerometer white noise, 1 sigma of one sample at imu_rate_hz, m/s^2
    accel_noise_m_s2: float = 0.05
    #: gyro bias random walk, rad/s per sqrt(s)
    gyro_bias_rw_rad_s_sqrt_s: float = 1.0e-4
    #: accelerometer bias random walk, m/s^2 per sqrt(s)
    accel_bias_rw_m_s2_sqrt_s: float = 1.0e-3
    #: prior 1-sigma of the gyro bias when it is not taken from the rest average, rad/s
    gyro_bias_init_std_rad_s: float = 0.02
    #: prior 1-sigma of each accelerometer bias component, m/s^2
    accel_bias_init_std_m_s2: float = 0.1
    #: take the initial gyro bias from the mean gyro reading during the static alignment
    gyro_bias_from_rest: bool = True
    #: 1-sigma of that rest estimate (earth rate, residual motion), rad/s
    gyro_bias_rest_std_rad_s: float = 0.002
    #: longest IMU interval integrated in one step; longer gaps are clamped and counted, s
    imu_max_dt_s: float = 0.05
    #: covariance propagated every n-th IMU sample with the accumulated interval (and always
    #: right before a measurement is fused); the nominal state is integrated every sample
    cov_decimation: int = 4
    #: gravity magnitude (NED +z down), m/s^2
    gravity_m_s2: float = 9.81

    # --- delayed fusion horizon --------------------------------------------------------
    #: the filter fuses at t_newest_imu - fusion_delay_s; must be >= the largest sensor
    #: latency (later measurements are fused at the horizon and counted as late), s
    fusion_delay_s: float = 0.11

    # --- GPS (NED position relative to the origin, NED velocity) -----------------------
    gps_latency_s: float = 0.1
    gps_pos_h_std_m: float = 0.5
    gps_pos_v_std_m: float = 1.0
    gps_vel_std_m_s: float = 0.1
    gps_pos_gate_chi2: float = 16.27  # 3 dof
    gps_vel_gate_chi2: float = 16.27  # 3 dof
    #: no GPS message for this long -> 'gps_timeout', s
    gps_timeout_s: float = 1.0
    #: every fix over this window rejected -> 'gps_rejected', s
    gps_reject_timeout_s: float = 1.0
    #: GPS position rejected continuously this long -> reset position/velocity to GPS, s
    gps_reset_after_s: float = 5.0

    # --- barometer (altitude, m, up; any constant datum) -------------------------------
    use_baro: bool = True
    #: vertical reference at alignment: "baro" starts the height from the barometer (the
    #: caller passes barometric altitude above the origin) with a zero datum, as ArduPilot's
    #: default baro height source does; "gps" starts it from the mean GPS fix
    height_source: str = "gps"
    baro_std_m: float = 0.3
    #: random walk of the baro datum (weather, temperature drift), m per sqrt(s)
    baro_datum_rw_m_sqrt_s: float = 0.01
    baro_gate_chi2: float = 10.83  # 1 dof
    baro_timeout_s: float = 0.5
    baro_reject_timeout_s: float = 2.0

    # --- magnetometer (body, gauss): heading-only update --------------------------------
    use_mag: bool = True
    #: declination: angle from true north to the field's horizontal projection, east +, rad
    mag_declination_rad: float = 0.0
    #: inclination (dip): angle of the field below the horizontal, down +, rad
    mag_inclination_rad: float = math.radians(60.0)
    #: total field strength, gauss
    mag_field_gauss: float = 0.5
    #: magnetometer white noise per axis, 1 sigma per sample, gauss
    mag_std_gauss: float = 0.005
    mag_gate_chi2: float = 10.83  # 1 dof
    mag_timeout_s: float = 0.5
    mag_reject_timeout_s: float = 2.0

    # --- static alignment -------------------------------------------------------------
    #: length of the at-rest window averaged for level, heading, gyro bias and baro datum, s
    align_time_s: float = 2.0
    #: the window restarts if the per-axis gyro / accelerometer scatter exceeds these
    align_max_gyro_std_rad_s: float = 0.05
    align_max_accel_std_m_s2: float = 0.5
    #: GPS fixes needed inside the window before the filter initialises
    align_min_gps_fixes: int = 2
    #: 'aligned' once the covariance is below all of these and enough fixes were fused
    aligned_max_tilt_std_rad: float = math.radians(2.0)
    aligned_max_heading_std_rad: float = math.radians(5.0)
    aligned_max_vel_std_m_s: float = 0.5
    aligned_max_pos_std_m: float = 2.0
    aligned_min_gps_fused: int = 4

    # --- health ----------------------------------------------------------------------
    #: any 1-sigma above these -> 'covariance_large'
    max_att_std_rad: float = math.radians(10.0)
    max_vel_std_m_s: float = 2.0
    max_pos_std_m: float = 10.0

    def __post_init__(self) -> None:
        if self.imu_rate_hz <= 0.0:
            raise ValueError("imu_rate_hz must be > 0")
        if self.cov_decimation < 1:
            raise ValueError("cov_decimation must be >= 1")
        if self.fusion_delay_s < 0.0:
            raise ValueError("fusion_delay_s must be >= 0")
        if self.align_time_s <= 0.0:
            raise ValueError("align_time_s must be > 0")
