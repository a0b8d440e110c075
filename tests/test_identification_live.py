"""Live identification (autopilot/identification_live.py): results applied at a fixed sim-time
delay whatever the wall-clock pacing, worker process == inline computation, the gate, the
published names and payloads, the CSVs, and bad samples (NaN) handled as status."""

import csv
import json
import math
import time

import numpy as np
import pytest

from autopilot.identification import IdentifierConfig
from autopilot.identification_live import (
    INPUT_NAMES,
    Gate,
    LiveIdentification,
    estimates_json,
    reidentify,
)

NAMES = ["Xu", "Xth", "Xa1", "Yv", "Yphi", "Yb1", "Zw", "Zcol", "Lv", "Lb1", "Ma1", "Mcol", "Nr", "Ndr",
         "Nt", "Aa1", "Alon", "Bb1", "Blat", "a1", "b1"]


def _rows(seconds=6.0, seed=0, nan_at=None):
    """400 Hz rows of a linear rotor-body pitch model driven by a 3211-like input."""
    rng = np.random.default_rng(seed)
    n = int(seconds * 400)
    dt = 0.0025
    a1 = q = th = 0.0
    out = np.zeros((n, len(INPUT_NAMES)))
    for k in range(n):
        t = k * dt
        dlon = 0.004 * (1 if (t % 2.1) < 0.9 else (-1 if (t % 2.1) < 1.5 else 1)) + 1e-4 * rng.standard_normal()
        a1 += dt * (-q - 8.35 * a1 + 35.07 * dlon)
        q += dt * (215.0 * a1)
        q -= dt * 0.5 * th  # a little attitude feedback keeps it bounded
        th += dt * q
        out[k] = 0.0
        out[k, INPUT_NAMES.index("q")] = q
        out[k, INPUT_NAMES.index("theta")] = th
        out[k, INPUT_NAMES.index("a1")] = a1
        out[k, INPUT_NAMES.index("delta_lon")] = dlon
        out[k, INPUT_NAMES.index("delta_col")] = 0.08
        out[k, INPUT_NAMES.index("delta_t")] = 1.0
    if nan_at is not None:
        out[nan_at:nan_at + 40, INPUT_NAMES.index("q")] = np.nan
    return out


def _fly(live, rows, jitter=None):
    applied = []
    def nn(x):  # NaN compares unequal to itself: None instead
        return None if math.isnan(x) else x

    live.on_table(lambda tb: applied.append((live_t[0], tb.t_s, nn(tb["M_a1"].value), nn(tb["A_lon"].value),
                                             tb["M_a1"].status)))
    live_t = [0.0]
    for k, r in enumerate(rows):
        t = k * 0.0025
        live_t[0] = t
        live.push(t, r)
        live.poll(t)
        if jitter is not None and k % 97 == 0:
            time.sleep(jitter)
    return applied


@pytest.fixture(scope="module")
def rows():
    return _rows()


def test_fixed_delay_and_identical_results_at_any_pacing(rows, tmp_path):
    cfg = IdentifierConfig(method="rls", window=150)
    inline = LiveIdentification(cfg, worker="inline", delay_s=0.5)
    a = _fly(inline, rows)
    fast = LiveIdentification(cfg, worker="process", delay_s=0.5, estimates_path=tmp_path / "e.csv",
                              samples_path=tmp_path / "s.csv", max_wait_s=None)
    try:
        b = _fly(fast, rows)
    finally:
        fast.close()
    slow = LiveIdentification(cfg, worker="process", delay_s=0.5, max_wait_s=None)
    try:
        c = _fly(slow, rows, jitter=0.003)  # a slower, irregular loop: same tables, same times
    finally:
        slow.close()
    assert len(a) > 40
    assert a == b == c
    # bounded wait (the autopilot's default): a loop far faster than real time outruns the
    # worker, so some tables come late -- but every table's content is the same
    bounded = LiveIdentification(cfg, worker="process", delay_s=0.5)
    try:
        d = _fly(bounded, rows)
    finally:
        bounded.close()
    assert [x[1:] for x in d] == [x[1:] for x in a[:len(d)]] and len(d) >= len(a) - 6
    assert all(x[0] >= x[1] + 0.5 for x in d)
    for t_applied, t_s, *_ in a:  # never before its data + the delay; at most a batch later
        assert t_s + 0.5 <= t_applied <= t_s + 0.5 + 0.1 + 1e-9
    last = a[-1]
    assert last[2] == pytest.approx(215.0, rel=0.05) and last[3] == pytest.approx(35.07, rel=0.05)
    # the CSVs beside the tlog: one row per applied table, the 50 Hz samples
    with open(tmp_path / "e.csv") as f:
        est = list(csv.DictReader(f))
    assert len(est) == len(b) and float(est[-1]["M_a1"]) == pytest.approx(last[2], rel=1e-5)
    smp = np.loadtxt(tmp_path / "s.csv", delimiter=",", skiprows=1)
    assert smp.shape[1] == 1 + 15 + 8 and len(smp) > 100
    # re-identification from the logged samples reproduces the live value
    tables = reidentify(smp, cfg)
    assert tables[-1]["M_a1"].value == pytest.approx(last[2], rel=0.02)


