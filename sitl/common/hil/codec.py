"""MAVLink 2 codec for the HIL link between the SITL and the autopilot (ARCHITECTURE §3, §4).

Dialect
-------
``pymavlink.dialects.v20.ardupilotmega``. The HIL messages are in ``common`` and are
byte-identical in both dialects (same CRC_EXTRA), but ``ardupilotmega`` is a superset: the
autopilot serves the ArduPilot Copter compatibility profile, so the whole stack uses one
dialect, and a stray ArduPilot-specific frame that reaches the HIL port is recognised
(CRC-checked) and counted as *foreign* instead of *malformed*.

Identities (ARCHITECTURE §4)
----------------------------
Instance ``N`` is MAVLink system ``N + 1``. The autopilot is component 1
(``MAV_COMP_ID_AUTOPILOT1``). The SITL sends its HIL frames as the **same system** ``N + 1``
with component **200** (``MAV_COMP_ID_IMU``): it plays the vehicle's own sensor suite, so the
frames belong to that vehicle (a distinct system id would look like a second vehicle if a frame
were ever forwarded to a ground station). See :func:`sitl_identity` / :func:`autopilot_identity`.

Encoding (SITL side: HIL_SENSOR, HIL_GPS, HIL_STATE_QUATERNION and the fuel-flow sensor's
BATTERY_STATUS (:meth:`HilEncoder.fuel_flow`, ArduPilot's fuel-flow battery-monitor
convention 1 mAh = 1 ml, 1 A = 1 L/h); autopilot side:
HIL_ACTUATOR_CONTROLS) packs each payload with one precompiled ``struct`` in the wire order of
pymavlink's message class (format, id and CRC_EXTRA are taken from the dialect, not retyped) and
frames it here: about 2 us per HIL_SENSOR frame against ~10-20 us for pymavlink's
``*_encode(...).pack(mav)``, which matters at 400 Hz x 2 directions in lockstep; the frames are
tested byte-identical to pymavlink's. HEARTBEAT uses pymavlink. :class:`HilEncoder` owns the sequence
number (one counter per identity, +1 per frame, wrapping at 256, first frame 0) and converts
SI units to the message's integer units with saturation at the field's type range; a NaN in an
integer field raises ``ValueError`` naming the field (float fields carry NaN as is).

Decoding (:class:`HilReceiver` for the SITL, :class:`SensorReceiver` for the autopilot) works
on **one UDP datagram at a time**: MAVLink frames never span datagrams, so a truncated frame at
the end of a datagram is dropped instead of being glued to the next datagram, as a stream parser
would. The framing, the CRC-16/MCRF4XX check with the dialect's CRC_EXTRA, and the payload
layout (the dialect message class's ``unpacker`` with MAVLink 2 zero-truncation restored) are
checked against pymavlink's own decoder in ``tests/test_hil_codec.py``. Resynchronisation is
per byte: after any invalid candidate frame the scan restarts one byte after its start marker,
so a false start marker inside garbage cannot swallow the valid frames behind it.

The receivers never raise on input bytes. What they reject is counted in :class:`LinkStats`:

* ``malformed``: bytes that are not a frame: junk, a truncated frame, unknown incompat flags,
  a message id the dialect does not know (its CRC cannot be checked). Counted once per
  contiguous run of rejected bytes; ``discarded_bytes`` counts the bytes.
* ``bad_crc``: a complete frame of a known message whose checksum fails (once per run, as above).
* ``foreign``: a valid frame of a message type the receiver does not consume.
* ``wrong_system``: a valid frame from a system (or component) other than the filter's.
* ``stale`` / ``ahead``: see :class:`HilReceiver` for the exact rule.
* ``invalid``: a valid frame whose values are unusable (non-finite controls or sensor values).

MAVLink 2 signatures are not checked (the HIL link is a loopback link without a key); a signed
frame is accepted on its CRC. MAVLink 1 frames are accepted too.

Channel map (contract, ARCHITECTURE §4): ``controls[0]`` longitudinal cyclic, ``[1]`` lateral
cyclic, ``[2]`` collective, ``[3]`` tail-rotor pedal, each -1..1; ``[4]`` engine throttle /
governor 0..1; ``mode`` carries the armed flag ``MAV_MODE_FLAG_SAFETY_ARMED``; ``flags`` bit 0
is ``HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP``.

This module uses nothing from the SITL's truth; it could live in ``sitl/common`` so the
autopilot may import it.
"""

from __future__ import annotations

import math
import os
import struct
from dataclasses import dataclass, fields
from typing import NamedTuple

from pymavlink.dialects.v20 import ardupilotmega as mavlink

try:  # pymavlink depends on fastcrc; the table fallback keeps this module usable without it
    from fastcrc.crc16 import mcrf4xx as _mcrf4xx
except ImportError:  # pragma: no cover - exercised only without fastcrc
    _mcrf4xx = None
try:  # the compiled framing (setup.py, optional): same bytes and messages, a fraction of the cost
    from sitl.common.hil import _codec_c
except ImportError:  # pragma: no cover - exercised only without a C compiler
    _codec_c = None
if os.environ.get("XCELL_PURE_PYTHON", "") not in ("", "0"):  # as sitl.model.fast: Python only
    _codec_c = None

DIALECT = mavlink

# --- identities and channel map --------------------------------------------------------------

AUTOPILOT_COMPONENT_ID = mavlink.MAV_COMP_ID_AUTOPILOT1  # 1
SITL_COMPONENT_ID = mavlink.MAV_COMP_ID_IMU  # 200
HIL_BASE_PORT = 4560

