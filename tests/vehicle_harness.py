"""Process-level harness: a real `xcell-sitl` + `xcell-autopilot` pair and a pymavlink client.

Everything waits on SIM time (the autopilot's time_boot_ms), with wall-clock timeouts only as
a safety net, like ArduPilot's autotest. The truth log is read after the SITL has stopped.
"""

from __future__ import annotations

import glob
import math
import os
import signal
import subprocess
import sys
import time

from pymavlink import mavutil

from sitl.common.geodesy import LocalFrame
from sitl.truthlog import load_truth
from sitl.world.airframe import DEFAULT_HOME

MAV = mavutil.mavlink


class Vehicle:
    """A started vehicle. Use as a context manager; ``stop()`` returns the truth log array."""

    def __init__(self, instance: int, tmp_path, speedup: float = 0.0, seed: int = 0,
                 scenario: str | None = None, wall_timeout_s: float = 240.0) -> None:
        self.instance = instance
        self.dir = str(tmp_path)
        self.log_dir = os.path.join(self.dir, "logs")
        self.state_dir = os.path.join(self.dir, "state")
        self.stderr = open(os.path.join(self.dir, f"vehicle-{instance}.err"), "w")  # noqa: SIM115 (closed in __exit__)
        cmd = [sys.executable, "-m", "autopilot.cli.vehicle", "--instance", str(instance),
               "--speedup", str(speedup), "--seed", str(seed), "--log-dir", self.log_dir,
               "--state-dir", self.state_dir]
        if scenario:
            path = os.path.join(self.dir, "scenario.toml")
            with open(path, "w") as f:
                f.write(scenario)
            cmd += ["--scenario", path]
        self.proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=self.stderr)
        self.deadline = time.monotonic() + wall_timeout_s
        self.m = None
        self.sim_s = 0.0
        self.msgs: dict[str, list] = {}
        self.keep = {"LOCAL_POSITION_NED", "ATTITUDE", "GLOBAL_POSITION_INT", "HEARTBEAT",
                     "STATUSTEXT", "COMMAND_ACK", "HOME_POSITION", "EXTENDED_SYS_STATE"}
        self._connect()

    def _connect(self) -> None:
        port = 5760 + 10 * self.instance
        while time.monotonic() < self.deadline:
            if self.proc.poll() is not None:
                raise RuntimeError(f"vehicle exited with {self.proc.returncode}: {self.errors()}")
            try:
                self.m = mavutil.mavlink_connection(f"tcp:127.0.0.1:{port}", autoreconnect=False)
                break
            except OSError:
                time.sleep(0.3)
        hb = self.m.wait_heartbeat(timeout=30)
        if hb is None:
            raise RuntimeError("no HEARTBEAT")
        # the GCS heartbeat the vehicle expects from a ground station
        self._gcs_hb_t = 0.0
        # ask for what the tests read, at modest rates (as a ground station does)
        for msg_id, hz in ((MAV.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 20), (MAV.MAVLINK_MSG_ID_ATTITUDE, 20),
                           (MAV.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 20)):
            self.m.mav.command_long_send(self.m.target_system, 1, MAV.MAV_CMD_SET_MESSAGE_INTERVAL,
                                         0, msg_id, 1e6 / hz, 0, 0, 0, 0, 0)

    def errors(self) -> str:
        self.stderr.flush()
        with open(self.stderr.name) as f:
            return f.read()[-3000:]

    # --- message pump ----------------------------------------------------------------------
    def pump(self, timeout: float = 0.2):
        msg = self.m.recv_match(blocking=True, timeout=timeout)
        if msg is None:
            return None
        t = msg.get_type()
        if hasattr(msg, "time_boot_ms") and t in ("ATTITUDE", "LOCAL_POSITION_NED",
                                                   "GLOBAL_POSITION_INT", "SYSTEM_TIME"):
            self.sim_s = max(self.sim_s, msg.time_boot_ms * 1e-3)
        if t in self.keep:
            self.msgs.setdefault(t, []).append(msg)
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
        mask = 0b0000_1111_1111_1000 if yaw is None else 0b0000_1011_1111_1000
        self.m.mav.set_position_target_local_ned_send(
            0, self.m.target_system, self.m.target_component, MAV.MAV_FRAME_LOCAL_NED, mask,
            n, e, d, 0, 0, 0, 0, 0, 0, yaw or 0.0, 0)

    def local_position(self):
        lp = self.msgs.get("LOCAL_POSITION_NED")
        return (lp[-1].x, lp[-1].y, lp[-1].z) if lp else None

    def take_off(self, alt_m: float = 10.0) -> None:
        """GUIDED, arm, wait for the rotor run-up, take off, wait until at height."""
        assert self.set_mode("GUIDED") == 0
        self.wait_until(lambda m: m.get_type() == "SYS_STATUS"
                        and m.onboard_control_sensors_health & MAV.MAV_SYS_STATUS_AHRS, 30, "AHRS")
        t0 = self.sim_s
        while self.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1) != 0:
            self.wait_sim(self.sim_s + 1.0)
            assert self.sim_s - t0 < 30, "arming refused for 30 s\n" + self.errors()
        t_arm = self.sim_s
        z_ground = self.local_position()[2]
        while True:
            r = self.command(MAV.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, alt_m)
            if r == MAV.MAV_RESULT_IN_PROGRESS:  # accepted; the final ACCEPTED comes at the height
                break
            assert self.sim_s - t_arm < 30, f"takeoff refused ({r})\n" + self.errors()
            self.wait_sim(self.sim_s + 1.0)
        n_acks = len(self.msgs.get("COMMAND_ACK", []))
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
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(20)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        if self.m is not None:
            self.m.close()
            self.m = None
        files = sorted(glob.glob(os.path.join(self.log_dir, f"sitl-{self.instance}-*.truth")))
        return load_truth(files[-1]) if files else (None, None)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.stop()
        self.stderr.close()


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
