"""Start and stop a simulated X-Cell (``xcell-vehicle``: SITL + autopilot) as a child process.

    from autopilot.harness.launch import VehicleConfig, VehicleProcess, free_instances

    (n,) = free_instances(1)
    v = VehicleProcess(VehicleConfig(instance=n, speedup=0.0, log_dir="run/logs", state_dir="run/state"))
    v.start()
    ...                                   # MAVLink on tcp:127.0.0.1:<v.tcp_port>
    v.stop()                              # SIGTERM to its process group, then SIGKILL

No child is ever left behind:

* the vehicle runs in its own session / process group; :meth:`VehicleProcess.stop` asks
  ``xcell-vehicle`` to stop (SIGTERM: it stops the SITL and autopilot it started), then
  terminates and kills whatever is left of the group;
* ``PR_SET_PDEATHSIG`` (Linux) sends the vehicle SIGTERM when the thread that started it dies
  (a killed test runner, a crashed script), and ``xcell-vehicle`` then stops its own children;
  start vehicles from a thread that lives as long as they should (the main thread);
* every vehicle still running at interpreter exit is stopped (``atexit``).

Instance numbers (and with them the ports: HIL UDP 4560+N, SITL control UDP 4660+N, MAVLink
TCP 5760+10N, MAVLink UDP 14540+N) are handed out by :func:`free_instances`: a number is given
only if all its ports can be bound now and no other process of this user holds the lock files
of its UDP ports (``<tmp>/xcell-instances-<uid>/udp-<port>.lock``, ``flock`` s held while the
vehicle runs; N and N+100 share a port, so they exclude each other), so parallel test runs and
scripts on one machine never collide.
"""

from __future__ import annotations

import atexit
import ctypes
import fcntl
import glob
import os
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterable
from dataclasses import dataclass, field

MAX_INSTANCE = 200
_PR_SET_PDEATHSIG = 1


def hil_port(instance: int) -> int:
    """SITL HIL UDP port of instance N (4560+N)."""
    return 4560 + instance


def control_port(instance: int) -> int:
    """SITL text control UDP port of instance N (4660+N)."""
    return 4660 + instance


def tcp_port(instance: int) -> int:
    """Autopilot MAVLink TCP server port of instance N (5760+10N)."""
    return 5760 + 10 * instance


def api_udp_port(instance: int) -> int:
    """Autopilot MAVLink UDP output port for API clients (MAVSDK) of instance N (14540+N)."""
    return 14540 + instance


# --- instance allocation ------------------------------------------------------------------------

_held: dict[int, list[int]] = {}  # instance -> fds of its lock files (held by this process)
_held_lock = threading.Lock()


def _lock_dir() -> str:
    d = os.path.join(tempfile.gettempdir(), f"xcell-instances-{os.getuid()}")
    os.makedirs(d, exist_ok=True)
    return d


def _port_free(kind: int, port: int) -> bool:
    s = socket.socket(socket.AF_INET, kind)
    try:
        if kind == socket.SOCK_STREAM:
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        s.bind(("127.0.0.1", port))
    except OSError:
        return False
    finally:
        s.close()
    return True


def ports_free(instance: int) -> bool:
    """True if every port of instance N can be bound now."""
    return (_port_free(socket.SOCK_DGRAM, hil_port(instance))
            and _port_free(socket.SOCK_DGRAM, control_port(instance))
            and _port_free(socket.SOCK_STREAM, tcp_port(instance))
            and _port_free(socket.SOCK_DGRAM, api_udp_port(instance)))


def _try_hold(instance: int) -> bool:
    """Lock the UDP ports of instance N (HIL 4560+N, control 4660+N) by name: instance N's
    control port is instance N+100's HIL port, so the two exclude each other too."""
    fds: list[int] = []
    for port in (hil_port(instance), control_port(instance)):
        fd = os.open(os.path.join(_lock_dir(), f"udp-{port}.lock"), os.O_RDWR | os.O_CREAT, 0o600)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            for f in fds:
                os.close(f)
            return False
        fds.append(fd)
    _held[instance] = fds
    return True


