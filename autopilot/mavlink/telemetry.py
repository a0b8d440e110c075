"""Telemetry: MAVLink messages built from a :class:`VehicleStatus`, and per-link streams.

No sockets, no clocks: :class:`Telemetry` turns a status snapshot and a sim time into
pymavlink message objects (the link shell packs them); :class:`LinkStreams` is one link's
schedule (which message is due when, on sim time).

Identity (ARCHITECTURE §4, ArduPilot Copter profile)
--------------------------------------------------
HEARTBEAT: ``MAV_TYPE_HELICOPTER``, ``MAV_AUTOPILOT_ARDUPILOTMEGA``, ``custom_mode`` = the
Copter mode number, ``base_mode`` = CUSTOM_MODE_ENABLED | STABILIZE_ENABLED |
MANUAL_INPUT_ENABLED, + GUIDED_ENABLED in AUTO, GUIDED, LOITER, RTL, POSHOLD, BRAKE, +
SAFETY_ARMED when armed (what Copter's ``base_mode()`` computes).  ``system_status``:
CRITICAL in a failsafe, else STANDBY on the ground, ACTIVE in the air (Copter's
``vehicle_system_status()``).  pymavlink's ``mode_mapping()``/``flightmode``, MAVProxy,
MAVSDK and QGroundControl name the modes from (type, autopilot, custom_mode) alone.

Health (what MAVSDK's ``health_all_ok`` reads)
----------------------------------------------
SYS_STATUS bits present/enabled/healthy: 3D gyro, 3D accel (healthy while the IMU reports a
non-zero specific force), 3D mag (non-zero field), absolute pressure (> 0 hPa), GPS (healthy
with a 3-D fix), AHRS (healthy = ``nav_healthy``), angular-rate/attitude/yaw controllers,
z and xy controllers (enabled in the modes that use them), motor outputs (enabled when
armed), battery (fuel, healthy while fuel remains and ``fuel_healthy``: the fuel-flow sensor
reports) and PREARM_CHECK (healthy when the
vehicle would arm: ``status.prearm_ok`` if the flight core provides it, else armed or
(navigation healthy and aligned, 3-D fix, on the ground); ArduPilot keeps the last pre-arm
result while armed) and geofence (present/enabled with FENCE_ENABLE, healthy unless
``status.fence_breached``).  MAVSDK: gyro/accel/mag "calibration ok" = present and healthy,
global/local position ok = GPS present and healthy, home ok = a HOME_POSITION was
received (served on request, MAVSDK asks every 2 s), armable = PREARM_CHECK healthy.

Optional status attributes (read with ``getattr`` so the flight core can add them later):
``prearm_ok`` (bool), ``failsafe`` (bool), ``fence_breached`` (bool), ``ekf_flags`` (int),
``nav_variances``
((velocity, pos_horiz, pos_vert, compass, terrain)), ``unix_time_us`` (int), and the fuel
gauge's ``fuel_flow_ml_h``, ``fuel_consumed_ml``, ``fuel_time_remaining_s``, ``fuel_state``,
``fuel_healthy``.

Fuel (BATTERY_STATUS id 0, PROPULSION, and SYS_STATUS): the fuel gauge in ArduPilot's
fuel-flow battery-monitor convention, 1 mAh = 1 ml and 1 A = 1 L/h (:func:`fuel_fields`):
current_consumed = ml counted, current_battery = flow in cA (10 ml/h), battery_remaining =
% of BATT_CAPACITY, time_remaining = remaining / flow, charge_state OK / LOW / CRITICAL /
EMERGENCY (empty) from BATT_LOW_MAH / BATT_CRT_MAH; no voltages (UINT16_MAX), no energy (-1).

Streams (per link, on sim time)
-------------------------------
Messages belong to the ArduPilot stream groups (MAV_DATA_STREAM_*); REQUEST_DATA_STREAM sets
a group's rate, SET_MESSAGE_INTERVAL one message's interval (-1 off, 0 default); the last
request wins per message, as in ArduPilot.  See :data:`STREAM_GROUPS` and
:data:`DEFAULT_GROUP_RATES_HZ`.  ArduPilot Copter's own SRx_* defaults are all 0 (only
HEARTBEAT) and rely on the GCS requesting streams; an unmodified MAVSDK client never does
that for SYS_STATUS, so the defaults here stream every group (MAVProxy's and QGC's usual
request rates) and :data:`ARDUPILOT_COPTER_GROUP_RATES_HZ` gives the strict Copter defaults.

Standard modes protocol: CURRENT_MODE (id 436) and AVAILABLE_MODES (id 435) are not in
pymavlink's ``ardupilotmega`` dialect (2.4.50); they are built with its ``development``
dialect classes (same wire format and CRC extra as the MAVLink ``common`` definitions) and
packed by the same per-link encoder.  Clients whose dialect lacks them see an unknown
message id and skip it (pymavlink yields ``UNKNOWN_436``; the C library drops it).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping
from typing import Any

from pymavlink.dialects.v20 import development as mavdev

from autopilot.mavlink.wire import MAV, StatusTexter, new_mav
from autopilot.vehicle_api import MODE_NAMES, MODES, VehicleStatus
from sitl.common.geodesy import LocalFrame

# ------------------------------------------------------------------------------------------
# Message ids and groups
# ------------------------------------------------------------------------------------------

HEARTBEAT = MAV.MAVLINK_MSG_ID_HEARTBEAT
SYS_STATUS = MAV.MAVLINK_MSG_ID_SYS_STATUS
SYSTEM_TIME = MAV.MAVLINK_MSG_ID_SYSTEM_TIME
GPS_RAW_INT = MAV.MAVLINK_MSG_ID_GPS_RAW_INT
SCALED_IMU = MAV.MAVLINK_MSG_ID_SCALED_IMU
RAW_IMU = MAV.MAVLINK_MSG_ID_RAW_IMU
SCALED_PRESSURE = MAV.MAVLINK_MSG_ID_SCALED_PRESSURE
ATTITUDE = MAV.MAVLINK_MSG_ID_ATTITUDE
LOCAL_POSITION_NED = MAV.MAVLINK_MSG_ID_LOCAL_POSITION_NED
GLOBAL_POSITION_INT = MAV.MAVLINK_MSG_ID_GLOBAL_POSITION_INT
SERVO_OUTPUT_RAW = MAV.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW
MISSION_CURRENT = MAV.MAVLINK_MSG_ID_MISSION_CURRENT
NAV_CONTROLLER_OUTPUT = MAV.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT
VFR_HUD = MAV.MAVLINK_MSG_ID_VFR_HUD
POSITION_TARGET_LOCAL_NED = MAV.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED
POSITION_TARGET_GLOBAL_INT = MAV.MAVLINK_MSG_ID_POSITION_TARGET_GLOBAL_INT
BATTERY_STATUS = MAV.MAVLINK_MSG_ID_BATTERY_STATUS
AUTOPILOT_VERSION = MAV.MAVLINK_MSG_ID_AUTOPILOT_VERSION
EXTENDED_SYS_STATE = MAV.MAVLINK_MSG_ID_EXTENDED_SYS_STATE
HOME_POSITION = MAV.MAVLINK_MSG_ID_HOME_POSITION
GPS_GLOBAL_ORIGIN = MAV.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN
EKF_STATUS_REPORT = MAV.MAVLINK_MSG_ID_EKF_STATUS_REPORT
AVAILABLE_MODES = mavdev.MAVLINK_MSG_ID_AVAILABLE_MODES
CURRENT_MODE = mavdev.MAVLINK_MSG_ID_CURRENT_MODE

STREAM_RAW_SENSORS = MAV.MAV_DATA_STREAM_RAW_SENSORS
STREAM_EXTENDED_STATUS = MAV.MAV_DATA_STREAM_EXTENDED_STATUS
STREAM_RC_CHANNELS = MAV.MAV_DATA_STREAM_RC_CHANNELS
STREAM_RAW_CONTROLLER = MAV.MAV_DATA_STREAM_RAW_CONTROLLER
STREAM_POSITION = MAV.MAV_DATA_STREAM_POSITION
STREAM_EXTRA1 = MAV.MAV_DATA_STREAM_EXTRA1
STREAM_EXTRA2 = MAV.MAV_DATA_STREAM_EXTRA2
STREAM_EXTRA3 = MAV.MAV_DATA_STREAM_EXTRA3
STREAM_ALL = MAV.MAV_DATA_STREAM_ALL

#: MAV_DATA_STREAM group -> message ids, following ArduPilot's stream lists
STREAM_GROUPS: dict[int, tuple[int, ...]] = {
    STREAM_RAW_SENSORS: (RAW_IMU, SCALED_IMU, SCALED_PRESSURE),
    STREAM_EXTENDED_STATUS: (SYS_STATUS, MISSION_CURRENT, GPS_RAW_INT, NAV_CONTROLLER_OUTPUT,
                             POSITION_TARGET_GLOBAL_INT, EXTENDED_SYS_STATE, CURRENT_MODE),
    STREAM_RC_CHANNELS: (SERVO_OUTPUT_RAW,),
    STREAM_RAW_CONTROLLER: (),
    STREAM_POSITION: (GLOBAL_POSITION_INT, LOCAL_POSITION_NED),
    STREAM_EXTRA1: (ATTITUDE,),
    STREAM_EXTRA2: (VFR_HUD,),
    STREAM_EXTRA3: (SYSTEM_TIME, BATTERY_STATUS, EKF_STATUS_REPORT),
}
GROUP_OF: dict[int, int] = {mid: g for g, ids in STREAM_GROUPS.items() for mid in ids}

#: default group rates (Hz) of every link: MAVProxy/QGC-like, so unmodified clients that
#: never request streams (MAVSDK) still get SYS_STATUS, positions and attitude
DEFAULT_GROUP_RATES_HZ: dict[int, float] = {
    STREAM_RAW_SENSORS: 2.0, STREAM_EXTENDED_STATUS: 2.0, STREAM_RC_CHANNELS: 2.0,
    STREAM_RAW_CONTROLLER: 0.0, STREAM_POSITION: 4.0, STREAM_EXTRA1: 4.0, STREAM_EXTRA2: 4.0,
    STREAM_EXTRA3: 2.0,
}
#: ArduPilot Copter's SRx_* defaults (everything 0; the GCS must request streams)
ARDUPILOT_COPTER_GROUP_RATES_HZ: dict[int, float] = dict.fromkeys(STREAM_GROUPS, 0.0)
HEARTBEAT_RATE_HZ = 1.0
MAX_STREAM_RATE_HZ = 50.0  # ArduPilot's SRx_* range

# ------------------------------------------------------------------------------------------
# Constants of the profile
# ------------------------------------------------------------------------------------------

MAV_TYPE = MAV.MAV_TYPE_HELICOPTER
MAV_AUTOPILOT = MAV.MAV_AUTOPILOT_ARDUPILOTMEGA

_F_CUSTOM = MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
_F_STAB = MAV.MAV_MODE_FLAG_STABILIZE_ENABLED
_F_GUIDED = MAV.MAV_MODE_FLAG_GUIDED_ENABLED
_F_MANUAL = MAV.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
_F_ARMED = MAV.MAV_MODE_FLAG_SAFETY_ARMED
#: modes for which ArduPilot Copter sets MAV_MODE_FLAG_GUIDED_ENABLED
GUIDED_FLAG_MODES = frozenset({"AUTO", "GUIDED", "LOITER", "RTL", "POSHOLD", "BRAKE"})

#: MAVLink standard mode of each Copter mode (ArduPilot's mapping; one mode per standard mode)
STANDARD_MODE_OF: dict[str, int] = {
    "LOITER": mavdev.MAV_STANDARD_MODE_POSITION_HOLD,
    "ALT_HOLD": mavdev.MAV_STANDARD_MODE_ALTITUDE_HOLD,
    "RTL": mavdev.MAV_STANDARD_MODE_SAFE_RECOVERY,
    "AUTO": mavdev.MAV_STANDARD_MODE_MISSION,
    "LAND": mavdev.MAV_STANDARD_MODE_LAND,
}
MODE_OF_STANDARD: dict[int, str] = {v: k for k, v in STANDARD_MODE_OF.items()}
ADVANCED_MODES = frozenset({"SYSTEMID"})
#: AVAILABLE_MODES enumeration order (by custom mode number), indexed from 1 on the wire
MODE_LIST: tuple[str, ...] = tuple(sorted(MODES, key=MODES.get))

#: modes whose controllers use the z / xy position loops (SYS_STATUS "enabled" bits)
Z_CONTROL_MODES = frozenset({"ALT_HOLD", "AUTO", "GUIDED", "LOITER", "RTL", "LAND", "POSHOLD",
                             "BRAKE", "SYSTEMID"})
XY_CONTROL_MODES = frozenset({"AUTO", "GUIDED", "LOITER", "RTL", "LAND", "POSHOLD", "BRAKE",
                              "SYSTEMID"})  # SYSTEMID holds its start point while it excites

S = MAV  # short alias for the sensor bit names below
SENSOR_GYRO = S.MAV_SYS_STATUS_SENSOR_3D_GYRO
SENSOR_ACCEL = S.MAV_SYS_STATUS_SENSOR_3D_ACCEL
SENSOR_MAG = S.MAV_SYS_STATUS_SENSOR_3D_MAG
SENSOR_BARO = S.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
SENSOR_GPS = S.MAV_SYS_STATUS_SENSOR_GPS
SENSOR_RATE_CTL = S.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
SENSOR_ATT_CTL = S.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
SENSOR_YAW_CTL = S.MAV_SYS_STATUS_SENSOR_YAW_POSITION
SENSOR_Z_CTL = S.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
SENSOR_XY_CTL = S.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
SENSOR_MOTORS = S.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
SENSOR_AHRS = S.MAV_SYS_STATUS_AHRS
SENSOR_BATTERY = S.MAV_SYS_STATUS_SENSOR_BATTERY
SENSOR_PREARM = S.MAV_SYS_STATUS_PREARM_CHECK
SENSOR_FENCE = S.MAV_SYS_STATUS_GEOFENCE

#: AUTOPILOT_VERSION capabilities (no FTP: FILE_TRANSFER_PROTOCOL is NAKed)
CAPABILITIES = (MAV.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT | MAV.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
                | MAV.MAV_PROTOCOL_CAPABILITY_MISSION_INT | MAV.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
                | MAV.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
                | MAV.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
                | MAV.MAV_PROTOCOL_CAPABILITY_MAVLINK2
                | MAV.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
                | MAV.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
                | MAV.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST)
#: ArduPilot Copter protocol version this profile follows (major, minor, patch, type):
#: QGroundControl's ArduPilot plugin picks its Copter mode list and feature checks from it
PROFILE_VERSION = (4, 5, 0, MAV.FIRMWARE_VERSION_TYPE_OFFICIAL)
#: our own software version, in flight_custom_version (8 ASCII bytes)
SOFTWARE_TAG = b"xcell010"

EKF_HEALTHY_FLAGS = (MAV.EKF_ATTITUDE | MAV.EKF_VELOCITY_HORIZ | MAV.EKF_VELOCITY_VERT
                     | MAV.EKF_POS_HORIZ_REL | MAV.EKF_POS_HORIZ_ABS | MAV.EKF_POS_VERT_ABS
                     | MAV.EKF_PRED_POS_HORIZ_REL | MAV.EKF_PRED_POS_HORIZ_ABS)
#: aligned but not healthy: attitude and height only, constant-position mode (no GPS aiding)
EKF_ALIGNED_ONLY_FLAGS = (MAV.EKF_ATTITUDE | MAV.EKF_VELOCITY_VERT | MAV.EKF_POS_VERT_ABS
                          | MAV.EKF_CONST_POS_MODE)

_G = 9.80665
_U16_UNKNOWN = 65535
_I16_MAX = 32767
_I16_MIN = -32768


def _int(v: float, lo: int, hi: int, default: int = 0) -> int:
    """``round(v)`` clamped to [lo, hi]; NaN/inf -> ``default`` (never breaks a pack)."""
    try:
        f = float(v)
    except (TypeError, ValueError):
        return default
    if f != f or f in (math.inf, -math.inf):
        return default
    i = int(round(f))
    return lo if i < lo else (hi if i > hi else i)


def _i16(v: float) -> int:
    return _int(v, _I16_MIN, _I16_MAX)


def _e7(deg: float) -> int:
    return _int(deg * 1e7, -2147483648, 2147483647)


def _cdeg_0_360(rad: float) -> int:
    """Heading in centidegrees 0..35999."""
    if not math.isfinite(rad):
        return _U16_UNKNOWN
    return _int(math.degrees(rad) % 360.0 * 100.0, 0, 35999)


def _f(v: float) -> float:
    try:
        return float(v)
    except (TypeError, ValueError):
        return 0.0


def base_mode_of(mode: str, armed: bool) -> int:
    """HEARTBEAT.base_mode as ArduPilot Copter computes it."""
    bm = _F_CUSTOM | _F_STAB | _F_MANUAL
    if mode in GUIDED_FLAG_MODES:
        bm |= _F_GUIDED
    if armed:
        bm |= _F_ARMED
    return bm


def system_status_of(status: VehicleStatus) -> int:
    """MAV_STATE: CRITICAL in a failsafe (or armed and flying with navigation lost), STANDBY
    on the ground, ACTIVE in the air."""
    if getattr(status, "failsafe", False) or (status.armed and not status.landed
                                             and not status.nav_healthy):
        return MAV.MAV_STATE_CRITICAL
    return MAV.MAV_STATE_STANDBY if status.landed else MAV.MAV_STATE_ACTIVE


def prearm_ok(status: VehicleStatus) -> bool:
    """Would the vehicle arm? ``status.prearm_ok`` if present, else derived (module doc)."""
    explicit = getattr(status, "prearm_ok", None)
    if explicit is not None:
        return bool(explicit)
    if status.armed:
        return True
    return bool(status.nav_healthy and status.nav_aligned and status.gps_fix_type >= 3
                and status.landed)


def sensor_bits(status: VehicleStatus, fence_enabled: bool = False) -> tuple[int, int, int]:
    """(present, enabled, healthy) MAV_SYS_STATUS_SENSOR bitmasks (module doc)."""
    present = (SENSOR_GYRO | SENSOR_ACCEL | SENSOR_MAG | SENSOR_BARO | SENSOR_GPS
               | SENSOR_RATE_CTL | SENSOR_ATT_CTL | SENSOR_YAW_CTL | SENSOR_Z_CTL
               | SENSOR_XY_CTL | SENSOR_MOTORS | SENSOR_AHRS | SENSOR_BATTERY | SENSOR_PREARM)
    enabled = (SENSOR_GYRO | SENSOR_ACCEL | SENSOR_MAG | SENSOR_BARO | SENSOR_GPS
               | SENSOR_RATE_CTL | SENSOR_ATT_CTL | SENSOR_YAW_CTL | SENSOR_AHRS
               | SENSOR_BATTERY | SENSOR_PREARM)
    mode = status.mode
    if mode in Z_CONTROL_MODES:
        enabled |= SENSOR_Z_CTL
    if mode in XY_CONTROL_MODES:
        enabled |= SENSOR_XY_CTL
    if status.armed:
        enabled |= SENSOR_MOTORS
    healthy = (SENSOR_RATE_CTL | SENSOR_ATT_CTL | SENSOR_YAW_CTL | SENSOR_Z_CTL
               | SENSOR_XY_CTL | SENSOR_MOTORS)
    ax, ay, az = status.accel_m_s2
    if ax * ax + ay * ay + az * az > 0.0:  # an IMU sample has arrived (gravity is measured)
        healthy |= SENSOR_GYRO | SENSOR_ACCEL
    mx, my, mz = status.mag_gauss
    if mx * mx + my * my + mz * mz > 0.0:
        healthy |= SENSOR_MAG
    if status.pressure_hpa > 0.0:
        healthy |= SENSOR_BARO
    if status.gps_fix_type >= 3:
        healthy |= SENSOR_GPS
    if status.nav_healthy:
        healthy |= SENSOR_AHRS
    if status.fuel_fraction > 0.0 and getattr(status, "fuel_healthy", True):
        healthy |= SENSOR_BATTERY
    if prearm_ok(status):
        healthy |= SENSOR_PREARM
    # geofence as ArduPilot: present/enabled when FENCE_ENABLE is set, healthy unless
    # breached (MAVProxy announces "fence breach" when the health bit drops)
    if fence_enabled:
        present |= SENSOR_FENCE
        enabled |= SENSOR_FENCE
    if not getattr(status, "fence_breached", False):
        healthy |= SENSOR_FENCE
    return present, enabled, healthy


#: fuel gauge state (autopilot/fuel.py) -> MAV_BATTERY_CHARGE_STATE
_CHARGE_STATES = {"OK": MAV.MAV_BATTERY_CHARGE_STATE_OK, "LOW": MAV.MAV_BATTERY_CHARGE_STATE_LOW,
                  "CRITICAL": MAV.MAV_BATTERY_CHARGE_STATE_CRITICAL,
                  "EMPTY": MAV.MAV_BATTERY_CHARGE_STATE_EMERGENCY}


def fuel_fields(status: VehicleStatus) -> tuple[int, int, int, int, int]:
    """The fuel gauge in battery-monitor units (fuel-flow convention 1 mAh = 1 ml, 1 A = 1 L/h):
    (current cA = flow / 10 ml/h or -1, consumed mAh = ml or -1, remaining % or -1,
    time remaining s or 0, MAV_BATTERY_CHARGE_STATE). Unknown values (NaN) get the
    message's 'not provided' value; nothing left (or an unknown fraction) is EMERGENCY."""
    frac = status.fuel_fraction
    current_ca = _int(getattr(status, "fuel_flow_ml_h", math.nan) * 0.1, 0, _I16_MAX, -1)
    consumed = _int(getattr(status, "fuel_consumed_ml", math.nan), 0, 2**31 - 1, -1)
    remaining = _int(frac * 100.0, 0, 100, -1)
    time_remaining = _int(getattr(status, "fuel_time_remaining_s", math.nan), 0, 2**31 - 1, 0)
    if not frac > 0.0:
        state = MAV.MAV_BATTERY_CHARGE_STATE_EMERGENCY
    else:
        state = _CHARGE_STATES.get(getattr(status, "fuel_state", "OK"),
                                   MAV.MAV_BATTERY_CHARGE_STATE_UNDEFINED)
    return current_ca, consumed, remaining, time_remaining, state


