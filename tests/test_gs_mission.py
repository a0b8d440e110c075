"""Mission files: every key checked, errors name the line and the key (issue 9 §5)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from groundstation.mission import MissionError, load_mission, loads_mission
from groundstation.obstacles import points_in_polygon_2d, sample_polygon, sample_polyline
from groundstation.params import SOURCE_FIELD_PARAMS

MISSIONS = Path(__file__).resolve().parents[1] / "groundstation" / "missions"
SHIPPED = sorted(MISSIONS.glob("*.toml"))


def test_the_shipped_missions_exist():
    names = {p.name for p in SHIPPED}
    assert {"source_four_step.toml", "s_h1_line_to_triangle_moving.toml", "s_h2_circle_swap.toml",
            "s_h3_power_line.toml", "wall_trap.toml"} <= names


@pytest.mark.parametrize("path", SHIPPED, ids=lambda p: p.name)
def test_every_shipped_mission_loads_and_checks_for_3_to_6_vehicles(path):
    for n in range(1, 7):
        m = load_mission(path, n_vehicles=n)
        assert m.steps and m.field.rate_hz > 0


def test_source_four_step_is_the_source_mission_with_table_a4():
    m = load_mission(MISSIONS / "source_four_step.toml")
    assert m.field == SOURCE_FIELD_PARAMS
    assert [s.formation for s in m.steps] == ["circle", "circle", "line", "triangle"]
    assert m.steps[0].leader_ned_m is None  # at the initial position (the centroid)
    assert m.steps[1].leader_ned_m == pytest.approx([15.0, 0.0, -15.0])  # north, east, UP -> NED
    assert m.steps[3].leader_ned_m == pytest.approx([100.0, 0.0, -20.0])
    assert m.minima.escape == "none"


def test_defaults_are_table_a4():
    m = loads_mission("[[step]]\nformation = 'line'\n")
    f = m.field
    assert (f.f_max_m, f.f_min_m, f.r_sav_m, f.k_vl, f.k_ij, f.k_ca, f.k_oa, f.rate_hz) == \
        (15.0, 2.0, 11.0, 1.0, 0.1, 165.0, 165.0, 10.0)
    assert (f.k_v_s, f.f_vl_max_m) == (0.0, 0.0)
    assert (f.k_sav_s, f.sav_speed, f.k_tan) == (3.0, "closing", 1.0)  # gs-fix: head-on protection on
    assert m.minima.detect and m.minima.escape == "tangent"


def test_k_oa_follows_k_ca_unless_given():
    assert loads_mission("[field]\nk_ca = 100.0\n[[step]]\nformation = 'line'\n").field.k_oa == 100.0
    assert loads_mission("[field]\nk_ca = 100.0\nk_oa = 50\n[[step]]\nformation = 'line'\n").field.k_oa == 50.0


def _error(text: str, n: int | None = None) -> MissionError:
    with pytest.raises(MissionError) as exc:
        loads_mission(text, "m.toml", n)
    return exc.value


GOOD_STEP = "[[step]]\nformation = 'circle'\nleader = [0.0, 0.0, 15.0]\n"


@pytest.mark.parametrize(("text", "line", "key"), [
    ("[field]\nf_max = 15.0\nfmax = 3\n" + GOOD_STEP, 3, "field.fmax"),                      # unknown key
    ("[fields]\nf_max = 1.0\n" + GOOD_STEP, 1, "fields"),                                    # unknown table
    ("[field]\nr_sav = 'eleven'\n" + GOOD_STEP, 2, "field.r_sav"),                           # wrong type
    ("[field]\nk_vl = true\n" + GOOD_STEP, 2, "field.k_vl"),                                 # bool is no number
    ("[field]\nf_max = nan\n" + GOOD_STEP, 2, "field.f_max"),                                # NaN
    ("[field]\nk_ca = inf\n" + GOOD_STEP, 2, "field.k_ca"),                                  # infinity
    ("[field]\nrate_hz = 0.0\n" + GOOD_STEP, 2, "field.rate_hz"),                            # range
    ("[field]\nk_ij = -0.1\n" + GOOD_STEP, 2, "field.k_ij"),
    ("[field]\nf_min = 20.0\n" + GOOD_STEP, 2, "field.f_min"),                               # f_min >= f_max
    ("[minima]\nescape = 'jump'\n" + GOOD_STEP, 2, "minima.escape"),
    ("[planner]\nyaw = 'spin'\n" + GOOD_STEP, 2, "planner.yaw"),
    (GOOD_STEP + "[[step]]\nformation = 'diamond'\n", 5, "step[1].formation"),               # unknown formation
    (GOOD_STEP + "[[step]]\nleader = [1.0, 2.0, 3.0]\n", 4, "step[1].formation"),            # missing formation
    (GOOD_STEP + "[[step]]\nformation = 'line'\nleader = [1.0, nan, 3.0]\n", 6, "step[1].leader"),
    (GOOD_STEP + "[[step]]\nformation = 'line'\nleader = [1.0, 2.0]\n", 6, "step[1].leader"),
    (GOOD_STEP + "[[step]]\nformation = 'line'\nleader_speed = 0\n", 6, "step[1].leader_speed"),
    (GOOD_STEP + "[[step]]\nformation = 'line'\nspeed = 3\n", 6, "step[1].speed"),
    (GOOD_STEP + "[[obstacle]]\npoints = [[0, 0, 1], [1, 1, 'x']]\n", 5, "obstacle[0].points"),
    (GOOD_STEP + "[[obstacle]]\npoints = [[0, 0, 1]]\nspacing = 6.0\n", 6, "obstacle[0].spacing"),
    (GOOD_STEP + "[[obstacle]]\nname = 'x'\n", 4, "obstacle[0].points"),                    # neither kind
    (GOOD_STEP + "[[obstacle]]\npolygon = [[0, 0, 1], [1, 0, 1]]\n", 5, "obstacle[0].polygon"),
    (GOOD_STEP + "[[obstacle]]\npolygon = [[0, 0, 0], [10, 0, 0], [10, 10, 0], [0, 10, 5]]\n", 5,
     "obstacle[0].polygon"),                                                                 # not planar
    ("[mission]\nvehicles = 0\n" + GOOD_STEP, 2, "mission.vehicles"),
    ("[mission]\norigin = [95.0, 0.0, 0.0]\n" + GOOD_STEP, 2, "mission.origin"),
])
def test_bad_missions_name_the_line_and_the_key(text, line, key):
    e = _error(text)
    assert (e.line, e.key) == (line, key), str(e)
    assert f"m.toml:{line}" in str(e) and key in str(e)


def test_no_step_and_bad_syntax():
    e = _error("[field]\nf_max = 15.0\n")
    assert e.key == "step"
    e = _error("[field]\nf_max = = 15.0\n")
    assert e.line == 2 and "TOML" in str(e)


def test_slots_overlapping_an_obstacle_are_refused_for_a_known_fleet_size():
    text = (GOOD_STEP + "[[step]]\nformation = 'line'\nleader = [50.0, 0.0, 15.0]\nheading_deg = 90\n"
            "[[obstacle]]\npoints = [[50.0, 12.0, 15.0], [50.0, 20.0, 15.0]]\n")
    m = loads_mission(text, "m.toml")  # fleet size unknown: no slot check
    assert len(m.obstacles) == 1
    e = _error(text, n=3)  # the line's slot 3 at east +11 is 1 m from the point at east 12
    assert (e.line, e.key) == (4, "step[1].leader")
    assert "r_sav/2" in str(e)
    with pytest.raises(MissionError):
        m.check_slots(3)
    loads_mission(text, "m.toml", n_vehicles=1)  # one vehicle sits at the leader: fine
    e = _error("[mission]\nvehicles = 3\n" + text)
    assert e.key == "step[1].leader"


def test_a_slot_pushed_by_an_obstacle_is_a_warning():
    text = (GOOD_STEP + "[[obstacle]]\npoints = [[0.0, 0.0, 24.0]]\n")  # 9 m above the leader
    m = loads_mission(text, "m.toml", n_vehicles=1)
    assert m.warnings and "may not be reached" in m.warnings[0]


def test_mission_coordinates_are_north_east_up():
    m = loads_mission(GOOD_STEP.replace("[0.0, 0.0, 15.0]", "[1.0, 2.0, 15.0]")
                      + "[[obstacle]]\npoints = [[40.0, -30.0, 12.0], [40.0, 30.0, 12.0]]\n")
    assert m.steps[0].leader_ned_m == pytest.approx([1.0, 2.0, -15.0])
    assert m.obstacles[0].vertices_ned_m[:, 2] == pytest.approx([-12.0, -12.0])
    assert m.steps[0].heading_rad is None


def test_heading_and_options_are_read():
    m = loads_mission("[minima]\nescape = 'none'\nt = 3.0\n[planner]\nyaw = 'travel'\n"
                      "[field]\nk_sav = 1.5\nsav_speed = 'closing'\nsav_deadband = 0.2\n"
                      "[[step]]\nformation = 'triangle'\nheading_deg = 90\nleader_speed = 2.5\nhold = 4\n")
    s = m.steps[0]
    assert s.heading_rad == pytest.approx(math.pi / 2) and s.leader_speed_m_s == 2.5 and s.hold_s == 4.0
    assert m.minima.escape == "none" and m.minima.t_s == 3.0 and m.planner.yaw == "travel"
    assert m.field.k_sav_s == 1.5 and m.field.sav_speed == "closing" and m.field.sav_deadband_m_s == 0.2


def test_unreadable_file(tmp_path):
    with pytest.raises(MissionError):
        load_mission(tmp_path / "missing.toml")


def test_polyline_sampling_respects_the_spacing():
    v = np.array([[0.0, 0.0, 0.0], [0.0, 23.0, 0.0], [7.0, 23.0, -3.0]])
    pts = sample_polyline(v, 5.5)
    gaps = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    assert gaps.max() <= 5.5 + 1e-12
    assert pts[0] == pytest.approx(v[0]) and pts[-1] == pytest.approx(v[-1])


def test_polygon_sampling_covers_the_wall():
    wall = np.array([[40.0, -25.0, 0.0], [40.0, 25.0, 0.0], [40.0, 25.0, -25.0], [40.0, -25.0, -25.0]])
    pts = sample_polygon(wall, 5.5)
    assert np.allclose(pts[:, 0], 40.0)  # in the wall's plane
    rng = np.random.default_rng(1)
    probe = np.column_stack([np.full(500, 40.0), rng.uniform(-25, 25, 500), rng.uniform(-25, 0, 500)])
    nearest = np.linalg.norm(probe[:, None, :] - pts[None, :, :], axis=2).min(axis=1)
    assert nearest.max() <= 5.5 * math.sqrt(0.5) + 1e-9  # every point of the wall near a sample


def test_points_in_polygon_even_odd():
    square = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 2.0], [0.0, 2.0]])
    inside = points_in_polygon_2d(np.array([[1.0, 1.0], [3.0, 1.0], [-0.5, 0.5]]), square)
    assert inside.tolist() == [True, False, False]


def test_lines_are_right_after_multi_line_values():
    text = ('[mission]\ndescription = """two\n[[step]]\nlines"""\n'
            "[[step]]\nformation = 'line'\n"
            "[[obstacle]]\npoints = [\n  [1.0, 2.0, 3.0],\n  [4.0, 5.0, 6.0],\n]\nspacing = 9.0\n")
    e = _error(text)
    assert (e.line, e.key) == (12, "obstacle[0].spacing")
    text = "[[step]]\nformation = 'line'\n[[step]]\nformation = 'line'\nleader = [\n1, 2,\n'x']\n"
    e = _error(text)
    assert (e.line, e.key) == (5, "step[1].leader")