CH_LON, CH_LAT, CH_COL, CH_PED, CH_THROTTLE = 0, 1, 2, 3, 4
N_CONTROLS = 16
N_USED_CONTROLS = 5

MODE_FLAG_ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED  # 128
FLAG_LOCKSTEP = mavlink.HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP  # 1

#: HIL_SENSOR.fields_updated groups
HIL_SENSOR_IMU = (
    mavlink.HIL_SENSOR_UPDATED_XACC | mavlink.HIL_SENSOR_UPDATED_YACC
    | mavlink.HIL_SENSOR_UPDATED_ZACC | mavlink.HIL_SENSOR_UPDATED_XGYRO
    | mavlink.HIL_SENSOR_UPDATED_YGYRO | mavlink.HIL_SENSOR_UPDATED_ZGYRO
)
HIL_SENSOR_MAG = (
    mavlink.HIL_SENSOR_UPDATED_XMAG | mavlink.HIL_SENSOR_UPDATED_YMAG
    | mavlink.HIL_SENSOR_UPDATED_ZMAG
)
HIL_SENSOR_BARO = (
    mavlink.HIL_SENSOR_UPDATED_ABS_PRESSURE | mavlink.HIL_SENSOR_UPDATED_PRESSURE_ALT
    | mavlink.HIL_SENSOR_UPDATED_TEMPERATURE
)
HIL_SENSOR_DIFF_PRESSURE = mavlink.HIL_SENSOR_UPDATED_DIFF_PRESSURE
HIL_SENSOR_ALL = HIL_SENSOR_IMU | HIL_SENSOR_MAG | HIL_SENSOR_BARO | HIL_SENSOR_DIFF_PRESSURE
HIL_SENSOR_RESET = mavlink.HIL_SENSOR_UPDATED_RESET

GPS_FIX_NONE, GPS_FIX_2D, GPS_FIX_3D = 1, 2, 3

G0_M_S2 = 9.80665  # standard gravity, for HIL_STATE_QUATERNION's mG

MSG_ID_HEARTBEAT = mavlink.MAVLINK_MSG_ID_HEARTBEAT
MSG_ID_HIL_ACTUATOR_CONTROLS = mavlink.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS
MSG_ID_HIL_SENSOR = mavlink.MAVLINK_MSG_ID_HIL_SENSOR
MSG_ID_HIL_GPS = mavlink.MAVLINK_MSG_ID_HIL_GPS
MSG_ID_HIL_STATE_QUATERNION = mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION
MSG_ID_BATTERY_STATUS = mavlink.MAVLINK_MSG_ID_BATTERY_STATUS

_UNKNOWN_VOLTAGES = (65535,) * 10  # BATTERY_STATUS.voltages: no cells


def system_id_for_instance(instance: int) -> int:
    """MAVLink system id of vehicle instance N (contract: N + 1)."""
    if not 0 <= instance <= 253:
        raise ValueError(f"instance {instance} out of range 0..253")
    return instance + 1


def hil_port_for_instance(instance: int) -> int:
    """UDP port of the HIL link of instance N (contract: 4560 + N on 127.0.0.1)."""
    return HIL_BASE_PORT + instance


def sitl_identity(instance: int) -> tuple[int, int]:
    """(system id, component id) the SITL of instance N sends its HIL frames with."""
    return system_id_for_instance(instance), SITL_COMPONENT_ID


def autopilot_identity(instance: int) -> tuple[int, int]:
    """(system id, component id) of the autopilot of instance N."""
    return system_id_for_instance(instance), AUTOPILOT_COMPONENT_ID


# --- CRC ----------------------------------------------------------------------------------------

def _crc_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = (crc >> 1) ^ 0x8408 if crc & 1 else crc >> 1
        table.append(crc)
    return tuple(table)


_CRC_TABLE = _crc_table()


def crc16_mcrf4xx(data: bytes | bytearray | memoryview, crc: int = 0xFFFF) -> int:
    """CRC-16/MCRF4XX (the MAVLink 'X.25' checksum) of ``data``, continuing from ``crc``."""
    if _mcrf4xx is not None:
        return _mcrf4xx(data, crc)
    table = _CRC_TABLE
    for b in bytes(data):
        crc = (crc >> 8) ^ table[(crc ^ b) & 0xFF]
    return crc


# --- encoding -----------------------------------------------------------------------------------

class _WireFormat:
    """One message's MAVLink 2 framing: payload struct (wire order), id, CRC_EXTRA.

    ``frame(seq, sysid, compid, *wire_values)`` builds the complete frame: the payload packed
    in wire order, trailing zero bytes truncated (MAVLink 2, at least one byte kept), the
    10-byte header (no incompat/compat flags, no signature) and the CRC-16/MCRF4XX over
    header (without the magic), payload and CRC_EXTRA. Byte-identical to pymavlink's
    ``pack`` (tests/test_hil_codec.py) at a fraction of its cost: one ``struct`` call, one
    CRC call, no message object."""

    __slots__ = ("_pack", "_extra", "_id")

    def __init__(self, cls: type) -> None:
        self._pack = struct.Struct(cls.unpacker.format).pack
        self._extra = cls.crc_extra
        self._id = cls.id

    def frame(self, seq: int, sysid: int, compid: int, *values) -> bytes:
        return _frame(self._pack(*values), seq, sysid, compid, self._id, self._extra)


