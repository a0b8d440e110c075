"""Formation geometry (spec §4.5, validation tests §7.2 items 1-3 and 8)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from groundstation import formation as fm


def _nearest_neighbour_m(o: np.ndarray) -> np.ndarray:
    d = np.linalg.norm(o[:, None, :] - o[None, :, :], axis=2)
    np.fill_diagonal(d, np.inf)
    return d.min(axis=1)


def test_circle_radius_n3_rsav11():
    assert fm.circle_radius_m(3, 11.0) == pytest.approx(6.3509, abs=5e-5)
    o = fm.circle_offsets(3, 11.0)
    assert np.linalg.norm(o, axis=1) == pytest.approx([6.3509] * 3, abs=5e-5)


def test_circle_radius_n6_is_rsav():
    assert fm.circle_radius_m(6, 11.0) == pytest.approx(11.0, rel=1e-12)


@pytest.mark.parametrize("n", [2, 3, 4, 5, 6, 7, 10])
def test_circle_neighbour_chord_is_rsav(n):
    o = fm.circle_offsets(n, 11.0)
    chords = np.linalg.norm(o - np.roll(o, -1, axis=0), axis=1)
    assert chords == pytest.approx([11.0] * n, rel=1e-12)
    assert np.all(o[:, 2] == 0.0)
    assert o.mean(axis=0) == pytest.approx([0.0, 0.0, 0.0], abs=1e-9)  # the VL is the centre


def test_circle_slot_angles_follow_6_14():
    o = fm.circle_offsets(4, 11.0)
    expected = np.radians([90.0, 180.0, 270.0, 360.0])
    assert o[:, 0] == pytest.approx(fm.circle_radius_m(4, 11.0) * np.cos(expected), abs=1e-9)
    assert o[:, 1] == pytest.approx(fm.circle_radius_m(4, 11.0) * np.sin(expected), abs=1e-9)


def test_single_vehicle_sits_at_the_leader():
    for name in fm.FORMATIONS:
        assert fm.slot_offsets(name, 1, 11.0, 0.7) == pytest.approx(np.zeros((1, 3)))


def test_triangle_rows_printed_and_integer_formula_agree():
    assert [fm.triangle_row_source(i) for i in range(1, 7)] == [1, 2, 2, 3, 3, 3]
    for i in range(1, 2000):
        assert fm.triangle_row(i) == fm.triangle_row_source(i)


def test_triangle_table_n6_rsav1():
    expected = np.array([[0, 0], [-0.5, -0.866], [0.5, -0.866], [-1, -1.732], [0, -1.732], [1, -1.732]])
    o = fm.triangle_offsets(6, 1.0)
    assert o[:, :2] == pytest.approx(expected, abs=5e-4)
    assert np.all(o[:, 2] == 0.0)
    assert _nearest_neighbour_m(o) == pytest.approx([1.0] * 6, rel=1e-12)


def test_triangle_corrected_m_puts_vehicle_one_at_the_leader():
    # AMBIG-23: m(i) = i - j(l(i) - 1) - 1; the printed "+1" would put vehicle 1 one r_sav off the VL
    assert [fm.triangle_position_in_row(i) for i in range(1, 7)] == [0, 0, 1, 0, 1, 2]
    assert fm.triangle_offsets(10, 11.0)[0] == pytest.approx([0.0, 0.0, 0.0])


@pytest.mark.parametrize("n", [3, 4, 6, 10, 15])
def test_triangle_is_an_equilateral_lattice(n):
    o = fm.triangle_offsets(n, 11.0)
    assert _nearest_neighbour_m(o) == pytest.approx([11.0] * n, rel=1e-12)


def test_line_offsets_n3_rsav11():
    o = fm.line_offsets(3, 11.0)
    assert o == pytest.approx(np.array([[-11.0, 0, 0], [0, 0, 0], [11.0, 0, 0]]))


@pytest.mark.parametrize("name", fm.FORMATIONS)
def test_rotation_is_about_the_centroid(name):
    o = fm.source_offsets(name, 6, 11.0)
    r = fm.rotate_about_centroid(o, math.radians(37.0))
    assert r.mean(axis=0) == pytest.approx(o.mean(axis=0), abs=1e-12)
    # distances between slots are kept
    d0 = np.linalg.norm(o[:, None] - o[None], axis=2)
    d1 = np.linalg.norm(r[:, None] - r[None], axis=2)
    assert d1 == pytest.approx(d0, abs=1e-9)


def test_rotating_the_triangle_moves_its_slots_relative_to_the_leader():
    o = fm.triangle_offsets(3, 11.0)
    r = fm.rotate_about_centroid(o, math.pi)
    cm = o.mean(axis=0)
    assert r[0] == pytest.approx(2 * cm - o[0])  # the apex mirrored through the centroid
    assert np.linalg.norm(r[0]) == pytest.approx(2 * 11.0 / math.sqrt(3.0))


def test_heading_is_the_direction_of_the_front():
    # triangle: the un-rotated apex points east (+y), which is heading 90 deg
    assert fm.slot_offsets("triangle", 3, 11.0, math.pi / 2) == pytest.approx(fm.triangle_offsets(3, 11.0))
    o = fm.slot_offsets("triangle", 3, 11.0, 0.0)
    rear = o[1:].mean(axis=0)
    assert math.degrees(math.atan2(o[0, 1] - rear[1], o[0, 0] - rear[0])) == pytest.approx(0.0, abs=1e-9)
    # line: along the heading, slot N in front
    o = fm.slot_offsets("line", 3, 11.0, math.radians(90.0))
    assert o[2] == pytest.approx([0.0, 11.0, 0.0], abs=1e-12)
    # circle: slot N on the heading
    o = fm.slot_offsets("circle", 3, 11.0, math.radians(45.0))
    assert math.degrees(math.atan2(o[2, 1], o[2, 0])) == pytest.approx(45.0)


def test_slots_are_assigned_by_ascending_system_id():
    assert fm.assign_slots([7, 2, 5]) == {2: 0, 5: 1, 7: 2}


def test_bad_input_is_refused():
    with pytest.raises(ValueError):
        fm.source_offsets("diamond", 3, 11.0)
    with pytest.raises(ValueError):
        fm.circle_offsets(0, 11.0)
    with pytest.raises(ValueError):
        fm.triangle_row(0)
