"""Spec rotor-state-observer §6.3 items 6-7 (DARE, gain, identities), §5.8 criteria 1-2, and
the accelerometer rows of the design model against the nonlinear model."""

import numpy as np
import pytest
from scipy.linalg import solve_discrete_are

from autopilot.observer import RotorStateObserver, design_schedule, kalman
from autopilot.observer.models import I_A1, I_B1, continuous_model, zoh
from autopilot.observer.schedule import check_interpolated, interpolate


@pytest.fixture(scope="module")
def sched():
    return design_schedule("physical", speeds_m_s=(0.0, 5.0, 10.0, 15.0, 20.0))


def test_every_scheduled_gain_is_stable_and_detectable(sched):
    for p in sched.points:
        assert p.detectable and kalman.pbh_detectable(p.A_d, p.model.C1)
        assert p.rho < 1.0
        assert p.dare_residual < 1e-9
        assert np.allclose(p.P, p.P.T) and np.min(np.linalg.eigvalsh(p.P)) > 0.0
    assert check_interpolated(sched, 0.5) < 1.0


def test_gain_is_the_filter_gain_and_dlqe_convention(sched):
    p = sched.points[0]
    c1, w, v = p.model.C1, sched.W, sched.V
    pp = solve_discrete_are(p.A_d.T, c1.T, w, v)
    gain = pp @ c1.T @ np.linalg.inv(c1 @ pp @ c1.T + v)
    assert np.allclose(gain, p.L, rtol=1e-8, atol=1e-12)
    # python-control's dlqe gain is the predictor gain A L: the steady-state predictor
    # x+ = A x + A L (y - C x) has error dynamics A - (A L) C = A (I - L C)
    f_pred = p.A_d - (p.A_d @ p.L) @ c1
    assert np.allclose(f_pred, kalman.error_dynamics(p.A_d, c1, p.L))


def test_specific_force_rows_match_the_nonlinear_model():
    from autopilot.control.design import NominalDesignModel
    from sitl.model.linearise import jacobians
    from sitl.model.options import PHYSICAL
    from sitl.model.state import LINEAR_STATES
    from sitl.model.trim import trim
    from sitl.model.xcell import OUTPUT_NAMES, XCellModel

    dm = NominalDesignModel()
    for speed in (0.0, 20.0):
        m = continuous_model(dm, speed)
        tr = trim(PHYSICAL, speed)
        model = XCellModel(options=PHYSICAL.but(governor=False), actuators="direct")
        idx = [i for i in LINEAR_STATES if i != 5]
        base = list(tr.state)
        k = [OUTPUT_NAMES.index(n) for n in ("f_x", "f_y", "f_z")]

        def f(xs, us, base=base, idx=idx, model=model, tr=tr, k=k):
            x = list(base)
            for j, i in enumerate(idx):
                x[i] = float(xs[j])
            out = [0.0] * len(OUTPUT_NAMES)
            model.rhs(x, list(us) + [tr.controls[4]], (0.0, 0.0, 0.0), out)
            return [out[i] for i in k]

        c, d = jacobians(f, [base[i] for i in idx], tr.controls[:4])
        # the observer's f rows: body part + the servo-position columns (the blade pitches)
        c_obs = m.C1[3:6, :10]
        d_obs = m.C1[3:6, [11, 14, 17, 20]]
        assert np.allclose(c_obs, c, atol=2e-3 * max(1.0, np.abs(c).max()))
        assert np.allclose(d_obs, d, atol=2e-3 * max(1.0, np.abs(d).max()))
        f0 = f([base[i] for i in idx], tr.controls[:4])
        assert np.allclose(m.y_trim[3:6], f0, atol=2e-3)


def _linear_truth(sched, n, x0, seed=0):
    """Exact discrete model at hover driven by random commands: (y_o, u, z) sequences."""
    p = sched.points[0]
    m = p.model
    rng = np.random.default_rng(seed)
    u = 0.005 * rng.standard_normal((n, 4))
    x = x0.copy()
    ys, zs = [], []
    for k in range(n):
        ys.append(m.C1 @ x)
        zs.append(m.C2 @ x)
        x = p.A_d @ x + p.B_d @ u[k]
    return np.array(ys), u, np.array(zs)


def _run(obs, ys, u, sched, trim_y):
    m = sched.points[0].model
    out = []
    prev = m.delta_trim.copy()
    for k in range(len(ys)):
        y = ys[k] + trim_y
        e = obs.update(y[0:3], y[3:6], prev, 0.0, sched.dt_s, y[6:8], y[8:11])
        out.append((e.a1_rad - m.x_trim[I_A1], e.b1_rad - m.x_trim[I_B1]))
        prev = m.delta_trim + u[k]
    return np.array(out)


