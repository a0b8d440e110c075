"""Fork server for the kill -9 storage test (tests/test_storage_kill9.py): the real
``xcell-autopilot`` main, started many times without paying Python's imports every time.

    python -m tests.autopilot_zygote          # then, one command per line on stdin:
    spawn STDERR_PATH ARG ...                 # -> "PID"   (fork; the child runs
                                              #    autopilot.cli.autopilot.main([ARG ...]))
    wait PID                                  # -> "STATUS" (os.waitpid status of that child)
    quit

The server imports the autopilot's modules once (about 1.3 s of CPU) and forks one child per
``spawn``; the child is an ordinary autopilot process from ``main()`` on: it builds its
controller, loads its parameters, missions and signing key from the state directory and
serves MAVLink exactly as ``xcell-autopilot`` does. The child gets its own session (so a test
can look for orphans in its process group), its stdout/stderr go to STDERR_PATH, and it gets
SIGKILL if this server dies (PR_SET_PDEATHSIG). The server has no threads when it forks.
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys
import traceback

import autopilot.cli.autopilot as cli  # the heavy imports happen here, once
import autopilot.process  # noqa: F401
import autopilot.vehicle_services  # noqa: F401

_PR_SET_PDEATHSIG = 1


def _child(stderr_path: str, args: list[str]) -> None:
    try:
        os.setsid()
        try:
            ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
        except (OSError, AttributeError):
            pass
        fd = os.open(stderr_path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
        null = os.open(os.devnull, os.O_RDONLY)
        os.dup2(null, 0)
        os.dup2(fd, 1)
        os.dup2(fd, 2)
        os.close(fd)
        os.close(null)
        sys.stdin = open(0, closefd=False)  # noqa: SIM115
        sys.stdout = open(1, "w", buffering=1, closefd=False)  # noqa: SIM115
        sys.stderr = open(2, "w", buffering=1, closefd=False)  # noqa: SIM115
        signal.signal(signal.SIGINT, signal.SIG_DFL)
        signal.signal(signal.SIGTERM, signal.SIG_DFL)
        rc = cli.main(args)
    except SystemExit as exc:
        rc = exc.code if isinstance(exc.code, int) else 1
    except BaseException:
        traceback.print_exc()
        rc = 1
    try:
        sys.stdout.flush()
        sys.stderr.flush()
    finally:
        os._exit(int(rc or 0))


def main() -> int:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the test stops us with "quit" or EOF
    out = sys.stdout
    for line in sys.stdin:
        words = line.split()
        if not words:
            continue
        cmd = words[0]
        if cmd == "spawn" and len(words) >= 2:
            out.flush()
            pid = os.fork()
            if pid == 0:
                _child(words[1], words[2:])
            print(pid, file=out, flush=True)
        elif cmd == "wait" and len(words) == 2:
            try:
                _pid, status = os.waitpid(int(words[1]), 0)
            except ChildProcessError:
                status = -1
            print(status, file=out, flush=True)
        elif cmd == "quit":
            break
        else:
            print(f"error {line.strip()!r}", file=out, flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
