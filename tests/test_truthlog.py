"""Truth log: round trip, header, crash-cut files, bit identity and column lookup."""

from __future__ import annotations

import json
import math
import os
import random
import struct
import subprocess
import sys

import numpy as np
import pytest

from sitl.model.state import INPUT_NAMES, N_STATES, OMEGA, STATE_NAMES
from sitl.scenario import fault_bit_legend
from sitl.truthlog import (
    MAGIC,
    N_STANDARD,
    STANDARD_COLUMNS,
    TruthLogWriter,
    as_matrix,
    column_units,
    load_truth,
    read_truth_header,
)

EXTRA = (("lat_deg", "deg", "geodetic latitude"), ("governor_cmd", "1"))


def _record(rng: random.Random, k: int):
    state = [rng.uniform(-10, 10) for _ in range(N_STATES)]
    fm = [rng.uniform(-100, 100) for _ in range(6)]
    inputs = [rng.uniform(-0.2, 0.2) for _ in range(5)]
    wind = (rng.gauss(0, 2), rng.gauss(0, 2), rng.gauss(0, 1))
    return k * 0.0025, state, fm, inputs, wind, rng.randrange(0, 2**26), (
        rng.uniform(-90, 90), rng.random())


def _write(path, records, **kw):
    with TruthLogWriter(path, extra_columns=EXTRA, **kw) as w:
        for r in records:
            w.write(*r)
    return w


def test_round_trip_preserves_every_value_bit_for_bit(tmp_path):
    rng = random.Random(1)
    records = [_record(rng, k) for k in range(1000)]
    # awkward floats: subnormal, negative zero, huge, NaN, inf
    t, st, fm, u, wind, mask, ex = records[3]
    st = list(st)
    st[:6] = [5e-324, -0.0, 1.7976931348623157e308, math.nan, -math.inf, 1 / 3]
    records[3] = (t, st, fm, u, wind, mask, ex)
    path = tmp_path / "run.xtruth"
    _write(path, records, chunk_records=37)
    header, data = load_truth(path)
    assert header["n_records"] == 1000 and header["trailing_bytes"] == 0
    m = as_matrix(data)
    for k, (t, st, fm, u, wind, mask, ex) in enumerate(records):
        expect = [t, *st, *fm, *u, *wind, float(mask), *ex]
        assert struct.pack(f"<{len(expect)}d", *expect) == m[k].tobytes(), k


def test_header_names_columns_with_units_and_run_identity(tmp_path):
    path = tmp_path / "h.xtruth"
    _write(path, [], instance=3, seed=42, scenario_text="[wind]\nspeed = 2.0\n",
           scenario_path="s.toml", model_profile={"name": "xcell-nominal", "m_kg": 8.2},
           dt_s=0.0025, decimation=4, start_wall_time_unix_s=1_700_000_000.0,
           metadata={"git": "abc"})
    h = read_truth_header(path)
    names = [c["name"] for c in h["columns"]]
    assert names[0] == "t_s" and tuple(names[1:1 + N_STATES]) == STATE_NAMES
    assert names[1 + N_STATES:1 + N_STATES + 6] == ["X_N", "Y_N", "Z_N", "L_Nm", "M_Nm", "N_Nm"]
    assert tuple(names[N_STATES + 7:N_STATES + 12]) == INPUT_NAMES
    assert names[N_STANDARD - 4:N_STANDARD] == ["wind_n_m_s", "wind_e_m_s", "wind_d_m_s",
                                                "faults_mask"]
    assert names[N_STANDARD:] == ["lat_deg", "governor_cmd"]
    units = column_units(h)
    assert (units["omega"], units["p"], units["x_n"], units["L_Nm"], units["lat_deg"]) == (
        "rad/s", "rad/s", "m", "N*m", "deg")
    assert all(c["unit"] for c in h["columns"] if c["name"] in STATE_NAMES)
    assert (h["instance"], h["seed"], h["scenario"], h["decimation"], h["dt_s"]) == (
        3, 42, "[wind]\nspeed = 2.0\n", 4, 0.0025)
    assert h["model_profile"] == {"name": "xcell-nominal", "m_kg": 8.2}
    assert h["start_wall_time_iso"].startswith("2023-11-14T22:13:20")
    assert h["fault_bits"] == fault_bit_legend() and h["metadata"] == {"git": "abc"}
    assert h["data_offset"] % 8 == 0 and h["record_size"] == 8 * len(names)
    raw = path.read_bytes()
    assert raw[:8] == MAGIC and len(raw) == h["data_offset"]  # no records, nothing else
    hlen = struct.unpack_from("<I", raw, 8)[0]
    assert json.loads(raw[12:12 + hlen]) == h


