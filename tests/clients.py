"""Helpers for the acceptance tests with the real ground-station clients (MAVProxy, MAVSDK).

* :func:`free_vehicle_instance` - a free instance number (the public harness' allocator,
  :func:`autopilot.harness.launch.free_instances`: ports checked and the number reserved).
* :class:`SideLink` - a started ``xcell-vehicle`` (:class:`autopilot.harness.vehicle.SimVehicle`)
  whose pymavlink TCP link, a second client beside the one under test, is drained by a thread
  (:meth:`autopilot.harness.link.VehicleLink.start_drain`). It keeps the sim time (``sim_s``,
  from the autopilot's ``time_boot_ms``) and the last messages, and can read a parameter or
  download the mission by itself, so a test can check the vehicle's state independently of
  what the client prints.  Waits are on sim time with a wall-clock deadline as a safety net.
* :class:`MavProxy` - ``mavproxy.py`` as a subprocess, commands written to its standard input
  (the interactive shell, reading a pipe), its standard output collected line by line.
* :func:`read_wpl` - the items of a ``QGC WPL 110`` file, parsed here independently of the
  product's own mission-file code.

Every process started here is stopped by ``stop()`` (terminate, then kill), which the tests
call from ``finally`` blocks or fixture teardowns.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

from autopilot.harness.launch import free_instances, start_child, stop_popen
from autopilot.harness.vehicle import SimVehicle
from tests.vehicle_harness import MAV

CLIENT_INSTANCES = range(120, 130)
KEEP = {"PARAM_VALUE", "MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ACK", "MISSION_CURRENT",
        "SYS_STATUS", "HOME_POSITION", "MISSION_ITEM_REACHED"}


def free_vehicle_instance() -> int:
    """An instance N (120..129 first, else any from 20) whose MAVLink TCP 5760+10N, HIL UDP
    4560+N, SITL control UDP 4660+N and API UDP 14540+N ports can be bound now, reserved for
    this process until the vehicle on it stops (so no stale vehicle answers and no parallel
    run takes it)."""
    try:
        return free_instances(1, start=CLIENT_INSTANCES.start, stop=CLIENT_INSTANCES.stop - 1)[0]
    except RuntimeError:
        return free_instances(1)[0]


class _ProcessView:
    """``link.vehicle.proc`` / ``.deadline`` as the older tests read them."""

    def __init__(self, sim: SimVehicle, deadline: float) -> None:
        self.sim = sim
        self.proc = sim.process.proc
        self.deadline = deadline


class SideLink:
    """A started vehicle and a pymavlink link to it drained by a background thread."""

    def __init__(self, tmp_path, speedup: float, wall_timeout_s: float = 240.0, seed: int = 0) -> None:
        Path(tmp_path).mkdir(parents=True, exist_ok=True)
        self.sim = SimVehicle.start(tmp_path, instance=free_vehicle_instance(), speedup=speedup, seed=seed,
                                    wall_timeout_s=wall_timeout_s)
        self.instance = self.sim.instance
        self.port = self.sim.process.tcp_port
        self.api_udp_port = self.sim.process.api_udp_port
        self.sysid = self.sim.sysid
        self.deadline = time.monotonic() + wall_timeout_s
        self.vehicle = _ProcessView(self.sim, self.deadline)
        self.link = self.sim.link
        self.link.keep |= KEEP
        self.link.start_drain()
        self.lock = self.link.lock
        self.truth = None
        self._header = None
        self._stopped = False

    @property
    def sim_s(self) -> float:
        return self.link.sim_s

    def errors(self) -> str:
        return self.sim.process.stderr_tail(3000)

    def msgs(self, kind: str) -> list:
        return self.link.messages(kind)

    def last(self, kind: str):
        return self.link.last(kind)

    def send(self, fn: Callable[..., None], *args) -> None:
        """Call a ``mav.*_send`` function of the link under the lock (e.g. ``l.send(l.mav.x_send, ...)``)."""
        self.link.send(fn, *args)

    @property
    def mav(self):
        return self.link.mav

    # --- waiting -------------------------------------------------------------------------------
    def wait(self, pred: Callable[[], object], sim_timeout_s: float, what: str):
        """Poll ``pred()`` until it returns something truthy (returned); fails after
        ``sim_timeout_s`` of sim time or at the wall deadline."""
        t_end = self.sim_s + sim_timeout_s
        while True:
            r = pred()
            if r:
                return r
            if not self.sim.process.alive():
                raise AssertionError(f"vehicle exited while waiting for {what}\n{self.errors()}")
            if self.sim_s > t_end:
                raise AssertionError(f"{what}: not within {sim_timeout_s} s of sim time\n{self.errors()}")
            if time.monotonic() > self.deadline:
                raise AssertionError(f"{what}: wall-clock safety timeout\n{self.errors()}")
            time.sleep(0.01)

    def wait_sim(self, dt_s: float) -> None:
        t = self.sim_s + dt_s
        self.wait(lambda: self.sim_s >= t, dt_s + 1.0, f"{dt_s} s of sim time")

    def next_msg(self, kind: str, cond: Callable[[object], bool], start: int, sim_timeout_s: float = 5.0):
        """The first ``kind`` message from index ``start`` on that satisfies ``cond``."""
        lst = self.msgs(kind)

        def find():
            for m in lst[start:]:
                if cond(m):
                    return m
            return None

        return self.wait(find, sim_timeout_s, kind)

    # --- state read independently of the client under test -----------------------------------
    def heartbeat(self):
        return self.wait(lambda: self.last("HEARTBEAT"), 5.0, "HEARTBEAT")

    def custom_mode(self) -> int:
        return int(self.heartbeat().custom_mode)

    def armed(self) -> bool:
        return bool(self.heartbeat().base_mode & MAV.MAV_MODE_FLAG_SAFETY_ARMED)

    def position_ned(self) -> tuple[float, float, float]:
        lp = self.wait(lambda: self.last("LOCAL_POSITION_NED"), 5.0, "LOCAL_POSITION_NED")
        return lp.x, lp.y, lp.z

    def home(self):
        """HOME_POSITION, asked for now (MAV_CMD_REQUEST_MESSAGE)."""
        start = len(self.msgs("HOME_POSITION"))
        self.send(self.mav.command_long_send, self.sysid, 1, MAV.MAV_CMD_REQUEST_MESSAGE, 0,
                  MAV.MAVLINK_MSG_ID_HOME_POSITION, 0, 0, 0, 0, 0, 0)
        return self.next_msg("HOME_POSITION", lambda m: True, start)

    def param(self, name: str):
        """PARAM_VALUE of ``name`` read now with PARAM_REQUEST_READ."""
        start = len(self.msgs("PARAM_VALUE"))
        self.send(self.mav.param_request_read_send, self.sysid, 1, name.encode(), -1)
        return self.next_msg("PARAM_VALUE", lambda m: m.param_id == name, start)

    def download_mission(self, mission_type: int = MAV.MAV_MISSION_TYPE_MISSION) -> list:
        """The vehicle's mission as MISSION_ITEM_INT messages (MISSION_REQUEST_INT per item)."""
        start = len(self.msgs("MISSION_COUNT"))
        self.send(self.mav.mission_request_list_send, self.sysid, 1, mission_type)
        count = self.next_msg("MISSION_COUNT", lambda m: m.mission_type == mission_type, start).count
        items = []
        for seq in range(count):
            i0 = len(self.msgs("MISSION_ITEM_INT"))
            self.send(self.mav.mission_request_int_send, self.sysid, 1, seq, mission_type)
            items.append(self.next_msg("MISSION_ITEM_INT", lambda m, s=seq: m.seq == s
                                       and m.mission_type == mission_type, i0))
        self.send(self.mav.mission_ack_send, self.sysid, 1, MAV.MAV_MISSION_ACCEPTED, mission_type)
        return items

    # --- stop ----------------------------------------------------------------------------------
    def stop(self):
        """Stop the drain thread and the vehicle; returns (header, truth) of the SITL's log."""
        if self._stopped:
            return self._header, self.truth
        self._stopped = True
        self._header, self.truth = self.sim.stop(timeout_s=20.0)
        return self._header, self.truth


