"""The exact-servo RK4 stepper against a fine RK4 of the full continuous right-hand side."""

import pytest

from sitl.model.integrator import rk4_step
from sitl.model.options import PHYSICAL
from sitl.model.simulate import Stepper
from sitl.model.state import SERVO0
from sitl.model.trim import trim
from sitl.model.xcell import XCellModel


def _doublet(t, tr):
    lon, lat, col, ped = tr.controls[:4]
    d = 0.02 if 0.1 <= t < 0.3 else (-0.02 if 0.3 <= t < 0.5 else 0.0)
    return (lon + d, lat - d, col + 0.5 * d, ped + d, 1.0)


@pytest.mark.parametrize("options", [PHYSICAL, PHYSICAL.but(gyro_kp=0.05, gyro_ki=0.02)])
def test_stepper_matches_fine_continuous_integration(options):
    tr = trim(PHYSICAL, 5.0)
    model = XCellModel(options=options)
    stepper = Stepper(model, 0.0025)
    xs = list(tr.state)
    xf = list(tr.state)
    wind = (1.0, -0.5, 0.2)
    n_fine = 10
    for k in range(int(1.0 / 0.0025)):
        t = k * 0.0025
        cmd = _doublet(t, tr)
        if options.gyro_kp:
            # the gyro samples r at the step start in the stepper; do the same for the reference
            ped = cmd[3] + options.s_tr * (options.gyro_kp * xf[8] + options.gyro_ki * xf[16])
            cmd_f = (cmd[0], cmd[1], cmd[2], ped, cmd[4])
            model_f = XCellModel(options=options.but(gyro_kp=0.0, gyro_ki=0.0))
        else:
            cmd_f, model_f = cmd, model
        xs = stepper.step(xs, cmd, wind)
        for _ in range(n_fine):
            xf = rk4_step(model_f.rhs, xf, cmd_f, wind, 0.0025 / n_fine)
    for i in range(len(xs)):
        assert xs[i] == pytest.approx(xf[i], abs=2e-5, rel=1e-5), i


def test_precomputed_k1_gives_bit_identical_step():
    # two fresh models: the inflow warm start is part of the history, so compare like with like
    tr = trim(PHYSICAL, 0.0)
    a, b = Stepper(XCellModel()), Stepper(XCellModel())
    xa = xb = list(tr.state)
    cmd = (*tr.controls[:4], 1.0)
    for k in range(50):
        c = (cmd[0] + 0.001 * k, *cmd[1:])
        k1 = a.derivative(xa, 1.0, (0.0, 0.0, 0.0))
        xa = a.step(xa, c, (0.0, 0.0, 0.0), k1=k1)
        xb = b.step(xb, c, (0.0, 0.0, 0.0))
    assert xa == xb


def test_servo_rate_and_position_limits_hold():
    model = XCellModel()
    stepper = Stepper(model)
    x = list(trim(PHYSICAL, 0.0).state)
    lim = model.options.limits
    prev = x[SERVO0 + 1]
    max_rate = 0.0
    for _ in range(400):
        x = stepper.step(x, (5.0, 0.0, 0.1, 0.25, 1.0), (0.0, 0.0, 0.0))
        max_rate = max(max_rate, (x[SERVO0 + 1] - prev) / 0.0025)
        prev = x[SERVO0 + 1]
    assert x[SERVO0 + 1] == pytest.approx(lim.lon_range_rad[1])
    assert max_rate <= lim.rate_cyc_rad_s * (1 + 1e-9)
