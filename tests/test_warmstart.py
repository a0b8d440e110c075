"""The in-flight record and the navigation alignment in motion (autopilot/warmstart.py), and the
record file of autopilot/recovery.py: pure tests, no processes."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from autopilot.recovery import read_record, write_record
from autopilot.warmstart import (
    InFlightRecord,
    MotionAlignment,
    _rodrigues,
    record_usable,
    reference_field_ned,
    resume_decision,
    rotor_lifting,
)
from sitl.common.frames import euler_to_quaternion, quaternion_to_euler

G = 9.81
MAG_REF = reference_field_ned(0.0, math.radians(60.0))


def _dcm(phi: float, theta: float, psi: float) -> np.ndarray:
    from autopilot.navigation.ekf import quaternion_to_dcm

    return np.array(quaternion_to_dcm(*euler_to_quaternion(phi, theta, psi))).reshape(3, 3)


def _fly(al: MotionAlignment, r0: np.ndarray, rate_body: np.ndarray, a_ned: np.ndarray, v0: np.ndarray,
         duration_s: float, rng=None, gyro_bias=None, accel_bias=None, vel_noise=0.0):
    """Feed ``al`` a synthetic flight: constant body rate and NED acceleration from t = 10 s;
    GPS (latency 0.1 s) at 4 Hz, mag every 4th sample. Returns the body->NED DCM at each IMU time."""
    gyro_bias = np.zeros(3) if gyro_bias is None else gyro_bias
    accel_bias = np.zeros(3) if accel_bias is None else accel_bias
    dt = 0.0025
    n = int(duration_s / dt) + 1
    r = r0.copy()
    truth = {}
    t0 = 10.0
    for k in range(n):
        t = t0 + k * dt
        if k:
            r = r @ _rodrigues(rate_body * dt)
        truth[round(t, 6)] = r.copy()
        p = v0 * (t - t0) + 0.5 * a_ned * (t - t0) ** 2 + np.array([5.0, -3.0, -10.0])
        # GPS fixes stamped at t are valid at t - 0.1
        if k % 100 == 40:
            tv = t - 0.1
            vv = v0 + a_ned * (tv - t0) + (rng.normal(0, vel_noise, 3) if rng is not None else 0.0)
            pv = v0 * (tv - t0) + 0.5 * a_ned * (tv - t0) ** 2 + np.array([5.0, -3.0, -10.0])
            al.gps(t, pv, vv)
        f_b = r.T @ (a_ned - np.array([0.0, 0.0, G])) + accel_bias
        mag = r.T @ (0.5 * MAG_REF) if k % 4 == 0 else None
        al.imu(t, rate_body + gyro_bias, f_b, mag)
        al.baro(t, -p[2])
    return truth


@pytest.mark.parametrize("accel", [(0.0, 0.0, 0.0), (-2.5, 1.0, 0.3)])
def test_alignment_in_motion_recovers_attitude(accel):
    """Noise-free: exact up to the integration; accelerated flight (braking 2.5 m/s^2) is not
    mistaken for tilt (the static formula would be off by ~15 deg)."""
    r0 = _dcm(math.radians(4.0), math.radians(-8.0), math.radians(120.0))
    a = np.array(accel)
    al = MotionAlignment((0.01, -0.02, 0.005), (0.1, 0.0, -0.05), 0.1, MAG_REF, span_s=0.5)
    truth = _fly(al, r0, np.array([0.05, -0.1, 0.2]), a, np.array([10.0, 0.0, 0.0]), 1.2,
                 gyro_bias=np.array([0.01, -0.02, 0.005]), accel_bias=np.array([0.1, 0.0, -0.05]))
    res = al.solve()
    assert res is not None
    r_true = truth[round(res.t_s, 6)]
    got = quaternion_to_euler(res.q_wxyz)
    want = quaternion_to_euler(tuple(_q(r_true)))
    for g_, w_ in zip(got, want):
        assert abs(math.remainder(g_ - w_, 2 * math.pi)) < math.radians(0.2)
    assert res.window_s == pytest.approx(0.5, abs=1e-6)
    assert np.allclose(res.mean_accel_ned_m_s2, a, atol=1e-6)
    assert rotor_lifting(res.specific_force_norm_m_s2)
    # the static (at-rest) formula on the same data would be far off when accelerating
    if any(accel):
        f = np.mean([r_true.T @ (a - [0, 0, G])], axis=0)
        phi_static = math.atan2(-f[1], -f[2])
        theta_static = math.atan2(f[0], math.hypot(f[1], f[2]))
        assert max(abs(phi_static - want[0]), abs(theta_static - want[1])) > math.radians(5.0)


def _q(r: np.ndarray):
    from autopilot.warmstart import dcm_to_quaternion

    return dcm_to_quaternion(r)


def test_alignment_tilt_error_with_gps_noise_matches_its_sigma():
    """With 0.1 m/s GPS velocity noise the tilt error stays within ~3 sigma of the stated figure."""
    rng = np.random.default_rng(4)
    errs = []
    for _ in range(20):
        al = MotionAlignment((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.1, MAG_REF, gps_vel_std_m_s=0.1)
        r0 = _dcm(0.02, -0.05, 1.0)
        truth = _fly(al, r0, np.array([0.0, 0.0, 0.05]), np.zeros(3), np.array([10.0, 0, 0]), 1.2, rng=rng,
                     vel_noise=0.1)
        res = al.solve()
        want = quaternion_to_euler(tuple(_q(truth[round(res.t_s, 6)])))
        got = quaternion_to_euler(res.q_wxyz)
        errs.append(max(abs(got[0] - want[0]), abs(got[1] - want[1])))
    assert max(errs) < 3.0 * res.tilt_std_rad
    assert res.tilt_std_rad < math.radians(2.0)  # within the filter's 'aligned' bound


def test_alignment_waits_for_two_fixes_inside_the_window():
    al = MotionAlignment((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.1, MAG_REF)
    _fly(al, np.eye(3), np.zeros(3), np.zeros(3), np.zeros(3), 0.4)
    assert al.solve() is None


def _record(**kw) -> InFlightRecord:
    base = dict(t_s=42.5, armed=True, flying=True, mode="GUIDED", origin=(47.4, 8.5, 430.0),
                home_ned_m=(0.1, -0.2, 0.0), gyro_bias_rad_s=(0.001, 0.0, -0.002), accel_bias_m_s2=(0.0, 0.01, 0.0),
                baro_datum_m=0.3, trim=(0.1, -0.05, 0.2, 0.3, 1.0), integrators=(0.1, 0.2, -0.3, 0.0))
    base.update(kw)
    return InFlightRecord(**base)


def test_record_round_trip_and_malformed(tmp_path):
    rec = _record()
    p = tmp_path / "inflight.json"
    write_record(p, rec)
    got, why = read_record(p)
    assert got == rec and why == "ok"
    assert [f.name for f in tmp_path.iterdir()] == ["inflight.json"]  # no temporary left
    assert read_record(tmp_path / "missing.json") == (None, "no in-flight record")
    p.write_text("{\"version\": 1, \"t_s\": ")
    got, why = read_record(p)
    assert got is None and "unreadable" in why
    bad = rec.to_json()
    bad["trim"] = [0.0, 0.0, 5.0, 0.0, 1.0]
    p.write_text(json.dumps(bad))
    got, why = read_record(p)
    assert got is None and "malformed" in why
    bad = rec.to_json()
    bad["origin"] = [float("nan"), 0.0, 0.0]
    p.write_text(json.dumps(bad).replace("NaN", "1e999"))
    assert read_record(p)[0] is None


def test_decisions():
    rec = _record()
    assert record_usable(rec, 42.7).resume
    assert not record_usable(None, 1.0).resume
    assert not record_usable(_record(flying=False), 42.7).resume
    assert "new simulation" in record_usable(rec, 3.0).reason  # the SITL restarted at t = 0
    assert not record_usable(rec, 42.5 + 11.0).resume
    assert resume_decision(rec, 9.5, 3).resume
    assert not resume_decision(rec, 0.3, 3).resume
    assert not resume_decision(rec, 9.5, 1).resume
    assert not rotor_lifting(0.5)


def test_recorder_writes_at_its_rate_and_says_when_the_flight_ends(tmp_path):
    """A real AutopilotProcess (no GCS): the record is written every 0.5 s of sim time while
    flying (with the filter's own estimates and the integrators), once more with flying false
    after landing, and a clock that goes back (new simulation) starts the schedule over."""
    from autopilot.process import AutopilotProcess
    from autopilot.recovery import InFlightRecorder
    from sitl.common.geodesy import LocalFrame

    proc = AutopilotProcess(instance=199)
    try:
        proc.nav.initialise_in_flight(10.0, (1.0, 0.0, 0.0, 0.0), (1.0, 0.0, 0.0), (0.0, 0.0, -10.0),
                                      (0.001, 0.0, 0.0), (0.0, 0.02, 0.0), 0.4,
                                      {"tilt": 0.02, "heading": 0.05, "vel": 0.2, "pos_h": 0.5, "pos_v": 0.5,
                                       "gyro_bias": 0.003, "accel_bias": 0.1, "baro": 0.3})
        assert proc.nav.initialised and proc.nav.aligned
        proc.origin = LocalFrame(47.0, 8.0, 400.0)
        rec = InFlightRecorder(tmp_path / "inflight.json")
        fc = proc.flight
        fc.armed, fc.landed, fc.mode = True, False, "GUIDED"
        fc.ctl.z = [0.1, 0.2, 0.3, 0.4]
        fc.controls = [0.1, 0.2, 0.3, 0.4, 1.0]
        for k in range(150):  # 1.5 s at the 100 Hz GCS period
            rec.update(10.0 + k * 0.01, proc)
        assert rec.writes == 3  # at 10.0, 10.5, 11.0 s
        got, _ = read_record(tmp_path / "inflight.json")
        assert got.flying and got.armed and got.mode == "GUIDED" and got.t_s == pytest.approx(11.0)
        assert got.integrators == (0.1, 0.2, 0.3, 0.4) and got.baro_datum_m == pytest.approx(0.4)
        assert got.gyro_bias_rad_s == pytest.approx((0.001, 0.0, 0.0))
        assert got.trim == pytest.approx((0.1, 0.2, 0.3, 0.4, 1.0))
        fc.landed = True
        rec.update(11.6, proc)
        rec.update(11.7, proc)
        assert rec.writes == 4
        assert not read_record(tmp_path / "inflight.json")[0].flying
        fc.landed = False
        rec.update(0.5, proc)  # the SITL restarted: written at once, not at 11.5 + 0.5 s
        assert rec.writes == 5 and read_record(tmp_path / "inflight.json")[0].t_s == 0.5
    finally:
        proc.close()
