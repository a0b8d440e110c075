"""AUTO mode: execute the stored mission item by item (ArduPilot Copter semantics).

Items (MAV_CMD_*): NAV_WAYPOINT (param1 hold s, param2 acceptance radius m), NAV_TAKEOFF
(z = height), NAV_LAND, NAV_RETURN_TO_LAUNCH, NAV_LOITER_TIME (param1 s), NAV_LOITER_TURNS
(param1 turns, param3 radius m, flown as a circle), NAV_LOITER_UNLIM, DO_CHANGE_SPEED
(param2 m/s), DO_JUMP (param1 target seq, param2 repeat count, -1 = forever), DO_SET_HOME
(param1 = 1: here), CONDITION_DELAY (param1 s), CONDITION_YAW (param1 deg, param2 deg/s,
param4 relative). Coordinates: MAV_FRAME_GLOBAL (AMSL) or *_RELATIVE_ALT (above home);
lat/lon 0 means "here". At the end of the mission the vehicle holds position (LOITER).
The store's current item, mission state and "item reached" events are updated for the GCS.
"""

from __future__ import annotations

import math

from autopilot.mavlink.mission import FRAME_GLOBAL, MissionStore
from autopilot.mavlink.wire import MAV

NAV_WAYPOINT = MAV.MAV_CMD_NAV_WAYPOINT
NAV_TAKEOFF = MAV.MAV_CMD_NAV_TAKEOFF
NAV_LAND = MAV.MAV_CMD_NAV_LAND
NAV_RTL = MAV.MAV_CMD_NAV_RETURN_TO_LAUNCH
NAV_LOITER_TIME = MAV.MAV_CMD_NAV_LOITER_TIME
NAV_LOITER_TURNS = MAV.MAV_CMD_NAV_LOITER_TURNS
NAV_LOITER_UNLIM = MAV.MAV_CMD_NAV_LOITER_UNLIM
DO_CHANGE_SPEED = MAV.MAV_CMD_DO_CHANGE_SPEED
DO_JUMP = MAV.MAV_CMD_DO_JUMP
DO_SET_HOME = MAV.MAV_CMD_DO_SET_HOME
CONDITION_DELAY = MAV.MAV_CMD_CONDITION_DELAY
CONDITION_YAW = MAV.MAV_CMD_CONDITION_YAW
STATE_ACTIVE = MAV.MISSION_STATE_ACTIVE
STATE_COMPLETE = MAV.MISSION_STATE_COMPLETE


