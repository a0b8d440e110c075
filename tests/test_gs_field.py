"""The potential field (spec §4.3-4.4, validation tests §7.2 item 4)."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from groundstation import formation as fm
from groundstation.field import clamp, compute_field, repulsion_magnitude
from groundstation.params import SOURCE_FIELD_PARAMS, FieldParams

A4 = SOURCE_FIELD_PARAMS  # Table A.4 (the source: no closing radius, no head-on term)


def _reference_field(p, s, prm: FieldParams, obs=None):
    """Spec §7.1 item 5 as written (per vehicle, per pair loops), with eps in both repulsion terms."""
    n = len(p)
    out = np.zeros((n, 3))
    for i in range(n):
        f = prm.k_vl * (s[i] - p[i])
        for j in range(n):
            if j != i:
                f += prm.k_ij * ((p[j] - p[i]) - (s[j] - s[i]))
                d = p[i] - p[j]
                nd = np.linalg.norm(d)
                if nd < prm.r_sav_m:
                    f += (prm.k_ca / (nd + prm.eps_m) - prm.k_ca / (prm.r_sav_m + prm.eps_m)) * d / nd
        for q in [] if obs is None else obs:
            d = p[i] - q
            nd = np.linalg.norm(d)
            if nd < prm.r_sav_m:
                f += (prm.k_oa / (nd + prm.eps_m) - prm.k_oa / (prm.r_sav_m + prm.eps_m)) * d / nd
        nf = np.linalg.norm(f)
        if nf >= prm.f_max_m:
            f = prm.f_max_m * f / nf
        out[i] = f
    return out


@pytest.mark.parametrize("name", fm.FORMATIONS)
@pytest.mark.parametrize("n", [2, 3, 4, 6, 7])
def test_zero_field_at_every_formation_equilibrium(name, n):
    leader = np.array([30.0, -12.0, -15.0])
    slots = leader + fm.slot_offsets(name, n, A4.r_sav_m, math.radians(25.0))
    res = compute_field(slots.copy(), slots, A4, vel_ned_m_s=np.tile([3.0, 0.0, 0.0], (n, 1)))
    assert np.abs(res.f).max() < 1e-9
    assert not res.clamped.any()
    # the same with the closing-speed radius while the formation moves as a whole
    closing = replace(A4, k_sav_s=2.0, sav_speed="closing")
    res = compute_field(slots.copy(), slots, closing, vel_ned_m_s=np.tile([3.0, 1.0, 0.0], (n, 1)))
    assert np.abs(res.f).max() < 1e-9


def test_f_vl_is_k_vl_times_slot_minus_position():
    prm = replace(A4, k_vl=0.7, k_ij=0.0)
    p = np.array([[0.0, 0.0, -10.0]])
    s = np.array([[3.0, -4.0, -12.0]])
    res = compute_field(p, s, prm)
    assert res.f_vl[0] == pytest.approx(0.7 * (s[0] - p[0]))
    assert res.f[0] == pytest.approx(res.f_vl[0])


def test_collision_term_is_15_at_5_5_m():
    exact = replace(A4, eps_m=1e-12)
    assert float(repulsion_magnitude(5.5, exact.k_ca, exact.r_sav_m, exact.eps_m)) == pytest.approx(15.0, abs=1e-9)
    # with the default eps (1e-3 m) the value moves by < 0.01 m
    p = np.array([[0.0, 0.0, -15.0], [5.5, 0.0, -15.0]])
    res = compute_field(p, p.copy(), A4)
    assert np.linalg.norm(res.f_ca, axis=1) == pytest.approx([15.0, 15.0], abs=0.01)
    assert res.f_ca[0, 0] < 0.0 < res.f_ca[1, 0]  # pushes apart
    # 45 at 2.75 m (spec §4.6 observations)
    assert float(repulsion_magnitude(2.75, exact.k_ca, exact.r_sav_m, exact.eps_m)) == pytest.approx(45.0)


def test_collision_term_is_continuous_at_r_sav():
    r = A4.r_sav_m
    inside = float(repulsion_magnitude(r - 1e-9, A4.k_ca, r, A4.eps_m))
    at = float(repulsion_magnitude(r, A4.k_ca, r, A4.eps_m))
    outside = float(repulsion_magnitude(r + 1e-9, A4.k_ca, r, A4.eps_m))
    assert at == 0.0 and outside == 0.0
    assert 0.0 <= inside < 1e-8
    # and it grows monotonically toward the centre
    d = np.linspace(0.1, r, 200)
    mag = repulsion_magnitude(d, A4.k_ca, r, A4.eps_m)
    assert np.all(np.diff(mag) < 0.0)


def test_clamp_keeps_direction_and_gives_f_max():
    p = np.array([[0.0, 0.0, -15.0]])
    s = np.array([[60.0, 80.0, -15.0]])  # 100 m away
    res = compute_field(p, s, A4)
    assert res.clamped[0]
    assert np.linalg.norm(res.f[0]) == pytest.approx(15.0)
    assert res.f[0] / 15.0 == pytest.approx(res.f_raw[0] / np.linalg.norm(res.f_raw[0]))
    small, flag = clamp(np.array([[1.0, 2.0, 2.0]]), 15.0)
    assert small[0] == pytest.approx([1.0, 2.0, 2.0]) and not flag[0]


def test_dynamic_cap_k_v():
    prm = replace(A4, k_v_s=0.5)
    p = np.array([[0.0, 0.0, -15.0]])
    s = np.array([[100.0, 0.0, -15.0]])
    res = compute_field(p, s, prm, vel_ned_m_s=np.array([[8.0, 0.0, 0.0]]))
    assert res.cap_m[0] == pytest.approx(19.0)
    assert np.linalg.norm(res.f[0]) == pytest.approx(19.0)


def test_speed_dependent_radius_k_sav():
    own = replace(A4, k_sav_s=1.0)
    p = np.array([[0.0, 0.0, -15.0], [12.0, 0.0, -15.0]])  # outside r_sav = 11
    v = np.array([[2.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    res = compute_field(p, p.copy(), own, vel_ned_m_s=v)
    assert res.r_sav_m == pytest.approx([13.0, 11.0])
    assert np.linalg.norm(res.f_ca[0]) > 0.0 and np.linalg.norm(res.f_ca[1]) == 0.0
    # closing: only the approaching pair's sphere grows
    closing = replace(A4, k_sav_s=1.0, sav_speed="closing")
    res = compute_field(p, p.copy(), closing, vel_ned_m_s=v)
    assert np.linalg.norm(res.f_ca[0]) > 0.0 and np.linalg.norm(res.f_ca[1]) > 0.0
    receding = compute_field(p, p.copy(), closing, vel_ned_m_s=-v)
    assert np.abs(receding.f_ca).max() == 0.0
    # closing speeds inside the deadband (velocity-estimate noise) do not grow the sphere
    near = np.array([[0.0, 0.0, -15.0], [11.3, 0.0, -15.0]])
    v_slow = np.array([[0.4, 0.0, 0.0], [0.0, 0.0, 0.0]])  # 0.4 m/s: r would be 11.4 > 11.3 without it
    assert np.abs(compute_field(near, near.copy(), closing, vel_ned_m_s=v_slow).f_ca).max() == 0.0
    no_band = replace(closing, sav_deadband_m_s=0.0)
    assert np.abs(compute_field(near, near.copy(), no_band, vel_ned_m_s=v_slow).f_ca).max() > 0.0
    # a pair 11.5 m apart closing at 1 m/s: r = 11 + 1.0 * (1.0 - 0.5) = 11.5 -> just outside
    q = np.array([[0.0, 0.0, -15.0], [11.49, 0.0, -15.0]])
    res = compute_field(q, q.copy(), closing, vel_ned_m_s=np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 0.0]]))
    expected = A4.k_ca / (11.49 + A4.eps_m) - A4.k_ca / (11.5 + A4.eps_m)
    assert np.linalg.norm(res.f_ca[0]) == pytest.approx(expected)


def test_obstacle_points_repel_like_vehicles():
    p = np.array([[0.0, 0.0, -15.0]])
    obs = np.array([[4.0, 0.0, -15.0], [40.0, 0.0, -15.0]])
    res = compute_field(p, p.copy(), A4, obstacles_ned_m=obs)
    expected = A4.k_oa / (4.0 + A4.eps_m) - A4.k_oa / (A4.r_sav_m + A4.eps_m)
    assert res.f_oa[0] == pytest.approx([-expected, 0.0, 0.0])
    assert np.linalg.norm(res.f[0]) == pytest.approx(15.0)  # clamped, full sum


def test_coincident_positions_have_a_deterministic_direction():
    p = np.array([[0.0, 0.0, -15.0], [0.0, 0.0, -15.0]])
    res = compute_field(p, p.copy(), A4)
    assert np.all(np.isfinite(res.f))
    assert res.f_ca[1, 0] > 0.0 > res.f_ca[0, 0]
    res = compute_field(p[:1], p[:1].copy(), A4, obstacles_ned_m=p[:1])
    assert res.f_oa[0, 2] < 0.0  # straight up


def test_vl_limit_f_vl_max():
    prm = replace(A4, f_vl_max_m=10.0)
    p = np.array([[0.0, 0.0, -15.0]])
    s = np.array([[0.0, 50.0, -15.0]])
    res = compute_field(p, s, prm)
    assert np.linalg.norm(res.f_vl[0]) == pytest.approx(10.0)


def test_vectorised_field_equals_the_per_vehicle_loop():
    rng = np.random.default_rng(3)
    n = 10
    p = rng.uniform(-20.0, 20.0, (n, 3))
    s = p + rng.normal(0.0, 6.0, (n, 3))
    obs = rng.uniform(-20.0, 20.0, (25, 3))
    res = compute_field(p, s, A4, obstacles_ned_m=obs)
    assert res.f == pytest.approx(_reference_field(p, s, A4, obs), abs=1e-9)
    assert res.f_raw == pytest.approx(res.f_vl + res.f_ij + res.f_ca + res.f_oa, abs=1e-12)


def test_inter_vehicle_term_is_the_per_pair_sum():
    prm = replace(A4, k_vl=0.0, k_ca=0.0)
    p = np.array([[0.0, 0.0, 0.0], [10.0, 0.0, 0.0], [0.0, 20.0, 0.0]])
    s = np.array([[0.0, 0.0, 0.0], [11.0, 0.0, 0.0], [0.0, 22.0, 0.0]])
    res = compute_field(p, s, prm)
    # vehicle 0: sum_j K_ij((p_j - p_0) - (s_j - s_0)) = 0.1 * ((-1, 0, 0) + (0, -2, 0))
    assert res.f_ij[0] == pytest.approx([-0.1, -0.2, 0.0])


def test_head_on_term_turns_both_vehicles_to_their_right():
    # two vehicles 8 m apart on the north axis, each with its slot behind the other (a swap)
    p = np.array([[4.0, 0.0, -15.0], [-4.0, 0.0, -15.0]])
    slots = np.array([[-10.0, 0.0, -15.0], [10.0, 0.0, -15.0]])
    params = FieldParams()  # the default has the head-on term (k_tan = 1)
    plain = compute_field(p, slots, replace(params, k_tan=0.0))
    turned = compute_field(p, slots, params)
    assert np.abs(plain.f_ca[:, 1]).max() == 0.0  # the source's repulsion: along the line only
    rep = A4.k_ca / (8.0 + A4.eps_m) - A4.k_ca / (11.0 + A4.eps_m)
    # vehicle 0 heads south (to its slot and to vehicle 1): right of south is west; vehicle 1: east
    assert turned.f_ca[0, 1] == pytest.approx(-rep) and turned.f_ca[1, 1] == pytest.approx(rep)
    assert turned.f_ca[:, 0] == pytest.approx(plain.f_ca[:, 0]) and np.all(turned.f_ca[:, 2] == 0.0)
    # a vehicle moving away from the other (slot on the far side) or sitting in its slot gets none
    away = compute_field(p, np.array([[10.0, 0.0, -15.0], [-4.0, 0.0, -15.0]]), params)
    assert np.abs(away.f_ca[:, 1]).max() == 0.0
