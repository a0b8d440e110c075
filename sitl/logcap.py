"""Bounded log directories: a size and count cap on the run logs, oldest removed first, and a
low-disk-space warning (shared by ``xcell-sitl``, ``xcell-autopilot`` and ``xcell-vehicle``).

The logs are the files of :data:`LOG_PATTERNS` directly in the log directory: SITL truth logs
(``*.truth``) and MAVLink telemetry logs (``*.tlog``).
When their total exceeds ``max_mb`` megabytes (10^6 bytes) or their number exceeds
``max_files``, the oldest (by modification time) are deleted until both caps hold again. Files
the calling process is still writing (``keep``) are never deleted, so the newest run always
survives; if those alone exceed the cap a warning says so. Other files (stderr captures,
reports, anything a user put there) are neither counted nor touched. ``0`` disables a cap.

:func:`plan_removals` is the pure decision; :func:`prune_logs` and :class:`LogCap` (periodic,
for long runs) are the shell.
"""

from __future__ import annotations

import fnmatch
import os
import shutil
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path

LOG_PATTERNS = ("*.truth", "*.tlog")
DEFAULT_MAX_MB = 2000.0
DEFAULT_MAX_FILES = 500
#: warn when the log directory's file system has less than this free (MB)
LOW_DISK_MB = 500.0
CHECK_EVERY_S = 60.0


@dataclass(frozen=True)
class LogFile:
    path: str
    size_bytes: int
    mtime_s: float


def is_log_name(name: str) -> bool:
    return any(fnmatch.fnmatch(name, p) for p in LOG_PATTERNS)


def plan_removals(files: Iterable[LogFile], max_mb: float, max_files: int,
                  keep: Iterable[str] = ()) -> tuple[list[str], bool]:
    """Which files to delete (oldest first) so that the total size is at most ``max_mb`` MB and
    the count at most ``max_files`` (0: no cap), never one of ``keep``. Returns (paths, still
    over: True when the kept files alone break a cap)."""
    keep_set = {os.path.abspath(k) for k in keep}
    ordered = sorted(files, key=lambda f: (f.mtime_s, f.path))
    total = sum(f.size_bytes for f in ordered)
    count = len(ordered)
    limit = max_mb * 1e6 if max_mb > 0 else float("inf")
    nmax = max_files if max_files > 0 else float("inf")
    out = []
    for f in ordered:
        if total <= limit and count <= nmax:
            break
        if os.path.abspath(f.path) in keep_set:
            continue
        out.append(f.path)
        total -= f.size_bytes
        count -= 1
    return out, (total > limit or count > nmax)


def scan(log_dir: str | os.PathLike) -> list[LogFile]:
    """The log files directly in ``log_dir`` (missing directory: none)."""
    out = []
    try:
        entries = list(os.scandir(log_dir))
    except OSError:
        return out
    for e in entries:
        if not is_log_name(e.name):
            continue
        try:
            if not e.is_file(follow_symlinks=False):
                continue
            st = e.stat(follow_symlinks=False)
        except OSError:
            continue
        out.append(LogFile(e.path, st.st_size, st.st_mtime))
    return out


def prune_logs(log_dir: str | os.PathLike, max_mb: float, max_files: int, keep: Iterable[str] = (),
               warn: Callable[[str], None] | None = None) -> list[str]:
    """Apply the caps to ``log_dir`` (see module docstring); returns the deleted paths."""
    removals, over = plan_removals(scan(log_dir), max_mb, max_files, keep)
    removed = []
    for p in removals:
        try:
            os.unlink(p)
            removed.append(p)
        except FileNotFoundError:
            removed.append(p)  # another process of the same vehicle got there first
        except OSError as exc:
            if warn is not None:
                warn(f"log cap: cannot remove {p}: {exc}")
    if removed and warn is not None:
        warn(f"log cap ({max_mb:g} MB, {max_files} files): removed {len(removed)} oldest log(s) "
             f"from {log_dir}, e.g. {Path(removed[0]).name}")
    if over and warn is not None:
        warn(f"log cap: the logs still being written in {log_dir} alone exceed "
             f"{max_mb:g} MB / {max_files} files")
    return removed


def low_disk_warning(log_dir: str | os.PathLike, min_free_mb: float = LOW_DISK_MB) -> str | None:
    """A warning text when the file system of ``log_dir`` has less than ``min_free_mb`` free."""
    try:
        free_mb = shutil.disk_usage(log_dir).free / 1e6
    except OSError:
        return None
    if free_mb < min_free_mb:
        return (f"low disk space: {free_mb:.0f} MB free where the logs go ({log_dir}); "
                f"lower --log-max-mb or free some space")
    return None


class LogCap:
    """Periodic cap and disk check for a long-running process: :meth:`check` at start and then
    every :data:`CHECK_EVERY_S` seconds of whatever clock the caller passes (sim time)."""

    def __init__(self, log_dir: str | os.PathLike, max_mb: float = DEFAULT_MAX_MB,
                 max_files: int = DEFAULT_MAX_FILES, warn: Callable[[str], None] | None = None,
                 min_free_mb: float = LOW_DISK_MB) -> None:
        if not (max_mb >= 0 and max_files >= 0):
            raise ValueError("log caps must be >= 0 (0: no cap)")
        self.log_dir = os.fspath(log_dir)
        self.max_mb = float(max_mb)
        self.max_files = int(max_files)
        self.warn = warn
        self.min_free_mb = float(min_free_mb)
        self.keep: set[str] = set()
        self._last_s: float | None = None
        self._disk_warned = False
        self.removed: list[str] = []

    def check(self, now_s: float = 0.0, force: bool = False) -> None:
        last = self._last_s
        if not force and last is not None and 0.0 <= now_s - last < CHECK_EVERY_S:
            return
        self._last_s = now_s
        self.removed += prune_logs(self.log_dir, self.max_mb, self.max_files, self.keep, self.warn)
        text = low_disk_warning(self.log_dir, self.min_free_mb)
        if text is not None and not self._disk_warned and self.warn is not None:
            self.warn(text)
        self._disk_warned = text is not None  # warn again after the space came back and went


def add_cap_arguments(ap) -> None:
    """``--log-max-mb`` and ``--log-max-files`` on an argparse parser."""
    ap.add_argument("--log-max-mb", type=float, default=DEFAULT_MAX_MB, metavar="MB",
                    help=f"cap on the logs (*.truth, *.tlog) in --log-dir: the oldest are "
                         f"removed first (default {DEFAULT_MAX_MB:g}; 0 no cap)")
    ap.add_argument("--log-max-files", type=int, default=DEFAULT_MAX_FILES, metavar="N",
                    help=f"cap on the number of those logs (default {DEFAULT_MAX_FILES}; 0 no cap)")


def check_cap_arguments(ap, args) -> None:
    import math

    if not (math.isfinite(args.log_max_mb) and args.log_max_mb >= 0):
        ap.error("--log-max-mb must be a number of megabytes >= 0 (0: no cap)")
    if args.log_max_files < 0:
        ap.error("--log-max-files must be >= 0 (0: no cap)")