def frame_py(payload: bytes, seq: int, sysid: int, compid: int, msgid: int, crc_extra: int) -> bytes:
    """The complete unsigned MAVLink 2 frame of a packed ``payload`` (see :class:`_WireFormat`):
    the Python reference of the compiled ``_codec_c.frame`` (used when it is not built)."""
    payload = payload.rstrip(b"\0") or b"\0"
    head = bytes((len(payload), 0, 0, seq, sysid, compid, msgid & 0xFF, (msgid >> 8) & 0xFF, msgid >> 16))
    body = head + payload
    crc = crc16_mcrf4xx(body + bytes((crc_extra,)))
    return b"\xfd" + body + bytes((crc & 0xFF, crc >> 8))


#: frame(payload, seq, sysid, compid, msgid, crc_extra) -> bytes: compiled when built
_frame = _codec_c.frame if _codec_c is not None else frame_py
#: split(datagram, crc_extras) -> [(msgid, sysid, compid, payload), ...] when the datagram is
#: exactly a run of CRC-valid MAVLink 2 frames of known messages, else None (compiled only;
#: without it feed() keeps its Python single-frame check and general scan)
_split = _codec_c.split if _codec_c is not None else None


_WF_HIL_SENSOR = _WireFormat(mavlink.MAVLink_hil_sensor_message)
_WF_HIL_GPS = _WireFormat(mavlink.MAVLink_hil_gps_message)
_WF_HIL_STATE_QUATERNION = _WireFormat(mavlink.MAVLink_hil_state_quaternion_message)
_WF_HIL_ACTUATOR_CONTROLS = _WireFormat(mavlink.MAVLink_hil_actuator_controls_message)
_ZERO_CONTROLS = (0.0,) * N_CONTROLS

def _sat_int(value: float, lo: int, hi: int, field: str) -> int:
    """Nearest integer to ``value``, saturated to [lo, hi]; NaN raises ValueError."""
    if value >= hi:
        return hi
    if value <= lo:
        return lo
    if value != value:
        raise ValueError(f"{field} is NaN")
    return round(value)