def _close_all(fds: list[int]) -> None:
    for fd in fds:
        os.close(fd)


def release_instance(instance: int) -> None:
    """Give instance N back (its lock files are unlocked); harmless if not held."""
    with _held_lock:
        fds = _held.pop(instance, None)
    if fds is not None:
        _close_all(fds)


def newest_truth_log(log_dir: str, instance: int) -> str | None:
    """The newest ``sitl-<instance>-*.truth`` in ``log_dir`` (the SITL's file name), or None."""
    files = glob.glob(os.path.join(log_dir, f"sitl-{int(instance)}-*.truth"))
    return max(files, key=os.path.getmtime) if files else None


def restart_events(log_dir: str, instance: int) -> list[str]:
    """The lines of ``log_dir/autopilot-<instance>-restarts.log``, xcell-vehicle's report of
    autopilot crashes and restarts ("UTC-time event"); [] when there were none."""
    try:
        with open(os.path.join(log_dir, f"autopilot-{int(instance)}-restarts.log"), encoding="utf-8") as f:
            return [line.rstrip("\n") for line in f]
    except OSError:
        return []


def free_instances(n: int, start: int = 20, stop: int = MAX_INSTANCE, exclude: Iterable[int] = ()) -> list[int]:
    """``n`` instance numbers in ``start..stop`` (not in ``exclude``) whose ports are all free
    now and that no other run holds; they are reserved for this process until
    :func:`release_instance` (done by :meth:`VehicleProcess.stop`) or its exit. Raises
    RuntimeError if there are not enough."""
    got: list[int] = []
    skip = set(exclude)
    with _held_lock:
        for k in range(start, stop + 1):
            if len(got) == n:
                break
            if k in _held or k in skip:
                continue
            if not _try_hold(k):
                continue
            if ports_free(k):
                got.append(k)
            else:
                _close_all(_held.pop(k))
    if len(got) < n:
        for k in got:
            release_instance(k)
        raise RuntimeError(f"only {len(got)} of {n} free X-Cell instance numbers in {start}..{stop}")
    return got


# --- the child process --------------------------------------------------------------------------

def _pdeathsig(sig: int) -> None:
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, sig, 0, 0, 0)
    except (OSError, AttributeError):  # not Linux: the process group and atexit still apply
        pass


def _die_with_parent() -> None:
    """preexec_fn: own session (process group) and SIGTERM when the parent thread dies."""
    os.setsid()
    _pdeathsig(signal.SIGTERM)


def _term_with_parent() -> None:
    """preexec_fn: SIGTERM when the parent thread dies (same process group)."""
    _pdeathsig(signal.SIGTERM)


def start_child(argv: list[str], **popen_kw) -> subprocess.Popen:
    """``subprocess.Popen(argv, **popen_kw)`` for any helper process of a test or benchmark
    (a bare SITL, MAVProxy, ...): it gets SIGTERM when the starting thread dies (PR_SET_PDEATHSIG)
    and is terminated at interpreter exit if still running. Stop it with :func:`stop_popen`."""
    p = subprocess.Popen(argv, preexec_fn=_term_with_parent, **popen_kw)  # noqa: PLW1509
    with _running_lock:
        _children.add(p)
    return p


def stop_popen(p: subprocess.Popen, grace_s: float = 0.0, term_s: float = 5.0) -> int:
    """Stop a child: wait ``grace_s`` for it to exit by itself (after a stop command), then
    SIGTERM and wait ``term_s``, then SIGKILL. Returns its exit code; idempotent."""
    if p.poll() is None and grace_s > 0:
        try:
            p.wait(grace_s)
        except subprocess.TimeoutExpired:
            pass
    if p.poll() is None:
        p.terminate()
        try:
            p.wait(term_s)
        except subprocess.TimeoutExpired:
            p.kill()
    rc = p.wait()
    with _running_lock:
        _children.discard(p)
    return rc


