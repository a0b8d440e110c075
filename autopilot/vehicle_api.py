"""The seam between the flight core and the MAVLink services (ARCHITECTURE §2).

The MAVLink layer (``autopilot/mavlink/``) reads :class:`VehicleStatus` to build telemetry and
calls :class:`VehicleCommands` to act; it never touches the controller or the filter. The
flight core (``autopilot/flight.py``) implements both. Units: SI, radians, NED metres relative
to the EKF origin, geodetic degrees where named ``_deg``; times are sim time in seconds.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Protocol

# ArduPilot Copter custom-mode numbers (ARCHITECTURE §4): the compatibility profile
MODES = {
    "STABILIZE": 0, "ALT_HOLD": 2, "AUTO": 3, "GUIDED": 4, "LOITER": 5, "RTL": 6, "LAND": 9,
    "POSHOLD": 16, "BRAKE": 17, "SYSTEMID": 25,
}
MODE_NAMES = {v: k for k, v in MODES.items()}


@dataclass
class VehicleStatus:
    """A snapshot of what the vehicle knows about itself (never the SITL's truth)."""

    time_s: float = 0.0
    armed: bool = False
    mode: str = "STABILIZE"
    landed: bool = True  # on the ground (MAV_LANDED_STATE_ON_GROUND)
    landed_state: int = 1  # MAV_LANDED_STATE: 1 ground, 2 in air, 3 taking off, 4 landing
    # navigation solution
    nav_healthy: bool = False
    nav_aligned: bool = False
    nav_reasons: tuple[str, ...] = ()
    position_ned_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    velocity_ned_m_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    euler_rad: tuple[float, float, float] = (0.0, 0.0, 0.0)  # phi, theta, psi
    rates_rad_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    lat_deg: float = 0.0
    lon_deg: float = 0.0
    alt_msl_m: float = 0.0
    alt_rel_m: float = 0.0  # above home
    origin_lat_deg: float = 0.0  # EKF origin (home on the ground at boot)
    origin_lon_deg: float = 0.0
    origin_alt_m: float = 0.0
    home_lat_deg: float = 0.0
    home_lon_deg: float = 0.0
    home_alt_m: float = 0.0
    home_set: bool = False
    # raw sensors of the last sample (for RAW_IMU, SCALED_PRESSURE, GPS_RAW_INT)
    accel_m_s2: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gyro_rad_s: tuple[float, float, float] = (0.0, 0.0, 0.0)
    mag_gauss: tuple[float, float, float] = (0.0, 0.0, 0.0)
    pressure_hpa: float = 0.0
    temperature_c: float = 0.0
    gps_fix_type: int = 0
    gps_satellites: int = 0
    gps_lat_deg: float = 0.0
    gps_lon_deg: float = 0.0
    gps_alt_m: float = 0.0
    gps_eph: float = 0.0
    gps_epv: float = 0.0
    gps_vel_m_s: float = 0.0
    gps_cog_deg: float = 0.0
    gps_time_s: float = 0.0
    # rotor and engine
    rotor_speed_rad_s: float = 0.0  # from the governor's sensing (the engine command loop)
    rotor_spooled: bool = False
    # controller
    actuators: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0)  # HIL controls -1..1 / 0..1
    target_position_ned_m: tuple[float, float, float] | None = None
    target_yaw_rad: float | None = None
    wp_distance_m: float = 0.0
    nav_bearing_deg: float = 0.0
    target_bearing_deg: float = 0.0
    xtrack_error_m: float = 0.0
    # fuel / battery-equivalent (the fuel gauge, autopilot/fuel.py; NaN: unknown)
    fuel_fraction: float = 1.0
    fuel_remaining_ml: float = float("nan")
    fuel_consumed_ml: float = float("nan")  # counted by the fuel-flow sensor since start
    fuel_flow_ml_h: float = float("nan")
    fuel_time_remaining_s: float = float("nan")  # at the current flow
    fuel_state: str = "OK"  # OK, LOW, CRITICAL, EMPTY (BATT_LOW_MAH / BATT_CRT_MAH)
    fuel_healthy: bool = True  # False: no fuel-flow sensor data while the engine runs
    # arming readiness and failsafe state (SYS_STATUS / HEARTBEAT system_status)
    prearm_ok: bool | None = None  # None: not reported (the link layer derives it)
    failsafe: bool = False
    # messages to report (STATUSTEXT): list of (severity, text); the link layer drains it
    statustexts: list[tuple[int, str]] = field(default_factory=list)


@dataclass(frozen=True)
class CommandResult:
    """Outcome of a command: a MAV_RESULT value and an optional reason text."""

    result: int  # MAV_RESULT: 0 ACCEPTED, 1 TEMPORARILY_REJECTED, 2 DENIED, 3 UNSUPPORTED,
    #              4 FAILED, 5 IN_PROGRESS
    text: str = ""


class VehicleCommands(Protocol):
    """What a ground station may ask of the vehicle."""

    def arm(self, force: bool = False) -> CommandResult: ...

    def disarm(self, force: bool = False) -> CommandResult: ...

    def set_mode(self, name: str) -> CommandResult: ...

    def takeoff(self, altitude_rel_m: float) -> CommandResult: ...

    def land(self) -> CommandResult: ...

    def return_to_launch(self) -> CommandResult: ...

    def goto_ned(self, north_m: float, east_m: float, down_m: float,
                 yaw_rad: float | None = None, speed_m_s: float | None = None) -> CommandResult: ...

    def goto_global(self, lat_deg: float, lon_deg: float, alt_rel_m: float,
                    yaw_rad: float | None = None) -> CommandResult: ...

    def set_velocity_ned(self, vn: float, ve: float, vd: float,
                         yaw_rad: float | None = None, yaw_rate_rad_s: float | None = None) -> CommandResult: ...

    def set_yaw(self, yaw_rad: float, rate_rad_s: float | None = None, relative: bool = False) -> CommandResult: ...

    def set_speed(self, speed_m_s: float) -> CommandResult: ...

    def set_home(self, lat_deg: float | None, lon_deg: float | None, alt_m: float | None) -> CommandResult: ...