def ekf_flags_of(status: VehicleStatus) -> int:
    explicit = getattr(status, "ekf_flags", None)
    if explicit is not None:
        return int(explicit)
    if status.nav_aligned and status.nav_healthy:
        return EKF_HEALTHY_FLAGS
    if status.nav_aligned:
        return EKF_ALIGNED_ONLY_FLAGS
    return MAV.EKF_UNINITIALIZED


def actuator_pwm_us(actuators: Iterable[float]) -> list[int]:
    """HIL controls -> servo microseconds: channels 0-3 (-1..1) -> 1000..2000 (1500 centre),
    channel 4 (engine throttle 0..1) -> 1000..2000; further channels as -1..1."""
    out = []
    for i, c in enumerate(actuators):
        if i == 4:
            out.append(_int(1000.0 + 1000.0 * _f(c), 1000, 2000, 1000))
        else:
            out.append(_int(1500.0 + 500.0 * _f(c), 1000, 2000, 1500))
    return out


# ------------------------------------------------------------------------------------------
# Message builder
# ------------------------------------------------------------------------------------------


class Telemetry:
    """Builds telemetry messages from a status snapshot (see module doc).

    ``mission_current``: callable returning the MISSION_CURRENT message (the mission
    service's); ``comm_errors``: callable returning the count of bad frames received;
    ``fence_enabled``: callable, True when the geofence is enabled (FENCE_ENABLE).
    """

    def __init__(self, system_id: int, component_id: int = 1, *,
                 mission_current: Callable[[], Any] | None = None,
                 comm_errors: Callable[[], int] | None = None,
                 fence_enabled: Callable[[], bool] | None = None,
                 capabilities: int = CAPABILITIES,
                 profile_version: tuple[int, int, int, int] = PROFILE_VERSION,
                 software_tag: bytes = SOFTWARE_TAG) -> None:
        self.system_id = int(system_id)
        self.component_id = int(component_id)
        self.mav = new_mav(self.system_id, self.component_id)
        self.dev = mavdev.MAVLink(None, srcSystem=self.system_id,
                                  srcComponent=self.component_id)
        self.mission_current = mission_current
        self.comm_errors = comm_errors
        self.fence_enabled = fence_enabled
        self.capabilities = int(capabilities)
        major, minor, patch, vtype = profile_version
        self.flight_sw_version = (major << 24) | (minor << 16) | (patch << 8) | vtype
        self.software_tag = (bytes(software_tag) + b"\0" * 8)[:8]
        self.say = StatusTexter(self.mav)
        self._frame_key: tuple[float, float, float] | None = None
        self._frame: LocalFrame | None = None
        self._builders: dict[int, Callable[[VehicleStatus, float], Any]] = {
            HEARTBEAT: self.heartbeat, SYS_STATUS: self.sys_status,
            SYSTEM_TIME: self.system_time, GPS_RAW_INT: self.gps_raw_int,
            SCALED_IMU: self.scaled_imu, RAW_IMU: self.raw_imu,
            SCALED_PRESSURE: self.scaled_pressure, ATTITUDE: self.attitude,
            LOCAL_POSITION_NED: self.local_position_ned,
            GLOBAL_POSITION_INT: self.global_position_int,
            SERVO_OUTPUT_RAW: self.servo_output_raw, MISSION_CURRENT: self.mission_current_msg,
            NAV_CONTROLLER_OUTPUT: self.nav_controller_output, VFR_HUD: self.vfr_hud,
            POSITION_TARGET_LOCAL_NED: self.position_target_local_ned,
            POSITION_TARGET_GLOBAL_INT: self.position_target_global_int,
            BATTERY_STATUS: self.battery_status, AUTOPILOT_VERSION: self.autopilot_version,
            EXTENDED_SYS_STATE: self.extended_sys_state, HOME_POSITION: self.home_position,
            GPS_GLOBAL_ORIGIN: self.gps_global_origin,
            EKF_STATUS_REPORT: self.ekf_status_report, CURRENT_MODE: self.current_mode,
        }

    @property
    def supported_ids(self) -> frozenset[int]:
        """Message ids this builder can produce (streamable / requestable)."""
        return frozenset(self._builders) | {AVAILABLE_MODES}

    def build(self, msg_id: int, status: VehicleStatus, now_s: float) -> Any:
        """The message ``msg_id`` for this snapshot, or None (unknown id, or nothing to say:
        no home, no target, no mission service)."""
        b = self._builders.get(msg_id)
        return b(status, now_s) if b is not None else None

    # -- geodesy helper -------------------------------------------------------------------
    def origin_frame(self, status: VehicleStatus) -> LocalFrame | None:
        """The EKF origin as a LocalFrame (cached), None while unknown."""
        key = (status.origin_lat_deg, status.origin_lon_deg, status.origin_alt_m)
        if key == (0.0, 0.0, 0.0) and not status.home_set:
            return None
        if key != self._frame_key:
            try:
                self._frame = LocalFrame(*key)
            except ValueError:
                self._frame = None
            self._frame_key = key
        return self._frame

    # -- identity -------------------------------------------------------------------------
    def heartbeat(self, status: VehicleStatus, now_s: float = 0.0) -> Any:
        return self.mav.heartbeat_encode(MAV_TYPE, MAV_AUTOPILOT,
                                         base_mode_of(status.mode, status.armed),
                                         MODES.get(status.mode, 0), system_status_of(status), 3)

    def autopilot_version(self, status: VehicleStatus | None = None, now_s: float = 0.0) -> Any:
        uid = (0x58434C00 << 32) | self.system_id  # "XCL\0" + system id: stable per vehicle
        return self.mav.autopilot_version_encode(
            self.capabilities, self.flight_sw_version, 0, 0, 0,
            list(self.software_tag), [0] * 8, [0] * 8, 0, 0, uid)

    def current_mode(self, status: VehicleStatus, now_s: float = 0.0) -> Any:
        number = MODES.get(status.mode, 0)
        return self.dev.current_mode_encode(STANDARD_MODE_OF.get(status.mode, 0), number, number)

    def available_modes(self, index: int = 0) -> list[Any]:
        """AVAILABLE_MODES for every mode (``index`` 0) or mode ``index`` (1-based); []
        when out of range."""
        n = len(MODE_LIST)
        indices = range(1, n + 1) if index == 0 else ([index] if 1 <= index <= n else [])
        out = []
        for i in indices:
            name = MODE_LIST[i - 1]
            props = mavdev.MAV_MODE_PROPERTY_ADVANCED if name in ADVANCED_MODES else 0
            out.append(self.dev.available_modes_encode(n, i, STANDARD_MODE_OF.get(name, 0),
                                                       MODES[name], props, name.encode()))
        return out

    # -- status ---------------------------------------------------------------------------
    def sys_status(self, status: VehicleStatus, now_s: float = 0.0) -> Any:
        fence = bool(self.fence_enabled()) if self.fence_enabled is not None else False
        present, enabled, healthy = sensor_bits(status, fence)
        errors = self.comm_errors() if self.comm_errors is not None else 0
        current_ca, _, remaining, _, _ = fuel_fields(status)
        return self.mav.sys_status_encode(present, enabled, healthy, 0, _U16_UNKNOWN, current_ca,
                                          remaining, 0, _int(errors, 0, 65535), 0, 0, 0, 0)

    def extended_sys_state(self, status: VehicleStatus, now_s: float = 0.0) -> Any:
        # MAV_VTOL_STATE_UNDEFINED: a helicopter is no VTOL (MAVSDK treats any other value as
        # "VTOL transitions possible")
        return self.mav.extended_sys_state_encode(MAV.MAV_VTOL_STATE_UNDEFINED,
                                                  _int(status.landed_state, 0, 4))

    def system_time(self, status: VehicleStatus, now_s: float) -> Any:
        unix_us = int(getattr(status, "unix_time_us", 0) or 0)
        return self.mav.system_time_encode(max(0, unix_us), _ms(now_s))

    def battery_status(self, status: VehicleStatus, now_s: float = 0.0) -> Any:
        current_ca, consumed_ml, remaining, time_remaining_s, state = fuel_fields(status)
        return self.mav.battery_status_encode(
            0, MAV.MAV_BATTERY_FUNCTION_PROPULSION, MAV.MAV_BATTERY_TYPE_UNKNOWN, _I16_MAX,
            [_U16_UNKNOWN] * 10, current_ca, consumed_ml, -1, remaining, time_remaining_s,
            state)

    def ekf_status_report(self, status: VehicleStatus, now_s: float = 0.0) -> Any:
        var = getattr(status, "nav_variances", None) or (0.0, 0.0, 0.0, 0.0, 0.0)
        v = [_f(x) for x in tuple(var)[:5]] + [0.0] * (5 - len(tuple(var)[:5]))
        return self.mav.ekf_status_report_encode(ekf_flags_of(status), *v)

    # -- navigation -----------------------------------------------------------------------
    def attitude(self, status: VehicleStatus, now_s: float) -> Any:
        phi, theta, psi = status.euler_rad
        p, q, r = status.rates_rad_s
        return self.mav.attitude_encode(_ms(now_s), _f(phi), _f(theta), _f(psi), _f(p), _f(q),
                                        _f(r))

    def local_position_ned(self, status: VehicleStatus, now_s: float) -> Any:
        n, e, d = status.position_ned_m
        vn, ve, vd = status.velocity_ned_m_s
        return self.mav.local_position_ned_encode(_ms(now_s), _f(n), _f(e), _f(d), _f(vn),
                                                  _f(ve), _f(vd))

    def global_position_int(self, status: VehicleStatus, now_s: float) -> Any:
        vn, ve, vd = status.velocity_ned_m_s
        return self.mav.global_position_int_encode(
            _ms(now_s), _e7(status.lat_deg), _e7(status.lon_deg),
            _int(status.alt_msl_m * 1000.0, -2147483648, 2147483647),
            _int(status.alt_rel_m * 1000.0, -2147483648, 2147483647),
            _i16(vn * 100.0), _i16(ve * 100.0), _i16(vd * 100.0),
            _cdeg_0_360(status.euler_rad[2]))

    def gps_raw_int(self, status: VehicleStatus, now_s: float) -> Any:
        fix = _int(status.gps_fix_type, 0, 8)
        has = fix >= 2
        eph = _int(status.gps_eph * 100.0, 0, 65534) if has and status.gps_eph > 0 else _U16_UNKNOWN
        epv = _int(status.gps_epv * 100.0, 0, 65534) if has and status.gps_epv > 0 else _U16_UNKNOWN
        vel = _int(status.gps_vel_m_s * 100.0, 0, 65534) if has else _U16_UNKNOWN
        cog = _int((status.gps_cog_deg % 360.0) * 100.0, 0, 35999) if has else _U16_UNKNOWN
        return self.mav.gps_raw_int_encode(
            _us(now_s), fix, _e7(status.gps_lat_deg), _e7(status.gps_lon_deg),
            _int(status.gps_alt_m * 1000.0, -2147483648, 2147483647), eph, epv, vel, cog,
            _int(status.gps_satellites, 0, 254))

    def home_position(self, status: VehicleStatus, now_s: float = 0.0) -> Any:
        """HOME_POSITION (None while home is not set)."""
        if not status.home_set:
            return None
        x = y = z = 0.0
        frame = self.origin_frame(status)
        if frame is not None:
            x, y, z = frame.lla_to_ned(status.home_lat_deg, status.home_lon_deg,
                                       status.home_alt_m)
        return self.mav.home_position_encode(
            _e7(status.home_lat_deg), _e7(status.home_lon_deg),
            _int(status.home_alt_m * 1000.0, -2147483648, 2147483647), x, y, z,
            [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, _us(now_s))

    def gps_global_origin(self, status: VehicleStatus, now_s: float = 0.0) -> Any:
        if self.origin_frame(status) is None:
            return None
        return self.mav.gps_global_origin_encode(
            _e7(status.origin_lat_deg), _e7(status.origin_lon_deg),
            _int(status.origin_alt_m * 1000.0, -2147483648, 2147483647), _us(now_s))

    def vfr_hud(self, status: VehicleStatus, now_s: float = 0.0) -> Any:
        vn, ve, vd = status.velocity_ned_m_s
        gs = math.hypot(_f(vn), _f(ve))
        heading = _int(math.degrees(_f(status.euler_rad[2])) % 360.0, 0, 359)
        acts = status.actuators
        collective = _f(acts[2]) if len(acts) > 2 else -1.0
        throttle = _int((collective + 1.0) * 50.0, 0, 100)  # heli "throttle" = collective
        return self.mav.vfr_hud_encode(gs, gs, heading, throttle, _f(status.alt_msl_m), -_f(vd))

    def nav_controller_output(self, status: VehicleStatus, now_s: float = 0.0) -> Any:
        phi, theta, _psi = status.euler_rad
        alt_error = 0.0
        tgt = status.target_position_ned_m
        if tgt is not None:
            alt_error = _f(status.position_ned_m[2]) - _f(tgt[2])  # + means climb needed
        return self.mav.nav_controller_output_encode(
            math.degrees(_f(phi)), math.degrees(_f(theta)),
            _i16(status.nav_bearing_deg), _i16(status.target_bearing_deg),
            _int(status.wp_distance_m, 0, 65535), alt_error, 0.0, _f(status.xtrack_error_m))

    def position_target_local_ned(self, status: VehicleStatus, now_s: float) -> Any:
        tgt = status.target_position_ned_m
        if tgt is None:
            return None
        yaw = status.target_yaw_rad
        mask = 0x0FF8 if yaw is None else 0x0BF8  # position (+ yaw)
        return self.mav.position_target_local_ned_encode(
            _ms(now_s), MAV.MAV_FRAME_LOCAL_NED, mask, _f(tgt[0]), _f(tgt[1]), _f(tgt[2]),
            0.0, 0.0, 0.0, 0.0, 0.0, 0.0, _f(yaw) if yaw is not None else 0.0, 0.0)

    def position_target_global_int(self, status: VehicleStatus, now_s: float) -> Any:
        tgt = status.target_position_ned_m
        frame = self.origin_frame(status)
        if tgt is None or frame is None:
            return None
        lat, lon, alt = frame.ned_to_lla(_f(tgt[0]), _f(tgt[1]), _f(tgt[2]))
        return self.mav.position_target_global_int_encode(
            _ms(now_s), MAV.MAV_FRAME_GLOBAL, 0xFFF8, _e7(lat), _e7(lon), alt,
            0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)

    # -- raw sensors ----------------------------------------------------------------------
    def _imu_fields(self, status: VehicleStatus) -> tuple[int, ...]:
        ax, ay, az = status.accel_m_s2
        gx, gy, gz = status.gyro_rad_s
        mx, my, mz = status.mag_gauss
        k = 1000.0 / _G
        return (_i16(ax * k), _i16(ay * k), _i16(az * k), _i16(gx * 1000.0), _i16(gy * 1000.0),
                _i16(gz * 1000.0), _i16(mx * 1000.0), _i16(my * 1000.0), _i16(mz * 1000.0))

    def raw_imu(self, status: VehicleStatus, now_s: float) -> Any:
        # ArduPilot's RAW_IMU carries the scaled values (mG, mrad/s, mGauss), as here
        return self.mav.raw_imu_encode(_us(now_s), *self._imu_fields(status), 0,
                                       _i16(status.temperature_c * 100.0))

    def scaled_imu(self, status: VehicleStatus, now_s: float) -> Any:
        return self.mav.scaled_imu_encode(_ms(now_s), *self._imu_fields(status),
                                          _i16(status.temperature_c * 100.0))

    def scaled_pressure(self, status: VehicleStatus, now_s: float) -> Any:
        return self.mav.scaled_pressure_encode(_ms(now_s), _f(status.pressure_hpa), 0.0,
                                               _i16(status.temperature_c * 100.0))

    def servo_output_raw(self, status: VehicleStatus, now_s: float) -> Any:
        pwm = (actuator_pwm_us(status.actuators) + [0] * 16)[:16]
        return self.mav.servo_output_raw_encode(_us(now_s) & 0xFFFFFFFF, 0, *pwm)

    def mission_current_msg(self, status: VehicleStatus | None = None, now_s: float = 0.0) -> Any:
        return self.mission_current() if self.mission_current is not None else None

    # -- text -------------------------------------------------------------------------------
    def named_value_floats(self, items: Iterable[tuple[str, float]], now_s: float) -> list[Any]:
        """NAMED_VALUE_FLOAT messages (name <= 10 characters) for (name, value) pairs; the
        online identification's derivatives and the observer's a1, b1 (identification_live)."""
        ms = _ms(now_s)
        return [self.mav.named_value_float_encode(ms, str(name)[:10].encode(), _f(value))
                for name, value in items]

    def statustexts(self, texts: Iterable[tuple[int, str]]) -> list[Any]:
        """STATUSTEXT messages (chunked over 50 characters) for (severity, text) pairs."""
        out: list[Any] = []
        for sev, text in texts:
            out.extend(self.say(_int(sev, 0, 7, MAV.MAV_SEVERITY_INFO), str(text)))
        return out


def _ms(now_s: float) -> int:
    """time_boot_ms (uint32) of sim time ``now_s``."""
    return int(now_s * 1000.0) & 0xFFFFFFFF if now_s > 0.0 else 0


def _us(now_s: float) -> int:
    return int(now_s * 1e6) if now_s > 0.0 else 0


# ------------------------------------------------------------------------------------------
# Per-link stream schedule
# ------------------------------------------------------------------------------------------


def default_intervals_s(group_rates_hz: Mapping[int, float] | None = None) -> dict[int, float]:
    """Message id -> default interval (s) for the given group rates (HEARTBEAT always 1 Hz);
    messages whose group rate is 0 are absent (off)."""
    rates = dict(DEFAULT_GROUP_RATES_HZ)
    if group_rates_hz:
        rates.update(group_rates_hz)
    out = {HEARTBEAT: 1.0 / HEARTBEAT_RATE_HZ}
    for group, ids in STREAM_GROUPS.items():
        hz = min(float(rates.get(group, 0.0)), MAX_STREAM_RATE_HZ)
        if hz > 0.0:
            for mid in ids:
                out[mid] = 1.0 / hz
    return out


class LinkStreams:
    """One link's telemetry schedule on sim time.

    ``intervals`` maps message id -> interval (s) for the messages being streamed;
    :meth:`due` returns the ids due at ``now_s`` and reschedules them (no catch-up bursts
    after a pause: a message late by more than one interval restarts its phase).
    """

    def __init__(self, defaults_s: Mapping[int, float], supported: Iterable[int]) -> None:
        self.defaults_s = dict(defaults_s)
        self.supported = frozenset(supported)
        self.intervals: dict[int, float] = dict(self.defaults_s)
        self._next: dict[int, float] = {}
        self.next_due_s = -math.inf

    def _changed(self, msg_id: int) -> None:
        self._next.pop(msg_id, None)
        self.next_due_s = -math.inf  # recompute at the next due()

    def set_interval_us(self, msg_id: int, interval_us: float) -> bool:
        """SET_MESSAGE_INTERVAL semantics: > 0 interval in µs, 0 default, -1 (< 0) off.
        Returns False for a message this vehicle cannot send."""
        if msg_id not in self.supported:
            return False
        if interval_us < 0:
            self.intervals.pop(msg_id, None)
        elif interval_us == 0:
            if msg_id in self.defaults_s:
                self.intervals[msg_id] = self.defaults_s[msg_id]
            else:
                self.intervals.pop(msg_id, None)
        else:
            self.intervals[msg_id] = max(float(interval_us) * 1e-6, 1.0 / MAX_STREAM_RATE_HZ)
        self._changed(msg_id)
        return True

    def interval_us(self, msg_id: int) -> int:
        """MESSAGE_INTERVAL semantics: interval in µs, -1 disabled, 0 not available."""
        if msg_id not in self.supported:
            return 0
        iv = self.intervals.get(msg_id)
        return -1 if iv is None else int(round(iv * 1e6))

    def set_group_rate_hz(self, group: int, rate_hz: float) -> bool:
        """REQUEST_DATA_STREAM semantics (group MAV_DATA_STREAM_ALL = every group).
        Returns False for an unknown group."""
        if group == STREAM_ALL:
            groups: Iterable[int] = STREAM_GROUPS
        elif group in STREAM_GROUPS:
            groups = (group,)
        else:
            return False
        hz = min(max(float(rate_hz), 0.0), MAX_STREAM_RATE_HZ)
        for g in groups:
            for mid in STREAM_GROUPS[g]:
                if hz > 0.0:
                    self.intervals[mid] = 1.0 / hz
                else:
                    self.intervals.pop(mid, None)
                self._changed(mid)
        return True

    def due(self, now_s: float) -> list[int]:
        """Message ids due at ``now_s`` (sim s), rescheduled. Cheap when nothing is due."""
        if now_s < self.next_due_s:
            return []
        nxt = self._next
        out = []
        soonest = math.inf
        for mid, iv in self.intervals.items():
            t = nxt.get(mid)
            if t is None or now_s >= t:
                out.append(mid)
                t = now_s + iv if (t is None or now_s - t >= iv) else t + iv
                nxt[mid] = t
            if t < soonest:
                soonest = t
        self.next_due_s = soonest
        return out

    def reset_phase(self) -> None:
        """Forget the schedule (e.g. sim time went backwards): everything is due now."""
        self._next.clear()
        self.next_due_s = -math.inf


def mode_name_of(number: int) -> str | None:
    """Copter mode name of a custom mode number, None when not in the profile."""
    return MODE_NAMES.get(int(number))