class HilEncoder:
    """Encodes HIL frames as one MAVLink identity (system id, component id).

    Every method returns the complete MAVLink 2 frame (bytes) and advances the sequence number.
    Frames may be concatenated into one UDP datagram. The SITL uses :meth:`hil_sensor`,
    :meth:`hil_gps`, :meth:`hil_state_quaternion` and :meth:`fuel_flow`; the autopilot (and
    tests, and minimal
    lockstep clients) use :meth:`hil_actuator_controls` and :meth:`heartbeat`.
    """

    def __init__(self, system_id: int, component_id: int) -> None:
        if not 1 <= system_id <= 255 or not 0 <= component_id <= 255:
            raise ValueError(f"bad MAVLink identity ({system_id}, {component_id})")
        self.system_id = system_id
        self.component_id = component_id
        self._mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=component_id)

    @property
    def seq(self) -> int:
        """Sequence number the next frame will carry (0..255)."""
        return self._mav.seq

    def _finish(self, msg: mavlink.MAVLink_message) -> bytes:
        mav = self._mav
        frame = msg.pack(mav)
        mav.seq = (mav.seq + 1) & 0xFF
        return frame

    def hil_sensor(
        self,
        time_usec: int,
        xacc_m_s2: float, yacc_m_s2: float, zacc_m_s2: float,
        xgyro_rad_s: float, ygyro_rad_s: float, zgyro_rad_s: float,
        xmag_gauss: float, ymag_gauss: float, zmag_gauss: float,
        abs_pressure_hpa: float, diff_pressure_hpa: float, pressure_alt_m: float,
        temperature_degc: float,
        fields_updated: int = HIL_SENSOR_ALL,
        sensor_id: int = 0,
    ) -> bytes:
        """HIL_SENSOR: one IMU sample. Accelerometer = specific force in body axes (FRD), so a
        vehicle at rest reads z = -9.81 m/s^2; gyro body rates; magnetic field in body axes;
        static and differential pressure in hPa; pressure altitude in m; temperature in degC.
        ``fields_updated`` says which groups are new (HIL_SENSOR_IMU | HIL_SENSOR_MAG | ...)."""
        mav = self._mav
        seq = mav.seq
        mav.seq = (seq + 1) & 0xFF
        return _WF_HIL_SENSOR.frame(
            seq, self.system_id, self.component_id,
            time_usec, xacc_m_s2, yacc_m_s2, zacc_m_s2, xgyro_rad_s, ygyro_rad_s, zgyro_rad_s,
            xmag_gauss, ymag_gauss, zmag_gauss, abs_pressure_hpa, diff_pressure_hpa,
            pressure_alt_m, temperature_degc, fields_updated, sensor_id)

    def hil_gps(
        self,
        time_usec: int,
        lat_deg: float, lon_deg: float, alt_msl_m: float,
        vn_m_s: float, ve_m_s: float, vd_m_s: float,
        fix_type: int = GPS_FIX_3D,
        hdop: float = 1.0, vdop: float = 1.5,
        satellites_visible: int = 12,
        yaw_deg: float | None = None,
        gps_id: int = 0,
        vel_m_s: float | None = None,
        cog_deg: float | None = None,
    ) -> bytes:
        """HIL_GPS: one GPS fix. WGS84 lat/lon in degrees (sent as degE7), MSL altitude in m
        (sent as mm), NED velocity in m/s (sent as cm/s). ``hdop``/``vdop`` are dilutions of
        precision (unitless; sent x100 as eph/epv per the MAVLink definition; NaN -> 'unknown').
        Ground speed and course over ground default to the ones of (vn, ve). ``yaw_deg`` None
        means 'not available' (0 on the wire; north is sent as 36000)."""
        if vel_m_s is None:
            vel_m_s = math.hypot(vn_m_s, ve_m_s)
        if cog_deg is None:
            cog_deg = math.degrees(math.atan2(ve_m_s, vn_m_s))
        cog = 65535 if cog_deg != cog_deg else _sat_int((cog_deg % 360.0) * 100.0, 0, 35999, "cog")
        # 0 on the wire means 'not available', so north is sent as 36000
        yaw = 0 if yaw_deg is None else (
            _sat_int((yaw_deg % 360.0) * 100.0, 0, 36000, "yaw") or 36000)
        eph = 65535 if hdop != hdop else _sat_int(hdop * 100.0, 0, 65534, "eph")
        epv = 65535 if vdop != vdop else _sat_int(vdop * 100.0, 0, 65534, "epv")
        mav = self._mav
        seq = mav.seq
        frame = _WF_HIL_GPS.frame(
            seq, self.system_id, self.component_id, time_usec,
            _sat_int(lat_deg * 1e7, -900_000_000, 900_000_000, "lat"),
            _sat_int(lon_deg * 1e7, -1_800_000_000, 1_800_000_000, "lon"),
            _sat_int(alt_msl_m * 1000.0, -2**31, 2**31 - 1, "alt"),
            eph, epv,
            _sat_int(vel_m_s * 100.0, 0, 65534, "vel"),
            _sat_int(vn_m_s * 100.0, -32768, 32767, "vn"),
            _sat_int(ve_m_s * 100.0, -32768, 32767, "ve"),
            _sat_int(vd_m_s * 100.0, -32768, 32767, "vd"),
            cog, fix_type, satellites_visible, gps_id, yaw)
        mav.seq = (seq + 1) & 0xFF
        return frame

    def hil_state_quaternion(
        self,
        time_usec: int,
        q_wxyz: tuple[float, float, float, float],
        rollspeed_rad_s: float, pitchspeed_rad_s: float, yawspeed_rad_s: float,
        lat_deg: float, lon_deg: float, alt_msl_m: float,
        vn_m_s: float, ve_m_s: float, vd_m_s: float,
        ind_airspeed_m_s: float, true_airspeed_m_s: float,
        xacc_m_s2: float, yacc_m_s2: float, zacc_m_s2: float,
    ) -> bytes:
        """HIL_STATE_QUATERNION (truth, for logs and tests): attitude quaternion [w, x, y, z]
        body -> NED, body rates rad/s, position (degE7, mm on the wire), NED velocity
        (cm/s on the wire), airspeeds (cm/s on the wire), body specific force in m/s^2
        (sent in mG, 1 mG = 9.80665e-3 m/s^2)."""
        k = 1000.0 / G0_M_S2
        mav = self._mav
        seq = mav.seq
        frame = _WF_HIL_STATE_QUATERNION.frame(
            seq, self.system_id, self.component_id,
            time_usec, q_wxyz[0], q_wxyz[1], q_wxyz[2], q_wxyz[3],
            rollspeed_rad_s, pitchspeed_rad_s, yawspeed_rad_s,
            _sat_int(lat_deg * 1e7, -900_000_000, 900_000_000, "lat"),
            _sat_int(lon_deg * 1e7, -1_800_000_000, 1_800_000_000, "lon"),
            _sat_int(alt_msl_m * 1000.0, -2**31, 2**31 - 1, "alt"),
            _sat_int(vn_m_s * 100.0, -32768, 32767, "vx"),
            _sat_int(ve_m_s * 100.0, -32768, 32767, "vy"),
            _sat_int(vd_m_s * 100.0, -32768, 32767, "vz"),
            _sat_int(ind_airspeed_m_s * 100.0, 0, 65535, "ind_airspeed"),
            _sat_int(true_airspeed_m_s * 100.0, 0, 65535, "true_airspeed"),
            _sat_int(xacc_m_s2 * k, -32768, 32767, "xacc"),
            _sat_int(yacc_m_s2 * k, -32768, 32767, "yacc"),
            _sat_int(zacc_m_s2 * k, -32768, 32767, "zacc"))
        mav.seq = (seq + 1) & 0xFF
        return frame

    def fuel_flow(self, consumed_ml: float, flow_ml_h: float, battery_id: int = 0) -> bytes:
        """BATTERY_STATUS as a fuel-flow sensor (ArduPilot's fuel-flow battery-monitor
        convention: 1 mAh = 1 ml, 1 A = 1 L/h). ``consumed_ml``: fuel counted through the feed
        line since start (sent as current_consumed, whole ml); ``flow_ml_h``: the flow now
        (sent as current_battery in cA = 10 ml/h). Function PROPULSION, type UNKNOWN,
        temperature and cell voltages 'unknown' (INT16_MAX / UINT16_MAX), energy_consumed -1
        and battery_remaining -1: a flow sensor does not know the tank."""
        mav = self._mav
        frame = mav.battery_status_encode(
            battery_id, mavlink.MAV_BATTERY_FUNCTION_PROPULSION, mavlink.MAV_BATTERY_TYPE_UNKNOWN,
            32767, _UNKNOWN_VOLTAGES,
            _sat_int(flow_ml_h * 0.1, 0, 32767, "current_battery"),
            _sat_int(consumed_ml, 0, 2**31 - 1, "current_consumed"), -1, -1,
        ).pack(mav)
        mav.seq = (mav.seq + 1) & 0xFF
        return frame

    def hil_actuator_controls(
        self,
        time_usec: int,
        controls: tuple[float, ...] | list[float],
        armed: bool,
        lockstep: bool = True,
        extra_mode_flags: int = 0,
    ) -> bytes:
        """HIL_ACTUATOR_CONTROLS (autopilot side). ``controls``: up to 16 values in the channel
        map of the module docstring (missing ones are sent as 0). In lockstep, ``time_usec``
        echoes the time_usec of the HIL_SENSOR sample these controls answer."""
        n = len(controls)
        if n > N_CONTROLS:
            raise ValueError(f"{n} controls, at most {N_CONTROLS}")
        mode = (MODE_FLAG_ARMED if armed else 0) | (extra_mode_flags & 0xFF & ~MODE_FLAG_ARMED)
        mav = self._mav
        seq = mav.seq
        frame = _WF_HIL_ACTUATOR_CONTROLS.frame(
            seq, self.system_id, self.component_id, time_usec, FLAG_LOCKSTEP if lockstep else 0,
            *controls, *_ZERO_CONTROLS[n:], mode)
        mav.seq = (seq + 1) & 0xFF
        return frame

    def heartbeat(
        self,
        mav_type: int = mavlink.MAV_TYPE_HELICOPTER,
        autopilot: int = mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
        base_mode: int = 0,
        custom_mode: int = 0,
        system_status: int = mavlink.MAV_STATE_ACTIVE,
    ) -> bytes:
        """HEARTBEAT (the autopilot's 'peer alive' on the HIL link)."""
        return self._finish(self._mav.heartbeat_encode(
            mav_type, autopilot, base_mode, custom_mode, system_status, 3))


