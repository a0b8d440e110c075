"""Process test of the fleet clock (FLEET_PROTOCOL §D): a real vehicle (SITL + autopilot,
lockstep, ``--speedup 0``) started with ``--fleet-sync 10``; the test is the ground station
(pymavlink on the vehicle's TCP port) and the clock master.

It checks that the vehicle holds sim time at t_0 until the first release (re-sending its
state stamped t_0), that each FLEET_TICK release advances sim time by exactly one tick,
that commands and a setpoint sent before a release take effect at that tick, that without
releases it announces "fleet clock lost" after ``--fleet-timeout`` and flies on, and that a
new release puts it back in step.
"""

from __future__ import annotations

import os
import time

import pytest
from pymavlink import mavutil

from autopilot.harness.launch import VehicleConfig, VehicleProcess, free_instances

MAV = mavutil.mavlink
T_MS = 100  # 10 Hz fleet ticks
TIMEOUT_S = 4.0  # --fleet-timeout (wall s; a loaded machine must not trip it between two ticks)
STAMPED = ("LOCAL_POSITION_NED", "ATTITUDE", "GLOBAL_POSITION_INT", "SYSTEM_TIME",
           "POSITION_TARGET_LOCAL_NED")


class FleetGcs:
    """The ground station and fleet clock master of one vehicle (pymavlink, TCP)."""

    def __init__(self, v: VehicleProcess, wall_timeout_s: float = 150.0) -> None:
        self.v = v
        self.deadline = time.monotonic() + wall_timeout_s
        self.m = None
        while self.m is None:
            self._check_wall("the vehicle's TCP port")
            try:
                self.m = mavutil.mavlink_connection(f"tcp:127.0.0.1:{v.tcp_port}", autoreconnect=False,
                                                    source_system=255, source_component=190)
            except OSError:
                time.sleep(0.2)
        self.max_stamp_ms = -1  # newest time_boot_ms seen on any stamped message
        self.stamps_ms: list[int] = []  # since the last clear
        self.tick_lpn: dict[int, list] = {}  # tick -> LOCAL_POSITION_NED stamped exactly t_j
        self.texts: list[str] = []
        self.acks: list = []
        self.targets: list = []  # POSITION_TARGET_LOCAL_NED
        self.sys_status = None
        self.heartbeat = None
        self._hb_sent_ms = -10_000

    def _check_wall(self, what: str) -> None:
        if time.monotonic() > self.deadline:
            raise TimeoutError(f"wall timeout waiting for {what}\n{self.errors()}")
        if not self.v.alive():
            raise RuntimeError(f"vehicle died waiting for {what}\n{self.errors()}")

    def errors(self) -> str:
        try:
            with open(self.v.stderr_path) as f:
                return f.read()[-3000:]
        except OSError:
            return ""

    def pump(self, timeout_s: float = 0.05):
        msg = self.m.recv_match(blocking=True, timeout=timeout_s)
        if msg is None:
            return None
        t = msg.get_type()
        if t in STAMPED:
            ms = int(msg.time_boot_ms)
            self.max_stamp_ms = max(self.max_stamp_ms, ms)
            self.stamps_ms.append(ms)
        if t == "LOCAL_POSITION_NED" and msg.time_boot_ms % T_MS == 0:
            self.tick_lpn.setdefault(msg.time_boot_ms // T_MS, []).append(msg)
        elif t == "STATUSTEXT":
            self.texts.append(msg.text)
        elif t == "COMMAND_ACK":
            self.acks.append(msg)
        elif t == "POSITION_TARGET_LOCAL_NED":
            self.targets.append(msg)
        elif t == "SYS_STATUS":
            self.sys_status = msg
        elif t == "HEARTBEAT" and msg.get_srcSystem() == self.v.sysid:
            self.heartbeat = msg
        return msg

    def wait_tick_state(self, j: int):
        """Pump until the state stamped t_j arrives; returns its LOCAL_POSITION_NED."""
        while j not in self.tick_lpn:
            self._check_wall(f"the state of tick {j}")
            self.pump()
        return self.tick_lpn[j][0]

    def release(self, j: int) -> None:
        """The GCS heartbeat (1 Hz of sim time) and FLEET_TICK for j."""
        if j * T_MS - self._hb_sent_ms >= 1000:
            self._hb_sent_ms = j * T_MS
            self.m.mav.heartbeat_send(MAV.MAV_TYPE_GCS, MAV.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        self.m.mav.named_value_int_send(j * T_MS, b"FLEET_TICK", j)

    def step(self, j: int) -> None:
        """Release tick j, then wait for tick j+1's state, checking that sim time advanced by
        exactly one tick in between (every stamp in [t_j - 1 ms, t_j+1]; the regular streams'
        time_boot_ms truncates, hence the 1 ms)."""
        self.stamps_ms.clear()
        self.release(j)
        self.wait_tick_state(j + 1)
        assert self.stamps_ms, "no stamped message between two ticks"
        assert min(self.stamps_ms) >= j * T_MS - 1, (j, self.stamps_ms)
        assert max(self.stamps_ms) == (j + 1) * T_MS, (j, self.stamps_ms)

    def command(self, j: int, cmd: int, *params: float) -> int:
        """COMMAND_LONG sent before the release of tick j; its ACK arrives while the vehicle
        waits at t_j (the command is handled before the flight core runs). Releases j and
        returns the result."""
        n = len(self.acks)
        p = list(params) + [0.0] * (7 - len(params))
        self.m.mav.command_long_send(self.v.sysid, 1, cmd, 0, *p)
        end = time.monotonic() + 0.8 * TIMEOUT_S
        while not any(a.command == cmd for a in self.acks[n:]):
            self._check_wall(f"COMMAND_ACK {cmd}")
            assert time.monotonic() < end, f"no COMMAND_ACK {cmd} while the vehicle waits at tick {j}"
            self.pump()
        ack = next(a for a in self.acks[n:] if a.command == cmd)
        assert self.max_stamp_ms <= j * T_MS, "sim time moved before the release"
        self.step(j)
        return int(ack.result)

    def close(self) -> None:
        self.m.close()


@pytest.fixture
def vehicle(tmp_path):
    (n,) = free_instances(1)
    cfg = VehicleConfig(instance=n, speedup=0.0, log_dir=str(tmp_path / "logs"),
                        state_dir=str(tmp_path / "state"),
                        autopilot_args=["--fleet-sync", "10", "--fleet-timeout", f"{TIMEOUT_S:g}"])
    v = VehicleProcess(cfg)
    v.start()
    gcs = FleetGcs(v)
    yield v, gcs
    gcs.close()
    v.stop()


def test_fleet_clock_hold_release_setpoint_loss_resync(vehicle):
    v, g = vehicle
    # --- the fleet starts in step: sim time held at t_0, the state re-sent every 0.25 s
    g.wait_tick_state(0)
    end = time.monotonic() + 0.6
    while time.monotonic() < end:
        g.pump()
    assert len(g.tick_lpn[0]) >= 2, "state of t_0 not re-sent while waiting"
    assert g.max_stamp_ms == 0, "sim time moved without a release"
    # a release with the wrong time_boot_ms (another rate) is rejected: still held
    g.m.mav.named_value_int_send(50, b"FLEET_TICK", 0)
    end = time.monotonic() + 0.2
    while time.monotonic() < end:
        g.pump()
    assert g.max_stamp_ms == 0
    # --- every release advances sim time by exactly one tick
    j = 0
    # the messages the test reads, asked for while the vehicle waits (handled at the tick)
    g.m.mav.command_long_send(v.sysid, 1, MAV.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                              MAV.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED, 20_000, 0, 0, 0, 0, 0)
    g.m.mav.command_long_send(v.sysid, 1, MAV.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                              MAV.MAVLINK_MSG_ID_SYS_STATUS, 100_000, 0, 0, 0, 0, 0)
    while not (g.sys_status is not None
               and g.sys_status.onboard_control_sensors_health & MAV.MAV_SYS_STATUS_AHRS):
        g.step(j)
        j += 1
        assert j < 400, "navigation not healthy within 40 s of sim time\n" + g.errors()
    # --- commands sent before a release act at that tick: GUIDED, arm, take off
    assert g.command(j, MAV.MAV_CMD_DO_SET_MODE, MAV.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4) == 0
    j += 1
    while g.command(j, MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1) != 0:
        j += 1
        for _ in range(9):
            g.step(j)
            j += 1
        assert j < 800, "arming refused\n" + g.errors()
    j += 1
    z_ground = g.wait_tick_state(j).z
    result = MAV.MAV_RESULT_DENIED
    while result != MAV.MAV_RESULT_IN_PROGRESS:
        result = g.command(j, MAV.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 5.0)
        j += 1
        for _ in range(9 if result != MAV.MAV_RESULT_IN_PROGRESS else 0):
            g.step(j)
            j += 1
        assert j < 1200, f"takeoff refused ({result})\n" + g.errors()
    while g.wait_tick_state(j).z > z_ground - 4.5:
        g.step(j)
        j += 1
        assert j < 1800, "take-off height not reached\n" + g.errors()
    for _ in range(20):  # settle
        g.step(j)
        j += 1
    # --- a setpoint sent before release j is in the flight core at step t_j
    here = g.wait_tick_state(j)
    target = (here.x + 8.0, here.y, here.z)
    g.m.mav.set_position_target_local_ned_send(
        j * T_MS, v.sysid, 1, MAV.MAV_FRAME_LOCAL_NED, 0b0000_1111_1111_1000, *target,
        0, 0, 0, 0, 0, 0, 0, 0)
    g.step(j)
    reports = [t for t in g.targets if (j - 1) * T_MS <= t.time_boot_ms <= (j + 1) * T_MS]
    assert any(abs(t.x - target[0]) < 1e-3 for t in reports), "the setpoint never reported as the target"
    # every target report stamped after t_j shows the setpoint (the flight core of step t_j
    # flew it), every one from before shows the old target; those stamped t_j itself may be
    # either (sent while waiting, or right after the core); time_boot_ms truncates by <= 1 ms
    for t in reports:
        if t.time_boot_ms > j * T_MS:
            assert abs(t.x - target[0]) < 1e-3, (j, t.time_boot_ms, t.x)
        elif t.time_boot_ms < j * T_MS - 1:
            assert abs(t.x - target[0]) >= 1e-3, (j, t.time_boot_ms, t.x)
    assert any(j * T_MS < t.time_boot_ms <= j * T_MS + 30 for t in reports), "no report just after t_j"
    j += 1
    for _ in range(20):  # flies towards it, in step
        g.step(j)
        j += 1
    assert g.wait_tick_state(j).x > here.x + 1.5, "the vehicle did not move towards the setpoint"
    # --- no releases: after --fleet-timeout "fleet clock lost", then it flies on
    t_lost = g.wait_tick_state(j).time_boot_ms
    n_texts = len(g.texts)
    w0 = time.monotonic()
    while not any("fleet clock lost" in s for s in g.texts[n_texts:]):
        g._check_wall("fleet clock lost")
        g.pump()
    waited = time.monotonic() - w0
    assert TIMEOUT_S - 1.0 <= waited <= TIMEOUT_S + 5.0, waited
    assert g.max_stamp_ms == t_lost, "sim time moved before the timeout"
    while g.max_stamp_ms < t_lost + 1000:  # runs free: a simulated second without releases
        g._check_wall("sim time to run on after the loss")
        g.pump()
    assert g.heartbeat.base_mode & MAV.MAV_MODE_FLAG_SAFETY_ARMED, "vehicle disarmed after the loss"
    # --- a release for a tick ahead puts it back in step: it waits again after that tick
    k = g.max_stamp_ms // T_MS + 20
    g.release(k)
    g.wait_tick_state(k + 1)
    held = g.max_stamp_ms
    assert held == (k + 1) * T_MS, (held, k)
    end = time.monotonic() + 0.6
    while time.monotonic() < end:
        g.pump()
    assert g.max_stamp_ms == held, "not back in step after the new release"
    g.step(k + 1)
    assert os.path.exists(v.stderr_path)
