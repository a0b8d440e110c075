"""Frozen configuration records of the emulated sensors, with documented defaults and units.

Defaults describe a typical small-UAV MEMS avionics box (an MPU-6000/ICM-20602-class IMU, a
u-blox M8-class GPS, an MS5611-class barometer, an HMC5883/IST8310-class magnetometer) with
the thesis' stated resolutions (spec §5.14, AMBIG-19): accelerometer 0.002 g, gyro
0.0027 deg/s, GPS horizontal precision 0.5 m, IMU 400 Hz, GPS 4 Hz.

Noise-density convention (all ``*_density`` fields): continuous-time white noise of the
given density, sampled at the sensor rate, so the per-sample standard deviation is
``density * sqrt(rate_hz)``; random-walk densities give a per-sample increment of
``density * sqrt(1 / rate_hz)``. This is the Allan-variance convention (angle/velocity
random walk, rate/acceleration random walk) used by common IMU noise models.

Every ``*_std`` quantity that is "drawn once" is drawn at construction from the sensor's
own generator (per axis, zero-mean normal); set it to 0 for a fixed, known sensor.
``ideal()`` constructors switch every error source off (the thesis' "ideal" case).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

#: standard gravity, m/s^2 (used only to express g-based specs in m/s^2)
G0_M_S2 = 9.80665
_DEG = math.pi / 180.0

Vec3 = tuple[float, float, float]
_ZERO3: Vec3 = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class ImuConfig:
    """IMU (3-axis gyro + 3-axis accelerometer) error model. Body axes x fwd, y stbd, z down.

    Measurement chain per axis, in order::

        gyro:  rate_body -> (+ rotor vibration) -> [suspension isolator] -> x (1 + scale + mult)
               -> + bias(t) + white noise + fault bias -> saturate -> quantise
        accel: specific force -> (+ rotor vibration) -> x (1 + scale + mult)
               -> + bias(t) + white noise -> saturate -> quantise

    bias(t) = turn-on bias (drawn once) + random walk (starts at 0).
    """

    #: sample rate, Hz (thesis: 400 Hz)
    rate_hz: float = 400.0
    #: gyro white-noise density, rad/s/sqrt(Hz). 0.005 deg/s/sqrt(Hz) (MPU-6000 datasheet
    #: class): 1.75e-3 rad/s (0.10 deg/s) per sample at 400 Hz.
    gyro_noise_density_rad_s_rthz: float = 0.005 * _DEG
    #: gyro turn-on bias, 1-sigma per axis, rad/s, drawn once. 0.1 deg/s: the residual after
    #: the usual at-rest gyro calibration at boot.
    gyro_turn_on_bias_std_rad_s: float = 0.1 * _DEG
    #: gyro bias random walk (rate random walk) density, rad/s/sqrt(s). 2e-5: ~0.07 deg/s of
    #: drift (1-sigma) after an hour, a small-MEMS in-run stability figure.
    gyro_bias_rw_rad_s_rts: float = 2.0e-5
    #: gyro scale-factor error, 1-sigma per axis, fraction, drawn once (0.3 % after calibration)
    gyro_scale_error_std: float = 0.003
    #: gyro multiplicative white noise, 1-sigma per sample, fraction (thesis "5 %" case uses
    #: a mix of additive and multiplicative noise; default off)
    gyro_mult_noise_std: float = 0.0
    #: gyro quantisation step, rad/s (thesis: 0.0027 deg/s); 0 disables quantisation
    gyro_resolution_rad_s: float = 0.0027 * _DEG
    #: gyro full scale, rad/s (+-2000 deg/s)
    gyro_range_rad_s: float = 2000.0 * _DEG

    #: accelerometer white-noise density, m/s^2/sqrt(Hz). 200 ug/sqrt(Hz): 0.039 m/s^2 per
    #: sample at 400 Hz.
    accel_noise_density_m_s2_rthz: float = 200e-6 * G0_M_S2
    #: accelerometer turn-on bias, 1-sigma per axis, m/s^2, drawn once (~5 mg residual after
    #: level calibration)
    accel_turn_on_bias_std_m_s2: float = 0.05
    #: accelerometer bias random walk density, m/s^2/sqrt(s) (~0.02 m/s^2 after an hour)
    accel_bias_rw_m_s2_rts: float = 3.0e-4
    #: accelerometer scale-factor error, 1-sigma per axis, fraction, drawn once (0.3 %)
    accel_scale_error_std: float = 0.003
    #: accelerometer multiplicative white noise, 1-sigma per sample, fraction (default off)
    accel_mult_noise_std: float = 0.0
    #: accelerometer quantisation step, m/s^2 (thesis: 0.002 g); 0 disables quantisation
    accel_resolution_m_s2: float = 0.002 * G0_M_S2
    #: accelerometer full scale, m/s^2 (+-16 g)
    accel_range_m_s2: float = 16.0 * G0_M_S2

    #: rotor vibration amplitudes per body axis at the rotor frequency Omega (1/rev) and at
    #: the blade-pass frequency 2 Omega (2/rev, two blades). Axis x uses sin, y cos, z sin of
    #: the rotor phase (a rotating in-plane imbalance plus a vertical component). Default 0.
    accel_vib_1p_m_s2: Vec3 = _ZERO3
    accel_vib_2p_m_s2: Vec3 = _ZERO3
    gyro_vib_1p_rad_s: Vec3 = _ZERO3
    gyro_vib_2p_rad_s: Vec3 = _ZERO3

    #: avionics suspension (spec §5.14, AMBIG-18): 2nd-order isolator per axis on the body
    #: rates, box/fuselage = w^2 / (s^2 + 2 zeta w s + w^2), w = 2 pi f. Default OFF: the
    #: isolator is a reconstruction (no equation printed) and adds lightly damped
    #: resonances (zeta 0.05) the autopilot would have to filter.
    suspension_enabled: bool = False
    #: isolator natural frequencies for p, q, r, Hz (thesis f^s_p, f^s_q, f^s_r)
    suspension_freq_hz: Vec3 = (12.5, 9.0, 9.6)
    #: isolator damping ratio (thesis zeta_s)
    suspension_zeta: float = 0.05

    #: die temperature reported in HIL_SENSOR, degC (constant; board above ambient)
    temperature_degC: float = 25.0
    #: random numbers are pre-drawn in blocks of this many samples (speed, not behaviour)
    block_len: int = 4096

    @classmethod
    def ideal(cls, **overrides: object) -> ImuConfig:
        """A perfect IMU: no noise, bias, scale error, quantisation, vibration or saturation."""
        base = cls(
            gyro_noise_density_rad_s_rthz=0.0, gyro_turn_on_bias_std_rad_s=0.0,
            gyro_bias_rw_rad_s_rts=0.0, gyro_scale_error_std=0.0, gyro_resolution_rad_s=0.0,
            gyro_range_rad_s=math.inf,
            accel_noise_density_m_s2_rthz=0.0, accel_turn_on_bias_std_m_s2=0.0,
            accel_bias_rw_m_s2_rts=0.0, accel_scale_error_std=0.0, accel_resolution_m_s2=0.0,
            accel_range_m_s2=math.inf,
        )
        return replace(base, **overrides)  # type: ignore[arg-type]


@dataclass(frozen=True)
class GpsConfig:
    """GPS receiver model: position (lat, lon, alt) and NED velocity.

    Position error per NED axis = white noise + first-order Gauss-Markov (GM) error
    x_k+1 = a x_k + sqrt(1 - a^2) sigma w_k, a = exp(-dt / tau), started from its stationary
    distribution. Total 1-sigma horizontal error per axis = sqrt(white^2 + GM^2) = 0.5 m
    (thesis precision 0.5 m, AMBIG-19); vertical twice that (typical VDOP/HDOP).
    """

    #: fix rate, Hz (thesis: 4 Hz)
    rate_hz: float = 4.0
    #: latency, s: a fix delivered at t describes the truth at t - latency_s. 0.1 s is a
    #: typical u-blox navigation latency at 4-5 Hz.
    latency_s: float = 0.1
    #: white position noise per horizontal axis, 1-sigma, m
    horiz_white_std_m: float = 0.3
    #: white position noise, vertical, 1-sigma, m
    vert_white_std_m: float = 0.6
    #: Gauss-Markov position error per horizontal axis, stationary 1-sigma, m
    horiz_gm_std_m: float = 0.4
    #: Gauss-Markov position error, vertical, stationary 1-sigma, m
    vert_gm_std_m: float = 0.8
    #: Gauss-Markov correlation time, s (satellite-geometry/ionosphere drift, ~minutes)
    gm_tau_s: float = 60.0
    #: NED velocity white noise, horizontal axes, 1-sigma, m/s (u-blox M8: 0.05 m/s spec)
    horiz_vel_std_m_s: float = 0.1
    #: NED velocity white noise, down axis, 1-sigma, m/s
    vert_vel_std_m_s: float = 0.15
    #: satellites visible while the fix is good
    satellites_visible: int = 12
    #: dilutions of precision reported with a good fix (HIL_GPS eph/epv carry DOP x 100)
    hdop: float = 0.8
    vdop: float = 1.2
    #: span of truth history kept for the latency, s (must exceed latency_s)
    history_s: float = 1.0

    @classmethod
    def ideal(cls, **overrides: object) -> GpsConfig:
        """A perfect GPS: no noise and no latency (rate and fix reporting unchanged)."""
        base = cls(
            latency_s=0.0, horiz_white_std_m=0.0, vert_white_std_m=0.0, horiz_gm_std_m=0.0,
            vert_gm_std_m=0.0, horiz_vel_std_m_s=0.0, vert_vel_std_m_s=0.0,
        )
        return replace(base, **overrides)  # type: ignore[arg-type]


@dataclass(frozen=True)
class BaroConfig:
    """Barometer: ISA static pressure at the true altitude + drift + white noise.

    Near sea level 1 m of height is ~12 Pa, so the defaults are ~0.25 m of noise and a drift
    of ~0.8 m (1-sigma) on a time scale of minutes.
    """

    #: update rate, Hz (MS5611-class at high oversampling; every 8th IMU sample at 400 Hz)
    rate_hz: float = 50.0
    #: white pressure noise, 1-sigma, Pa
    noise_std_pa: float = 3.0
    #: slow drift: first-order Gauss-Markov, stationary 1-sigma, Pa (starts at 0 = just zeroed).
    #: Weather-like: sigma 6 Pa with tau 1 h changes the reading by ~0.8 Pa (7 cm) in 30 s and
    #: ~1 hPa over hours, the scale of real pressure-tendency and MEMS thermal drift at a
    #: steady temperature (a 300 s time constant would move it 0.3 m in 30 s).
    drift_std_pa: float = 6.0
    #: drift correlation time, s
    drift_tau_s: float = 3600.0
    #: offset of the air temperature from ISA at the true altitude, K (ISA day = 0)
    temperature_offset_K: float = 0.0
    #: white temperature noise, 1-sigma, K
    temperature_noise_std_K: float = 0.01
    #: random numbers pre-drawn per block of this many samples
    block_len: int = 1024

    @classmethod
    def ideal(cls, **overrides: object) -> BaroConfig:
        """A perfect barometer (pressure exactly ISA at the true altitude)."""
        base = cls(noise_std_pa=0.0, drift_std_pa=0.0, temperature_noise_std_K=0.0)
        return replace(base, **overrides)  # type: ignore[arg-type]


@dataclass(frozen=True)
class MagConfig:
    """Magnetometer: constant Earth field at home rotated into body axes, plus errors.

    Field in NED: H = F cos(I); (H cos D, H sin D, F sin I). The defaults are a generic
    northern mid-latitude field (F 0.50 gauss, I 60 deg, D 0 deg): set the three values
    from a geomagnetic model for the home you fly from (e.g. F 0.52 G, I 66 deg,
    D -14 deg near Boston). Heading from this sensor is true heading only when D = 0.
    """

    #: update rate, Hz (every 4th IMU sample at 400 Hz)
    rate_hz: float = 100.0
    #: total field intensity, gauss (1 gauss = 100 uT)
    field_intensity_gauss: float = 0.50
    #: inclination (dip), deg, positive down
    inclination_deg: float = 60.0
    #: declination, deg, positive east of true north
    declination_deg: float = 0.0
    #: white noise per axis, 1-sigma, gauss (~ 3 mG: sensor noise plus engine/servo pickup)
    noise_std_gauss: float = 0.003
    #: fixed hard-iron offset in body axes, gauss
    hard_iron_gauss: Vec3 = _ZERO3
    #: additional hard-iron residual, 1-sigma per axis, gauss, drawn once (after calibration)
    hard_iron_std_gauss: float = 0.005
    #: random numbers pre-drawn per block of this many samples
    block_len: int = 1024

    @classmethod
    def ideal(cls, **overrides: object) -> MagConfig:
        """A perfect magnetometer: the Earth field in body axes, no noise or offsets."""
        base = cls(noise_std_gauss=0.0, hard_iron_std_gauss=0.0)
        return replace(base, **overrides)  # type: ignore[arg-type]


@dataclass(frozen=True)
class SensorSuiteConfig:
    """All sensors of one vehicle. Rates live in each sensor's config."""

    imu: ImuConfig = ImuConfig()
    gps: GpsConfig = GpsConfig()
    baro: BaroConfig = BaroConfig()
    mag: MagConfig = MagConfig()

    @classmethod
    def ideal(cls) -> SensorSuiteConfig:
        """Every sensor perfect (the thesis' "ideal" case; rates and GPS schedule unchanged)."""
        return cls(ImuConfig.ideal(), GpsConfig.ideal(), BaroConfig.ideal(), MagConfig.ideal())