def sitl_encoder(instance: int) -> HilEncoder:
    """Encoder with the SITL identity of instance N (system N + 1, component 200)."""
    return HilEncoder(*sitl_identity(instance))


def autopilot_encoder(instance: int) -> HilEncoder:
    """Encoder with the autopilot identity of instance N (system N + 1, component 1)."""
    return HilEncoder(*autopilot_identity(instance))


# --- decoded messages ---------------------------------------------------------------------------

class ActuatorControls(NamedTuple):
    """An accepted HIL_ACTUATOR_CONTROLS. ``controls``: 16 floats, channel map in the module
    docstring; ``mode``: MAV_MODE_FLAG bits; ``flags``: HIL_ACTUATOR_CONTROLS_FLAGS bits."""

    time_usec: int
    controls: tuple[float, ...]
    mode: int
    flags: int
    system_id: int
    component_id: int

    @property
    def armed(self) -> bool:
        return bool(self.mode & MODE_FLAG_ARMED)

    @property
    def lockstep(self) -> bool:
        return bool(self.flags & FLAG_LOCKSTEP)


class Heartbeat(NamedTuple):
    """A HEARTBEAT from the peer (fields as in MAVLink)."""

    system_id: int
    component_id: int
    type: int
    autopilot: int
    base_mode: int
    custom_mode: int
    system_status: int
    mavlink_version: int


class HilSensorSample(NamedTuple):
    """A decoded HIL_SENSOR (units as in :meth:`HilEncoder.hil_sensor`)."""

    time_usec: int
    xacc_m_s2: float
    yacc_m_s2: float
    zacc_m_s2: float
    xgyro_rad_s: float
    ygyro_rad_s: float
    zgyro_rad_s: float
    xmag_gauss: float
    ymag_gauss: float
    zmag_gauss: float
    abs_pressure_hpa: float
    diff_pressure_hpa: float
    pressure_alt_m: float
    temperature_degc: float
    fields_updated: int
    sensor_id: int
    system_id: int
    component_id: int


class HilGpsFix(NamedTuple):
    """A decoded HIL_GPS in SI units; 'unknown' wire values (UINT16_MAX, yaw 0) become NaN."""

    time_usec: int
    fix_type: int
    lat_deg: float
    lon_deg: float
    alt_msl_m: float
    hdop: float
    vdop: float
    vel_m_s: float
    vn_m_s: float
    ve_m_s: float
    vd_m_s: float
    cog_deg: float
    satellites_visible: int
    gps_id: int
    yaw_deg: float
    system_id: int
    component_id: int


class HilStateQuaternion(NamedTuple):
    """A decoded HIL_STATE_QUATERNION in SI units (accelerations back from mG to m/s^2)."""

    time_usec: int
    q_wxyz: tuple[float, float, float, float]
    rollspeed_rad_s: float
    pitchspeed_rad_s: float
    yawspeed_rad_s: float
    lat_deg: float
    lon_deg: float
    alt_msl_m: float
    vn_m_s: float
    ve_m_s: float
    vd_m_s: float
    ind_airspeed_m_s: float
    true_airspeed_m_s: float
    xacc_m_s2: float
    yacc_m_s2: float
    zacc_m_s2: float
    system_id: int
    component_id: int


class HilFuelFlow(NamedTuple):
    """A decoded fuel-flow BATTERY_STATUS (see :meth:`HilEncoder.fuel_flow`): fuel counted
    since start (ml) and the flow now (ml/h; NaN when the sender says 'not measured', -1).
    BATTERY_STATUS carries no time stamp: there is no stale rule for it."""

    consumed_ml: float
    flow_ml_h: float
    battery_id: int
    system_id: int
    component_id: int


# --- datagram scanning ----------------------------------------------------------------------------