def test_truncated_last_record_is_dropped_and_complete_ones_load(tmp_path):
    rng = random.Random(2)
    records = [_record(rng, k) for k in range(50)]
    path = tmp_path / "cut.xtruth"
    _write(path, records)
    full = path.read_bytes()
    rec = 8 * (N_STANDARD + len(EXTRA))
    path.write_bytes(full[:-rec // 2])  # half of the last record lost
    h, data = load_truth(path)
    assert h["n_records"] == 49 and h["trailing_bytes"] == rec - rec // 2
    assert data["t_s"][-1] == records[48][0]
    assert data["governor_cmd"][0] == records[0][6][1]


def test_column_lookup_by_name_and_state_index_agree(tmp_path):
    rng = random.Random(3)
    records = [_record(rng, k) for k in range(20)]
    path = tmp_path / "c.xtruth"
    _write(path, records)
    _, data = load_truth(path)
    assert np.array_equal(data["omega"], [r[1][OMEGA] for r in records])
    assert np.array_equal(data["faults_mask"], [float(r[5]) for r in records])
    assert np.array_equal(data["wind_d_m_s"], [r[4][2] for r in records])
    assert np.array_equal(data["lat_deg"], [r[6][0] for r in records])
    with pytest.raises((KeyError, ValueError)):
        data["no_such_column"]


def test_decimation_keeps_every_kth_step_starting_with_the_first(tmp_path):
    rng = random.Random(4)
    records = [_record(rng, k) for k in range(10)]
    path = tmp_path / "d.xtruth"
    w = _write(path, records, decimation=3)
    _, data = load_truth(path)
    assert w.records_written == 4
    assert list(data["t_s"]) == [records[k][0] for k in (0, 3, 6, 9)]


def test_records_reach_the_file_in_chunks_before_close(tmp_path):
    rng = random.Random(5)
    path = tmp_path / "b.xtruth"
    w = TruthLogWriter(path, extra_columns=EXTRA, chunk_records=10)
    offset = w.header["data_offset"]
    rec = 8 * w.n_columns
    for k in range(25):
        w.write(*_record(rng, k))
    assert os.path.getsize(path) == offset + 20 * rec  # two chunks written, 5 buffered
    w.flush()
    assert os.path.getsize(path) == offset + 25 * rec
    w.close()
    w.close()  # idempotent
    assert w.closed
    with pytest.raises(ValueError):
        w.flush()


def test_wrong_record_shape_raises_and_leaves_the_log_consistent(tmp_path):
    rng = random.Random(6)
    path = tmp_path / "s.xtruth"
    w = TruthLogWriter(path, extra_columns=EXTRA)
    t, st, fm, u, wind, mask, ex = _record(rng, 0)
    with pytest.raises(ValueError, match="expected"):
        w.write(t, st[:-1], fm, u, wind, mask, ex)
    w.write(t, st, fm, u, wind, mask, ex)
    w.write(t + 1, np.asarray(st), fm, u, wind, mask, ex)  # numpy state works too
    w.close()
    h, data = load_truth(path)
    assert h["n_records"] == 2 and list(data["u"]) == [st[0], st[0]]


def test_unclosed_writer_is_flushed_when_the_process_exits(tmp_path):
    path = tmp_path / "exit.xtruth"
    code = (
        "import sys; from sitl.truthlog import TruthLogWriter\n"
        f"w = TruthLogWriter({str(path)!r}, chunk_records=1000)\n"
        "for k in range(7): w.write(k, [0.0]*29, [0.0]*6, [0.0]*5, (0.0,0.0,0.0), 0)\n"
        "raise RuntimeError('simulated crash')\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert "simulated crash" in r.stderr
    h, data = load_truth(path)
    assert h["n_records"] == 7 and list(data["t_s"]) == list(range(7))


def test_duplicate_column_names_and_foreign_files_are_refused(tmp_path):
    with pytest.raises(ValueError, match="duplicate"):
        TruthLogWriter(tmp_path / "x", extra_columns=["omega"])
    other = tmp_path / "other.bin"
    other.write_bytes(b"NOTTRUTH" + bytes(20))
    with pytest.raises(ValueError, match="not a truth log"):
        load_truth(other)
    assert len(STANDARD_COLUMNS) == N_STANDARD == 1 + N_STATES + 6 + 5 + 3 + 1