@dataclass
class VehicleConfig:
    """How to start one vehicle (``xcell-vehicle`` arguments)."""

    instance: int
    speedup: float = 0.0                 # 0 = lockstep as fast as possible
    seed: int = 0
    scenario: str | None = None          # scenario TOML path
    home: str | None = None              # "LAT,LON,ALT[,HDG]"
    log_dir: str = os.path.join("var", "logs")
    state_dir: str = os.path.join("var", "state")
    autopilot_args: list[str] = field(default_factory=list)   # passed through to xcell-autopilot
    sitl_args: list[str] = field(default_factory=list)        # passed through to xcell-sitl
    mavlink: list[str] = field(default_factory=list)          # extra --mavlink URLs
    free_run: bool = False
    duration_s: float | None = None      # SITL stops after this much sim time
    cwd: str | None = None               # working directory of the child (default: log_dir's parent)


_running: set[VehicleProcess] = set()
_children: set[subprocess.Popen] = set()
_running_lock = threading.Lock()


def _vehicle_supports(flag: str) -> bool:
    try:
        from autopilot.cli import vehicle

        return flag in vehicle.build_parser().format_help()
    except Exception:  # noqa: BLE001 - an old or broken CLI: treat as unsupported
        return False


class VehicleProcess:
    """One ``python -m autopilot.cli.vehicle`` child (see the module docstring)."""

    def __init__(self, cfg: VehicleConfig) -> None:
        self.cfg = cfg
        self.instance = cfg.instance
        self.sysid = cfg.instance + 1
        self.hil_port = hil_port(cfg.instance)
        self.control_port = control_port(cfg.instance)
        self.tcp_port = tcp_port(cfg.instance)
        self.api_udp_port = api_udp_port(cfg.instance)
        self.proc: subprocess.Popen | None = None
        self.stderr_path = os.path.join(cfg.log_dir, f"vehicle-{cfg.instance}.stderr")
        self.stdout_path = os.path.join(cfg.log_dir, f"vehicle-{cfg.instance}.stdout")
        self.returncode: int | None = None
        self.started_wall = None

    # --- command line -------------------------------------------------------------------------
    def argv(self) -> list[str]:
        c = self.cfg
        cmd = [sys.executable, "-m", "autopilot.cli.vehicle", "--instance", str(c.instance),
               "--speedup", f"{c.speedup:g}", "--seed", str(c.seed),
               "--log-dir", os.path.abspath(c.log_dir), "--state-dir", os.path.abspath(c.state_dir)]
        if c.scenario:
            cmd += ["--scenario", os.path.abspath(c.scenario)]
        if c.home:
            cmd += ["--home", c.home]
        if c.free_run:
            cmd.append("--free-run")
        if c.duration_s is not None:
            cmd += ["--duration", f"{c.duration_s:g}"]
        for url in c.mavlink:
            cmd += ["--mavlink", url]
        for flag, args in (("--autopilot-arg", c.autopilot_args), ("--sitl-arg", c.sitl_args)):
            if args and not _vehicle_supports(flag):
                raise RuntimeError(f"xcell-vehicle has no {flag} option yet; cannot pass {args}")
            for a in args:
                cmd.append(f"{flag}={a}")
        return cmd

    # --- life cycle -----------------------------------------------------------------------------
    def start(self) -> VehicleProcess:
        """Start the vehicle (returns at once; connect to :attr:`tcp_port` to know it is up)."""
        if self.proc is not None:
            raise RuntimeError("vehicle already started")
        c = self.cfg
        os.makedirs(c.log_dir, exist_ok=True)
        os.makedirs(c.state_dir, exist_ok=True)
        cwd = c.cwd or os.path.dirname(os.path.abspath(c.log_dir))
        argv = self.argv()
        with open(self.stderr_path, "ab") as err, open(self.stdout_path, "ab") as out:
            self.proc = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=out, stderr=err, cwd=cwd,
                                         preexec_fn=_die_with_parent)  # noqa: PLW1509 - no threads race it
        self.started_wall = time.monotonic()
        with _running_lock:
            _running.add(self)
        return self

    def alive(self) -> bool:
        return self.proc is not None and self.proc.poll() is None

    @property
    def pid(self) -> int | None:
        return self.proc.pid if self.proc is not None else None

    def _signal_group(self, sig: int) -> None:
        try:
            os.killpg(self.proc.pid, sig)
        except (ProcessLookupError, PermissionError):
            pass

    def stop(self, timeout_s: float = 10.0) -> int:
        """SIGTERM to ``xcell-vehicle`` (it stops its SITL and autopilot and exits 0), wait up
        to ``timeout_s``; then SIGTERM and, 2 s later, SIGKILL to whatever is left of its
        process group. Returns the exit code of ``xcell-vehicle`` (negative: killed by that
        signal). Idempotent; releases the instance number."""
        if self.proc is None:
            return 0
        if self.returncode is None:
            if self.proc.poll() is None:
                try:
                    self.proc.send_signal(signal.SIGTERM)
                    self.proc.wait(timeout_s)
                except subprocess.TimeoutExpired:
                    pass
            if self._group_alive():
                self._signal_group(signal.SIGTERM)
                deadline = time.monotonic() + 2.0
                while self._group_alive() and time.monotonic() < deadline:
                    time.sleep(0.05)
            self._signal_group(signal.SIGKILL)
            self.returncode = self.proc.wait()
            with _running_lock:
                _running.discard(self)
            release_instance(self.instance)
        return self.returncode

    def _group_alive(self) -> bool:
        try:
            os.killpg(self.proc.pid, 0)
        except (ProcessLookupError, PermissionError):
            return False
        return True

    def wait_exit(self, timeout_s: float) -> int | None:
        """Wait for the vehicle to exit by itself (``duration_s``); its exit code, None if still running."""
        if self.proc is None:
            return None
        try:
            rc = self.proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            return None
        self.stop()
        return rc

    # --- children (crash recovery) ----------------------------------------------------------------
    def child_pid(self, module: str) -> int | None:
        """Pid of the running child of ``xcell-vehicle`` whose command line names ``module``
        (``"autopilot.cli.autopilot"``, ``"sitl.cli.sitl"``), or None (Linux /proc)."""
        if self.proc is None:
            return None
        try:
            with open(f"/proc/{self.proc.pid}/task/{self.proc.pid}/children", encoding="ascii") as f:
                pids = [int(x) for x in f.read().split()]
        except OSError:
            return None
        for pid in pids:
            try:
                with open(f"/proc/{pid}/cmdline", "rb") as f:
                    argv = f.read().split(b"\0")
            except OSError:
                continue
            if module.encode() in argv:
                return pid
        return None

    def restart_events(self) -> list[str]:
        """The lines of ``LOG_DIR/autopilot-N-restarts.log`` (xcell-vehicle's crash report)."""
        return restart_events(self.cfg.log_dir, self.instance)

    # --- logs -------------------------------------------------------------------------------------
    def truth_path(self) -> str | None:
        """The newest truth log of this instance in ``log_dir`` (None before the SITL wrote one)."""
        return newest_truth_log(self.cfg.log_dir, self.instance)

    def tlog_paths(self) -> list[str]:
        """The autopilot's ``.tlog`` files (one per MAVLink link) of this vehicle in ``log_dir``."""
        return sorted(glob.glob(os.path.join(self.cfg.log_dir, f"sys{self.sysid}_*.tlog")))

    def stderr_tail(self, n_chars: int = 4000) -> str:
        """The end of the vehicle's stderr (both children write there)."""
        try:
            with open(self.stderr_path, "rb") as f:
                f.seek(0, os.SEEK_END)
                f.seek(max(0, f.tell() - n_chars))
                return f.read().decode("utf-8", "replace")
        except OSError:
            return ""

    def __enter__(self) -> VehicleProcess:
        if self.proc is None:
            self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop()

    def __repr__(self) -> str:
        return f"VehicleProcess(instance={self.instance}, pid={self.pid}, alive={self.alive()})"


@atexit.register
def _stop_all() -> None:
    with _running_lock:
        procs = list(_running)
        children = list(_children)
    for p in procs:
        p.stop(timeout_s=5.0)
    for c in children:
        stop_popen(c, term_s=3.0)
