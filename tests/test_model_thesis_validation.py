"""Validation vectors V1-V7 of spec §9.3 for the thesis profile."""

import math

import numpy as np
import pytest

from sitl.model.linearise import linearise_thesis, modes
from sitl.model.options import THESIS
from sitl.model.params import XCELL_60, derived
from sitl.model.state import A1, B1, OMEGA, THETA, W
from sitl.model.trim import trim
from sitl.model.xcell import XCellModel
from tests.appendix_a import PRINTED


@pytest.fixture(scope="module")
def thesis_cases():
    out = {}
    for v in (0.0, 10.0, 20.0):
        tr = trim(THESIS, v)
        out[v] = (tr, linearise_thesis(tr, THESIS))
    return out


def test_v1_derived_constants_match_spec_table():
    d = derived(XCELL_60)
    p = XCELL_60
    expected = {
        "sigma_mr": (d.sigma_mr, 0.0476438),
        "sigma_tr": (d.sigma_tr, 0.1420152),
        "f_t": (d.f_t, 0.830486),
        "tau_e": (d.tau_e_nom, 0.119760),
        "omega_tr": (p.n_tr * p.omega_nom, 778.22),
        "g_i": (d.g_i, 0.0625),
        "g_f": (d.g_f, 3.3125),
        "I_rot": (d.I_rot, 0.095),
        "A_lon/tau_e": (p.A_lon_nom / d.tau_e_nom, 35.07),
        "P_max/(omega I_zz)": (p.P_max / (p.omega_nom * p.I_zz), 42.7716),
    }
    for name, (got, want) in expected.items():
        assert got == pytest.approx(want, rel=1e-4), name


def test_v2_hover_main_rotor_matches_spec(thesis_cases):
    tr, lin = thesis_cases[0.0]
    o = tr.outputs
    assert o["T_mr"] == pytest.approx(80.434, abs=0.01)
    assert tr.controls[2] == pytest.approx(0.0989, abs=1e-4)
    assert o["lambda0"] == pytest.approx(0.0341, abs=1e-4)
    ct = o["T_mr"] / (1.2192 * (167 * 0.775) ** 2 * math.pi * 0.775**2)
    assert ct == pytest.approx(0.002087, abs=2e-6)
    assert o["lambda0"] * 167 * 0.775 == pytest.approx(4.407, abs=0.005)
    assert o["Q_mr"] == pytest.approx(6.39, abs=0.01)
    tau_lambda = 0.849 / (4 * o["lambda0"] * 167)
    assert tau_lambda == pytest.approx(0.0373, abs=2e-4)
    a = lin.A
    assert a[2, 2] == pytest.approx(-0.7751, abs=1e-4)
    assert lin.B[2, 2] == pytest.approx(-133.7566, abs=0.01)
    assert a[7, 9] == pytest.approx(214.42, abs=0.01)
    assert a[6, 10] == pytest.approx(405.01, abs=0.01)
    assert a[9, 0] == pytest.approx(0.0025, abs=1e-4)
    assert a[10, 1] == pytest.approx(0.0025, abs=1e-4)


def test_v3_flapping_fuselage_modes_at_all_trims(thesis_cases):
    for v, want in {0.0: ((-4.17, 19.69), (-4.18, 14.04)),
                    10.0: ((-4.171, 19.673), (-4.104, 13.847)),
                    20.0: ((-4.155, 19.441), (-4.227, 13.633))}.items():
        ms = [m for m in modes(thesis_cases[v][1].A) if m.im > 5.0]
        assert len(ms) == 2
        for m, (re, im) in zip(sorted(ms, key=lambda m: -m.im), want):
            assert m.re == pytest.approx(re, abs=0.05)
            assert m.im == pytest.approx(im, abs=0.3)


