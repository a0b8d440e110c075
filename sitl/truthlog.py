"""Truth log: a compact binary record of what the SITL simulated, one record per physics step.

File format (version 1)
-----------------------
All integers and floats little-endian.

====================  ======================================================================
bytes                 content
====================  ======================================================================
0..7                  magic ``b"XCTRUTH\\x00"``
8..11                 uint32 ``H``: length of the JSON header in bytes (including padding)
12..12+H-1            UTF-8 JSON object (the header), padded with spaces so that the records
                      start at a multiple of 8 bytes
12+H..                records: ``n_columns`` float64 each, in header column order, no gaps
====================  ======================================================================

The number of records is not stored: it is ``(file size - data_offset) // record_size``. A file
cut short by a crash therefore loads every complete record; a partial last record is ignored
(:func:`load_truth` reports its size as ``trailing_bytes``).

Header keys: ``format`` ("xcell-truth"), ``version`` (1), ``columns`` (list of
``{"name", "unit", "description"}``), ``n_columns``, ``record_size`` (bytes), ``data_offset``
(bytes), ``dtype`` ("<f8"), ``decimation`` (a record every k-th physics step), ``dt_s`` (physics
step, if given), ``instance``, ``seed``, ``scenario`` (the scenario file's text), ``scenario_path``,
``start_wall_time_unix_s`` and ``start_wall_time_iso`` (UTC), ``model_profile`` (free JSON: the
model parameter set's name and values), ``fault_bits`` (legend of the faults bitmask, see
:func:`sitl.scenario.fault_bit_legend`) and ``metadata`` (free JSON from the caller).

Columns, in order: ``t_s``; the 29 states (``sitl.model.state.STATE_NAMES``); body forces
``X_N Y_N Z_N`` and moments ``L_Nm M_Nm N_Nm`` about the c.g.; the 5 applied model inputs
(``sitl.model.state.INPUT_NAMES``) after actuator faults; wind ``wind_n/e/d_m_s`` (NED, the air
velocity); ``faults_mask`` (bitmask of active faults as a float64, exact up to 2**53); then the
caller's extra diagnostic columns. :func:`standard_columns` lists them with units.

Writing is buffered: records go into an in-memory ``array('d')``; every ``chunk_records`` records
the chunk is written to the OS with one unbuffered ``write`` (so a killed process loses at most one
chunk). :meth:`TruthLogWriter.close` (also on ``with`` exit, on garbage collection and at
interpreter exit) writes what is buffered.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import struct
import sys
import weakref
from array import array
from collections.abc import Iterable, Mapping, Sequence
from typing import Any, NamedTuple

import numpy as np

from sitl.model.state import INPUT_NAMES, N_STATES, SERVO_CHANNELS, STATE_NAMES
from sitl.scenario import fault_bit_legend

MAGIC = b"XCTRUTH\x00"
FORMAT_NAME = "xcell-truth"
FORMAT_VERSION = 1
_PREFIX = struct.Struct("<8sI")


class Column(NamedTuple):
    """One float64 column of the truth log."""

    name: str
    unit: str
    description: str = ""


def _state_columns() -> tuple[Column, ...]:
    base = {
        "u": ("m/s", "body x velocity of the c.g."), "v": ("m/s", "body y velocity"),
        "w": ("m/s", "body z velocity"), "phi": ("rad", "roll (3-2-1 Euler)"),
        "theta": ("rad", "pitch"), "psi": ("rad", "yaw"), "p": ("rad/s", "body roll rate"),
        "q": ("rad/s", "body pitch rate"), "r": ("rad/s", "body yaw rate"),
        "x_n": ("m", "north position of the c.g."), "y_e": ("m", "east position"),
        "z_d": ("m", "down position"), "a1": ("rad", "longitudinal flapping, >0 aft"),
        "b1": ("rad", "lateral flapping, >0 to starboard"),
        "omega": ("rad/s", "main-rotor speed"), "omega_i": ("rad", "governor integrator"),
        "r_i": ("rad", "yaw-gyro integrator"),
    }
    servo = {"z": ("rad", "servo lead-lag state"), "pos": ("rad", "servo position"),
             "rate": ("rad/s", "servo rate")}
    for ch in SERVO_CHANNELS:
        for k, (unit, desc) in servo.items():
            base[f"{ch}_{k}"] = (unit, f"{ch} {desc}")
    assert tuple(base) == STATE_NAMES and len(base) == N_STATES
    return tuple(Column(n, u, d) for n, (u, d) in base.items())


_INPUT_UNITS = {"delta_lon": "rad", "delta_lat": "rad", "delta_col": "rad", "delta_r": "rad",
                "delta_t": "1"}

#: the columns every truth log has, in order
STANDARD_COLUMNS: tuple[Column, ...] = (
    (Column("t_s", "s", "simulated time"),)
    + _state_columns()
    + (
        Column("X_N", "N", "body x force at the c.g."), Column("Y_N", "N", "body y force"),
        Column("Z_N", "N", "body z force"), Column("L_Nm", "N*m", "body roll moment"),
        Column("M_Nm", "N*m", "body pitch moment"), Column("N_Nm", "N*m", "body yaw moment"),
    )
    + tuple(Column(n, _INPUT_UNITS.get(n, ""), "applied model input (after actuator faults)")
            for n in INPUT_NAMES)
    + (
        Column("wind_n_m_s", "m/s", "wind (air velocity) north"),
        Column("wind_e_m_s", "m/s", "wind east"), Column("wind_d_m_s", "m/s", "wind down"),
        Column("faults_mask", "bitmask", "active faults, see header fault_bits"),
    )
)
N_STANDARD = len(STANDARD_COLUMNS)
_N_FM = 6
_N_INPUTS = len(INPUT_NAMES)


def standard_columns() -> tuple[Column, ...]:
    """The fixed columns (name, unit, description) at the start of every record."""
    return STANDARD_COLUMNS


def _as_column(c: Column | tuple | str) -> Column:
    if isinstance(c, Column):
        return c
    if isinstance(c, str):
        return Column(c, "")
    return Column(*c)


def _close_file(fd_holder: list, buf: array, swap: bool) -> None:
    """Write what is buffered and close (shared by close(), GC and interpreter exit)."""
    f = fd_holder[0]
    if f is None:
        return
    fd_holder[0] = None
    try:
        if buf:
            if swap:
                buf.byteswap()
            f.write(buf.tobytes())
            del buf[:]
    finally:
        f.close()


class TruthLogWriter:
    """Writes a truth log; see the module docstring for the format.

    ``extra_columns``: extra diagnostic columns after the standard ones, as names,
    ``(name, unit)``/``(name, unit, description)`` tuples or :class:`Column`.
    ``decimation``: keep every k-th call of :meth:`write` (the first call is always kept).
    ``chunk_records``: records buffered in memory before one write to the OS.
    """

    def __init__(
        self,
        path: str | os.PathLike,
        *,
        extra_columns: Iterable[Column | tuple | str] = (),
        instance: int = 0,
        seed: int | None = None,
        scenario_text: str = "",
        scenario_path: str | None = None,
        model_profile: Mapping[str, Any] | str | None = None,
        dt_s: float | None = None,
        decimation: int = 1,
        chunk_records: int = 512,
        start_wall_time_unix_s: float | None = None,
        metadata: Mapping[str, Any] | None = None,
    ) -> None:
        if decimation < 1 or chunk_records < 1:
            raise ValueError("decimation and chunk_records must be >= 1")
        extra = tuple(_as_column(c) for c in extra_columns)
        columns = STANDARD_COLUMNS + extra
        names = [c.name for c in columns]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise ValueError(f"duplicate column names: {dup}")
        if start_wall_time_unix_s is None:
            start_wall_time_unix_s = _dt.datetime.now(_dt.UTC).timestamp()
        header: dict[str, Any] = {
            "format": FORMAT_NAME,
            "version": FORMAT_VERSION,
            "columns": [c._asdict() for c in columns],
            "n_columns": len(columns),
            "record_size": 8 * len(columns),
            "dtype": "<f8",
            "decimation": decimation,
            "dt_s": dt_s,
            "instance": instance,
            "seed": seed,
            "scenario": scenario_text,
            "scenario_path": scenario_path,
            "start_wall_time_unix_s": start_wall_time_unix_s,
            "start_wall_time_iso": _dt.datetime.fromtimestamp(
                start_wall_time_unix_s, _dt.UTC).isoformat(),
            "model_profile": model_profile,
            "fault_bits": fault_bit_legend(),
            "metadata": dict(metadata or {}),
        }
        # data_offset depends on the header length, which contains data_offset: iterate
        header["data_offset"] = 0
        while True:
            text = json.dumps(header, sort_keys=False, allow_nan=True).encode()
            hlen = -(-(len(text) + _PREFIX.size) // 8) * 8 - _PREFIX.size
            if header["data_offset"] == _PREFIX.size + hlen:
                break
            header["data_offset"] = _PREFIX.size + hlen
        self.header = header
        self.columns = columns
        self.path = os.fspath(path)
        self.n_columns = len(columns)
        self._n_extra = len(extra)
        self._decimation = decimation
        self._chunk_len = chunk_records * self.n_columns
        self._calls = 0
        self.records_written = 0
        self._buf = array("d")
        self._swap = sys.byteorder != "little"
        f = open(self.path, "wb", buffering=0)  # noqa: SIM115 - closed by close()/finalizer
        f.write(_PREFIX.pack(MAGIC, hlen) + text + b" " * (hlen - len(text)))
        self._file = [f]
        self._finalizer = weakref.finalize(self, _close_file, self._file, self._buf, self._swap)

    # -- hot path ------------------------------------------------------------------------------

    def write(
        self,
        t_s: float,
        state: Sequence[float],
        forces_moments_body: Sequence[float],
        applied_inputs: Sequence[float],
        wind_ned_m_s: Sequence[float],
        faults_mask: int = 0,
        extras: Sequence[float] = (),
    ) -> bool:
        """Log one physics step (kept if it falls on the decimation). ``state``: 29 values
        (a list, tuple, array('d') or 1-D float64 numpy array); ``forces_moments_body``:
        X Y Z (N), L M N (N*m); ``applied_inputs``: the 5 model inputs; ``wind_ned_m_s``: 3;
        ``extras``: one value per extra column. Returns True if a record was buffered."""
        calls = self._calls
        self._calls = calls + 1
        if calls % self._decimation:
            return False
        buf = self._buf
        n0 = len(buf)
        buf.append(t_s)
        buf.extend(state)
        buf.extend(forces_moments_body)
        buf.extend(applied_inputs)
        buf.extend(wind_ned_m_s)
        buf.append(faults_mask)
        buf.extend(extras)
        if len(buf) - n0 != self.n_columns:
            del buf[n0:]
            self._calls = calls
            raise ValueError(self._shape_error(state, forces_moments_body, applied_inputs,
                                               wind_ned_m_s, extras))
        self.records_written += 1
        if len(buf) >= self._chunk_len:
            self.flush()
        return True

    def due(self) -> bool:
        """True when the next :meth:`write` call keeps its record (falls on the decimation):
        a caller may build the record only then and call :meth:`skip` otherwise."""
        return not self._calls % self._decimation

    def skip(self) -> None:
        """Count one :meth:`write` call whose record is not kept, without building it (only
        while :meth:`due` is False; ValueError otherwise, as that record would be lost)."""
        if not self._calls % self._decimation:
            raise ValueError("skip() of a record the decimation keeps")
        self._calls += 1

    def _shape_error(self, state, fm, inputs, wind, extras) -> str:
        got = (len(state), len(fm), len(inputs), len(wind), len(extras))
        want = (N_STATES, _N_FM, _N_INPUTS, 3, self._n_extra)
        return (f"truth record shape (state, forces/moments, inputs, wind, extras) = {got}, "
                f"expected {want}")

    # -- buffering -------------------------------------------------------------------------------

    def flush(self) -> None:
        """Write the buffered records to the OS now."""
        f = self._file[0]
        if f is None:
            raise ValueError("truth log is closed")
        buf = self._buf
        if buf:
            if self._swap:
                buf.byteswap()
            f.write(buf.tobytes())
            del buf[:]

    def close(self) -> None:
        """Write what is buffered and close the file (idempotent)."""
        self._finalizer()

    @property
    def closed(self) -> bool:
        return self._file[0] is None

    def __enter__(self) -> TruthLogWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def read_truth_header(path: str | os.PathLike) -> dict[str, Any]:
    """The JSON header of a truth log (raises ValueError if it is not one)."""
    with open(path, "rb") as f:
        prefix = f.read(_PREFIX.size)
        if len(prefix) < _PREFIX.size:
            raise ValueError(f"{os.fspath(path)}: too short for a truth log")
        magic, hlen = _PREFIX.unpack(prefix)
        if magic != MAGIC:
            raise ValueError(f"{os.fspath(path)}: not a truth log (magic {magic!r})")
        text = f.read(hlen)
    if len(text) < hlen:
        raise ValueError(f"{os.fspath(path)}: header cut short")
    header = json.loads(text)
    if header.get("format") != FORMAT_NAME or header.get("version") != FORMAT_VERSION:
        raise ValueError(f"{os.fspath(path)}: unsupported truth log "
                         f"{header.get('format')} v{header.get('version')}")
    return header


def truth_dtype(header: Mapping[str, Any]) -> np.dtype:
    """Structured numpy dtype of one record (one little-endian float64 field per column)."""
    return np.dtype([(c["name"], "<f8") for c in header["columns"]])


def load_truth(path: str | os.PathLike) -> tuple[dict[str, Any], np.ndarray]:
    """Load a truth log: ``(header, records)``. ``records`` is a structured numpy array, one
    element per complete record, a field per column (``records["omega"]``). The header gets
    two keys from the loader: ``n_records`` and ``trailing_bytes`` (a partial last record)."""
    header = read_truth_header(path)
    size = os.path.getsize(path)
    rec = header["record_size"]
    n = max(0, (size - header["data_offset"]) // rec)
    data = np.fromfile(path, dtype=truth_dtype(header), count=n, offset=header["data_offset"])
    header["n_records"] = int(n)
    header["trailing_bytes"] = int(size - header["data_offset"] - n * rec)
    return header, data


def column_units(header: Mapping[str, Any]) -> dict[str, str]:
    """Column name -> unit."""
    return {c["name"]: c["unit"] for c in header["columns"]}


def as_matrix(records: np.ndarray) -> np.ndarray:
    """The records as a plain (n_records, n_columns) float64 array (a view, no copy)."""
    return records.view("<f8").reshape(len(records), len(records.dtype.names))


__all__ = [
    "FORMAT_VERSION", "MAGIC", "N_STANDARD", "STANDARD_COLUMNS", "Column", "TruthLogWriter",
    "as_matrix", "column_units", "load_truth", "read_truth_header", "standard_columns",
    "truth_dtype",
]
