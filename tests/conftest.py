"""Shared fixtures: ``xcell-sitl`` as a real subprocess, always stopped at teardown.

``start_sitl`` (per test) and ``start_module_sitl`` (per module) are factories::

    run = start_sitl("--seed", "3", speedup=0)      # starts xcell-sitl, waits until its ports are bound
    client = LockstepClient(run.instance)
    ...
    summary = run.stop()                      # 'stop' on the control port; the JSON summary
    header, records = load_truth(run.truth_path)

Each SITL gets a free instance number from 20..60 (both its HIL port 4560+N and its control
port 4660+N are checked free, and a SITL that still fails to bind is restarted on the next
number), so the tests never meet a developer's SITL on 0..9 nor each other. Logs go to a
temporary directory, the working directory is temporary too (nothing lands in the repo). At
teardown every SITL still running is asked to stop, then terminated, then killed.
"""

from __future__ import annotations

import itertools
import json
import shutil
import socket
import subprocess
import sys
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from tests.hil_client import control_command, control_status

INSTANCE_RANGE = range(20, 61)
_instances = itertools.cycle(INSTANCE_RANGE)
_instances_lock = threading.Lock()


def sitl_command() -> list[str]:
    """The ``xcell-sitl`` console script of this interpreter's environment."""
    exe = Path(sys.executable).with_name("xcell-sitl")
    if exe.exists():
        return [str(exe)]
    found = shutil.which("xcell-sitl")
    return [found] if found else [sys.executable, "-m", "sitl.cli.sitl"]


def _port_free(port: int) -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return False
    return True


def free_instance() -> int:
    """The next instance number in 20..60 whose HIL and control ports are both free."""
    with _instances_lock:
        for _ in range(len(INSTANCE_RANGE)):
            n = next(_instances)
            if _port_free(4560 + n) and _port_free(4660 + n):
                return n
    raise RuntimeError("no free SITL instance number in 20..60")


