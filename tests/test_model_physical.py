"""Physical profile: spec §9.2 reference values, its modes, and physics properties."""

import numpy as np
import pytest

from sitl.model.linearise import jacobians, linearise_full, linearise_thesis, modes
from sitl.model.options import PHYSICAL
from sitl.model.simulate import Stepper
from sitl.model.state import OMEGA, OMEGA_I, ZD, U, V, W
from sitl.model.trim import TrimError, trim
from sitl.model.xcell import XCellModel

REFERENCE = {  # spec §9.2 "physical" reference values (hover, 10, 20 m/s)
    "phi": (0.089, 0.076, 0.117),
    "theta": (0.0, -0.072, -0.296),
    "a1": (0.0, -0.0067, -0.026),
    "b1": (0.0086, 0.0073, 0.0105),
    "delta_col": (0.100, 0.080, 0.134),
    "delta_r": (0.254, 0.190, 0.216),
    "delta_t": (0.596, 0.511, 0.758),
}
OUT_REF = {
    "T_mr": (81.9, 83.2, 93.2), "lambda0": (0.0344, 0.0150, 0.0082),
    "V_imr": (4.45, 1.94, 1.06), "Q_mr": (6.45, 5.65, 8.53), "Y_tr": (-7.86, -6.92, -10.29),
}


@pytest.fixture(scope="module")
def trims():
    return [trim(PHYSICAL, v) for v in (0.0, 10.0, 20.0)]


def _close(got, want, rel=0.05, abs_floor=5e-4):
    return abs(got - want) <= max(rel * abs(want), abs_floor)


def test_physical_trims_match_spec_reference_values_within_5_percent(trims):
    for k, vals in REFERENCE.items():
        for tr, want in zip(trims, vals):
            assert _close(tr.as_dict()[k], want), (k, tr.speed_m_s)
    for k, vals in OUT_REF.items():
        for tr, want in zip(trims, vals):
            assert _close(tr.outputs[k], want), (k, tr.speed_m_s)
    hover_power = trims[0].outputs["Q_mr"] * 167.0
    assert _close(hover_power, 1077.0)


def test_physical_rotor_fuselage_modes_near_spec_values(trims):
    ms = [m for m in modes(linearise_thesis(trims[0], PHYSICAL).A) if m.im > 5.0]
    got = sorted(((m.re, m.im) for m in ms), key=lambda z: -z[1])
    assert got[0] == pytest.approx((-4.2, 19.7), abs=0.1)
    assert got[1] == pytest.approx((-4.2, 14.1), abs=0.1)


def test_physical_open_loop_is_stable_or_neutral_at_every_trim(trims):
    for tr in trims:
        ms = modes(linearise_thesis(tr, PHYSICAL).A)
        assert max(m.re for m in ms) < 1e-6, tr.speed_m_s


def test_full_state_linearisation_has_servo_and_rotor_speed_modes(trims):
    lin = linearise_full(trims[0], PHYSICAL)
    assert lin.A.shape == (29, 29) and lin.B.shape == (29, 5)
    ev = np.linalg.eigvals(lin.A)
    assert np.any(np.abs(ev + 33.0) < 1e-3)  # servo lead-lag pole
    assert max(ev.real) < 1e-6


def test_jacobians_agree_with_a_finer_step(trims):
    a1, b1 = linearise_thesis(trims[1], PHYSICAL, step=1e-5).A, None
    a2 = linearise_thesis(trims[1], PHYSICAL, step=1e-6).A
    assert np.max(np.abs(a1 - a2)) < 1e-5 * max(1.0, np.max(np.abs(a1)))
    # the helper itself on a known function
    f = lambda x, u: np.array([x[0] ** 3 + u[0] * x[1], np.sin(x[1])])  # noqa: E731
    a, b = jacobians(f, [2.0, 0.5], [3.0])
    assert a == pytest.approx(np.array([[12.0, 3.0], [0.0, np.cos(0.5)]]), abs=1e-7)
    assert b == pytest.approx(np.array([[0.5], [0.0]]), abs=1e-7)
    del b1


def test_rotor_stopped_helicopter_falls_at_g():
    model = XCellModel()
    x = [0.0] * model.n_states
    x[ZD] = -100.0
    dx = model.rhs(x, (0.0, 0.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    assert dx[W] == pytest.approx(9.81, abs=1e-12)
    stepper = Stepper(model)
    for _ in range(200):  # 0.5 s
        x = stepper.step(x, (0.0, 0.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    assert x[W] == pytest.approx(9.81 * 0.5, rel=0.03)  # fuselage drag is small at 5 m/s
    assert x[W] < 9.81 * 0.5
    assert x[OMEGA] == 0.0


@pytest.mark.parametrize("speed", [0.0, 10.0])
def test_trimmed_flight_held_for_10_s_drifts_less_than_spec_v8(speed):
    tr = trim(PHYSICAL, speed)
    model = XCellModel()
    stepper = Stepper(model)
    x = list(tr.state)
    cmd = (*tr.controls[:4], tr.engine_command)
    for _ in range(4000):
        x = stepper.step(x, cmd, (0.0, 0.0, 0.0))
    for i, v0 in ((U, speed), (V, 0.0), (W, tr.state[W])):
        assert abs(x[i] - v0) <= 1e-4, i
    assert abs(x[OMEGA] - 167.0) < 1e-3


def test_governor_returns_rotor_speed_after_collective_step():
    """Rotor on a test stand: the airframe held at the hover trim, only Omega and the governor
    integrator evolve after a +0.02 rad collective step (blade pitch applied directly)."""
    tr = trim(PHYSICAL, 0.0)
    model = XCellModel(actuators="direct")
    x = list(tr.state)
    cmd = (tr.controls[0], tr.controls[1], tr.controls[2] + 0.02, tr.controls[3], 1.0)
    h = 0.0025
    omegas = []
    for _ in range(int(8.0 / h)):
        def f(om, wi):
            xx = list(x)
            xx[OMEGA], xx[OMEGA_I] = om, wi
            dx = model.rhs(xx, cmd, (0.0, 0.0, 0.0))
            return dx[OMEGA], dx[OMEGA_I]
        om, wi = x[OMEGA], x[OMEGA_I]
        k1 = f(om, wi)
        k2 = f(om + 0.5 * h * k1[0], wi + 0.5 * h * k1[1])
        k3 = f(om + 0.5 * h * k2[0], wi + 0.5 * h * k2[1])
        k4 = f(om + h * k3[0], wi + h * k3[1])
        x[OMEGA] = om + h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        x[OMEGA_I] = wi + h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        omegas.append(x[OMEGA])
    assert min(omegas) < 166.0  # the extra collective loads the rotor ...
    assert abs(omegas[-1] - 167.0) < 0.2  # ... and the governor brings it back
    assert x[OMEGA_I] > tr.state[OMEGA_I]  # with more throttle


def test_trim_out_of_range_is_a_clear_error():
    with pytest.raises(TrimError, match="outside"):
        trim(PHYSICAL, 45.0)
    with pytest.raises(TrimError):
        trim(PHYSICAL, 0.0, climb_m_s=40.0)  # not enough power
