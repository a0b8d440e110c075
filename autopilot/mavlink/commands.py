"""GCS commands -> :class:`autopilot.vehicle_api.VehicleCommands` calls (no sockets, no clocks).

:class:`CommandHandler.handle` takes one decoded message from one link together with that
link's :class:`~autopilot.mavlink.telemetry.LinkStreams`, the current status snapshot and the
sim time, and fills an :class:`Outbox` (replies for the requesting link, broadcasts for all,
texts to report).  The facade (:mod:`autopilot.mavlink.gcs`) does the sending.

Messages (ArduPilot Copter behaviour unless said otherwise)
-----------------------------------------------------------
* COMMAND_LONG / COMMAND_INT addressed to us (target system ours or 0, component ours or 0)
  -> one COMMAND_ACK (result from the :class:`CommandResult`, target = the sender).  Unknown
  commands -> MAV_RESULT_UNSUPPORTED.  Long commands (NAV_TAKEOFF, NAV_LAND, DO_LAND_START)
  follow the command protocol's IN_PROGRESS sequence instead (:mod:`autopilot.mavlink.progress`):
  accepted -> IN_PROGRESS (progress 0) at once, IN_PROGRESS updates every 0.5 s of sim time
  from :meth:`CommandHandler.tick`, then one final ACK (ACCEPTED at the altitude / landed and
  disarmed, FAILED when the vehicle leaves the operation), all to the sender on the link it
  used; an identical retry while one runs is answered IN_PROGRESS and does not restart it;
  a rejection stays one final ACK; a land command on the ground is one ACCEPTED.  Any other
  command the vehicle answers IN_PROGRESS gets that single ACK (no completion is tracked).
* SET_MODE -> like DO_SET_MODE, acknowledged with ``command`` = 11 (the SET_MODE message id),
  as ArduPilot does.
* SET_POSITION_TARGET_LOCAL_NED / _GLOBAL_INT -> goto_ned / goto_global / set_velocity_ned /
  set_yaw (no ACK, as in MAVLink). Type-mask handling as Copter's GUIDED: any position bit
  set -> position ignored, likewise velocity, acceleration; position (with or without
  velocity, acceleration ignored) -> go to the position (velocity feed-forward is not part
  of the seam and is dropped); velocity only -> velocity; yaw and yaw rate unless their bits
  are set.  Frames: LOCAL_NED (x/y/z from the EKF origin, as ArduPilot since 4.1 and as
  LOCAL_POSITION_NED reports them),
  LOCAL_OFFSET_NED (offset from the current position), BODY_NED (body-yaw-rotated x/y, z
  offset, relative yaw), BODY_OFFSET_NED (same); GLOBAL/GLOBAL_INT (altitude AMSL),
  GLOBAL_RELATIVE_ALT(_INT) (altitude above home); other frames are ignored.  Extension:
  a target with position, velocity and acceleration all ignored but a yaw set is a
  ``set_yaw`` while in GUIDED (ArduPilot stops in place instead).  The vehicle enforces
  "GUIDED only" for positions and velocities (the flight core answers DENIED otherwise;
  there is no ACK to carry that).  Global targets go to ``goto_global``; if that answers
  UNSUPPORTED and the EKF origin is known, the point is converted to NED from the origin
  and sent to ``goto_ned``.
* REQUEST_DATA_STREAM -> the requesting link's group rate (start_stop 0 stops the group).
* FILE_TRANSFER_PROTOCOL -> NAK (ERR_UnknownCommand) for every request, so MAVProxy's
  parameter download falls back to PARAM_REQUEST_LIST at once (FTP is not in
  AUTOPILOT_VERSION capabilities, so QGroundControl and MAVSDK do not try it).
* TIMESYNC requests (tc1 == 0) -> answered with tc1 = our sim time in ns.

Commands served
---------------
COMPONENT_ARM_DISARM (param1 1 arm / 0 disarm, param2 21196 force), DO_SET_MODE (base mode
with CUSTOM_MODE_ENABLED + Copter custom mode number; base mode 128 alone = safety switch,
accepted as a no-op; anything else DENIED; unknown mode numbers FAILED with "No such mode"),
DO_SET_STANDARD_MODE (POSITION_HOLD -> LOITER, ALTITUDE_HOLD -> ALT_HOLD, SAFE_RECOVERY ->
RTL, MISSION -> AUTO, LAND -> LAND; others DENIED), NAV_TAKEOFF (altitude above home: param7
/ z; IN_PROGRESS until at the altitude; accepted during the rotor run-up too, the climb
starting when the rotor is at speed), NAV_LAND and DO_LAND_START (LAND mode; IN_PROGRESS
until landed and disarmed), NAV_RETURN_TO_LAUNCH (a mode change: one ACK, not tracked),
NAV_LOITER_UNLIM (-> LOITER), CONDITION_YAW,
DO_CHANGE_SPEED (types 0/1; climb/descent speed types UNSUPPORTED; speed <= 0 FAILED),
DO_REPOSITION (GUIDED, or any mode with MAV_DO_REPOSITION_FLAGS_CHANGE_MODE -> GUIDED first;
lat/lon 0/0 = here; yaw ignored as ArduPilot does; param1 > 0 sets the speed; COMMAND_LONG
form: param5/6 degrees, param7 above home), DO_SET_HOME (param1 1 or lat/lon 0/0 = current
position; COMMAND_LONG altitude AMSL; COMMAND_INT per frame), MISSION_START (armed only ->
AUTO; param1 > 0 sets the current item first), DO_SET_MISSION_CURRENT, SET_MESSAGE_INTERVAL
(per link; unknown message ids DENIED with a STATUSTEXT, as ArduPilot), GET_MESSAGE_INTERVAL,
REQUEST_MESSAGE (message sent once after the ACK on the requesting link; AVAILABLE_MODES with
param2 0 = all / index; HOME_POSITION FAILED while home is unknown; unknown ids FAILED, as
ArduPilot), GET_HOME_POSITION (HOME_POSITION + GPS_GLOBAL_ORIGIN), REQUEST_AUTOPILOT_CAPABILITIES
(param1 1), PREFLIGHT_REBOOT_SHUTDOWN (param1 1 or 3: the caller's reboot callback, called
after the ACK is sent; FAILED while armed; UNSUPPORTED without a callback or for shutdown).
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from autopilot.mavlink import telemetry as tm
from autopilot.mavlink.progress import CommandProgress, ProgressOutput, command_key
from autopilot.mavlink.wire import MAV, addressed_to, source_of
from autopilot.vehicle_api import MODE_NAMES, CommandResult, VehicleCommands, VehicleStatus

log = logging.getLogger(__name__)

ACCEPTED = MAV.MAV_RESULT_ACCEPTED
TEMPORARILY_REJECTED = MAV.MAV_RESULT_TEMPORARILY_REJECTED
DENIED = MAV.MAV_RESULT_DENIED
UNSUPPORTED = MAV.MAV_RESULT_UNSUPPORTED
FAILED = MAV.MAV_RESULT_FAILED
IN_PROGRESS = MAV.MAV_RESULT_IN_PROGRESS

FORCE_MAGIC = 21196.0
MSG_ID_SET_MODE = MAV.MAVLINK_MSG_ID_SET_MODE

# type_mask bits (POSITION_TARGET_TYPEMASK)
POS_IGNORE = 0b111
VEL_IGNORE = 0b111000
ACC_IGNORE = 0b111000000
YAW_IGNORE = 1 << 10
YAW_RATE_IGNORE = 1 << 11

FRAME_LOCAL_NED = MAV.MAV_FRAME_LOCAL_NED
FRAME_LOCAL_OFFSET_NED = MAV.MAV_FRAME_LOCAL_OFFSET_NED
FRAME_BODY_NED = MAV.MAV_FRAME_BODY_NED
FRAME_BODY_OFFSET_NED = MAV.MAV_FRAME_BODY_OFFSET_NED
LOCAL_FRAMES = frozenset({FRAME_LOCAL_NED, FRAME_LOCAL_OFFSET_NED, FRAME_BODY_NED,
                          FRAME_BODY_OFFSET_NED})
BODY_FRAMES = frozenset({FRAME_BODY_NED, FRAME_BODY_OFFSET_NED})
AMSL_FRAMES = frozenset({MAV.MAV_FRAME_GLOBAL, MAV.MAV_FRAME_GLOBAL_INT})
RELATIVE_FRAMES = frozenset({MAV.MAV_FRAME_GLOBAL_RELATIVE_ALT,
                             MAV.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT})

# FTP (MAVLink FTP payload header: seq u16, session, opcode, size, req_opcode,
# burst_complete, padding, offset u32, data)
FTP_OP_ACK = 128
FTP_OP_NAK = 129
FTP_ERR_UNKNOWN_COMMAND = 7
FTP_PAYLOAD_LEN = 251

C = MAV  # command ids below
CMD_ARM_DISARM = C.MAV_CMD_COMPONENT_ARM_DISARM
CMD_DO_SET_MODE = C.MAV_CMD_DO_SET_MODE
CMD_NAV_TAKEOFF = C.MAV_CMD_NAV_TAKEOFF
CMD_NAV_LAND = C.MAV_CMD_NAV_LAND
CMD_NAV_RTL = C.MAV_CMD_NAV_RETURN_TO_LAUNCH
CMD_NAV_LOITER_UNLIM = C.MAV_CMD_NAV_LOITER_UNLIM
CMD_CONDITION_YAW = C.MAV_CMD_CONDITION_YAW
CMD_SET_MESSAGE_INTERVAL = C.MAV_CMD_SET_MESSAGE_INTERVAL
CMD_GET_MESSAGE_INTERVAL = C.MAV_CMD_GET_MESSAGE_INTERVAL
CMD_REQUEST_MESSAGE = C.MAV_CMD_REQUEST_MESSAGE
CMD_GET_HOME_POSITION = C.MAV_CMD_GET_HOME_POSITION
CMD_DO_SET_HOME = C.MAV_CMD_DO_SET_HOME
CMD_DO_CHANGE_SPEED = C.MAV_CMD_DO_CHANGE_SPEED
CMD_DO_REPOSITION = C.MAV_CMD_DO_REPOSITION
CMD_MISSION_START = C.MAV_CMD_MISSION_START
CMD_DO_SET_MISSION_CURRENT = C.MAV_CMD_DO_SET_MISSION_CURRENT
CMD_REQUEST_AUTOPILOT_CAPABILITIES = C.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES
CMD_REBOOT_SHUTDOWN = C.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN
CMD_DO_SET_STANDARD_MODE = getattr(C, "MAV_CMD_DO_SET_STANDARD_MODE", 262)


@dataclass
class Outbox:
    """What handling one message produced: ``reply`` goes to the requesting link,
    ``broadcast`` to every link, ``texts`` ((severity, text), e.g. why a command failed)
    are reported by the facade as STATUSTEXT on every link."""

    reply: list[Any] = field(default_factory=list)
    broadcast: list[Any] = field(default_factory=list)
    texts: list[tuple[int, str]] = field(default_factory=list)


@dataclass
class Cmd:
    """COMMAND_LONG and COMMAND_INT in one shape.  ``x``/``y`` are degrees for commands with
    a location (COMMAND_INT x/y * 1e-7; COMMAND_LONG param5/6 as sent), ``z`` param7/z;
    ``frame`` is None for COMMAND_LONG."""

    command: int
    p1: float
    p2: float
    p3: float
    p4: float
    x: float
    y: float
    z: float
    frame: int | None
    sender: tuple[int, int]


@dataclass
class _Ctx:
    streams: Any
    status: VehicleStatus
    now_s: float
    out: Outbox
    after_ack: list[Any] = field(default_factory=list)
    before_ack: list[Any] = field(default_factory=list)
    route: Any = None  # where the message came from (opaque; the facade passes the link)


def _wrap_pi(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def _rotate_body_to_ne(x: float, y: float, psi: float) -> tuple[float, float]:
    c, s = math.cos(psi), math.sin(psi)
    return x * c - y * s, x * s + y * c


def _finite_or_none(v: float) -> float | None:
    f = float(v)
    return f if math.isfinite(f) else None


def _is(v: float, target: float) -> bool:
    return math.isfinite(v) and abs(v - target) < 1e-3


class CommandHandler:
    """See module docstring.

    ``mission_service``: the shared :class:`~autopilot.mavlink.mission.MissionService`
    (MISSION_START / DO_SET_MISSION_CURRENT); ``reboot_cb``: called (no arguments) by the
    facade after the ACK of an accepted reboot went out.
    """

    def __init__(self, vehicle: VehicleCommands, telemetry: tm.Telemetry, *,
                 system_id: int, component_id: int = 1, mission_service: Any = None,
                 reboot_cb: Callable[[], None] | None = None) -> None:
        self.vehicle = vehicle
        self.telemetry = telemetry
        self.system_id = int(system_id)
        self.component_id = int(component_id)
        self.mission_service = mission_service
        self.reboot_cb = reboot_cb
        self.reboot_requested = False
        self.mav = telemetry.mav
        #: IN_PROGRESS updates and final ACKs of NAV_TAKEOFF / NAV_LAND / DO_LAND_START
        self.progress = CommandProgress(self.mav)
        #: the last CommandResult of a SET_POSITION_TARGET_* (there is no ACK to carry it)
        self.last_target_result: CommandResult | None = None
        self._messages: dict[str, Callable[[Any, _Ctx], None]] = {
            "COMMAND_LONG": self._on_command_long,
            "COMMAND_INT": self._on_command_int,
            "SET_MODE": self._on_set_mode,
            "SET_POSITION_TARGET_LOCAL_NED": self._on_position_target_local,
            "SET_POSITION_TARGET_GLOBAL_INT": self._on_position_target_global,
            "REQUEST_DATA_STREAM": self._on_request_data_stream,
            "FILE_TRANSFER_PROTOCOL": self._on_ftp,
            "TIMESYNC": self._on_timesync,
        }
        self._commands: dict[int, Callable[[Cmd, _Ctx], Any]] = {
            CMD_ARM_DISARM: self._arm_disarm,
            CMD_DO_SET_MODE: self._do_set_mode,
            CMD_DO_SET_STANDARD_MODE: self._do_set_standard_mode,
            CMD_NAV_TAKEOFF: self._takeoff,
            CMD_NAV_LAND: lambda c, x: self.vehicle.land(),
            # MAVProxy's `land`: with no landing sequence in the mission, land here (LAND mode)
            C.MAV_CMD_DO_LAND_START: lambda c, x: self.vehicle.land(),
            CMD_NAV_RTL: lambda c, x: self.vehicle.return_to_launch(),
            CMD_NAV_LOITER_UNLIM: lambda c, x: self.vehicle.set_mode("LOITER"),
            CMD_CONDITION_YAW: self._condition_yaw,
            CMD_SET_MESSAGE_INTERVAL: self._set_message_interval,
            CMD_GET_MESSAGE_INTERVAL: self._get_message_interval,
            CMD_REQUEST_MESSAGE: self._request_message,
            CMD_GET_HOME_POSITION: self._get_home_position,
            CMD_DO_SET_HOME: self._do_set_home,
            CMD_DO_CHANGE_SPEED: self._do_change_speed,
            CMD_DO_REPOSITION: self._do_reposition,
            CMD_MISSION_START: self._mission_start,
            CMD_DO_SET_MISSION_CURRENT: self._do_set_mission_current,
            CMD_REQUEST_AUTOPILOT_CAPABILITIES: self._request_autopilot_capabilities,
            CMD_REBOOT_SHUTDOWN: self._reboot,
        }

    @property
    def handled_types(self) -> frozenset[str]:
        return frozenset(self._messages)

    @property
    def supported_commands(self) -> frozenset[int]:
        return frozenset(self._commands)

    # -- entry point ----------------------------------------------------------------------
    def handle(self, msg: Any, streams: Any, status: VehicleStatus, now_s: float,
               out: Outbox, route: Any = None) -> bool:
        """Handle ``msg`` (from a link whose schedule is ``streams``); False when not ours.
        ``route``: where later ACKs of a long command go (see :attr:`progress`)."""
        h = self._messages.get(msg.get_type())
        if h is None:
            return False
        h(msg, _Ctx(streams, status, float(now_s), out, route=route))
        return True

    def tick(self, status: VehicleStatus, now_s: float) -> ProgressOutput:
        """Progress updates and final ACKs of the long commands (every poll)."""
        return self.progress.tick(status, now_s)

    def _addressed(self, msg: Any) -> bool:
        return addressed_to(msg, self.system_id, self.component_id)

    # -- commands -------------------------------------------------------------------------
    def _on_command_long(self, msg: Any, ctx: _Ctx) -> None:
        if not self._addressed(msg):
            return
        cmd = Cmd(int(msg.command), msg.param1, msg.param2, msg.param3, msg.param4,
                  msg.param5, msg.param6, msg.param7, None, source_of(msg))
        self._run(cmd, ctx)

    def _on_command_int(self, msg: Any, ctx: _Ctx) -> None:
        if not self._addressed(msg):
            return
        cmd = Cmd(int(msg.command), msg.param1, msg.param2, msg.param3, msg.param4,
                  int(msg.x) * 1e-7, int(msg.y) * 1e-7, msg.z, int(msg.frame), source_of(msg))
        self._run(cmd, ctx)

    def _run(self, cmd: Cmd, ctx: _Ctx) -> None:
        tracked = self.progress.is_tracked(cmd.command)
        key = None
        if tracked:
            key = command_key(cmd.command, (cmd.p1, cmd.p2, cmd.p3, cmd.p4, cmd.x, cmd.y, cmd.z))
            progress = self.progress.repeat(cmd.command, key, cmd.sender, ctx.route)
            if progress is not None:  # a retry of the command in progress: not restarted
                ctx.out.reply.append(self.mav.command_ack_encode(
                    cmd.command, IN_PROGRESS, progress, 0, cmd.sender[0], cmd.sender[1]))
                return
        handler = self._commands.get(cmd.command)
        if handler is None:
            result: Any = UNSUPPORTED
        else:
            try:
                result = handler(cmd, ctx)
            except Exception:  # a faulty vehicle call must not take the link down
                log.exception("command %d failed", cmd.command)
                result = FAILED
        code, text = self._code(result)
        if text and code not in (ACCEPTED, IN_PROGRESS):
            ctx.out.texts.append((MAV.MAV_SEVERITY_WARNING, text))
        progress = 0
        if tracked and code in (ACCEPTED, IN_PROGRESS):
            code, progress = self.progress.start(cmd.command, key, cmd.sender, ctx.route,
                                                 ctx.status, ctx.now_s)
        ctx.out.reply.extend(ctx.before_ack)
        ctx.out.reply.append(self.mav.command_ack_encode(cmd.command, code, progress, 0,
                                                          cmd.sender[0], cmd.sender[1]))
        ctx.out.reply.extend(ctx.after_ack)

    @staticmethod
    def _code(result: Any) -> tuple[int, str]:
        if isinstance(result, CommandResult):
            return int(result.result), result.text
        return int(result), ""

    def _arm_disarm(self, cmd: Cmd, ctx: _Ctx) -> Any:
        force = _is(cmd.p2, FORCE_MAGIC)
        if _is(cmd.p1, 1.0):
            return self.vehicle.arm(force=force)
        if _is(cmd.p1, 0.0):
            return self.vehicle.disarm(force=force)
        return UNSUPPORTED

    def set_mode_common(self, base_mode: int, custom_mode: int, out: Outbox) -> Any:
        """ArduPilot's ``_set_mode_common`` (DO_SET_MODE and SET_MODE)."""
        if base_mode & MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            name = MODE_NAMES.get(int(custom_mode))
            if name is None:
                out.texts.append((MAV.MAV_SEVERITY_WARNING, f"No such mode {int(custom_mode)}"))
                return FAILED
            return self.vehicle.set_mode(name)
        if base_mode == MAV.MAV_MODE_FLAG_DECODE_POSITION_SAFETY:
            # safety switch on/off: SITL has no safety switch; accepted as a no-op
            return ACCEPTED if int(custom_mode) in (0, 1) else DENIED
        return DENIED

    def _do_set_mode(self, cmd: Cmd, ctx: _Ctx) -> Any:
        if not (math.isfinite(cmd.p1) and math.isfinite(cmd.p2)):
            return DENIED
        return self.set_mode_common(int(cmd.p1), int(cmd.p2), ctx.out)

    def _do_set_standard_mode(self, cmd: Cmd, ctx: _Ctx) -> Any:
        name = tm.MODE_OF_STANDARD.get(int(cmd.p1)) if math.isfinite(cmd.p1) else None
        if name is None:
            return DENIED
        return self.vehicle.set_mode(name)

    def _takeoff(self, cmd: Cmd, ctx: _Ctx) -> Any:
        alt = cmd.z if math.isfinite(cmd.z) else 0.0
        return self.vehicle.takeoff(float(alt))

    def _condition_yaw(self, cmd: Cmd, ctx: _Ctx) -> Any:
        relative = _is(cmd.p4, 1.0)
        if not (math.isfinite(cmd.p1) and 0.0 <= cmd.p1 <= 360.0
                and (relative or _is(cmd.p4, 0.0))):
            return FAILED
        yaw = math.radians(cmd.p1)
        if relative and cmd.p3 < 0:
            yaw = -yaw
        rate = math.radians(cmd.p2) if math.isfinite(cmd.p2) and cmd.p2 > 0 else None
        return self.vehicle.set_yaw(yaw if relative else _wrap_pi(yaw), rate, relative)

    def _set_message_interval(self, cmd: Cmd, ctx: _Ctx) -> Any:
        if not (math.isfinite(cmd.p1) and math.isfinite(cmd.p2)) or ctx.streams is None:
            return DENIED
        msg_id = int(cmd.p1)
        if not ctx.streams.set_interval_us(msg_id, cmd.p2):
            ctx.out.texts.append((MAV.MAV_SEVERITY_INFO,
                                  f"No ap_message for mavlink id ({msg_id})"))
            return DENIED
        return ACCEPTED

    def _get_message_interval(self, cmd: Cmd, ctx: _Ctx) -> Any:
        if not math.isfinite(cmd.p1) or ctx.streams is None:
            return DENIED
        msg_id = int(cmd.p1)
        ctx.before_ack.append(self.mav.message_interval_encode(msg_id,
                                                               ctx.streams.interval_us(msg_id)))
        return ACCEPTED

    def _request_message(self, cmd: Cmd, ctx: _Ctx) -> Any:
        if not math.isfinite(cmd.p1):
            return DENIED
        msg_id = int(cmd.p1)
        if msg_id == tm.AVAILABLE_MODES:
            index = int(cmd.p2) if math.isfinite(cmd.p2) else 0
            msgs = self.telemetry.available_modes(index)
            if not msgs:
                return DENIED
            ctx.after_ack.extend(msgs)
            return ACCEPTED
        if msg_id == tm.MISSION_CURRENT and self.mission_service is not None:
            ctx.after_ack.append(self.mission_service.mission_current_message())
            return ACCEPTED
        m = self.telemetry.build(msg_id, ctx.status, ctx.now_s)
        if m is None:
            return FAILED  # unknown id or nothing to report yet (ArduPilot: FAILED)
        ctx.after_ack.append(m)
        return ACCEPTED

    def _get_home_position(self, cmd: Cmd, ctx: _Ctx) -> Any:
        home = self.telemetry.home_position(ctx.status, ctx.now_s)
        if home is None:
            return FAILED
        ctx.after_ack.append(home)
        origin = self.telemetry.gps_global_origin(ctx.status, ctx.now_s)
        if origin is not None:
            ctx.after_ack.append(origin)
        return ACCEPTED

    def _do_set_home(self, cmd: Cmd, ctx: _Ctx) -> Any:
        if _is(cmd.p1, 1.0) or (cmd.x == 0.0 and cmd.y == 0.0):
            return self.vehicle.set_home(None, None, None)
        lat, lon, alt = cmd.x, cmd.y, cmd.z
        if not (math.isfinite(lat) and math.isfinite(lon) and math.isfinite(alt)
                and -90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
            return DENIED
        if cmd.frame is not None and cmd.frame not in AMSL_FRAMES:
            if cmd.frame not in RELATIVE_FRAMES or not ctx.status.home_set:
                return DENIED
            alt = alt + ctx.status.home_alt_m
        return self.vehicle.set_home(lat, lon, alt)

    def _do_change_speed(self, cmd: Cmd, ctx: _Ctx) -> Any:
        kind = int(cmd.p1) if math.isfinite(cmd.p1) else -1
        if kind in (2, 3):
            return UNSUPPORTED  # climb / descent speed: not in the vehicle seam
        if kind not in (0, 1):
            return DENIED
        if not (math.isfinite(cmd.p2) and cmd.p2 > 0.0):
            return FAILED
        return self.vehicle.set_speed(float(cmd.p2))

    def _do_reposition(self, cmd: Cmd, ctx: _Ctx) -> Any:
        st = ctx.status
        flags = int(cmd.p2) if math.isfinite(cmd.p2) else 0
        in_guided = st.mode == "GUIDED"
        if not in_guided and not flags & MAV.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE:
            return DENIED
        lat, lon, alt = cmd.x, cmd.y, cmd.z
        if lat == 0.0 and lon == 0.0:
            lat, lon = st.lat_deg, st.lon_deg
        if not (math.isfinite(lat) and math.isfinite(lon)
                and -90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
            return DENIED
        if cmd.frame is None or cmd.frame in RELATIVE_FRAMES:
            alt_rel = alt if math.isfinite(alt) else st.alt_rel_m
        elif cmd.frame in AMSL_FRAMES:
            if not st.home_set:
                return DENIED
            alt_rel = (alt if math.isfinite(alt) else st.alt_msl_m) - st.home_alt_m
        else:
            return DENIED
        if not in_guided:
            r = self.vehicle.set_mode("GUIDED")
            if self._code(r)[0] != ACCEPTED:
                return r
        if math.isfinite(cmd.p1) and cmd.p1 > 0.0:
            self.vehicle.set_speed(float(cmd.p1))
        return self.goto_global(lat, lon, alt_rel, None, st)

    def _mission_start(self, cmd: Cmd, ctx: _Ctx) -> Any:
        if not ctx.status.armed:
            return CommandResult(FAILED, "Mission start: not armed")
        if math.isfinite(cmd.p1) and cmd.p1 >= 1.0:
            if self.mission_service is None:
                return DENIED
            ok, msgs = self.mission_service.set_current(int(cmd.p1))
            ctx.out.broadcast.extend(msgs)
            if not ok:
                return DENIED
        return self.vehicle.set_mode("AUTO")

    def _do_set_mission_current(self, cmd: Cmd, ctx: _Ctx) -> Any:
        if self.mission_service is None:
            return UNSUPPORTED
        if not math.isfinite(cmd.p1):
            return DENIED
        ok, msgs = self.mission_service.set_current(int(cmd.p1))
        ctx.out.broadcast.extend(msgs)
        return ACCEPTED if ok else FAILED

    def _request_autopilot_capabilities(self, cmd: Cmd, ctx: _Ctx) -> Any:
        if not _is(cmd.p1, 1.0):
            return FAILED
        ctx.after_ack.append(self.telemetry.autopilot_version(ctx.status, ctx.now_s))
        return ACCEPTED

    def _reboot(self, cmd: Cmd, ctx: _Ctx) -> Any:
        if not (_is(cmd.p1, 1.0) or _is(cmd.p1, 3.0)):
            return UNSUPPORTED  # shutdown, or nothing for the autopilot
        if self.reboot_cb is None:
            return UNSUPPORTED
        if ctx.status.armed:
            return CommandResult(FAILED, "Reboot refused: armed")
        self.reboot_requested = True
        return ACCEPTED

    # -- guided targets -------------------------------------------------------------------
    def goto_global(self, lat: float, lon: float, alt_rel: float, yaw: float | None,
                    st: VehicleStatus) -> Any:
        """``goto_global``; on UNSUPPORTED convert to NED from the EKF origin -> ``goto_ned``."""
        r = self.vehicle.goto_global(lat, lon, alt_rel, yaw)
        if self._code(r)[0] != UNSUPPORTED or not st.home_set:
            return r
        frame = self.telemetry.origin_frame(st)
        if frame is None:
            return r
        n, e, d = frame.lla_to_ned(lat, lon, alt_rel + st.home_alt_m)
        return self.vehicle.goto_ned(n, e, d, yaw)

    def _on_position_target_local(self, msg: Any, ctx: _Ctx) -> None:
        if not self._addressed(msg):
            return
        frame = int(msg.coordinate_frame)
        if frame not in LOCAL_FRAMES:
            return
        st = ctx.status
        mask = int(msg.type_mask)
        pos_ignore = bool(mask & POS_IGNORE)
        vel_ignore = bool(mask & VEL_IGNORE)
        acc_ignore = bool(mask & ACC_IGNORE)
        psi = float(st.euler_rad[2])
        body = frame in BODY_FRAMES
        yaw = None if mask & YAW_IGNORE else _finite_or_none(msg.yaw + (psi if body else 0.0))
        yaw = None if yaw is None else _wrap_pi(yaw)
        rate = None if mask & YAW_RATE_IGNORE else _finite_or_none(msg.yaw_rate)
        result = None
        if not pos_ignore and acc_ignore:
            x, y, z = float(msg.x), float(msg.y), float(msg.z)
            if body:
                x, y = _rotate_body_to_ne(x, y, psi)
            if frame == FRAME_LOCAL_NED:
                # positions relative to the EKF origin, as ArduPilot's GUIDED takes them and
                # as LOCAL_POSITION_NED reports them (so a reported point can be sent back)
                if not st.home_set:
                    return
            else:
                n0, e0, d0 = st.position_ned_m
                x, y, z = x + n0, y + e0, z + d0
            result = self.vehicle.goto_ned(x, y, z, yaw)
        elif pos_ignore and not vel_ignore and acc_ignore:
            vx, vy, vz = float(msg.vx), float(msg.vy), float(msg.vz)
            if body:
                vx, vy = _rotate_body_to_ne(vx, vy, psi)
            result = self.vehicle.set_velocity_ned(vx, vy, vz, yaw, rate)
        elif pos_ignore and vel_ignore and acc_ignore and yaw is not None and st.mode == "GUIDED":
            result = self.vehicle.set_yaw(yaw, rate, False)
        self.last_target_result = result

    def _on_position_target_global(self, msg: Any, ctx: _Ctx) -> None:
        if not self._addressed(msg):
            return
        frame = int(msg.coordinate_frame)
        if frame not in AMSL_FRAMES and frame not in RELATIVE_FRAMES:
            return
        st = ctx.status
        mask = int(msg.type_mask)
        pos_ignore = bool(mask & POS_IGNORE)
        vel_ignore = bool(mask & VEL_IGNORE)
        acc_ignore = bool(mask & ACC_IGNORE)
        yaw = None if mask & YAW_IGNORE else _finite_or_none(msg.yaw)
        yaw = None if yaw is None else _wrap_pi(yaw)
        rate = None if mask & YAW_RATE_IGNORE else _finite_or_none(msg.yaw_rate)
        result = None
        if not pos_ignore and acc_ignore:
            lat, lon = int(msg.lat_int) * 1e-7, int(msg.lon_int) * 1e-7
            if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
                return
            alt = float(msg.alt)
            if frame in AMSL_FRAMES:
                if not st.home_set:
                    return
                alt -= st.home_alt_m
            result = self.goto_global(lat, lon, alt, yaw, st)
        elif pos_ignore and not vel_ignore and acc_ignore:
            result = self.vehicle.set_velocity_ned(float(msg.vx), float(msg.vy), float(msg.vz),
                                                   yaw, rate)
        elif pos_ignore and vel_ignore and acc_ignore and yaw is not None and st.mode == "GUIDED":
            result = self.vehicle.set_yaw(yaw, rate, False)
        self.last_target_result = result

    # -- other messages -------------------------------------------------------------------
    def _on_set_mode(self, msg: Any, ctx: _Ctx) -> None:
        if int(msg.target_system) not in (0, self.system_id):
            return
        result = self.set_mode_common(int(msg.base_mode), int(msg.custom_mode), ctx.out)
        code, text = self._code(result)
        if text and code != ACCEPTED:
            ctx.out.texts.append((MAV.MAV_SEVERITY_WARNING, text))
        sender = source_of(msg)
        ctx.out.reply.append(self.mav.command_ack_encode(MSG_ID_SET_MODE, code, 0, 0,
                                                          sender[0], sender[1]))

    def _on_request_data_stream(self, msg: Any, ctx: _Ctx) -> None:
        if not self._addressed(msg) or ctx.streams is None:
            return
        start_stop = int(msg.start_stop)
        if start_stop == 0:
            rate = 0.0
        elif start_stop == 1:
            rate = float(msg.req_message_rate)
        else:
            return
        ctx.streams.set_group_rate_hz(int(msg.req_stream_id), rate)

    def _on_ftp(self, msg: Any, ctx: _Ctx) -> None:
        if int(msg.target_system) not in (0, self.system_id) or \
                int(msg.target_component) not in (0, self.component_id):
            return
        payload = list(msg.payload)
        if len(payload) < 12:
            return
        opcode = payload[3]
        if opcode in (FTP_OP_ACK, FTP_OP_NAK):
            return
        seq = (payload[0] | (payload[1] << 8)) + 1
        reply = [0] * FTP_PAYLOAD_LEN
        reply[0], reply[1] = seq & 0xFF, (seq >> 8) & 0xFF
        reply[2] = payload[2]  # session
        reply[3] = FTP_OP_NAK
        reply[4] = 1  # size
        reply[5] = opcode  # req_opcode
        reply[12] = FTP_ERR_UNKNOWN_COMMAND
        sender = source_of(msg)
        ctx.out.reply.append(self.mav.file_transfer_protocol_encode(0, sender[0], sender[1],
                                                                    reply))

    def _on_timesync(self, msg: Any, ctx: _Ctx) -> None:
        if int(msg.tc1) != 0:
            return  # a reply to someone else's request
        now_ns = int(ctx.now_s * 1e9) if ctx.now_s > 0 else 0
        ctx.out.reply.append(self.mav.timesync_encode(now_ns, int(msg.ts1)))