def test_observer_identities(sched):
    m = sched.points[0].model
    n = 600
    x0 = np.zeros(22)
    ys, u, zs = _linear_truth(sched, n, x0)
    # exact model, no noise, true x0 (= trim): z_hat == z
    obs = RotorStateObserver(sched)
    est = _run(obs, ys, u, sched, m.y_trim)
    # the first sample's prediction uses the previous command = trim: identical to the truth
    assert np.max(np.abs(est - zs)) < 1e-12
    # wrong x0: the error decays at about rho per step
    x0w = np.zeros(22)
    x0w[I_A1], x0w[I_B1], x0w[6] = 0.01, -0.01, 0.05
    ys2, u2, zs2 = _linear_truth(sched, n, x0w)
    est2 = _run(RotorStateObserver(sched), ys2, u2, sched, m.y_trim)
    err = np.abs(est2 - zs2).max(axis=1)
    assert err[0] > 1e-3
    assert err[-1] < 1e-4 * err[0]
    rho = sched.points[0].rho
    assert err[-1] <= 10.0 * err[0] * rho ** (n - 1) + 1e-12


def test_zero_gain_reproduces_open_loop(sched):
    from dataclasses import replace

    p = sched.points[0]
    zero = replace(sched, points=(replace(p, L=np.zeros_like(p.L)),))
    m = p.model
    n = 200
    x0 = np.zeros(22)
    x0[I_A1] = 0.01
    ys, u, zs = _linear_truth(sched, n, x0)
    est = _run(RotorStateObserver(zero), ys + 5.0, u, zero, m.y_trim)  # the measurements are ignored
    # open loop from x = 0 with the same inputs
    x = np.zeros(22)
    ol = []
    for k in range(n):
        ol.append(m.C2 @ x)
        x = p.A_d @ x + p.B_d @ u[k]
    assert np.max(np.abs(est - np.array(ol))) < 1e-12


def test_batch_matches_lti_form(sched):
    """The LTI form x+ = A(I-LC1) x + [B, A L][u; y] step by step matches the observer."""
    p = sched.points[0]
    m = p.model
    ys, u, zs = _linear_truth(sched, 300, np.zeros(22), seed=3)
    ys = ys + 1e-3 * np.random.default_rng(4).standard_normal(ys.shape)
    est = _run(RotorStateObserver(sched), ys, u, sched, m.y_trim)
    f = kalman.error_dynamics(p.A_d, m.C1, p.L)
    g_u, g_y = p.B_d, p.A_d @ p.L
    i_lc = np.eye(22) - p.L @ m.C1
    x = np.zeros(22)
    u_prev = np.zeros(4)
    out = []
    for k in range(len(ys)):
        x = f @ x + g_u @ u_prev + g_y @ ys[k - 1] if k else x  # prior at k
        post = i_lc @ x + p.L @ ys[k]
        out.append(m.C2 @ post)
        u_prev = u[k]
    assert np.max(np.abs(np.array(out) - est)) < 1e-12


def test_interpolation_and_bad_input(sched):
    a_d, b_d, c1, gain, x_trim, d_trim, y_trim = interpolate(sched, 7.5)
    p5, p10 = sched.points[1], sched.points[2]
    assert np.allclose(gain, 0.5 * (p5.L + p10.L))
    obs = RotorStateObserver(sched)
    e = obs.update((0.1, 0.0, 0.0), (0.0, 0.0, -9.8), (0.0, 0.0, 0.08, 0.1), 0.0, sched.dt_s)
    assert np.isfinite(e.a1_rad)
    e = obs.update((np.nan, 0.0, 0.0), (0.0, 0.0, -9.8), (0.0, 0.0, 0.08, 0.1), 0.0, sched.dt_s)
    assert e.a1_rad == pytest.approx(sched.points[0].model.x_trim[I_A1])  # reset to trim
    e = obs.update((0.1, 0.0, 0.0), (0.0, 0.0, -9.8), (0.0, 0.0, 0.08, 0.1), 0.0, 1.0)  # time gap
    assert e.a1_rad == pytest.approx(sched.points[0].model.x_trim[I_A1])


def test_zoh_matches_expm_of_a_scalar():
    a_d, b_d = zoh(np.array([[-2.0]]), np.array([[3.0]]), 0.1)
    assert a_d[0, 0] == pytest.approx(np.exp(-0.2))
    assert b_d[0, 0] == pytest.approx(1.5 * (1 - np.exp(-0.2)))
