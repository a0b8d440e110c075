"""A bounded queue that a callback thread fills and a ``select`` loop drains.

Zenoh delivers samples on its own threads; the MAVLink loops (the autopilot's link manager,
the ground station's transport) wait in one ``select`` over file descriptors. A
:class:`WakeQueue` joins the two: :meth:`put` (any thread) appends an item and writes one
byte to a non-blocking pipe, :meth:`fileno` is the pipe's read end for ``select``, and
:meth:`drain` (the loop's thread) empties the pipe, then returns the queued items in arrival
order. A full pipe only means a wake-up is already pending. Beyond ``max_items`` the oldest
items are dropped (``dropped`` counts them), so a stalled loop cannot grow memory without
bound. After :meth:`close` (idempotent) puts are ignored and the descriptors are closed under
a lock, so a late callback never writes to a reused descriptor.
"""

from __future__ import annotations

import collections
import os
import threading
from typing import Any


class WakeQueue:
    """See module docstring."""

    def __init__(self, max_items: int) -> None:
        self.max_items = int(max_items)
        self.dropped = 0
        self._items: collections.deque[Any] = collections.deque()
        self._lock = threading.Lock()
        self._open = True
        self._rfd, self._wfd = os.pipe()
        os.set_blocking(self._rfd, False)
        os.set_blocking(self._wfd, False)

    def fileno(self) -> int:
        return self._rfd

    def __len__(self) -> int:
        return len(self._items)

    def put(self, item: Any) -> None:
        """Queue ``item`` and wake the loop (any thread)."""
        if not self._open:
            return
        if len(self._items) >= self.max_items:
            try:
                self._items.popleft()
                self.dropped += 1
            except IndexError:
                pass
        self._items.append(item)
        self.wake()

    def wake(self) -> None:
        """Wake the loop without queueing anything (any thread)."""
        with self._lock:
            if not self._open:
                return
            try:
                os.write(self._wfd, b"\0")
            except OSError:  # full pipe: a wake-up is pending already
                pass

    def drain(self) -> list[Any]:
        """The queued items in arrival order (the loop's thread); [] once closed."""
        try:
            while os.read(self._rfd, 4096):
                pass
        except (BlockingIOError, InterruptedError):
            pass
        except OSError:
            return []
        items = self._items
        out: list[Any] = []
        while items:
            try:
                out.append(items.popleft())
            except IndexError:
                break
        return out

    def close(self) -> None:
        with self._lock:
            if not self._open:
                return
            self._open = False
            for fd in (self._rfd, self._wfd):
                try:
                    os.close(fd)
                except OSError:
                    pass
