"""The project's process tests' view of a vehicle, on the public harness (:mod:`autopilot.harness`).

:class:`Vehicle` starts ``xcell-vehicle`` through :class:`autopilot.harness.vehicle.SimVehicle`
(process group, PDEATHSIG, logs in ``tmp_path/logs``, state in ``tmp_path/state``) and keeps the
small message-level API the older tests are written against: ``pump()`` one message,
``wait_sim(t)`` to an ABSOLUTE sim time, ``wait_until(pred(msg), sim_timeout_s)``,
``command()`` returning the MAV_RESULT, ``msgs`` (type -> the messages kept). Everything waits
on SIM time (the autopilot's time_boot_ms), with a wall-clock deadline as a safety net, like
ArduPilot's autotest. New tests should use :class:`~autopilot.harness.vehicle.SimVehicle` or the
``xcell_vehicle`` fixture directly.
"""

from __future__ import annotations

import math
import time

from autopilot.harness.link import MAV
from autopilot.harness.vehicle import SimVehicle
from sitl.common.geodesy import LocalFrame
from sitl.world.airframe import DEFAULT_HOME

#: streams the tests read, at modest rates (as a ground station asks for them)
RATES = {"LOCAL_POSITION_NED": 20.0, "ATTITUDE": 20.0, "GLOBAL_POSITION_INT": 20.0}


class _StderrFile:
    """``v.stderr.name``: the vehicle's stderr log (both children write there)."""

    def __init__(self, path: str) -> None:
        self.name = path

    def flush(self) -> None:
        pass

    def close(self) -> None:
        pass