@dataclass(slots=True)
class LinkStats:
    """Counters of one receiver (see the module docstring for the exact meaning of each)."""

    datagrams: int = 0
    frames: int = 0  # valid frames (CRC ok), of any type
    accepted: int = 0
    heartbeats: int = 0
    malformed: int = 0
    bad_crc: int = 0
    foreign: int = 0
    wrong_system: int = 0
    stale: int = 0
    ahead: int = 0
    invalid: int = 0
    discarded_bytes: int = 0

    def as_dict(self) -> dict[str, int]:
        return {f.name: getattr(self, f.name) for f in fields(self)}


_STX_V2 = 0xFD
_STX_V1 = 0xFE
_CRC_EXTRA = {msgid: cls.crc_extra for msgid, cls in mavlink.mavlink_map.items()}

_HB = mavlink.MAVLink_heartbeat_message.unpacker
_HAC = mavlink.MAVLink_hil_actuator_controls_message.unpacker
_HS = mavlink.MAVLink_hil_sensor_message.unpacker
_HG = mavlink.MAVLink_hil_gps_message.unpacker
_HSQ = mavlink.MAVLink_hil_state_quaternion_message.unpacker
_BS = mavlink.MAVLink_battery_status_message.unpacker

# the field orders the unpacking below relies on (guard against a dialect change)
assert mavlink.MAVLink_hil_actuator_controls_message.ordered_fieldnames == [
    "time_usec", "flags", "controls", "mode"]
assert mavlink.MAVLink_heartbeat_message.ordered_fieldnames == [
    "custom_mode", "type", "autopilot", "base_mode", "system_status", "mavlink_version"]
assert mavlink.MAVLink_hil_sensor_message.ordered_fieldnames == [
    "time_usec", "xacc", "yacc", "zacc", "xgyro", "ygyro", "zgyro", "xmag", "ymag", "zmag",
    "abs_pressure", "diff_pressure", "pressure_alt", "temperature", "fields_updated", "id"]
assert mavlink.MAVLink_hil_gps_message.ordered_fieldnames == [
    "time_usec", "lat", "lon", "alt", "eph", "epv", "vel", "vn", "ve", "vd", "cog", "fix_type",
    "satellites_visible", "id", "yaw"]
assert mavlink.MAVLink_hil_state_quaternion_message.ordered_fieldnames == [
    "time_usec", "attitude_quaternion", "rollspeed", "pitchspeed", "yawspeed", "lat", "lon",
    "alt", "vx", "vy", "vz", "ind_airspeed", "true_airspeed", "xacc", "yacc", "zacc"]
assert mavlink.MAVLink_battery_status_message.ordered_fieldnames[:6] == [
    "current_consumed", "energy_consumed", "temperature", "voltages", "current_battery", "id"]
assert _BS.size == 54  # with the MAVLink 2 extensions


class _DatagramReceiver:
    """Splits one datagram into CRC-valid MAVLink frames and hands each to ``_dispatch``."""

    def __init__(self, system_id: int | None, component_id: int | None) -> None:
        self.system_id = system_id
        self.component_id = component_id
        self.stats = LinkStats()
        self.last_heartbeat: Heartbeat | None = None

    def _dispatch(self, msgid: int, sysid: int, compid: int, payload: bytes, out: list) -> None:
        raise NotImplementedError

    def feed(self, data: bytes | bytearray | memoryview) -> list:
        """Scan one UDP datagram; return the accepted messages in arrival order. Never raises
        on the content of ``data``."""
        stats = self.stats
        stats.datagrams += 1
        try:
            data = bytes(data)
        except TypeError:
            stats.malformed += 1
            return []
        out: list = []
        crc_extras = _CRC_EXTRA
        split = _split
        if split is not None:
            # compiled: a datagram that is exactly a run of valid MAVLink 2 frames (what both
            # sides send); anything else takes the general scan below (its error accounting)
            got = split(data, crc_extras)
            if got is not None:
                stats.frames += len(got)
                dispatch = self._dispatch
                for msgid, sysid, compid, payload in got:
                    dispatch(msgid, sysid, compid, payload, out)
                return out
        n = len(data)
        crc = crc16_mcrf4xx
        # the common datagram: exactly one unsigned MAVLink 2 frame (what both sides send);
        # anything else, or a failed check, takes the general scan below
        if split is None and n >= 12 and data[0] == _STX_V2 and not data[2] and n == 12 + data[1]:
            msgid = data[7] | (data[8] << 8) | (data[9] << 16)
            extra = crc_extras.get(msgid)
            if extra is not None and crc(bytes((extra,)), crc(data[1:n - 2])) == data[n - 2] | (data[n - 1] << 8):
                stats.frames += 1
                self._dispatch(msgid, data[5], data[6], data[10:n - 2], out)
                return out
        pos = 0
        in_error = False  # inside a run of rejected bytes (counted once)
        while pos < n:
            stx = data[pos]
            if stx != _STX_V2 and stx != _STX_V1:
                a = data.find(b"\xfd", pos)
                b = data.find(b"\xfe", pos)
                nxt = n if a < 0 and b < 0 else (b if a < 0 else (a if b < 0 else min(a, b)))
                stats.discarded_bytes += nxt - pos
                if not in_error:
                    stats.malformed += 1
                    in_error = True
                pos = nxt
                continue
            # a candidate frame starts at pos
            fail_crc = False
            if stx == _STX_V2:
                if n - pos >= 12 and not data[pos + 2] & 0xFE:
                    plen = data[pos + 1]
                    end = pos + 10 + plen  # end of payload = start of checksum
                    flen = 12 + plen + (13 if data[pos + 2] & 1 else 0)
                    msgid = data[pos + 7] | (data[pos + 8] << 8) | (data[pos + 9] << 16)
                    sysid = data[pos + 5]
                    compid = data[pos + 6]
                    poff = pos + 10
                else:
                    flen = 0
            else:
                if n - pos >= 8:
                    plen = data[pos + 1]
                    end = pos + 6 + plen
                    flen = 8 + plen
                    msgid = data[pos + 5]
                    sysid = data[pos + 3]
                    compid = data[pos + 4]
                    poff = pos + 6
                else:
                    flen = 0
            if flen and pos + flen <= n:
                extra = crc_extras.get(msgid)
                if extra is not None:
                    c = crc(bytes((extra,)), crc(data[pos + 1:end]))
                    if c == data[end] | (data[end + 1] << 8):
                        in_error = False
                        stats.frames += 1
                        self._dispatch(msgid, sysid, compid, data[poff:end], out)
                        pos += flen
                        continue
                    fail_crc = True
            # invalid candidate: drop its start marker and rescan from the next byte
            stats.discarded_bytes += 1
            if not in_error:
                if fail_crc:
                    stats.bad_crc += 1
                else:
                    stats.malformed += 1
                in_error = True
            pos += 1
        return out

    def _system_ok(self, sysid: int, compid: int) -> bool:
        if (self.system_id is not None and sysid != self.system_id) or (
                self.component_id is not None and compid != self.component_id):
            self.stats.wrong_system += 1
            return False
        return True

    def _heartbeat(self, sysid: int, compid: int, payload: bytes) -> None:
        if len(payload) < 9:
            payload = payload + bytes(9 - len(payload))
        custom_mode, mav_type, autopilot, base_mode, status, version = _HB.unpack_from(payload)
        self.last_heartbeat = Heartbeat(
            sysid, compid, mav_type, autopilot, base_mode, custom_mode, status, version)
        self.stats.heartbeats += 1