def test_v4_forward_flight_trims_match_tables(thesis_cases):
    # theta, a1 to +-1e-4 as the spec says. w is tied to theta by the level-flight identity
    # (w ~ u tan(theta)), so the table's print precision of theta (+-5e-5) reaches w amplified
    # by dw/dtheta = u / cos^2(theta) (1.1e-3 at 20 m/s); the thesis' own 10 m/s point is not
    # quite level either (z_E' = 1e-4 m/s, spec §7.1). w's tolerance is that propagated bound.
    for v, (w, theta, a1, phi) in {10.0: (-0.8168, -0.0815, 0.0015, 0.0118),
                                   20.0: (-7.0245, -0.3378, 0.0273, 0.0181)}.items():
        x = thesis_cases[v][0].state
        w_tol = 1e-4 + v / math.cos(theta) ** 2 * 5e-5 + 1e-4
        assert x[W] == pytest.approx(w, abs=w_tol)
        assert x[THETA] == pytest.approx(theta, abs=1e-4)
        assert x[A1] == pytest.approx(a1, abs=1e-4)
        assert x[3] == pytest.approx(phi, abs=5e-4)


def test_v5_hover_jacobian_reproduces_appendix_a(thesis_cases):
    lin = thesis_cases[0.0][1]
    a_p, b_p = PRINTED[0.0]
    assert np.max(np.abs(lin.A - a_p)) <= 0.003
    assert np.max(np.abs(lin.B[:, [0, 1, 2, 4]] - b_p[:, [0, 1, 2, 4]])) <= 0.04
    nz = np.abs(b_p[:, 3]) > 0
    assert np.all(np.abs(lin.B[nz, 3] / b_p[nz, 3] - 1.0) <= 0.01)
    assert np.all(lin.B[~nz, 3] == pytest.approx(0.0, abs=1e-6))


@pytest.mark.parametrize("speed", [10.0, 20.0])
def test_v5_forward_flight_longitudinal_rows_reproduce_appendix_a(thesis_cases, speed):
    lin = thesis_cases[speed][1]
    a_p, b_p = PRINTED[speed]
    rows = [0, 2, 4, 7, 9]  # u_dot, w_dot, theta_dot, q_dot, a1_dot
    assert np.max(np.abs(lin.A[rows] - a_p[rows])) <= 0.005
    assert np.max(np.abs(lin.B[np.ix_(rows, [0, 1, 2])] - b_p[np.ix_(rows, [0, 1, 2])])) <= 0.015
    assert lin.A[10, 1] == pytest.approx(a_p[10, 1], abs=2e-4)  # d b1_dot / d v


def test_v6_modal_analysis_of_printed_matrices():
    expect = {
        0.0: [(-4.1711, 19.6865), (-4.1755, 14.0354), (0.0160, 0.1558), (-0.7751, 0),
              (-0.1346, 0), (0.1646, 0), (0.6237, 0)],
        10.0: [(-4.1701, 19.6766), (-4.1041, 13.8468), (-1.4052, 0), (-1.2879, 0),
               (-0.2456, 0), (-0.0785, 0), (0.0832, 0), (1.6325, 0)],
        20.0: [(-4.1539, 19.4406), (-4.2267, 13.6333), (-0.8478, 0.1295), (-1.5184, 0),
               (-0.1618, 0), (0.2963, 0), (1.1754, 0)],
    }
    for v, evs in expect.items():
        ms = modes(PRINTED[v][0])
        for re, im in evs:
            assert any(abs(m.re - re) < 2e-3 and abs(m.im - im) < 2e-3 for m in ms), (v, re, im)
    # formulas (3.7)-(3.10) against Table 3.4 Mode 2-3 and Mode 6
    m = next(m for m in modes(np.array([[-4.172, 19.687], [-19.687, -4.172]])) if m.im > 0)
    assert m.zeta == pytest.approx(0.207, abs=1e-3)
    assert m.wn == pytest.approx(20.124, abs=1e-3)
    assert m.period_s == pytest.approx(0.312, abs=1e-3)
    assert m.t_half_or_double_s == pytest.approx(0.166, abs=1e-3)
    heave = modes(np.array([[-0.775]]))[0]
    assert heave.t_half_or_double_s == pytest.approx(0.894, abs=1e-3)


def test_v7_every_trim_is_level_at_nominal_rotor_speed(thesis_cases):
    model = XCellModel(options=THESIS.but(governor=False), actuators="direct")
    for tr, _ in thesis_cases.values():
        x = tr.state
        assert x[OMEGA] == 167.0
        dx = model.rhs(list(x), tr.controls, (0.0, 0.0, 0.0))
        assert abs(dx[11]) < 1e-9
        assert abs(dx[OMEGA]) == 0.0
        assert x[B1] == pytest.approx({0.0: 0.0013, 10.0: 0.0011, 20.0: 0.0016}[tr.speed_m_s])
