"""Process-level flight tests of the autopilot on the SITL (issue: autopilot that flies).

One vehicle (xcell-sitl + xcell-autopilot, lockstep, --speedup 0, default sensor noise) flies a
scripted sequence over pymavlink/TCP: take-off to 10 m, 30 s hover, GUIDED legs of 100 m at
10 and 20 m/s, a 90 deg yaw, RTL and landing. The tests below judge what was recorded against
the SITL's truth log.

"Control error" removes the navigation solution's mean absolute offset over the window (the
GPS's slowly varying Gauss-Markov error, tau = 60 s, sigma 0.4 m per horizontal axis, which no
filter can observe from GPS alone): it is (truth + mean(nav - truth)) - target. The filter's
own absolute error is tested separately against truth.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from tests.vehicle_harness import MAV, Vehicle, home_frame, wrap

INSTANCE = 110


def _nav_series(v: Vehicle, t0: float, t1: float):
    lp = [m for m in v.msgs["LOCAL_POSITION_NED"] if t0 <= m.time_boot_ms * 1e-3 <= t1]
    t = np.array([m.time_boot_ms * 1e-3 for m in lp])
    p = np.array([(m.x, m.y, m.z) for m in lp])
    return t, p


def _truth_interp(truth, t):
    tt = truth["t_s"]
    return np.column_stack([np.interp(t, tt, truth[k]) for k in ("x_n", "y_e", "z_d")])


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("flight")
    rec = {}
    with Vehicle(INSTANCE, tmp) as v:
        v.take_off(10.0)
        # settle, then hold 30 s at the current point
        v.wait_sim(v.sim_s + 8.0)
        hold = v.local_position()
        v.goto_local(*hold)
        t0 = v.sim_s + 2.0
        v.wait_sim(t0 + 30.0)
        rec["hover"] = (t0, t0 + 30.0, hold)
        # legs: 100 m north at 10 m/s, then 100 m east at 20 m/s (accel raised for the leg)
        for name, speed, dn, de, accel_cm in (("leg10", 10.0, 100.0, 0.0, 250.0),
                                               ("leg20", 20.0, 0.0, 100.0, 400.0)):
            v.m.mav.param_set_send(v.m.target_system, v.m.target_component, b"WPNAV_ACCEL",
                                   accel_cm, MAV.MAV_PARAM_TYPE_REAL32)
            v.wait_until(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == "WPNAV_ACCEL",
                         5.0, "param echo")
            assert v.command(MAV.MAV_CMD_DO_CHANGE_SPEED, 1, speed, -1) == 0
            start = v.local_position()
            target = (start[0] + dn, start[1] + de, start[2])
            ts = v.sim_s
            v.goto_local(*target)
            v.wait_sim(ts + 100.0 / speed + 20.0)
            rec[name] = (ts, v.sim_s, start, target)
        # 90 deg yaw to the right
        att = v.msgs["ATTITUDE"][-1]
        yaw_target = wrap(att.yaw + math.pi / 2)
        ty = v.sim_s
        v.goto_local(*v.local_position(), yaw=yaw_target)
        v.wait_sim(ty + 12.0)
        rec["yaw"] = (ty, v.sim_s, yaw_target)
        # return and land
        assert v.set_mode("RTL") == 0
        tr = v.sim_s
        v.wait_until(lambda m: m.get_type() == "HEARTBEAT"
                     and not m.base_mode & MAV.MAV_MODE_FLAG_SAFETY_ARMED, 150.0, "auto-disarm")
        rec["rtl"] = (tr, v.sim_s)
        v.wait_sim(v.sim_s + 1.0)
        rec["vehicle"] = v
        header, truth = v.stop()
        rec["truth"] = truth
        rec["stderr"] = v.errors()
    return rec


def test_takes_off_to_10_m(flight):
    truth = flight["truth"]
    t0, t1, _ = flight["hover"]
    sel = (truth["t_s"] >= t0) & (truth["t_s"] <= t1)
    height = -(truth["z_d"][sel]) - 0.33  # skids on the ground at z_d = -0.32
    assert abs(np.mean(height) - 10.0) < 1.5


def test_hover_30_s_calm_air_control_error(flight):
    v, truth = flight["vehicle"], flight["truth"]
    t0, t1, hold = flight["hover"]
    t, nav = _nav_series(v, t0, t1)
    tr = _truth_interp(truth, t)
    offset = np.mean(nav - tr, axis=0)
    err = tr + offset - np.array(hold)
    horiz = math.sqrt(np.mean(err[:, 0] ** 2 + err[:, 1] ** 2))
    vert = math.sqrt(np.mean(err[:, 2] ** 2))
    print(f"hover control error RMS: horizontal {horiz:.3f} m, height {vert:.3f} m; "
          f"nav offset {offset.round(3)}; mean error {err.mean(axis=0).round(3)}; "
          f"truth std {tr.std(axis=0).round(3)} nav std {nav.std(axis=0).round(3)} "
          f"nav-truth std {(nav - tr).std(axis=0).round(3)} n={len(t)}")
    assert horiz <= 0.5
    assert vert <= 0.3


def _leg_metrics(flight, name):
    v, truth = flight["vehicle"], flight["truth"]
    t0, t1, start, target = flight[name]
    t, nav = _nav_series(v, t0, t1)
    tr = _truth_interp(truth, t)
    offset = np.mean(nav - tr, axis=0)
    pos = tr + offset
    s = np.array(start[:2])
    d = np.array(target[:2]) - s
    u = d / np.linalg.norm(d)
    rel = pos[:, :2] - s
    along = rel @ u
    cross = rel @ np.array([-u[1], u[0]])
    on_leg = (along > 5.0) & (along < 95.0)
    return math.sqrt(np.mean(cross[on_leg] ** 2)), float(np.max(along) - 100.0)


@pytest.mark.parametrize("name", ["leg10", "leg20"])
def test_guided_leg_cross_track_and_overshoot(flight, name):
    xtrack, overshoot = _leg_metrics(flight, name)
    print(f"{name}: cross-track RMS {xtrack:.3f} m, overshoot {overshoot:.3f} m")
    assert xtrack <= 1.0
    assert overshoot <= 2.0


def test_leg_at_20_m_s_reaches_its_speed(flight):
    truth = flight["truth"]
    t0, t1, _, _ = flight["leg20"]
    sel = (truth["t_s"] >= t0) & (truth["t_s"] <= t1)
    speed = np.hypot(truth["u"][sel], truth["v"][sel])
    assert np.max(speed) >= 19.0


def test_yaw_90_degrees(flight):
    truth = flight["truth"]
    t0, t1, yaw_target = flight["yaw"]
    i = int(np.searchsorted(truth["t_s"], t1)) - 1
    assert abs(wrap(truth["psi"][i] - yaw_target)) < math.radians(3.0)


def test_rtl_lands_softly_near_home_and_disarms(flight):
    stderr = flight["stderr"]
    touchdowns = [line for line in stderr.splitlines() if "ground: touchdown" in line]
    assert touchdowns, stderr
    speed = float(touchdowns[-1].rsplit("vertical speed", 1)[1].split()[0])
    assert speed <= 1.0
    assert "hard_landing" not in stderr
    truth = flight["truth"]
    assert math.hypot(truth["x_n"][-1], truth["y_e"][-1]) < 3.0  # back where it took off


def test_filter_against_truth_in_hover(flight):
    v, truth = flight["vehicle"], flight["truth"]
    t0, t1, _ = flight["hover"]
    home = home_frame()
    gp = [m for m in v.msgs["GLOBAL_POSITION_INT"] if t0 <= m.time_boot_ms * 1e-3 <= t1]
    t = np.array([m.time_boot_ms * 1e-3 for m in gp])
    nav = np.array([home.lla_to_ned(m.lat * 1e-7, m.lon * 1e-7, m.alt * 1e-3) for m in gp])
    pos_err = nav - _truth_interp(truth, t)
    pos_rms = math.sqrt(np.mean(np.sum(pos_err ** 2, axis=1)))
    att = [m for m in v.msgs["ATTITUDE"] if t0 <= m.time_boot_ms * 1e-3 <= t1]
    ta = np.array([m.time_boot_ms * 1e-3 for m in att])
    tt = truth["t_s"]
    e_roll = np.array([m.roll for m in att]) - np.interp(ta, tt, truth["phi"])
    e_pitch = np.array([m.pitch for m in att]) - np.interp(ta, tt, truth["theta"])
    att_rms = math.degrees(math.sqrt(np.mean(e_roll ** 2 + e_pitch ** 2)))
    print(f"filter vs truth in hover: position RMS {pos_rms:.3f} m, attitude RMS {att_rms:.3f} deg")
    assert pos_rms <= 1.0
    assert att_rms <= 1.0


def test_arming_is_refused_without_gps_fix(tmp_path):
    scenario = '[[fault]]\nt = 0.0\nkind = "gps_loss"\n'
    with Vehicle(INSTANCE + 1, tmp_path, scenario=scenario) as v:
        v.wait_sim(6.0)
        assert v.set_mode("GUIDED") == 0
        assert v.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1) != 0
        v.wait_sim(v.sim_s + 1.0)
        texts = [m.text for m in v.msgs.get("STATUSTEXT", [])]
        assert any("PreArm" in t and "GPS" in t for t in texts), texts
        assert not v.armed()


def test_hover_in_light_turbulence(tmp_path):
    scenario = '[turbulence]\nlevel = "light"\n'
    with Vehicle(INSTANCE + 2, tmp_path, scenario=scenario, seed=3) as v:
        v.take_off(10.0)
        v.wait_sim(v.sim_s + 8.0)
        hold = v.local_position()
        v.goto_local(*hold)
        t0 = v.sim_s + 2.0
        v.wait_sim(t0 + 30.0)
        _, truth = v.stop()
        t, nav = _nav_series(v, t0, t0 + 30.0)
    tr = _truth_interp(truth, t)
    err = tr + np.mean(nav - tr, axis=0) - np.array(hold)
    horiz = math.sqrt(np.mean(err[:, 0] ** 2 + err[:, 1] ** 2))
    print(f"hover in light turbulence: horizontal control error RMS {horiz:.3f} m")
    assert horiz <= 1.5