def mavproxy_executable() -> str | None:
    """``mavproxy.py`` of this interpreter's environment, else the one on PATH, else None."""
    exe = Path(sys.executable).with_name("mavproxy.py")
    if exe.exists():
        return str(exe)
    return shutil.which("mavproxy.py")


class MavProxy:
    """``mavproxy.py --master tcp:127.0.0.1:PORT`` with its shell on a pipe.

    No console, no map, no logs (``--no-state``); HOME and the working directory are
    ``workdir``, so no user start-up script (``~/.mavinit.scr``) is read and nothing lands in
    the repository.  Standard output and error are merged and kept as ``lines``.
    """

    def __init__(self, port: int, workdir, extra_args: tuple[str, ...] = ()) -> None:
        exe = mavproxy_executable()
        if exe is None:
            raise FileNotFoundError("mavproxy.py not found")
        workdir = Path(workdir)
        workdir.mkdir(parents=True, exist_ok=True)
        env = dict(os.environ, HOME=str(workdir), PYTHONUNBUFFERED="1")
        self.argv = [exe, "--master", f"tcp:127.0.0.1:{port}", "--no-state",
                     "--state-basedir", str(workdir), *extra_args]
        self.proc = start_child(self.argv, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                stderr=subprocess.STDOUT, text=True, bufsize=1, cwd=workdir, env=env)
        self.lines: list[str] = []
        self._reader = threading.Thread(target=self._read, name="mavproxy-stdout", daemon=True)
        self._reader.start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            self.lines.append(line.rstrip("\n"))

    def send(self, command: str) -> int:
        """Type ``command`` into the shell; returns the index of the first output line after it."""
        mark = len(self.lines)
        self.proc.stdin.write(command + "\n")
        self.proc.stdin.flush()
        return mark

    def find(self, pattern: str, start: int = 0):
        """The first ``re.search`` match of ``pattern`` in the output from line ``start`` on."""
        rx = re.compile(pattern)
        for line in self.lines[start:]:
            m = rx.search(line)
            if m:
                return m
        return None

    def expect(self, link: SideLink, pattern: str, start: int = 0, sim_timeout_s: float = 30.0):
        """Wait (on the vehicle's sim time) for ``pattern`` in the output from line ``start``.
        MAVProxy itself runs on the wall clock, so the default leaves it a few wall seconds
        even when the lockstep sim runs several times faster than real time."""
        def found():
            if self.proc.poll() is not None:
                raise AssertionError(f"MAVProxy exited ({self.proc.returncode}):\n{self.output()}")
            return self.find(pattern, start)

        try:
            return link.wait(found, sim_timeout_s, f"MAVProxy output {pattern!r}")
        except AssertionError as exc:
            raise AssertionError(f"{exc}\n--- MAVProxy output ---\n{self.output(start)}") from None

    def output(self, start: int = 0) -> str:
        return "\n".join(self.lines[start:])[-6000:]

    def stop(self, timeout_s: float = 10.0) -> int:
        """Close the shell's input (MAVProxy exits on EOF), then terminate, then kill."""
        p = self.proc
        if p.poll() is None:
            try:
                p.stdin.close()
            except OSError:
                pass
        stop_popen(p, grace_s=timeout_s)
        self._reader.join(2.0)
        if p.stdout is not None:
            p.stdout.close()
        return p.returncode


def read_wpl(path) -> list[tuple]:
    """Items of a ``QGC WPL 110`` file: (seq, current, frame, command, p1, p2, p3, p4, lat_deg,
    lon_deg, alt_m, autocontinue) per line."""
    lines = Path(path).read_text().splitlines()
    assert lines[0].startswith("QGC WPL 110"), lines[0]
    items = []
    for line in lines[1:]:
        if not line.strip():
            continue
        f = line.split("\t")
        items.append((int(f[0]), int(f[1]), int(f[2]), int(f[3]), *(float(x) for x in f[4:11]), int(f[11])))
    return items