def test_nan_samples_are_a_status_not_a_crash():
    live = LiveIdentification(IdentifierConfig(method="rls", window=50), worker="inline", delay_s=0.1)
    seen = _fly(live, _rows(4.0, nan_at=800))
    assert seen and all(s in ("learning", "valid", "hold", "unexcited", "invalid") for *_, s in seen)
    assert seen[-1][2] is not None and math.isfinite(seen[-1][2])


def test_gate_holds_low_confidence():
    from autopilot.identification import DerivativeTable, Estimate

    g = Gate(0.25)
    t1 = g.apply(DerivativeTable(1.0, {"M_a1": Estimate(200.0, 10.0, 0, "valid")}, "rls", 150))
    assert t1["M_a1"].status == "valid" and t1["M_a1"].value == 200.0
    t2 = g.apply(DerivativeTable(1.1, {"M_a1": Estimate(50.0, 40.0, 0, "valid")}, "rls", 150))
    assert t2["M_a1"].status == "hold" and t2["M_a1"].value == 200.0  # 40 > 0.25 x 50
    t3 = g.apply(DerivativeTable(1.2, {"M_a1": Estimate(60.0, 1.0, 0, "unexcited")}, "rls", 150))
    assert t3["M_a1"].status == "unexcited" and t3["M_a1"].value == 200.0


def test_names_and_payload(rows):
    live = LiveIdentification(IdentifierConfig(method="rls"), worker="inline", delay_s=0.2)
    assert [n for n, _ in live.named_values(0.01, -0.02)] == NAMES
    _fly(live, rows[:1200])
    tb = live.latest()
    from autopilot.identification.reference import reference_derivatives

    obj = estimates_json(tb, 0.0, reference_derivatives("physical", 0.0))
    obj = json.loads(json.dumps(obj))  # plain JSON (no NaN: None)
    assert set(obj) == {"t_s", "condition_speed_m_s", "window", "method", "derivatives"}
    d = obj["derivatives"]["M_a1"]
    assert set(d) == {"value", "ci95", "reference", "n_neurons", "status"}
    assert d["reference"] == pytest.approx(215.45, rel=1e-3)
    assert len(obj["derivatives"]) == 19


def test_batch_decimation_is_the_decimator():
    """The worker's vectorised batch path gives the Decimator's samples bit for bit (and falls
    back to it around non-finite rows)."""
    from autopilot.identification import Decimator
    from autopilot.identification_live import _decimate

    rows = np.random.default_rng(0).standard_normal((400, 15))
    rows[130, 3] = np.nan
    a, b = Decimator(8), Decimator(8)
    ref = [(k * 0.0025, d) for k in range(400) if (d := a.push(rows[k])) is not None]
    got = []
    for i in range(0, 400, 40):
        got += _decimate(b, np.arange(i, i + 40) * 0.0025, rows[i:i + 40])
    assert [t for t, _ in ref] == [t for t, _ in got]
    for (_, x), (_, y) in zip(ref, got):
        assert np.array_equal(x, y, equal_nan=True)