class HilReceiver(_DatagramReceiver):
    """SITL side of the HIL link: accepts HIL_ACTUATOR_CONTROLS, notes HEARTBEATs.

    ``system_id`` / ``component_id``: if not None, frames from other senders are counted as
    ``wrong_system`` and ignored (HEARTBEATs too). Use the autopilot's identity.

    Stale rule (exact). Let ``L`` be the time_usec of the last accepted controls (none at start
    or after :meth:`reset`) and ``E`` the time_usec set with :meth:`expect` (None = free run).
    A valid HIL_ACTUATOR_CONTROLS from the right sender with time ``t`` is

    * with ``E`` set (lockstep): *accepted* iff ``t == E`` and ``t > L``; *stale* iff
      ``t < E``, or ``t == E`` and already accepted (``t <= L``); *ahead* iff ``t > E``;
    * with ``E`` None (free run): *accepted* iff ``t > L`` (strictly newer); else *stale*.

    So in lockstep exactly one message per expected step is accepted; duplicates, replays and
    answers to older steps are stale; an answer for a step the SITL has not reached is ahead.
    An otherwise acceptable message whose controls are not all finite is counted ``invalid``
    and not accepted (the SITL keeps waiting). HEARTBEATs update :attr:`last_heartbeat` and
    ``stats.heartbeats`` (peer alive) and are never controls.
    """

    def __init__(self, system_id: int | None = None, component_id: int | None = None) -> None:
        super().__init__(system_id, component_id)
        self.expected_time_usec: int | None = None
        self.last_accepted_time_usec: int | None = None
        self.last_controls: ActuatorControls | None = None

    def expect(self, time_usec: int | None) -> None:
        """Set the time_usec of the step the SITL waits for (None: free run, any newer one).
        Raises ValueError if it is not after the last accepted time."""
        if time_usec is not None and self.last_accepted_time_usec is not None and (
                time_usec <= self.last_accepted_time_usec):
            raise ValueError(
                f"expected time_usec {time_usec} is not after the last accepted "
                f"{self.last_accepted_time_usec}; call reset() when sim time restarts")
        self.expected_time_usec = time_usec

    @property
    def waiting(self) -> bool:
        """True while an expected step is set and its controls have not been accepted."""
        e = self.expected_time_usec
        return e is not None and e != self.last_accepted_time_usec

    def reset(self) -> None:
        """Forget the last accepted time and the expectation (sim time restarted)."""
        self.expected_time_usec = None
        self.last_accepted_time_usec = None
        self.last_controls = None

    def _dispatch(self, msgid: int, sysid: int, compid: int, payload: bytes, out: list) -> None:
        stats = self.stats
        if msgid == MSG_ID_HIL_ACTUATOR_CONTROLS:
            if not self._system_ok(sysid, compid):
                return
            if len(payload) < 81:
                payload = payload + bytes(81 - len(payload))
            v = _HAC.unpack_from(payload)
            t = v[0]
            last = self.last_accepted_time_usec
            e = self.expected_time_usec
            if e is None:
                if last is not None and t <= last:
                    stats.stale += 1
                    return
            elif t != e or (last is not None and t <= last):
                if t > e:
                    stats.ahead += 1
                else:
                    stats.stale += 1
                return
            controls = v[2:18]
            if not math.isfinite(sum(controls)):  # float32 values cannot overflow the sum
                stats.invalid += 1
                return
            msg = ActuatorControls(t, controls, v[18], v[1], sysid, compid)
            self.last_accepted_time_usec = t
            self.last_controls = msg
            stats.accepted += 1
            out.append(msg)
        elif msgid == MSG_ID_HEARTBEAT:
            if self._system_ok(sysid, compid):
                self._heartbeat(sysid, compid, payload)
        else:
            stats.foreign += 1


