"""Helper child processes with their output drained by threads (a bare SITL, an autopilot, a
benchmark's programs): never blocked on a full pipe, never left behind.

    c = DrainedChild([*console_script("xcell-sitl", "sitl.cli.sitl"), "--instance", "21"], cwd=tmp)
    c.wait_stderr("X-Cell SITL instance", timeout_s=30)     # the line, or None
    ...
    c.kill()                                               # SIGTERM, then SIGKILL; pipes closed

The process is started with :func:`autopilot.harness.launch.start_child` (SIGTERM when the
starting thread dies, stopped at interpreter exit).
"""

from __future__ import annotations

import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import IO

from autopilot.harness.launch import start_child, stop_popen


def console_script(name: str, module: str) -> list[str]:
    """``name`` from this interpreter's environment, else on PATH, else ``python -m module``."""
    exe = Path(sys.executable).with_name(name)
    if exe.exists():
        return [str(exe)]
    found = shutil.which(name)
    return [found] if found else [sys.executable, "-m", module]


class DrainedChild:
    """One subprocess whose stdout and stderr lines are collected into :attr:`stdout` and
    :attr:`stderr` (and stderr copied to ``stderr_path`` if given)."""

    def __init__(self, argv: list[str], cwd: str | Path | None = None, stderr_path: str | Path | None = None,
                 env: dict | None = None) -> None:
        self.argv = list(argv)
        self.stdout: list[str] = []
        self.stderr: list[str] = []
        self.paused = False
        self._cond = threading.Condition()
        copy: IO[str] | None = open(stderr_path, "w") if stderr_path else None  # noqa: SIM115 - drain closes it
        self.proc = start_child(self.argv, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True, cwd=cwd, bufsize=1, env=env)
        self._threads = [threading.Thread(target=self._drain, args=(self.proc.stdout, self.stdout, None),
                                          daemon=True),
                         threading.Thread(target=self._drain, args=(self.proc.stderr, self.stderr, copy),
                                          daemon=True)]
        for t in self._threads:
            t.start()

    @property
    def pid(self) -> int:
        return self.proc.pid

    def _drain(self, stream, sink: list[str], copy: IO[str] | None) -> None:
        try:
            for line in stream:
                with self._cond:
                    sink.append(line.rstrip("\n"))
                    self._cond.notify_all()
                if copy is not None:
                    copy.write(line)
                    copy.flush()
        except (OSError, ValueError):  # the pipe closed under us (kill)
            pass
        finally:
            if copy is not None:
                copy.close()
            with self._cond:
                self._cond.notify_all()

    def _ended(self) -> bool:
        return self.proc.poll() is not None and not any(t.is_alive() for t in self._threads)

    def wait_stderr(self, text: str, timeout_s: float, start: int = 0) -> str | None:
        """The first stderr line (from line index ``start``) containing ``text``; None when the
        process ended or ``timeout_s`` wall seconds passed without one."""
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while True:
                for line in self.stderr[start:]:
                    if text in line:
                        return line
                left = deadline - time.monotonic()
                if left <= 0 or self._ended():
                    return None
                self._cond.wait(min(left, 0.1))

    @property
    def stderr_text(self) -> str:
        with self._cond:
            return "\n".join(self.stderr)

    @property
    def stdout_text(self) -> str:
        with self._cond:
            return "\n".join(self.stdout)

    def stderr_tail(self, n: int = 15) -> str:
        with self._cond:
            return "\n".join(self.stderr[-n:])

    def pause(self) -> None:
        """SIGSTOP (a benchmark holding a program at a start line)."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGSTOP)
            self.paused = True

    def resume(self) -> None:
        if self.paused and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGCONT)
        self.paused = False

    def wait_exit(self, timeout_s: float) -> int | None:
        """Its exit code once it has ended (output drained); None after ``timeout_s``."""
        try:
            rc = self.proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            return None
        for t in self._threads:
            t.join(5.0)
        stop_popen(self.proc)  # forget it (already exited)
        return rc

    def kill(self, grace_s: float = 0.0, term_s: float = 5.0) -> int:
        """Wait ``grace_s`` for it to end by itself, then SIGTERM (resuming it if paused), then
        SIGKILL; the output threads joined and the pipes closed. Idempotent."""
        if self.proc.poll() is None:
            self.resume()
        rc = stop_popen(self.proc, grace_s=grace_s, term_s=term_s)
        for t in self._threads:
            t.join(2.0)
        for s in (self.proc.stdout, self.proc.stderr):
            if s is not None and not s.closed:
                try:
                    s.close()
                except OSError:
                    pass
        return rc