class MissionRunner:
    """Runs ``store``'s MISSION list on a :class:`autopilot.flight.FlightCore`.

    ``to_ned(lat_deg, lon_deg, alt_msl_m)`` converts to the navigation frame (None while the
    origin is unknown). ``reached`` collects the seq numbers reached (the GCS link turns them
    into MISSION_ITEM_REACHED).
    """

    def __init__(self, store: MissionStore, to_ned) -> None:
        self.store = store
        self.to_ned = to_ned
        self.reached: list[int] = []
        self._item = None
        self._started_t = 0.0
        self._arrived_t: float | None = None
        self._jumps: dict[int, int] = {}
        self._delay_until: float | None = None
        self.done = False
        self._circle = None

    # -- called by the flight core ----------------------------------------------------------
    def start(self, fc) -> None:
        items = self.store.executable_items()
        if not items:
            fc._text(4, "AUTO: no mission")
            return
        if self.store.current_seq < 1:
            self.store.set_current(1)
        self.done = False
        self._jumps = {}
        self._begin(fc, self.store.current_seq)

    def on_ground(self, fc) -> None:
        """Armed on the ground in AUTO: a NAV_TAKEOFF item lifts off once the rotor is up."""
        it = self._item
        if it is not None and not self.done and it.command == NAV_TAKEOFF and fc.rotor_spooled():
            fc.takeoff(it.z if it.z > 0 else fc.p.takeoff_alt_m)

    def landed(self, fc) -> None:
        """Touchdown during a NAV_LAND or NAV_RETURN_TO_LAUNCH item: it is reached and the
        mission is complete."""
        if self._item is not None and not self.done:
            self._reach(fc)
        fc.rtl_in_auto = False
        self._complete(fc)

    def update(self, fc, dt: float) -> None:
        if self.done or self._item is None:
            return
        it = self._item
        cmd = it.command
        t = fc.t
        if cmd in (NAV_WAYPOINT, NAV_LOITER_TIME, NAV_LOITER_TURNS, NAV_LOITER_UNLIM, NAV_TAKEOFF):
            radius = (it.param2 if cmd == NAV_WAYPOINT and it.param2 > 0 else fc.p.wp_radius)
            if self._circle is not None:
                self._fly_circle(fc, dt)
                return
            if self._arrived_t is None and fc.guide.distance_m <= max(radius, 0.5):
                self._arrived_t = t
                self._reach(fc)
                if cmd == NAV_LOITER_TURNS and it.param1 > 0:
                    self._start_circle(fc)
                    return
            if self._arrived_t is not None:
                hold = it.param1 if cmd in (NAV_WAYPOINT, NAV_LOITER_TIME) else 0.0
                if cmd == NAV_LOITER_UNLIM:
                    return
                if t - self._arrived_t >= hold:
                    self._next(fc)
        elif cmd == CONDITION_DELAY and t >= self._delay_until:
            self._next(fc)

    # -- item sequencing -------------------------------------------------------------------
    def _items(self):
        return {i.seq: i for i in self.store.executable_items()}

    def _begin(self, fc, seq: int) -> None:
        items = self._items()
        for _ in range(len(items) + 2):  # do-items run at once; guards a DO_JUMP loop
            it = items.get(seq)
            if it is None:
                self._complete(fc)
                return
            self.store.current_seq = seq
            self.store.mission_state = STATE_ACTIVE
            self._item = it
            self._arrived_t = None
            self._circle = None
            cmd = it.command
            if cmd == DO_JUMP:
                target, repeat = int(it.param1), int(it.param2)
                done = self._jumps.get(seq, 0)
                if repeat < 0 or done < repeat:
                    self._jumps[seq] = done + 1
                    seq = target
                else:
                    seq += 1
                continue
            if cmd == DO_CHANGE_SPEED:
                if it.param2 > 0:
                    fc.set_speed(min(it.param2, fc.p.max_speed))
                seq += 1
                continue
            if cmd == DO_SET_HOME:
                if it.param1 == 1:
                    fc.set_home(None, None, None)
                else:
                    self._set_home(fc, it)
                seq += 1
                continue
            if cmd == CONDITION_YAW:
                yaw = math.radians(it.param1)
                if it.param4:
                    yaw = fc.nav.euler_rad[2] + (math.copysign(yaw, it.param3 or 1.0))
                fc.target_yaw = (yaw + math.pi) % (2 * math.pi) - math.pi
                seq += 1
                continue
            break
        cmd = self._item.command
        if cmd == CONDITION_DELAY:
            self._delay_until = fc.t + max(0.0, self._item.param1)
            fc._hold_here()
        elif cmd == NAV_TAKEOFF:
            if fc.landed:
                if fc.rotor_spooled():
                    fc.takeoff(self._item.z if self._item.z > 0 else fc.p.takeoff_alt_m)
            else:
                pos = fc._pos()
                tgt = (pos[0], pos[1], fc.home_ned[2] - max(self._item.z, 1.0))
                self._leg(fc, tgt)
        elif cmd == NAV_LAND:
            tgt = self._target(fc, self._item)
            fc._start_land((tgt[0], tgt[1]) if self._item.x or self._item.y else None)
        elif cmd == NAV_RTL:
            # as ArduCopter: the return is flown inside AUTO; the item completes on landing
            fc._start_rtl()
            fc.rtl_in_auto = True
        else:
            self._leg(fc, self._target(fc, self._item))

    def _next(self, fc) -> None:
        self._begin(fc, self._item.seq + 1)

    def _reach(self, fc) -> None:
        self.reached.append(self._item.seq)
        fc._text(6, f"Reached command #{self._item.seq}")

    def _complete(self, fc) -> None:
        if self.done:
            return
        self.done = True
        self.store.mission_state = STATE_COMPLETE
        fc._text(6, "Mission complete")
        if not fc.landed:
            fc._hold_here()

    def _target(self, fc, it) -> tuple[float, float, float]:
        """Item position in the navigation frame (relative altitudes are above home)."""
        pos = fc._pos()
        rel_d = fc.home_ned[2] - it.z
        if it.x == 0 and it.y == 0:
            return (pos[0], pos[1], pos[2] if it.z == 0 else rel_d)
        ned = self.to_ned(it.lat_deg, it.lon_deg, it.alt_m)
        if ned is None:
            return tuple(pos)
        return (ned[0], ned[1], ned[2] if it.frame == FRAME_GLOBAL else rel_d)

    def _set_home(self, fc, it) -> None:
        ned = self._target(fc, it)
        fc.home_ned = ned

    def _leg(self, fc, tgt) -> None:
        fc.target_ned = tgt
        fc.guide.set_leg(fc._pos(), tgt)
        fc.vel_target = None
        fc.target_yaw = fc.target_yaw if self._item.command == CONDITION_YAW else None
        fc.phase = "fly"

    def _start_circle(self, fc) -> None:
        it = self._item
        radius = max(abs(it.param3), 2.0)
        c = fc.target_ned
        pos = fc._pos()
        ang = math.atan2(pos[1] - c[1], pos[0] - c[0])
        if math.hypot(pos[0] - c[0], pos[1] - c[1]) < 0.5:
            ang = 0.0
        self._circle = [c, radius, ang, 0.0, abs(it.param1) * 2 * math.pi,
                        1.0 if it.param3 >= 0 else -1.0]

    def _fly_circle(self, fc, dt: float) -> None:
        c, radius, ang, swept, total, sense = self._circle
        speed = min(fc.p.wp_speed, 5.0)
        dang = sense * speed / radius * dt
        ang += dang
        swept += abs(dang)
        self._circle[2], self._circle[3] = ang, swept
        tgt = (c[0] + radius * math.cos(ang), c[1] + radius * math.sin(ang), c[2])
        fc.target_ned = tgt
        fc.guide.set_leg(tgt, tgt)
        if swept >= total:
            self._circle = None
            self._next(fc)