class SitlRun:
    """One ``xcell-sitl`` subprocess with its stdout/stderr collected by reader threads."""

    READY = "X-Cell SITL instance"

    def __init__(self, instance: int, args: list[str], log_dir: Path, cwd: Path) -> None:
        self.instance = instance
        self.hil_port = 4560 + instance
        self.control_port = 4660 + instance
        self.log_dir = log_dir
        self.argv = [*sitl_command(), "--instance", str(instance), "--log-dir", str(log_dir), *args]
        self.stdout_lines: list[str] = []
        self.stderr_lines: list[str] = []
        self._cond = threading.Condition()
        self.proc = subprocess.Popen(self.argv, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True, cwd=cwd, bufsize=1)
        self._threads = [threading.Thread(target=self._read, args=(self.proc.stdout, self.stdout_lines),
                                          daemon=True),
                         threading.Thread(target=self._read, args=(self.proc.stderr, self.stderr_lines),
                                          daemon=True)]
        for t in self._threads:
            t.start()
        self.summary: dict | None = None

    def _read(self, stream, sink: list[str]) -> None:
        for line in stream:
            with self._cond:
                sink.append(line.rstrip("\n"))
                self._cond.notify_all()
        with self._cond:
            self._cond.notify_all()

    # --- waiting ------------------------------------------------------------------------------
    def wait_stderr(self, text: str, timeout_s: float = 10.0, start: int = 0) -> str:
        """The first stderr line (from line index ``start``) containing ``text``."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while True:
                for line in self.stderr_lines[start:]:
                    if text in line:
                        return line
                left = deadline - time.monotonic()
                if left <= 0 or (self.proc.poll() is not None and not any(t.is_alive() for t in self._threads)):
                    raise TimeoutError(f"no stderr line with {text!r}; stderr so far:\n{self.stderr_text}")
                self._cond.wait(min(left, 0.1))

    def wait_ready(self, timeout_s: float = 30.0) -> bool:
        """True once the SITL has bound its ports; False if it exited before."""
        try:
            self.wait_stderr(self.READY, timeout_s)
            return True
        except TimeoutError:
            if self.proc.poll() is not None:
                return False
            raise

    @property
    def stderr_text(self) -> str:
        with self._cond:
            return "\n".join(self.stderr_lines)

    @property
    def stdout_text(self) -> str:
        with self._cond:
            return "\n".join(self.stdout_lines)

    # --- control socket -----------------------------------------------------------------------
    def command(self, text: str, timeout_s: float = 3.0) -> str:
        return control_command(self.instance, text, timeout_s)

    def status(self, timeout_s: float = 3.0) -> dict:
        return control_status(self.instance, timeout_s)

    def wait_exit(self, timeout_s: float = 15.0) -> int:
        rc = self.proc.wait(timeout_s)
        for t in self._threads:
            t.join(5.0)
        return rc

    def stop(self, timeout_s: float = 15.0) -> dict:
        """Send ``stop``, wait for the exit, return the JSON summary line of stdout."""
        if self.proc.poll() is None:
            self.command("stop")
        rc = self.wait_exit(timeout_s)
        assert rc == 0, f"xcell-sitl exited with {rc}:\n{self.stderr_text}"
        self.summary = json.loads(self.stdout_lines[-1])
        return self.summary

    @property
    def truth_path(self) -> str:
        if self.summary is not None and self.summary.get("truth_log"):
            return self.summary["truth_log"]
        logs = sorted(self.log_dir.glob(f"sitl-{self.instance}-*.truth"))
        assert len(logs) == 1, logs
        return str(logs[0])

    def kill(self) -> None:
        """Stop the process whatever state it is in (stop command, SIGTERM, SIGKILL)."""
        p = self.proc
        if p.poll() is None:
            try:
                self.command("stop", timeout_s=1.0)
                p.wait(3.0)
            except (TimeoutError, OSError, subprocess.TimeoutExpired):
                pass
        if p.poll() is None:
            p.terminate()
            try:
                p.wait(3.0)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(5.0)
        for t in self._threads:
            t.join(2.0)
        for s in (p.stdout, p.stderr):
            if s is not None:
                s.close()


def _factory(tmp_dir: Path):
    runs: list[SitlRun] = []
    counter = itertools.count()

    def start(*args: str, speedup: float = 0.0, seed: int = 0, log_dir: Path | None = None,
              attempts: int = 5) -> SitlRun:
        """Start ``xcell-sitl --speedup S --seed K ARGS...`` on a free instance; wait until ready."""
        k = next(counter)
        logs = Path(log_dir) if log_dir is not None else tmp_dir / f"sitl-logs-{k}"
        logs.mkdir(parents=True, exist_ok=True)
        for _ in range(attempts):
            run = SitlRun(free_instance(), ["--speedup", f"{speedup:g}", "--seed", str(seed), *args],
                          logs, tmp_dir)
            runs.append(run)
            if run.wait_ready():
                return run
            run.kill()
            if "cannot bind" not in run.stderr_text:
                raise RuntimeError(f"xcell-sitl did not start ({run.proc.returncode}):\n{run.stderr_text}")
        raise RuntimeError("xcell-sitl could not bind a free instance")

    def cleanup() -> None:
        for run in runs:
            run.kill()
        alive = [r.proc.pid for r in runs if r.proc.poll() is None]
        assert not alive, f"SITL processes left running: {alive}"

    return start, cleanup


@pytest.fixture
def start_sitl(tmp_path):
    """Factory of ``xcell-sitl`` subprocesses that live for one test (see module docstring)."""
    start, cleanup = _factory(tmp_path)
    yield start
    cleanup()


@pytest.fixture(scope="module")
def start_module_sitl(tmp_path_factory):
    """Like ``start_sitl``, for module-scoped fixtures (the processes live until the module ends)."""
    start, cleanup = _factory(tmp_path_factory.mktemp("sitl"))
    yield start
    cleanup()



@pytest.fixture(scope="session")
def run_sitl_cli_many():
    """Run ``xcell-sitl --instance N ARGS...`` to completion for several argument lists at
    once (each on a free instance; ARGS may override it); returns name -> CompletedProcess
    (returncode None if it had to be killed after ``timeout_s``)."""

    def run(cases: dict[str, list[str]], cwd: Path, timeout_s: float = 30.0,
            parallel: int = 4) -> dict[str, subprocess.CompletedProcess]:
        def one(args: list[str]) -> subprocess.CompletedProcess:
            argv = [*sitl_command(), "--instance", str(free_instance()), *args]
            try:
                return subprocess.run(argv, stdin=subprocess.DEVNULL, capture_output=True, text=True,
                                      timeout=timeout_s, cwd=cwd)
            except subprocess.TimeoutExpired as exc:  # subprocess.run has killed it
                return subprocess.CompletedProcess(argv, None, exc.stdout or "", exc.stderr or "")

        with ThreadPoolExecutor(parallel) as pool:
            futures = {name: pool.submit(one, args) for name, args in cases.items()}
            return {name: f.result() for name, f in futures.items()}

    return run
