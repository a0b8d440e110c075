"""One vehicle's MAVLink session at the ground station (no sockets, no clocks: sim time in).

:class:`VehicleSession` eats the vehicle's decoded MAVLink messages (:meth:`handle`) and, once
per fleet tick, returns the messages the ground station sends it (:meth:`tick`). It does what
a GCS does with a vehicle, the way the vehicle answers (README "Long commands"):

* GCS HEARTBEAT (MAV_TYPE_GCS) every 1 s of sim time;
* asks for GPS_GLOBAL_ORIGIN and HOME_POSITION (MAV_CMD_GET_HOME_POSITION) until the EKF
  origin is known - the vehicle's LOCAL_POSITION_NED and the SET_POSITION_TARGET_LOCAL_NED it
  takes are relative to that origin;
* goal ``airborne``: GUIDED (DO_SET_MODE), arm (retried every 1 s while refused, e.g. until
  the navigation filter is ready), NAV_TAKEOFF: IN_PROGRESS -> wait for the final ACK;
  TEMPORARILY_REJECTED (the rotor is still running up) -> try again 1 s of sim time later;
  ACCEPTED -> airborne; a command not answered within 3 s of sim time is resent (an identical
  retry is answered IN_PROGRESS and does not restart the take-off);
* goal ``landed``: NAV_LAND until the final ACK (landed and disarmed) or a disarmed heartbeat;
* setpoints: SET_POSITION_TARGET_LOCAL_NED (MAV_FRAME_LOCAL_NED, position + velocity
  feed-forward + yaw; time_boot_ms = the tick's sim time), converted from the fleet frame;
* the fleet-clock release NAMED_VALUE_INT "FLEET_TICK" = j (FLEET_PROTOCOL §D).

Frames: the *fleet frame* is a flat-earth NED frame at the fleet origin; each vehicle's *local
frame* is NED at its EKF origin. Both are :class:`sitl.common.geodesy.LocalFrame`; a point
goes local -> (lat, lon, alt) -> fleet and back, exactly invertible.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from autopilot.mavlink.wire import MAV, new_mav
from groundstation.links import GCS_COMPONENT_ID, GCS_SYSTEM_ID
from sitl.common.geodesy import LocalFrame

GUIDED_MODE = 4  # ArduPilot Copter custom mode
RETRY_S = 1.0  # sim seconds between tries of a refused command
ACK_TIMEOUT_S = 3.0  # sim seconds before an unanswered command is resent
# type mask: position + velocity + yaw; acceleration and yaw rate ignored
SETPOINT_MASK = (MAV.POSITION_TARGET_TYPEMASK_AX_IGNORE | MAV.POSITION_TARGET_TYPEMASK_AY_IGNORE
                 | MAV.POSITION_TARGET_TYPEMASK_AZ_IGNORE | MAV.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE)
FLEET_TICK_NAME = b"FLEET_TICK"


def convert_ned(p_ned_m: np.ndarray, src: LocalFrame, dst: LocalFrame) -> np.ndarray:
    """A NED point (m) of frame ``src`` expressed in frame ``dst`` (via lat, lon, alt)."""
    return np.array(dst.lla_to_ned(*src.ned_to_lla(float(p_ned_m[0]), float(p_ned_m[1]),
                                                   float(p_ned_m[2]))))


@dataclass
class TickStamp:
    """A state the vehicle stamped with a fleet tick (LOCAL_POSITION_NED), vehicle local frame."""

    tick: int
    t_s: float
    pos_local_ned_m: np.ndarray
    vel_ned_m_s: np.ndarray


class VehicleSession:
    """See module docstring. ``tick_ms`` is the fleet-tick period in ms (whole ms)."""

    def __init__(self, sysid: int, fleet_frame: LocalFrame, tick_ms: int) -> None:
        self.sysid = int(sysid)
        self.fleet_frame = fleet_frame
        self.tick_ms = int(tick_ms)
        self.mav = new_mav(GCS_SYSTEM_ID, GCS_COMPONENT_ID)
        self.origin: LocalFrame | None = None
        self.origins_seen = 0  # GPS_GLOBAL_ORIGIN messages taken (a rejoin waits for a fresh one)
        self.home_lla: tuple[float, float, float] | None = None
        self.armed = False
        self.custom_mode: int | None = None
        self.heard = False
        self.stamp: TickStamp | None = None  # the newest tick-stamped state
        self.stamps_seen = 0  # tick-stamped states received (re-sends included): "heard again" after a loss
        self.statustexts: list[tuple[float, str]] = []
        self.goal = "connect"
        self.takeoff_alt_m = 10.0
        self.airborne = False
        self.landed = False
        self.takeoff_result: int | None = None
        self.land_result: int | None = None
        self.errors: list[str] = []
        self._t_s = 0.0
        self._last_hb_s = -math.inf
        self._last_origin_req_s = -math.inf
        self._pending: dict[int, float] = {}  # command id -> sim time sent, awaiting an ACK
        self._next_try_s: dict[int, float] = {}
        self._last_ack: dict[int, int] = {}
        self.takeoff_tries = 0
        self._regain_guided = False  # set by rejoin(): switch an airborne vehicle back to GUIDED

    # -- inbound ---------------------------------------------------------------------------
    def handle(self, msg: Any) -> None:
        """One decoded message from this vehicle."""
        self.heard = True
        t = msg.get_type()
        if t == "LOCAL_POSITION_NED":
            ms = int(msg.time_boot_ms)
            if ms % self.tick_ms == 0:
                tick = ms // self.tick_ms
                self.stamps_seen += 1
                if self.stamp is None or tick >= self.stamp.tick:
                    self.stamp = TickStamp(tick, ms * 1e-3, np.array([msg.x, msg.y, msg.z], float),
                                           np.array([msg.vx, msg.vy, msg.vz], float))
        elif t == "HEARTBEAT":
            if msg.get_srcComponent() != 1 or msg.type == MAV.MAV_TYPE_GCS:
                return
            self.armed = bool(msg.base_mode & MAV.MAV_MODE_FLAG_SAFETY_ARMED)
            self.custom_mode = int(msg.custom_mode)
        elif t == "GPS_GLOBAL_ORIGIN":
            try:
                self.origin = LocalFrame(msg.latitude * 1e-7, msg.longitude * 1e-7, msg.altitude * 1e-3)
                self.origins_seen += 1
            except ValueError:
                self.errors.append("GPS_GLOBAL_ORIGIN outside the flat-earth model")
        elif t == "HOME_POSITION":
            self.home_lla = (msg.latitude * 1e-7, msg.longitude * 1e-7, msg.altitude * 1e-3)
        elif t == "COMMAND_ACK":
            self._on_ack(int(msg.command), int(msg.result))
        elif t == "STATUSTEXT":
            text = msg.text.decode("utf-8", "replace") if isinstance(msg.text, bytes) else str(msg.text)
            self.statustexts.append((self._t_s, text.rstrip("\0")))

    def _on_ack(self, command: int, result: int) -> None:
        self._last_ack[command] = result
        if command == MAV.MAV_CMD_NAV_TAKEOFF:
            if result == MAV.MAV_RESULT_IN_PROGRESS:
                self._pending[command] = self._t_s  # still running: keep waiting
                return
            self.takeoff_result = result
            if result == MAV.MAV_RESULT_ACCEPTED:
                self.airborne = True
            else:  # TEMPORARILY_REJECTED (rotor run-up), FAILED, DENIED: try again later
                self._next_try_s[command] = self._t_s + RETRY_S
        elif command == MAV.MAV_CMD_NAV_LAND:
            if result == MAV.MAV_RESULT_IN_PROGRESS:
                self._pending[command] = self._t_s
                return
            self.land_result = result
            if result == MAV.MAV_RESULT_ACCEPTED:
                self.landed = True
            else:
                self._next_try_s[command] = self._t_s + RETRY_S
        elif result != MAV.MAV_RESULT_ACCEPTED:
            self._next_try_s[command] = self._t_s + RETRY_S
        self._pending.pop(command, None)

    # -- state in the fleet frame -------------------------------------------------------------
    @property
    def guided(self) -> bool:
        return self.custom_mode == GUIDED_MODE

    def has_tick(self, tick: int) -> bool:
        return self.stamp is not None and self.stamp.tick >= tick

    def fleet_state(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(position, velocity) of the newest tick stamp in the fleet frame (None before the
        origin is known)."""
        if self.stamp is None or self.origin is None:
            return None
        return convert_ned(self.stamp.pos_local_ned_m, self.origin, self.fleet_frame), self.stamp.vel_ned_m_s

    def to_local(self, p_fleet_ned_m: np.ndarray) -> np.ndarray:
        return convert_ned(p_fleet_ned_m, self.fleet_frame, self.origin)

    # -- outbound -------------------------------------------------------------------------------
    def _command(self, cmd: int, *params: float) -> Any:
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        self._pending[cmd] = self._t_s
        return self.mav.command_long_encode(self.sysid, 1, cmd, 0, *p)

    def _due(self, cmd: int) -> bool:
        """True when ``cmd`` may be (re)sent now: not awaiting an answer (or unanswered for
        ACK_TIMEOUT_S) and past its retry time."""
        sent = self._pending.get(cmd)
        if sent is not None and self._t_s - sent < ACK_TIMEOUT_S:
            return False
        return self._t_s >= self._next_try_s.get(cmd, -math.inf)

    def heartbeat(self, t_s: float) -> list[Any]:
        """The GCS HEARTBEAT when one is due (every 1 s of sim time), else nothing. Also sent to
        a lost vehicle that is catching up, so its GCS failsafe sees a ground station."""
        if t_s - self._last_hb_s >= 1.0 - 1e-9:
            self._last_hb_s = t_s
            return [self.mav.heartbeat_encode(MAV.MAV_TYPE_GCS, MAV.MAV_AUTOPILOT_INVALID, 0, 0,
                                              MAV.MAV_STATE_ACTIVE)]
        return []

    def request_origin(self, t_s: float) -> list[Any]:
        """MAV_CMD_GET_HOME_POSITION (answered with GPS_GLOBAL_ORIGIN and HOME_POSITION) when
        one is due (every 1 s of sim time), else nothing."""
        if t_s - self._last_origin_req_s >= 1.0 - 1e-9:
            self._last_origin_req_s = t_s
            return [self._command(MAV.MAV_CMD_GET_HOME_POSITION)]
        return []

    def rejoin(self, goal: str) -> None:
        """Take the vehicle back after a loss with ``goal`` ("connect", "airborne", "landed"):
        forget the commands left unanswered while it was gone (they go out again at once); a
        vehicle that is no longer armed must take off again (goal airborne); one that is armed
        but not in GUIDED (e.g. an autopilot restarted in another mode) is switched back."""
        self.goal = goal
        self._pending.clear()
        self._next_try_s.clear()
        if goal == "airborne":
            if not self.armed:
                self.airborne = False
            elif self.airborne and not self.guided:
                self._regain_guided = True
        elif goal == "landed" and self.armed:
            self.landed = False

    def tick(self, t_s: float) -> list[Any]:
        """The messages for this vehicle at the fleet tick at sim time ``t_s`` (before the
        setpoint and the release)."""
        self._t_s = t_s
        out: list[Any] = self.heartbeat(t_s)
        if self.origin is None:
            return out + self.request_origin(t_s)
        if self.goal == "airborne" and not self.airborne:
            out += self._airborne_step()
        elif self.goal == "airborne" and self._regain_guided:
            if self.guided:
                self._regain_guided = False
            elif self._due(MAV.MAV_CMD_DO_SET_MODE):
                out.append(self._command(MAV.MAV_CMD_DO_SET_MODE, MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, GUIDED_MODE))
        elif self.goal == "landed" and not self.landed:
            if not self.armed:
                self.landed = True  # disarmed: on the ground (touchdown disarms)
            elif self._due(MAV.MAV_CMD_NAV_LAND):
                out.append(self._command(MAV.MAV_CMD_NAV_LAND))
        return out

    def _airborne_step(self) -> list[Any]:
        if not self.guided:
            if self._due(MAV.MAV_CMD_DO_SET_MODE):
                return [self._command(MAV.MAV_CMD_DO_SET_MODE, MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, GUIDED_MODE)]
            return []
        if not self.armed:
            if self._due(MAV.MAV_CMD_COMPONENT_ARM_DISARM):
                return [self._command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1)]
            return []
        if self._due(MAV.MAV_CMD_NAV_TAKEOFF):
            self.takeoff_tries += 1
            return [self._command(MAV.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, self.takeoff_alt_m)]
        return []

    def setpoint(self, t_s: float, pos_fleet_ned_m: np.ndarray, vel_ned_m_s: np.ndarray, yaw_rad: float) -> Any:
        """SET_POSITION_TARGET_LOCAL_NED for a fleet-frame setpoint (origin must be known)."""
        x, y, z = self.to_local(pos_fleet_ned_m)
        vx, vy, vz = (float(v) for v in vel_ned_m_s)
        yaw = float(yaw_rad) if math.isfinite(yaw_rad) else 0.0
        mask = SETPOINT_MASK | (0 if math.isfinite(yaw_rad) else MAV.POSITION_TARGET_TYPEMASK_YAW_IGNORE)
        return self.mav.set_position_target_local_ned_encode(
            int(round(t_s * 1000.0)), self.sysid, 1, MAV.MAV_FRAME_LOCAL_NED, mask,
            float(x), float(y), float(z), vx, vy, vz, 0.0, 0.0, 0.0, yaw, 0.0)

    def release(self, tick: int) -> Any:
        """The fleet-clock release of tick ``tick`` (NAMED_VALUE_INT "FLEET_TICK")."""
        return self.mav.named_value_int_encode(tick * self.tick_ms, FLEET_TICK_NAME, int(tick))
