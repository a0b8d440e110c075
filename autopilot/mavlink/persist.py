"""Atomic JSON persistence for the autopilot's per-instance state files (the imperative shell).

``atomic_write_json`` writes ``path`` so that a reader (or a crash at any instant) sees either
the old complete file or the new complete file, never a mixture: the JSON goes to a temporary
file in the same directory, is flushed and fsync'ed, then renamed over ``path`` (``os.replace``
is atomic on POSIX and Windows), and finally the directory is fsync'ed so the rename itself is
durable.

``read_json_or_quarantine`` loads such a file.  A missing file is not an error (first start).
A file that cannot be read or parsed (truncated by a disk-full event, edited by hand, bit rot)
must never stop the vehicle from booting: it is renamed aside to ``<name>.corrupt-N`` (kept for
inspection, never overwritten), a warning is logged, and the caller falls back to defaults.
It also removes the temporary files (``.<name>.*.tmp``) that writes of ``path`` interrupted by
a crash or a SIGKILL left behind: such a write never reached its rename, so ``path`` still
holds the previous complete file and the temporary file is garbage. (Only one process writes
an instance's files, and it reads them at its start, before it writes any.)

What a crash can do, and what it cannot: a process killed at any instant (SIGKILL, a crash)
leaves the old or the new file, because the rename is atomic and the kernel keeps what was
written; a power loss or kernel crash also leaves the old or the new file because the data is
fsync'ed before the rename and the directory after it. A write that the caller reported done
(the function returned) is durable in both cases. ``tests/test_storage_kill9.py`` kills the
autopilot at random moments during parameter sets, mission uploads and signing setup.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

log = logging.getLogger(__name__)


def atomic_write_text(path: str | os.PathLike[str], text: str) -> None:
    """Write ``text`` to ``path`` atomically (temp file + fsync + rename + dir fsync).

    Parent directories are created.
    """
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp_name = tempfile.mkstemp(prefix="." + target.name + ".", suffix=".tmp",
                                    dir=str(target.parent))
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp_name, target)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp_name)
        raise
    _fsync_dir(target.parent)


def atomic_write_json(path: str | os.PathLike[str], data: Any) -> None:
    """Write ``data`` as JSON to ``path`` atomically (see :func:`atomic_write_text`).

    NaN/inf are rejected (strict JSON); callers encode them (as null).
    """
    atomic_write_text(path, json.dumps(data, indent=1, allow_nan=False) + "\n")


def _fsync_dir(directory: Path) -> None:
    try:
        dfd = os.open(str(directory), os.O_RDONLY)
    except OSError:  # e.g. Windows: directories cannot be opened; rename is durable enough
        return
    try:
        os.fsync(dfd)
    except OSError:
        pass
    finally:
        os.close(dfd)


def quarantine(path: str | os.PathLike[str]) -> Path | None:
    """Rename ``path`` to the first free ``<path>.corrupt-N``; returns the new path (or None)."""
    src = Path(path)
    n = 1
    while True:
        dst = src.with_name(f"{src.name}.corrupt-{n}")
        if not dst.exists():
            break
        n += 1
    try:
        os.replace(src, dst)
    except OSError as exc:
        log.warning("could not move corrupt file %s aside: %s", src, exc)
        return None
    return dst


def stale_temps(path: str | os.PathLike[str]) -> list[Path]:
    """The temporary files of interrupted :func:`atomic_write_text` calls on ``path``."""
    target = Path(path)
    try:
        names = os.listdir(target.parent)
    except OSError:
        return []
    prefix = "." + target.name + "."
    return [target.parent / n for n in names if n.startswith(prefix) and n.endswith(".tmp")]


def remove_stale_temps(path: str | os.PathLike[str]) -> int:
    """Delete the :func:`stale_temps` of ``path``; returns how many were removed (logged)."""
    removed = 0
    for tmp in stale_temps(path):
        try:
            tmp.unlink()
            removed += 1
        except OSError as exc:
            log.warning("cannot remove the interrupted write %s: %s", tmp, exc)
    if removed:
        log.info("%s: removed %d temporary file(s) of an interrupted write", path, removed)
    return removed


@dataclass
class ReadResult:
    """Outcome of :func:`read_json_or_quarantine`: ``status`` is "ok", "missing" or "corrupt"."""

    status: str
    data: Any = None
    moved_to: Path | None = None
    reason: str = ""


def read_json_or_quarantine(path: str | os.PathLike[str], what: str) -> ReadResult:
    """Parse ``path`` as JSON.  Missing -> status "missing"; unreadable or not JSON -> the file
    is moved aside, a warning logged, status "corrupt".  ``what`` names the content in the log
    ("parameter file", "mission file" ...)."""
    src = Path(path)
    remove_stale_temps(src)
    if not src.exists():
        return ReadResult("missing")
    try:
        with open(src, encoding="utf-8") as fh:
            return ReadResult("ok", json.load(fh))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        return report_corrupt(src, what, str(exc))


def report_corrupt(path: str | os.PathLike[str], what: str, reason: str) -> ReadResult:
    """Move a corrupt file aside, log why, and return the "corrupt" :class:`ReadResult`."""
    moved = quarantine(path)
    log.warning("%s %s is corrupt (%s); using defaults, corrupt file kept as %s",
                what, path, reason, moved)
    return ReadResult("corrupt", None, moved, reason)
