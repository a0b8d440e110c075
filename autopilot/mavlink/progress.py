"""Long commands: COMMAND_ACK IN_PROGRESS, progress updates, one final ACK (no sockets, no clocks).

The MAVLink command protocol lets a command that takes time answer MAV_RESULT_IN_PROGRESS at
once, send further IN_PROGRESS ACKs (``progress`` 0..100, 255 = unknown) while it runs, and
end with one COMMAND_ACK carrying the final result.  :class:`CommandProgress` does that for
the commands in :data:`TRACKED_COMMANDS`, judged only from the vehicle's status snapshots
(:class:`~autopilot.vehicle_api.VehicleStatus`) and the sim time it is given:

* NAV_TAKEOFF (22): accepted -> IN_PROGRESS 0; progress = height climbed / height to climb
  (from the position at acceptance to the flight core's target, ``target_position_ned_m``);
  accepted during the rotor run-up, it stays IN_PROGRESS 0 (updates every period) until the
  flight core sets its climb target once the rotor is at speed;
  final ACCEPTED once the vehicle reports MAV_LANDED_STATE_IN_AIR (take-off phase over, the
  flight core holding at the target) in the mode it took off in; FAILED when it disarms or
  its mode changes (the user, a failsafe) first.
* NAV_LAND (21) and DO_LAND_START (189, MAVProxy's ``land``; both select LAND): accepted in
  the air -> IN_PROGRESS 0; progress = fraction of the height above home at acceptance
  descended (255 when home is unknown or the vehicle was below 1 m); final ACCEPTED once it
  has landed and disarmed (the flight core disarms DISARM_DELAY after touchdown; a mode
  change after touchdown also ends it ACCEPTED); FAILED when it leaves LAND in the air or is
  disarmed in the air.  Accepted on the ground: one final ACCEPTED at once, as before.
* NAV_RETURN_TO_LAUNCH is not tracked: it is a mode change (ArduPilot answers it at once)
  whose end, a landing at home, can be minutes away; clients watch the mode and the landed
  state instead (MAVSDK's ``return_to_launch()`` is a mode change, too).

MAV_RESULT_CANCELLED is not used: it is not in the ArduPilot dialect pymavlink ships (the
common set defines it only as the answer to COMMAND_CANCEL); an operation the vehicle leaves
ends FAILED with a STATUSTEXT saying why.

Updates go out every ``update_period_s`` of sim time (default 0.5 s: QGroundControl gives up
on a command 1.2 s of wall time after the last ACK it heard, MAVSDK after its retries x
timeout, 1.5 s by default; half a second keeps both waiting even when the sim runs at half
real time).  Every ACK goes to each sender of the command (``target_system`` /
``target_component``) over the ``route`` it came on (an opaque handle: the facade passes the
link).  A repeated identical command (same command id and parameters; clients resend when an
ACK is lost) is answered IN_PROGRESS with the current progress and adds its sender; it does
not restart the operation.  A new, different command with the same id replaces the
operation (its ACKs answer the client for that id).  An operation is judged only from a
status newer than the one it was accepted with (``status.time_s`` moved on), so a snapshot
taken before the command was applied cannot end it; sim time going backwards (SITL restart)
ends every operation FAILED.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from autopilot.mavlink.wire import MAV
from autopilot.vehicle_api import VehicleStatus

ACCEPTED = MAV.MAV_RESULT_ACCEPTED
FAILED = MAV.MAV_RESULT_FAILED
IN_PROGRESS = MAV.MAV_RESULT_IN_PROGRESS
PROGRESS_UNKNOWN = 255
LANDED_STATE_IN_AIR = MAV.MAV_LANDED_STATE_IN_AIR
SEV_WARNING = MAV.MAV_SEVERITY_WARNING
SEV_INFO = MAV.MAV_SEVERITY_INFO

TAKEOFF = "takeoff"
LAND = "land"
#: command id -> kind of operation it starts
TRACKED_COMMANDS: dict[int, str] = {
    MAV.MAV_CMD_NAV_TAKEOFF: TAKEOFF,
    MAV.MAV_CMD_NAV_LAND: LAND,
    MAV.MAV_CMD_DO_LAND_START: LAND,
}
DEFAULT_UPDATE_PERIOD_S = 0.5
LAND_MODE = "LAND"
MIN_LAND_HEIGHT_M = 1.0  # below this the descended fraction says nothing: progress unknown


def command_key(command: int, params: tuple[float, ...]) -> tuple:
    """What makes two commands "the same" for retries: the id and the parameters (NaN equal
    to NaN; the confirmation field and the message form are not part of it)."""
    return (int(command),) + tuple(None if not math.isfinite(float(p)) else float(p)
                                   for p in params)


def _pct(fraction: float) -> int:
    return max(0, min(100, int(round(100.0 * fraction))))


@dataclass
class Operation:
    """One long command being carried out (read-only for callers)."""

    kind: str
    command: int
    key: tuple
    accepted_s: float
    status_time_s: float  # status.time_s of the snapshot it was accepted with
    mode: str  # the mode the operation runs in (leaving it ends the operation)
    next_update_s: float
    #: (system id, component id) of each sender -> the route its ACKs go on
    requesters: dict[tuple[int, int], Any] = field(default_factory=dict)
    progress: int = 0
    start_down_m: float = 0.0  # take-off: NED down at acceptance
    target_down_m: float | None = None  # take-off: the flight core's target
    start_height_m: float | None = None  # land: height above home at acceptance
    touched_down: bool = False


@dataclass
class ProgressOutput:
    """What one :meth:`CommandProgress.tick` produced: ``sends`` are (route, COMMAND_ACK)
    pairs, ``texts`` (severity, text) for STATUSTEXT on every link."""

    sends: list[tuple[Any, Any]] = field(default_factory=list)
    texts: list[tuple[int, str]] = field(default_factory=list)


_EMPTY = ProgressOutput()


class CommandProgress:
    """See module docstring.  ``mav``: the pymavlink ``MAVLink`` instance used to encode the
    ACKs (``command_ack_encode``)."""

    def __init__(self, mav: Any, update_period_s: float = DEFAULT_UPDATE_PERIOD_S) -> None:
        self.mav = mav
        self.update_period_s = float(update_period_s)
        self._ops: dict[int, Operation] = {}

    # -- queries --------------------------------------------------------------------------
    @staticmethod
    def is_tracked(command: int) -> bool:
        return int(command) in TRACKED_COMMANDS

    def operation(self, command: int) -> Operation | None:
        """The operation in progress for ``command`` (None: none)."""
        return self._ops.get(int(command))

    @property
    def active(self) -> list[Operation]:
        return list(self._ops.values())

    # -- from the command handler ---------------------------------------------------------
    def repeat(self, command: int, key: tuple, sender: tuple[int, int], route: Any) -> int | None:
        """Progress (0..100 or 255) when ``key`` is the operation in progress for ``command``
        (the sender joins its requesters; answer IN_PROGRESS without acting), else None."""
        op = self._ops.get(int(command))
        if op is None or op.key != key:
            return None
        op.requesters[tuple(sender)] = route
        return op.progress

    def start(self, command: int, key: tuple, sender: tuple[int, int], route: Any,
              status: VehicleStatus, now_s: float) -> tuple[int, int]:
        """The vehicle accepted ``command``: (result, progress) of the first ACK.  IN_PROGRESS
        0 and tracking from here on, or ACCEPTED when there is nothing to wait for (a land
        command on the ground)."""
        kind = TRACKED_COMMANDS[int(command)]
        if kind == LAND and status.landed:
            self._ops.pop(int(command), None)
            return ACCEPTED, 0
        op = Operation(kind=kind, command=int(command), key=key, accepted_s=float(now_s),
                       status_time_s=float(status.time_s),
                       mode=LAND_MODE if kind == LAND else status.mode,
                       next_update_s=float(now_s) + self.update_period_s)
        op.requesters[tuple(sender)] = route
        if kind == TAKEOFF:
            op.start_down_m = float(status.position_ned_m[2])
        elif status.home_set and status.alt_rel_m >= MIN_LAND_HEIGHT_M:
            op.start_height_m = float(status.alt_rel_m)
        self._ops[int(command)] = op
        return IN_PROGRESS, 0

    # -- every poll -----------------------------------------------------------------------
    def tick(self, status: VehicleStatus, now_s: float) -> ProgressOutput:
        """Judge every operation on ``status`` at sim time ``now_s``: final ACKs for those that
        ended, IN_PROGRESS updates for those due."""
        if not self._ops:
            return _EMPTY
        out = ProgressOutput()
        now = float(now_s)
        for command, op in list(self._ops.items()):
            if now < op.accepted_s:
                self._finish(op, FAILED, f"{op.kind.capitalize()} failed: vehicle restarted", out)
                del self._ops[command]
                continue
            if float(status.time_s) > op.status_time_s:
                judge = self._judge_takeoff if op.kind == TAKEOFF else self._judge_land
                verdict = judge(op, status)
                if verdict is not None:
                    result, text = verdict
                    self._finish(op, result, text, out)
                    del self._ops[command]
                    continue
            if now >= op.next_update_s:
                op.next_update_s = now + self.update_period_s
                self._send(op, IN_PROGRESS, op.progress, out)
        return out

    def clear(self) -> None:
        """Forget every operation without answering (the server is closing)."""
        self._ops.clear()

    # -- judging --------------------------------------------------------------------------
    @staticmethod
    def _judge_takeoff(op: Operation, st: VehicleStatus) -> tuple[int, str] | None:
        if not st.armed:
            return FAILED, "Takeoff failed: disarmed"
        if st.mode != op.mode:
            return FAILED, f"Takeoff failed: mode changed to {st.mode}"
        if op.target_down_m is None and st.target_position_ned_m is not None:
            target_down_m = float(st.target_position_ned_m[2])
            if op.start_down_m - target_down_m > 0.1 or st.rotor_spooled:
                op.target_down_m = target_down_m
            else:  # accepted during the rotor run-up: still holding on the ground, 0 % climbed
                op.progress = 0
                return None
        if op.target_down_m is not None:
            to_climb = op.start_down_m - op.target_down_m
            if to_climb > 0.1:
                op.progress = _pct((op.start_down_m - float(st.position_ned_m[2])) / to_climb)
            else:
                op.progress = PROGRESS_UNKNOWN
        else:
            op.progress = PROGRESS_UNKNOWN
        if int(st.landed_state) == LANDED_STATE_IN_AIR:
            return ACCEPTED, ""
        return None

    @staticmethod
    def _judge_land(op: Operation, st: VehicleStatus) -> tuple[int, str] | None:
        if st.landed:
            op.touched_down = True
            op.progress = 100
            if not st.armed or st.mode != op.mode:
                return ACCEPTED, ""
            return None  # landed: the flight core disarms after DISARM_DELAY
        if op.touched_down:  # airborne again after the touchdown: someone took off
            return ACCEPTED, ""
        if not st.armed:
            return FAILED, "Land failed: disarmed in the air"
        if st.mode != op.mode:
            return FAILED, f"Land failed: mode changed to {st.mode}"
        if op.start_height_m is not None:
            op.progress = _pct((op.start_height_m - float(st.alt_rel_m)) / op.start_height_m)
        else:
            op.progress = PROGRESS_UNKNOWN
        return None

    # -- output ---------------------------------------------------------------------------
    def _finish(self, op: Operation, result: int, text: str, out: ProgressOutput) -> None:
        if text:
            out.texts.append((SEV_WARNING if result != ACCEPTED else SEV_INFO, text))
        self._send(op, result, 0, out)

    def _send(self, op: Operation, result: int, progress: int, out: ProgressOutput) -> None:
        for (sysid, compid), route in op.requesters.items():
            out.sends.append((route, self.mav.command_ack_encode(op.command, result, progress, 0,
                                                                 sysid, compid)))