class SensorReceiver(_DatagramReceiver):
    """Autopilot side of the HIL link: accepts HIL_SENSOR, HIL_GPS, HIL_STATE_QUATERNION and
    the fuel-flow BATTERY_STATUS (:class:`HilFuelFlow`).

    Each stamped type must be strictly newer (time_usec) than the last accepted one of the
    same type, else it is counted ``stale``; a HIL_SENSOR with a non-finite IMU value is
    ``invalid``, and so is a BATTERY_STATUS with current_consumed < 0 or current_battery < -1
    (BATTERY_STATUS has no stamp, so no stale rule).
    ``system_id`` / ``component_id`` filter the sender (use the SITL's identity). HEARTBEATs
    are noted as for :class:`HilReceiver`; other types are ``foreign``.
    """

    def __init__(self, system_id: int | None = None, component_id: int | None = None) -> None:
        super().__init__(system_id, component_id)
        self.last_sensor_time_usec = -1
        self.last_gps_time_usec = -1
        self.last_state_time_usec = -1

    def reset(self) -> None:
        """Forget the last accepted times (sim time restarted)."""
        self.last_sensor_time_usec = -1
        self.last_gps_time_usec = -1
        self.last_state_time_usec = -1

    def _dispatch(self, msgid: int, sysid: int, compid: int, payload: bytes, out: list) -> None:
        stats = self.stats
        if msgid == MSG_ID_HIL_SENSOR:
            if not self._system_ok(sysid, compid):
                return
            if len(payload) < 65:
                payload = payload + bytes(65 - len(payload))
            v = _HS.unpack_from(payload)
            if v[0] <= self.last_sensor_time_usec:
                stats.stale += 1
                return
            if not math.isfinite(sum(v[1:7])):
                stats.invalid += 1
                return
            self.last_sensor_time_usec = v[0]
            out.append(HilSensorSample(*v, sysid, compid))
        elif msgid == MSG_ID_HIL_GPS:
            if not self._system_ok(sysid, compid):
                return
            if len(payload) < 39:
                payload = payload + bytes(39 - len(payload))
            (t, lat, lon, alt, eph, epv, vel, vn, ve, vd, cog, fix, sats, gid,
             yaw) = _HG.unpack_from(payload)
            if t <= self.last_gps_time_usec:
                stats.stale += 1
                return
            self.last_gps_time_usec = t
            nan = math.nan
            out.append(HilGpsFix(
                t, fix, lat * 1e-7, lon * 1e-7, alt * 1e-3,
                nan if eph == 65535 else eph * 0.01, nan if epv == 65535 else epv * 0.01,
                nan if vel == 65535 else vel * 0.01, vn * 0.01, ve * 0.01, vd * 0.01,
                nan if cog == 65535 else cog * 0.01, sats, gid,
                nan if yaw == 0 else (0.0 if yaw == 36000 else yaw * 0.01), sysid, compid))
        elif msgid == MSG_ID_HIL_STATE_QUATERNION:
            if not self._system_ok(sysid, compid):
                return
            if len(payload) < 64:
                payload = payload + bytes(64 - len(payload))
            v = _HSQ.unpack_from(payload)
            if v[0] <= self.last_state_time_usec:
                stats.stale += 1
                return
            self.last_state_time_usec = v[0]
            k = G0_M_S2 * 1e-3
            out.append(HilStateQuaternion(
                v[0], v[1:5], v[5], v[6], v[7], v[8] * 1e-7, v[9] * 1e-7, v[10] * 1e-3,
                v[11] * 0.01, v[12] * 0.01, v[13] * 0.01, v[14] * 0.01, v[15] * 0.01,
                v[16] * k, v[17] * k, v[18] * k, sysid, compid))
        elif msgid == MSG_ID_BATTERY_STATUS:
            if not self._system_ok(sysid, compid):
                return
            if len(payload) < 54:
                payload = payload + bytes(54 - len(payload))
            v = _BS.unpack_from(payload)
            consumed, current = v[0], v[13]
            if consumed < 0 or current < -1:  # -1 consumed: 'not provided', no use to a gauge
                stats.invalid += 1
                return
            out.append(HilFuelFlow(float(consumed), math.nan if current == -1 else current * 10.0,
                                   v[14], sysid, compid))
        elif msgid == MSG_ID_HEARTBEAT:
            if self._system_ok(sysid, compid):
                self._heartbeat(sysid, compid, payload)
            return
        else:
            stats.foreign += 1
            return
        stats.accepted += 1


__all__ = [
    "AUTOPILOT_COMPONENT_ID", "CH_COL", "CH_LAT", "CH_LON", "CH_PED", "CH_THROTTLE", "DIALECT",
    "FLAG_LOCKSTEP", "GPS_FIX_2D", "GPS_FIX_3D", "GPS_FIX_NONE", "HIL_BASE_PORT",
    "HIL_SENSOR_ALL", "HIL_SENSOR_BARO", "HIL_SENSOR_DIFF_PRESSURE", "HIL_SENSOR_IMU",
    "HIL_SENSOR_MAG", "HIL_SENSOR_RESET", "MODE_FLAG_ARMED", "N_CONTROLS", "SITL_COMPONENT_ID",
    "ActuatorControls", "Heartbeat", "HilEncoder", "HilFuelFlow", "HilGpsFix", "HilReceiver",
    "HilSensorSample", "HilStateQuaternion", "LinkStats", "SensorReceiver",
    "autopilot_encoder", "autopilot_identity", "crc16_mcrf4xx", "hil_port_for_instance",
    "sitl_encoder", "sitl_identity", "system_id_for_instance",
]
