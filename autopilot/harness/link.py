"""A connected pymavlink link to a simulated X-Cell that waits on SIM time.

    link = VehicleLink.connect("tcp:127.0.0.1:5960", wall_timeout_s=60)
    link.set_mode("GUIDED")
    link.arm()
    link.takeoff(10.0)                      # returns at the final COMMAND_ACK (at the altitude)
    link.wait_sim(5.0)                      # 5 s of sim time
    link.land()

The sim clock is the vehicle's ``time_boot_ms`` (ATTITUDE, LOCAL_POSITION_NED, ...): every wait
is bounded in sim seconds, with a wall-clock timeout only as a safety net (``wall_timeout_s``
per wait, default ``10 s + 4 x`` the sim bound), so a test behaves the same on a loaded
machine and at any speed-up. Every message that arrives -- also through the user's own
``link.mavlink.recv_match`` calls -- passes a pymavlink message hook that advances the clock,
keeps the last message of every type (and the whole history of :attr:`VehicleLink.KEEP`), and
sends the GCS HEARTBEAT (MAV_TYPE_GCS) once per second of sim time, as a ground station does.

Commands follow the MAVLink command protocol: ``IN_PROGRESS`` answers are followed to their
final ACK, ``TEMPORARILY_REJECTED`` (and, for arming, ``DENIED`` pre-arm failures) are
retried once per sim second until a sim-time bound, and a lost ACK is re-sent with the
confirmation field counting up.

For a second client beside a program under test (MAVProxy, MAVSDK), :meth:`start_drain` runs
the pump in a background thread; the waits then only watch the state it collects.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Sequence
from typing import Any

from pymavlink import mavutil

MAV = mavutil.mavlink
GCS_SYSTEM = 255
GCS_COMPONENT = MAV.MAV_COMP_ID_MISSIONPLANNER

#: message types whose time_boot_ms is the vehicle's sim clock
CLOCK_TYPES = frozenset({"ATTITUDE", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT", "SYSTEM_TIME",
                         "SCALED_PRESSURE", "ATTITUDE_QUATERNION", "NAV_CONTROLLER_OUTPUT"})
#: streams asked for at connect (message name -> Hz), as a ground station does
DEFAULT_RATES = {"LOCAL_POSITION_NED": 20.0, "ATTITUDE": 20.0, "GLOBAL_POSITION_INT": 10.0}

RESULT_NAMES = {e: v.name for e, v in MAV.enums["MAV_RESULT"].items()}


class LinkError(AssertionError):
    """A wait that timed out (sim or wall), a refused command, or a vehicle that died. An
    AssertionError, so pytest shows it as a test failure with its message."""


def result_name(result: int) -> str:
    return RESULT_NAMES.get(int(result), str(result))


class VehicleLink:
    """See the module docstring. Build with :meth:`connect`."""

    KEEP = frozenset({"HEARTBEAT", "STATUSTEXT", "COMMAND_ACK", "LOCAL_POSITION_NED",
                      "GLOBAL_POSITION_INT", "MISSION_ITEM_REACHED", "MISSION_CURRENT",
                      "HOME_POSITION", "EXTENDED_SYS_STATE", "SYS_STATUS", "PARAM_VALUE",
                      "MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ACK", "ATTITUDE"})

    def __init__(self, conn: Any, sysid: int, *, alive: Callable[[], bool] | None = None,
                 diagnostics: Callable[[], str] | None = None, gcs_heartbeat: bool = True,
                 max_history: int = 20000) -> None:
        self.mavlink = conn
        self.sysid = int(sysid)
        self.compid = 1
        self.sim_s = 0.0
        self.keep = set(self.KEEP)
        self.history: dict[str, list] = {}
        self.latest: dict[str, Any] = {}
        self.max_history = int(max_history)
        self._alive = alive
        self._diagnostics = diagnostics
        self._gcs_heartbeat = gcs_heartbeat
        self._hb_sim_s = -1e9
        self.lock = threading.RLock()
        self._drain: threading.Thread | None = None
        self._drain_stop = threading.Event()
        self._closed = False
        conn.message_hooks.append(self._on_message)
        if gcs_heartbeat:
            self.send_gcs_heartbeat()

    # --- connecting -----------------------------------------------------------------------------
    @classmethod
    def connect(cls, url: str, *, target_system: int | None = None, wall_timeout_s: float = 60.0,
                alive: Callable[[], bool] | None = None, diagnostics: Callable[[], str] | None = None,
                rates: dict[str, float] | None = None, gcs_heartbeat: bool = True,
                source_system: int = GCS_SYSTEM, source_component: int = GCS_COMPONENT) -> VehicleLink:
        """Connect to ``url`` (pymavlink syntax; a refused TCP connection is retried while the
        vehicle starts) and wait for the vehicle's HEARTBEAT, all within ``wall_timeout_s``.
        ``alive()``: False once the vehicle process has died (fail at once, with
        ``diagnostics()`` in the message). ``rates``: streams to ask for (default
        :data:`DEFAULT_RATES`; ``{}`` for none)."""
        deadline = time.monotonic() + wall_timeout_s

        def why() -> str:
            return ("\n" + diagnostics()) if diagnostics else ""

        conn = None
        while conn is None:
            if alive is not None and not alive():
                raise LinkError(f"vehicle exited before {url} accepted a connection{why()}")
            try:
                conn = mavutil.mavlink_connection(url, source_system=source_system,
                                                  source_component=source_component,
                                                  retries=0, autoreconnect=False)
            except OSError as exc:
                if not url.startswith("tcp:") or time.monotonic() > deadline:
                    raise LinkError(f"cannot connect to {url}: {exc}{why()}") from None
                time.sleep(0.2)
        while True:
            if time.monotonic() > deadline:
                conn.close()
                raise LinkError(f"no vehicle HEARTBEAT on {url} within {wall_timeout_s:g} s{why()}")
            if alive is not None and not alive():
                conn.close()
                raise LinkError(f"vehicle exited while connecting to {url}{why()}")
            hb = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
            if hb is None or hb.type == MAV.MAV_TYPE_GCS or hb.autopilot == MAV.MAV_AUTOPILOT_INVALID:
                continue
            if target_system is not None and hb.get_srcSystem() != target_system:
                continue
            break
        conn.target_system = hb.get_srcSystem()
        conn.target_component = hb.get_srcComponent()
        link = cls(conn, hb.get_srcSystem(), alive=alive, diagnostics=diagnostics,
                   gcs_heartbeat=gcs_heartbeat)
        link.compid = hb.get_srcComponent()
        link._on_message(conn, hb)
        link.request_rates(DEFAULT_RATES if rates is None else rates)
        return link

    # --- every message ----------------------------------------------------------------------------
    def _on_message(self, _conn: Any, msg: Any) -> None:
        t = msg.get_type()
        if t == "BAD_DATA" or msg.get_srcSystem() != self.sysid:
            return
        if t in CLOCK_TYPES:
            ms = getattr(msg, "time_boot_ms", None)
            if ms is not None:
                s = ms * 1e-3
                if s > self.sim_s:
                    self.sim_s = s
        msg._sim_s = self.sim_s  # the sim time it arrived at (for reports)
        self.latest[t] = msg
        if t in self.keep:
            lst = self.history.setdefault(t, [])
            lst.append(msg)
            if len(lst) > self.max_history:
                del lst[: len(lst) // 2]
        if self._gcs_heartbeat and self.sim_s - self._hb_sim_s >= 1.0:
            self.send_gcs_heartbeat()

    def send_gcs_heartbeat(self) -> None:
        """One HEARTBEAT as a ground station (MAV_TYPE_GCS)."""
        self._hb_sim_s = self.sim_s
        try:
            self.mavlink.mav.heartbeat_send(MAV.MAV_TYPE_GCS, MAV.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        except OSError:
            pass

    def diagnostics(self) -> str:
        return self._diagnostics() if self._diagnostics else ""

    def check_alive(self, what: str) -> None:
        if self._alive is not None and not self._alive():
            raise LinkError(f"vehicle exited while waiting for {what} (sim {self.sim_s:.2f} s)\n"
                            + self.diagnostics())

    # --- pumping ------------------------------------------------------------------------------------
    def pump(self, timeout_s: float = 0.1) -> Any:
        """Receive one message (None after ``timeout_s`` wall seconds); with the drain thread
        running, just wait a little."""
        if self._drain is not None:
            time.sleep(min(timeout_s, 0.01))
            return None
        with self.lock:
            return self.mavlink.recv_match(blocking=True, timeout=timeout_s)

    def start_drain(self) -> None:
        """Pump in a background thread from now on (for a second client beside a program
        under test); :meth:`close` stops it."""
        if self._drain is not None:
            return

        def run() -> None:
            while not self._drain_stop.is_set():
                try:
                    with self.lock:
                        self.mavlink.recv_match(blocking=True, timeout=0.02)
                except (OSError, AttributeError, ValueError):  # link closed under us
                    return

        self._drain = threading.Thread(target=run, name=f"xcell-link-{self.sysid}", daemon=True)
        self._drain.start()

    def send(self, fn: Callable[..., Any], *args: Any) -> None:
        """Call a pymavlink ``mav.*_send`` function under the link lock (thread-safe with the
        drain thread): ``link.send(link.mav.heartbeat_send, ...)``."""
        with self.lock:
            fn(*args)

    @property
    def mav(self) -> Any:
        return self.mavlink.mav

    # --- waiting on sim time -------------------------------------------------------------------------
    @staticmethod
    def default_wall_s(sim_s: float) -> float:
        return 10.0 + 4.0 * max(0.0, sim_s)

    def wait_until(self, cond: Callable[[], Any], sim_timeout_s: float, what: str = "condition",
                   wall_timeout_s: float | None = None) -> Any:
        """Pump until ``cond()`` returns something truthy (returned); LinkError after
        ``sim_timeout_s`` of sim time or ``wall_timeout_s`` of wall time."""
        t_end = self.sim_s + sim_timeout_s
        wall_end = time.monotonic() + (wall_timeout_s or self.default_wall_s(sim_timeout_s))
        while True:
            r = cond()
            if r:
                return r
            if self.sim_s >= t_end:
                raise LinkError(f"{what}: not within {sim_timeout_s:g} s of sim time "
                                f"(sim {self.sim_s:.2f} s)\n{self.diagnostics()}")
            if time.monotonic() > wall_end:
                raise LinkError(f"{what}: wall-clock safety timeout (sim {self.sim_s:.2f} s; "
                                f"sim time not advancing?)\n{self.diagnostics()}")
            self.check_alive(what)
            self.pump(0.1)

    def wait_sim(self, dt_s: float) -> float:
        """Let ``dt_s`` seconds of sim time pass; returns the sim time."""
        t = self.sim_s + dt_s
        self.wait_until(lambda: self.sim_s >= t, dt_s + 2.0, f"{dt_s:g} s of sim time")
        return self.sim_s

    def wait_sim_until(self, t_s: float, wall_timeout_s: float | None = None) -> float:
        """Pump until the sim time reaches ``t_s``."""
        dt = max(0.0, t_s - self.sim_s)
        self.wait_until(lambda: self.sim_s >= t_s, dt + 2.0, f"sim time {t_s:g} s", wall_timeout_s)
        return self.sim_s

    def wait_message(self, kind: str | Sequence[str], cond: Callable[[Any], bool] | None = None,
                     sim_timeout_s: float = 5.0, what: str | None = None) -> Any:
        """The next message of ``kind`` (received from now on) for which ``cond(msg)`` holds."""
        kinds = {kind} if isinstance(kind, str) else set(kind)
        got: list = []

        def hook(_c: Any, m: Any) -> None:
            if not got and m.get_type() in kinds and m.get_srcSystem() == self.sysid and (cond is None or cond(m)):
                got.append(m)

        with self.lock:
            self.mavlink.message_hooks.append(hook)
        try:
            return self.wait_until(lambda: got[0] if got else None, sim_timeout_s, what or f"{sorted(kinds)}")
        finally:
            with self.lock:
                self.mavlink.message_hooks.remove(hook)

    # --- state --------------------------------------------------------------------------------------
    def last(self, kind: str) -> Any:
        return self.latest.get(kind)

    def messages(self, kind: str) -> list:
        """Every ``kind`` message received so far (``kind`` must be in :attr:`keep`)."""
        return self.history.setdefault(kind, [])

    def statustexts(self) -> list[str]:
        return [str(m.text) for m in self.messages("STATUSTEXT")]

    def heartbeat(self) -> Any:
        return self.wait_until(lambda: self.latest.get("HEARTBEAT"), 5.0, "HEARTBEAT")

    def armed(self) -> bool:
        hb = self.latest.get("HEARTBEAT")
        return bool(hb and hb.base_mode & MAV.MAV_MODE_FLAG_SAFETY_ARMED)

    def mode(self) -> str:
        """The flight mode's name from the last HEARTBEAT."""
        hb = self.heartbeat()
        for name, num in self.mavlink.mode_mapping().items():
            if num == hb.custom_mode:
                return name
        return str(hb.custom_mode)

    def position_ned(self) -> tuple[float, float, float]:
        """The vehicle's LOCAL_POSITION_NED (its EKF origin frame), m."""
        lp = self.wait_until(lambda: self.latest.get("LOCAL_POSITION_NED"), 5.0, "LOCAL_POSITION_NED")
        return float(lp.x), float(lp.y), float(lp.z)

    def landed_state(self) -> int | None:
        ext = self.latest.get("EXTENDED_SYS_STATE")
        return int(ext.landed_state) if ext is not None else None

    # --- commands -----------------------------------------------------------------------------------
    def request_rates(self, rates: dict[str, float]) -> None:
        """SET_MESSAGE_INTERVAL for each message name -> Hz (no wait for the ACKs)."""
        for name, hz in rates.items():
            msg_id = getattr(MAV, f"MAVLINK_MSG_ID_{name}")
            self.send(self.mav.command_long_send, self.sysid, self.compid, MAV.MAV_CMD_SET_MESSAGE_INTERVAL,
                      0, msg_id, 1e6 / hz if hz > 0 else -1, 0, 0, 0, 0, 0)

    def command(self, cmd: int, *params: float, sim_timeout_s: float = 3.0, tries: int = 3,
                use_int: bool = False, frame: int = MAV.MAV_FRAME_GLOBAL_RELATIVE_ALT) -> Any:
        """COMMAND_LONG (or COMMAND_INT: params 5, 6 in degrees -> degE7) and its first
        COMMAND_ACK (the message), re-sent with the confirmation counting up when no ACK
        comes within ``sim_timeout_s``."""
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        for confirmation in range(tries):
            if use_int:
                self.send(self.mav.command_int_send, self.sysid, self.compid, frame, cmd, 0, 0,
                          p[0], p[1], p[2], p[3], int(round(p[4] * 1e7)), int(round(p[5] * 1e7)), p[6])
            else:
                self.send(self.mav.command_long_send, self.sysid, self.compid, cmd, confirmation, *p)
            try:
                return self.wait_message("COMMAND_ACK", lambda m: m.command == cmd, sim_timeout_s,
                                         f"COMMAND_ACK of command {cmd}")
            except LinkError:
                if confirmation == tries - 1:
                    raise
        raise AssertionError("unreachable")

    def long_command(self, cmd: int, *params: float, sim_timeout_s: float = 60.0,
                     retry_rejected_s: float = 30.0, use_int: bool = False) -> Any:
        """A command that may take time: the final COMMAND_ACK. IN_PROGRESS answers are
        followed to the final one (within ``sim_timeout_s``); TEMPORARILY_REJECTED is retried
        every sim second for ``retry_rejected_s``. Returns the final ACK message (the caller
        judges its ``result``)."""
        t0 = self.sim_s
        while True:
            final: list = []

            def hook(_c: Any, m: Any, final: list = final) -> None:
                if (not final and m.get_type() == "COMMAND_ACK" and m.command == cmd
                        and m.result != MAV.MAV_RESULT_IN_PROGRESS and m.get_srcSystem() == self.sysid):
                    final.append(m)

            with self.lock:
                self.mavlink.message_hooks.append(hook)
            try:
                ack = self.command(cmd, *params, use_int=use_int)
                if ack.result == MAV.MAV_RESULT_IN_PROGRESS:
                    return self.wait_until(lambda final=final: final[0] if final else None, sim_timeout_s,
                                           f"the final COMMAND_ACK of command {cmd}")
            finally:
                with self.lock:
                    self.mavlink.message_hooks.remove(hook)
            if ack.result != MAV.MAV_RESULT_TEMPORARILY_REJECTED or self.sim_s - t0 > retry_rejected_s:
                return ack
            self.wait_sim(1.0)

    def set_mode(self, name: str, sim_timeout_s: float = 5.0) -> None:
        """DO_SET_MODE to ``name`` (ArduPilot Copter mode names); waits for the HEARTBEAT."""
        mapping = self.mavlink.mode_mapping()
        if name not in mapping:
            raise LinkError(f"unknown mode {name!r}; modes: {sorted(mapping)}")
        num = mapping[name]
        ack = self.command(MAV.MAV_CMD_DO_SET_MODE, MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, num)
        if ack.result != MAV.MAV_RESULT_ACCEPTED:
            raise LinkError(f"mode {name} refused: {result_name(ack.result)}; {self._recent_texts()}")
        self.wait_until(lambda: (hb := self.latest.get("HEARTBEAT")) is not None and hb.custom_mode == num,
                        sim_timeout_s, f"HEARTBEAT in mode {name}")

    def _recent_texts(self, n: int = 5) -> str:
        return "STATUSTEXT: " + " | ".join(self.statustexts()[-n:])

    def wait_ready_to_arm(self, sim_timeout_s: float = 60.0) -> None:
        """Until SYS_STATUS reports a healthy AHRS (the navigation filter has converged)."""
        self.wait_until(lambda: (s := self.latest.get("SYS_STATUS")) is not None
                        and s.onboard_control_sensors_health & MAV.MAV_SYS_STATUS_AHRS,
                        sim_timeout_s, "a healthy AHRS (SYS_STATUS)")

    def arm(self, sim_timeout_s: float = 60.0, force: bool = False) -> None:
        """Arm: refusals (pre-arm checks not yet passing, TEMPORARILY_REJECTED) are retried
        every sim second until ``sim_timeout_s``; waits for the armed HEARTBEAT."""
        t0 = self.sim_s
        while True:
            ack = self.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1, 21196 if force else 0)
            if ack.result == MAV.MAV_RESULT_ACCEPTED:
                break
            if self.sim_s - t0 > sim_timeout_s:
                raise LinkError(f"arming refused for {sim_timeout_s:g} s of sim time "
                                f"({result_name(ack.result)}); {self._recent_texts()}")
            self.wait_sim(1.0)
        self.wait_until(self.armed, 5.0, "armed HEARTBEAT")

    def disarm(self, force: bool = False) -> None:
        ack = self.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196 if force else 0)
        if ack.result != MAV.MAV_RESULT_ACCEPTED:
            raise LinkError(f"disarm refused: {result_name(ack.result)}; {self._recent_texts()}")
        self.wait_until(lambda: not self.armed(), 5.0, "disarmed HEARTBEAT")

    def takeoff(self, alt_m: float = 10.0, sim_timeout_s: float = 90.0, use_int: bool = False) -> None:
        """NAV_TAKEOFF to ``alt_m`` above home, returning at the final ACCEPTED (the vehicle
        at the altitude). Accepted during the rotor run-up (IN_PROGRESS until the climb is
        done); a vehicle that answers TEMPORARILY_REJECTED is asked again every sim second."""
        ack = self.long_command(MAV.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, alt_m,
                                sim_timeout_s=sim_timeout_s, use_int=use_int)
        if ack.result != MAV.MAV_RESULT_ACCEPTED:
            raise LinkError(f"take-off to {alt_m:g} m failed: {result_name(ack.result)}; {self._recent_texts()}")

    def land(self, wait: bool = True, sim_timeout_s: float = 120.0) -> None:
        """LAND mode; with ``wait``, until landed and disarmed."""
        self.set_mode("LAND")
        if wait:
            self.wait_disarmed(sim_timeout_s)

    def wait_disarmed(self, sim_timeout_s: float = 120.0) -> None:
        self.wait_until(lambda: not self.armed(), sim_timeout_s, "disarmed")

    def wait_altitude(self, alt_m: float, tolerance_m: float = 0.5, sim_timeout_s: float = 60.0) -> None:
        """Until the height above home (GLOBAL_POSITION_INT.relative_alt) is within
        ``tolerance_m`` of ``alt_m``."""
        self.wait_until(lambda: (g := self.latest.get("GLOBAL_POSITION_INT")) is not None
                        and abs(g.relative_alt * 1e-3 - alt_m) <= tolerance_m,
                        sim_timeout_s, f"height {alt_m:g} m +- {tolerance_m:g}")

    def goto_local(self, north_m: float, east_m: float, down_m: float, yaw_rad: float | None = None) -> None:
        """SET_POSITION_TARGET_LOCAL_NED (GUIDED; NED from the EKF origin, m)."""
        mask = 0b0000_1111_1111_1000 if yaw_rad is None else 0b0000_1011_1111_1000
        self.send(self.mav.set_position_target_local_ned_send, 0, self.sysid, self.compid,
                  MAV.MAV_FRAME_LOCAL_NED, mask, north_m, east_m, down_m, 0, 0, 0, 0, 0, 0, yaw_rad or 0.0, 0)

    def upload_mission(self, items: Sequence[Any], mission_type: int = MAV.MAV_MISSION_TYPE_MISSION) -> None:
        """Upload ``autopilot.mavlink.mission.MissionItem`` s as the vehicle's list (the mission
        protocol of ``xcell-mission upload``); raises LinkError when the vehicle refuses."""
        from autopilot.cli.mission import MissionClient, VehicleError

        with self.lock:
            try:
                MissionClient(self.mavlink, (self.sysid, self.compid)).upload(mission_type, list(items))
            except VehicleError as exc:
                raise LinkError(str(exc)) from None

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._drain_stop.set()
        if self._drain is not None:
            self._drain.join(5.0)
        try:
            self.mavlink.close()
        except OSError:
            pass
