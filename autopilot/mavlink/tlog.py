"""Telemetry logs (``.tlog``) in pymavlink's format: each record is an 8-byte big-endian
timestamp in microseconds followed by one raw MAVLink frame, exactly as MAVProxy writes them,
so ``mavlogdump.py``, ``mavutil.mavlink_connection(path)`` and MAVExplorer read them.

The timestamp is **sim time** (ARCHITECTURE §3: logs are stamped with sim time), so a
``mavlogdump`` of a run shows dates near 1970-01-01 plus the sim seconds since boot.
Only complete frames are written (received garbage is not logged).

The file is opened in append mode: a second run into the same directory adds its records
after the first run's (pymavlink reads concatenated tlogs; the timestamps restart).
The log directory is bounded like the truth logs' (``sitl.logcap``: ``--log-max-mb``,
``--log-max-files``, oldest first): ``xcell-autopilot`` applies the cap before it opens its
tlogs and every minute of sim time after (:attr:`LinkManager.log_cap`; open tlogs are kept).
"""

from __future__ import annotations

import struct
from pathlib import Path

_STAMP = struct.Struct(">Q")


class TlogWriter:
    """Appends (sim time, frame) records to one ``.tlog`` file; buffered, flushed by the
    caller (:meth:`flush`) and on :meth:`close`."""

    def __init__(self, path: str | Path, buffer_bytes: int = 65536) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f = open(self.path, "ab", buffering=buffer_bytes)  # noqa: SIM115 - long-lived
        self.records = 0

    def write(self, t_sim_s: float, frame: bytes | bytearray) -> None:
        """One record: ``t_sim_s`` (sim seconds, clamped at 0) and the raw frame bytes."""
        if self._f is None:
            return
        usec = int(t_sim_s * 1e6) if t_sim_s > 0.0 else 0
        self._f.write(_STAMP.pack(usec & 0xFFFFFFFFFFFFFFFF))
        self._f.write(frame)
        self.records += 1

    def flush(self) -> None:
        if self._f is not None:
            self._f.flush()

    def close(self) -> None:
        if self._f is not None:
            try:
                self._f.close()
            finally:
                self._f = None

    @property
    def closed(self) -> bool:
        return self._f is None
