"""Emulated sensors of the SITL: IMU (400 Hz), GPS (4 Hz), barometer and magnetometer.

Each sensor is a pure class over floats: it takes the true state at a sim time, returns a
measurement, and draws its randomness from its own numpy Generator. :class:`SensorSuite`
composes them behind one seed and shapes the output for HIL_SENSOR / HIL_GPS.
"""

from sitl.sensors.baro import Baro, isa_pressure_altitude_m, isa_temperature_pressure
from sitl.sensors.config import BaroConfig, GpsConfig, ImuConfig, MagConfig, SensorSuiteConfig
from sitl.sensors.gps import GPS_FIX_TYPE_3D_FIX, GPS_FIX_TYPE_NO_FIX, Gps, GpsFix
from sitl.sensors.imu import Imu, isolator_coefficients
from sitl.sensors.mag import Mag, earth_field_ned_gauss
from sitl.sensors.suite import (
    HIL_SENSOR_UPDATED_ACCEL,
    HIL_SENSOR_UPDATED_BARO,
    HIL_SENSOR_UPDATED_GYRO,
    HIL_SENSOR_UPDATED_MAG,
    HilSensorSample,
    SensorSuite,
)

__all__ = [
    "GPS_FIX_TYPE_3D_FIX", "GPS_FIX_TYPE_NO_FIX", "HIL_SENSOR_UPDATED_ACCEL",
    "HIL_SENSOR_UPDATED_BARO", "HIL_SENSOR_UPDATED_GYRO", "HIL_SENSOR_UPDATED_MAG", "Baro",
    "BaroConfig", "Gps", "GpsConfig", "GpsFix", "HilSensorSample", "Imu", "ImuConfig", "Mag",
    "MagConfig", "SensorSuite", "SensorSuiteConfig", "earth_field_ned_gauss",
    "isa_pressure_altitude_m", "isa_temperature_pressure", "isolator_coefficients",
]
