"""The NN-RFC core (autopilot/control/nnrfc.py) on the linear hover model: the dynamic
inversion with the velocity outer loop is stable and tracks a 1 m/s step, also with the cyclic
50 % effective; the adaptive element adds no bias on the healthy plant; hedging under
saturation keeps the reference from winding up. (Not wired into the autopilot: see its
docstring for why.)"""

from __future__ import annotations

import numpy as np
import pytest

from autopilot.control.design import NominalDesignModel, design
from autopilot.control.nnrfc import NnRfcAttitude, NnrfcGains, reduced_model
from autopilot.process import DEFAULT_WEIGHTS


@pytest.fixture(scope="module")
def hover():
    return design(NominalDesignModel(), speeds=(0.0,), weights=DEFAULT_WEIGHTS)[0]


def fly(g, loe=1.0, adapt=False, T=20.0, step=1.0, lim=0.2):
    a, b = g.A, g.B
    bp = b.copy()
    bp[:, :2] *= loe
    pitch, roll = reduced_model(a, b)
    nn = NnRfcAttitude(NnrfcGains(adapt=adapt))
    nn.engage((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0))
    x, z, dt = np.zeros(11), np.zeros(4), 0.0025
    ts, us, th, hedge = [], [], [], []
    for i in range(int(T / dt)):
        t = i * dt
        e = x.copy()
        e[0] -= step if t > 2.0 else 0.0
        dl = -(g.K @ e) - g.K_i @ z  # collective and pedal stay with the LQR
        dlon, dlat = nn.update(dt, pitch, roll, (e[0], e[1]), (z[0], z[1]), x[3:6], x[6:9], x[1], (0.0, 0.0),
                               (0.0, 0.0), np.zeros(4), dl[2], (-lim, lim), (-lim, lim))
        x = x + dt * (a @ x + bp @ np.array([dlon, dlat, dl[2], dl[3]]))
        z += dt * np.array([e[0], e[1], e[2], e[5]])
        ts.append(t)
        us.append(x[0])
        th.append(x[4])
        hedge.append(nn.hedge[0])
    return np.array(ts), np.array(us), np.array(th), np.array(hedge), nn


def test_reduced_model_matches_the_spec_hover_values(hover):
    pitch, roll = reduced_model(hover.A, hover.B)
    # spec §5.6 (thesis Appendix A): M_q -25.68, M_d 900.6, L_p -48.50, L_d 1701.0
    assert pitch.damp == pytest.approx(-25.68, rel=0.02) and pitch.ctrl == pytest.approx(900.6, rel=0.02)
    assert roll.damp == pytest.approx(-48.50, rel=0.02) and roll.ctrl == pytest.approx(1701.0, rel=0.02)


@pytest.mark.parametrize("loe", [1.0, 0.5])
def test_inversion_tracks_a_velocity_step(hover, loe):
    t, u, th, _, _ = fly(hover, loe)
    assert np.all(np.isfinite(u)) and np.abs(th).max() < 0.2
    assert abs(u[-1] - 1.0) < 0.05  # the step reached, no steady error (integrators)
    assert np.sqrt(np.mean((u[t > 2] - 1.0) ** 2)) < 0.35


def test_adaptive_element_adds_no_bias_when_healthy(hover):
    t, u, _, _, _ = fly(hover, 1.0, adapt=False)
    ta, ua, _, _, nn = fly(hover, 1.0, adapt=True)
    assert nn.pitch_ad.trainings > 10
    rms = np.sqrt(np.mean((u[t > 2] - 1.0) ** 2))
    rms_a = np.sqrt(np.mean((ua[ta > 2] - 1.0) ** 2))
    assert rms_a <= 1.05 * rms
    _, slope = nn.pitch_ad.local(0.0, 0.0)
    assert abs(slope) < 0.15 * 904.9  # no spurious loss of effectiveness learnt


def test_hedging_under_saturation(hover):
    t, u, th, hedge, _ = fly(hover, 1.0, step=4.0, lim=0.01, T=10.0)
    assert np.max(np.abs(hedge)) > 0.0  # the limit was hit and hedged
    assert np.all(np.isfinite(u)) and np.abs(th).max() < 0.5
