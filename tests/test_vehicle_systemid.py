"""SYSTEMID (mode 25) and the live identification on a real vehicle pair (xcell-sitl +
xcell-autopilot, lockstep --speedup 0, physical profile, default sensors), over pymavlink.

One flight: SYSTEMID refused while disarmed and with a bad parameter (STATUSTEXT); take-off to
10 m; a 3211 of 0.01 rad on lon cyclic in hover (closed loop, XC_SID_OPENLOOP 0, the default);
back to GUIDED at the start point. Judged afterwards: NAMED_VALUE_FLOAT names and rates, the
estimates CSV beside the .tlog, M_a1 / A_a1 / A_lon from the observer's a1 against the
physical-profile linearisation, and the same samples re-identified with the SITL's truth a1
(the observer's bias)."""

from __future__ import annotations

import glob
import math
import os

import numpy as np
import pytest

from autopilot.identification import IdentifierConfig
from autopilot.identification.reference import reference_derivatives
from autopilot.identification_live import reidentify
from tests.vehicle_harness import MAV, Vehicle

INSTANCE = 65
#: record time: the 3211 (7 x 0.3 s) and 0.5 s after it
T_REC = 2.6
NAMES = ("Xu", "Xth", "Xa1", "Yv", "Yphi", "Yb1", "Zw", "Zcol", "Lv", "Lb1", "Ma1", "Mcol", "Nr", "Ndr",
         "Nt", "Aa1", "Alon", "Bb1", "Blat", "a1", "b1")


def _set_param(v: Vehicle, name: str, value: float) -> None:
    v.m.mav.param_set_send(v.m.target_system, v.m.target_component, name.encode(), float(value),
                           MAV.MAV_PARAM_TYPE_REAL32)
    v.wait_until(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == name, 5.0, f"{name} echo")


def _texts(v: Vehicle, t0: float = -1.0):
    return [m.text for m in v.msgs.get("STATUSTEXT", [])]


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("systemid")
    rec = {}
    with Vehicle(INSTANCE, tmp, wall_timeout_s=420.0) as v:
        v.keep |= {"NAMED_VALUE_FLOAT", "PARAM_VALUE"}
        v.wait_sim(3.0)
        rec["disarmed_ack"] = v.set_mode("SYSTEMID")
        v.wait_sim(v.sim_s + 0.5)
        rec["texts_disarmed"] = _texts(v)
        v.take_off(10.0)
        v.wait_sim(v.sim_s + 6.0)
        _set_param(v, "SID_T_REC", 1.0)  # shorter than the 3211 (7 x 0.3 s): refused
        rec["bad_ack"] = v.set_mode("SYSTEMID")
        v.wait_sim(v.sim_s + 0.5)
        rec["texts_bad"] = _texts(v)
        for name, val in (("SID_AXIS", 1), ("SID_WAVEFORM", 0), ("SID_MAGNITUDE", 0.01), ("SID_T_UNIT", 0.3),
                          ("SID_T_FADE_IN", 1.0), ("SID_T_REC", T_REC), ("SID_T_FADE_OUT", 1.0),
                          ("XC_SID_OPENLOOP", 0)):
            _set_param(v, name, val)
        start = v.local_position()
        t_start = v.sim_s
        rec["start"] = start
        rec["ack"] = v.set_mode("SYSTEMID")
        v.wait_until(lambda m: m.get_type() == "STATUSTEXT" and "SYSTEMID done" in m.text, 20.0, "SYSTEMID done")
        t_done = v.sim_s
        v.wait_sim(t_done + 8.0)
        rec["t"] = (t_start, t_done, v.sim_s)
        rec["end"] = v.local_position()
        rec["mode_end"] = v.msgs["HEARTBEAT"][-1].custom_mode
        rec["texts"] = _texts(v)
        rec["nvf"] = list(v.msgs.get("NAMED_VALUE_FLOAT", []))
        rec["log_dir"] = v.log_dir
        rec["header"], rec["truth"] = v.stop()
    return rec


def test_refusals_with_statustext(flight):
    assert flight["disarmed_ack"] != 0
    assert any("SYSTEMID refused: disarmed" in t for t in flight["texts_disarmed"])
    assert flight["bad_ack"] != 0
    assert any("SYSTEMID refused" in t and "SID_T_REC" in t for t in flight["texts_bad"])


def test_manoeuvre_runs_and_returns(flight):
    assert flight["ack"] == 0
    assert flight["mode_end"] == 4, flight["texts"]  # GUIDED, where it came from
    s, e = np.array(flight["start"]), np.array(flight["end"])
    assert np.linalg.norm(s - e) < 1.5, (s, e)
    # the truth shows the lon cyclic 3211 on the servo command (+-0.01 rad around the hold)
    truth = flight["truth"]
    t0, t1, _ = flight["t"]
    sel = (truth["t_s"] > t0 + 1.0) & (truth["t_s"] < t0 + 3.2)
    lon = truth["delta_lon"][sel]
    assert np.ptp(lon) > 0.015