class Vehicle:
    """A started vehicle. Use as a context manager; ``stop()`` returns the truth log array."""

    def __init__(self, instance: int, tmp_path, speedup: float = 0.0, seed: int = 0,
                 scenario: str | None = None, wall_timeout_s: float = 240.0) -> None:
        self.instance = instance
        self.dir = str(tmp_path)
        self.deadline = time.monotonic() + wall_timeout_s
        self.sim = SimVehicle.start(self.dir, instance=instance, speedup=speedup, seed=seed,
                                    scenario_text=scenario, connect=False)
        self.proc = self.sim.process.proc
        self.stderr = _StderrFile(self.sim.process.stderr_path)
        self.log_dir = self.sim.log_dir
        self.m = None
        self._gcs_hb_t = 0.0  # sim time of the last GCS heartbeat sent (pump sends one a second)
        try:
            link = self.sim.connect(wall_timeout_s=max(5.0, self.deadline - time.monotonic()), rates=RATES)
        except BaseException:
            self.sim.stop()
            raise
        link._gcs_heartbeat = False  # pump() sends them (a subclass may silence them)
        link.max_history = 1 << 40  # tests index msgs[kind][n:] with counts taken earlier
        self.link = link
        self.m = link.mavlink
        self.msgs = link.history
        self.keep = link.keep

    @property
    def sim_s(self) -> float:
        return self.link.sim_s

    @property
    def sysid(self) -> int:
        return self.sim.sysid

    @property
    def tcp_port(self) -> int:
        return self.sim.process.tcp_port

    def errors(self) -> str:
        return self.sim.process.stderr_tail(3000)

    # --- message pump ----------------------------------------------------------------------
    def pump(self, timeout: float = 0.2):
        msg = self.m.recv_match(blocking=True, timeout=timeout)
        if self.sim_s - self._gcs_hb_t > 1.0:
            self._gcs_hb_t = self.sim_s
            self.m.mav.heartbeat_send(MAV.MAV_TYPE_GCS, MAV.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        return msg

    def wait_sim(self, t_s: float) -> None:
        """Pump messages until sim time reaches ``t_s``."""
        while self.sim_s < t_s:
            if time.monotonic() > self.deadline:
                raise TimeoutError(f"sim time {self.sim_s:.1f} s never reached {t_s:.1f} s\n"
                                   + self.errors())
            self.pump()

    def wait_until(self, pred, sim_timeout_s: float, what: str = "condition"):
        t_end = self.sim_s + sim_timeout_s
        while self.sim_s < t_end:
            if time.monotonic() > self.deadline:
                raise TimeoutError(f"wall timeout waiting for {what}\n" + self.errors())
            m = self.pump()
            if m is not None and pred(m):
                return m
        raise TimeoutError(f"{what} not within {sim_timeout_s} s of sim time\n" + self.errors())

    def command(self, cmd: int, *params: float, tries: int = 3) -> int:
        """COMMAND_LONG with retries (confirmation field counting up), as ground stations do:
        at --speedup 0 a busy link may drop a frame."""
        p = list(params) + [0.0] * (7 - len(params))
        for confirmation in range(tries):
            self.m.mav.command_long_send(self.m.target_system, 1, cmd, confirmation, *p)
            try:
                ack = self.wait_until(lambda m: m.get_type() == "COMMAND_ACK" and m.command == cmd,
                                      3.0, f"COMMAND_ACK {cmd}")
                return ack.result
            except TimeoutError:
                if confirmation == tries - 1:
                    raise
        raise AssertionError("unreachable")

    def set_mode(self, name: str) -> int:
        mode = self.m.mode_mapping()[name]
        return self.command(MAV.MAV_CMD_DO_SET_MODE, MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, mode)

    def armed(self) -> bool:
        hb = self.msgs.get("HEARTBEAT", [])
        return bool(hb and hb[-1].base_mode & MAV.MAV_MODE_FLAG_SAFETY_ARMED)

    def goto_local(self, n: float, e: float, d: float, yaw: float | None = None) -> None:
        self.link.goto_local(n, e, d, yaw)

    def local_position(self):
        lp = self.msgs.get("LOCAL_POSITION_NED")
        return (lp[-1].x, lp[-1].y, lp[-1].z) if lp else None

    def take_off(self, alt_m: float = 10.0) -> None:
        """GUIDED, arm, take off at once (accepted during the rotor run-up), wait until at height
        and for the final ACCEPTED."""
        assert self.set_mode("GUIDED") == 0
        self.wait_until(lambda m: m.get_type() == "SYS_STATUS"
                        and m.onboard_control_sensors_health & MAV.MAV_SYS_STATUS_AHRS, 30, "AHRS")
        t0 = self.sim_s
        while self.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1) != 0:
            self.wait_sim(self.sim_s + 1.0)
            assert self.sim_s - t0 < 30, "arming refused for 30 s\n" + self.errors()
        z_ground = self.local_position()[2]
        n_acks = len(self.msgs.get("COMMAND_ACK", []))
        r = self.command(MAV.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, alt_m)
        assert r == MAV.MAV_RESULT_IN_PROGRESS, f"takeoff answered {r}\n" + self.errors()
        self.wait_until(lambda m: m.get_type() == "LOCAL_POSITION_NED"
                        and m.z < z_ground - (alt_m - 0.5), 60, "take-off height")

        def final_ack():
            return next((a for a in self.msgs.get("COMMAND_ACK", [])[n_acks:]
                         if a.command == MAV.MAV_CMD_NAV_TAKEOFF
                         and a.result != MAV.MAV_RESULT_IN_PROGRESS), None)

        if final_ack() is None:
            self.wait_until(lambda m: final_ack() is not None, 20, "the final take-off COMMAND_ACK")
        assert final_ack().result == MAV.MAV_RESULT_ACCEPTED, final_ack()

    # --- truth ---------------------------------------------------------------------------
    def stop(self):
        """Stop both processes; returns (header, truth array)."""
        self.m = None
        return self.sim.stop(timeout_s=20.0)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.stop()


def home_frame() -> LocalFrame:
    lat, lon, alt, _ = DEFAULT_HOME
    return LocalFrame(lat, lon, alt)


def truth_at(truth, t_s: float):
    """Index of the truth record nearest sim time ``t_s``."""
    import numpy as np

    return int(np.clip(np.searchsorted(truth["t_s"], t_s), 0, len(truth) - 1))


def wrap(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def upload_items(v: Vehicle, mission_type: int, items: list[tuple]) -> int:
    """MISSION_COUNT, answer every request with MISSION_ITEM_INT; the MISSION_ACK result.
    ``items``: (frame, command, param1..4, x, y, z) per item (x, y in degE7 for global frames)."""
    m = v.m
    m.mav.mission_count_send(m.target_system, 1, len(items), mission_type)
    while True:
        msg = v.wait_until(lambda x: x.get_type() in ("MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK")
                           and x.mission_type == mission_type, 5.0, "mission request")
        if msg.get_type() == "MISSION_ACK":
            return msg.type
        frame, cmd, p1, p2, p3, p4, x, y, z = items[msg.seq]
        m.mav.mission_item_int_send(m.target_system, 1, msg.seq, frame, cmd, 0, 1, p1, p2, p3, p4, x, y, z,
                                    mission_type)