def test_named_value_float_names_and_rate(flight):
    msgs = flight["nvf"]
    names = {m.name for m in msgs}
    assert set(NAMES) <= names, sorted(names)
    t0, _, t_end = flight["t"]
    for n in ("Ma1", "a1"):
        ts = sorted(m.time_boot_ms * 1e-3 for m in msgs if m.name == n and t0 <= m.time_boot_ms * 1e-3 <= t_end)
        rate = (len(ts) - 1) / (ts[-1] - ts[0])
        assert 2.0 <= rate <= 5.0 + 1e-6, (n, rate)


def _csv(path):
    import csv

    with open(path) as f:
        return list(csv.DictReader(f))


def _at(rows, name, t_s):
    """The value of the table computed from the samples up to sim time t_s."""
    r = [row for row in rows if float(row["t_s"]) <= t_s and row[name] not in ("", "nan")]
    return float(r[-1][name]) if r else math.nan


@pytest.fixture(scope="module")
def logged(flight):
    """The flight's 50 Hz identification samples, and the same samples with the SITL's truth
    a1, b1 and their central differences. The truth log is at 50 Hz; the worker's samples went
    through its 12 Hz anti-alias low-pass, whose effect on the < 3 Hz content here is its
    group delay: truth is taken that much earlier (interpolated)."""
    from scipy.signal import group_delay, sos2tf

    from autopilot.identification import Decimator

    log = flight["log_dir"]
    est = glob.glob(os.path.join(log, "sys*_estimates.csv"))
    smp = glob.glob(os.path.join(log, "sys*_idsamples.csv"))
    assert est and smp
    samples = np.loadtxt(smp[0], delimiter=",", skiprows=1, ndmin=2)
    truth = flight["truth"]
    dec = Decimator(8)
    _, gd = group_delay(sos2tf(dec.sos), w=[1.0], fs=dec.fs_in_hz)
    lag_s = float(gd[0]) / dec.fs_in_hz
    t = samples[:, 0]
    tr = samples.copy()
    tr[:, 9] = np.interp(t - lag_s, truth["t_s"], truth["a1"])
    tr[:, 10] = np.interp(t - lag_s, truth["t_s"], truth["b1"])
    tr[1:-1, 1 + 15 + 6] = (tr[2:, 9] - tr[:-2, 9]) / (t[2:] - t[:-2])
    tr[1:-1, 1 + 15 + 7] = (tr[2:, 10] - tr[:-2, 10]) / (t[2:] - t[:-2])
    return _csv(est[0]), samples, tr[1:-1]


def test_observer_against_truth_in_flight(flight, logged):
    """d1 of the observer's a1, b1 (as the identification got them, 50 Hz) against truth over
    the SYSTEMID run and the hover after it (issue 10: >= 0.8 in calm air)."""
    from autopilot.observer.metrics import d1, d1_overall

    _, samples, tr = logged
    t_start, _, t_end = flight["t"]
    sel = (tr[:, 0] >= t_start) & (tr[:, 0] <= t_end)
    obs = samples[1:-1][sel]
    tru = tr[sel]
    d = [d1(tru[:, 9], obs[:, 9]), d1(tru[:, 10], obs[:, 10])]
    print(f"in flight: d1(a1) {d[0]:.3f} d1(b1) {d[1]:.3f} d1_bar {d1_overall(d):.3f}")
    assert d[0] >= 0.8 and d[1] >= 0.8, d


def test_derivatives_from_the_observer_and_its_bias(flight, logged):
    rows, samples, tr = logged
    t_start, t_done, t_end = flight["t"]
    t_rec_end = t_start + 1.0 + T_REC  # end of the recording: the window holds the 3211
    ref = reference_derivatives("physical", 0.0)
    got = {n: _at(rows, n, t_rec_end) for n in ("M_a1", "A_a1", "A_lon")}
    assert rows[-1]["method"] == "rls"  # XC_ID_METHOD default
    def at(tables, n):
        done = [tb for tb in tables if tb.t_s <= t_rec_end]
        return done[-1][n].value if done else math.nan

    cfg = IdentifierConfig(method="rls", window=150)
    re_obs = reidentify(samples, cfg)
    re_truth = reidentify(tr, cfg)
    report = {n: {"live_observer": round(got[n], 3), "offline_observer": round(at(re_obs, n), 3),
                  "offline_truth_a1": round(at(re_truth, n), 3), "reference": round(ref[n], 3)} for n in got}
    print("RLS, L=150: ", report)
    for n in got:  # the offline re-run of the worker's computation reproduces the live table
        assert at(re_obs, n) == pytest.approx(got[n], rel=0.02, abs=1e-6), report
    for n in got:
        assert abs(got[n] - ref[n]) <= 0.10 * abs(ref[n]), report
