"""Process tests: the spec §5 scenarios flown by real fleets (SITL + autopilot per vehicle,
``xcell-fleet`` as ground station) over both transports, judged on the SITLs' truth logs.

By default each behaviour runs once, the transports alternating so both are covered; the rest
of the scenario x transport matrix is ``slow`` (``--runslow`` / XCELL_RUNSLOW=1), and so is S-H3
(~110 s of wall time on a quiet 2-core machine; the default suite must stay well under 20 min;
its kinematic counterpart is in tests/test_gs_planner.py). Lockstep (``--speedup 0``); each run
~1-2 min of wall time on a quiet 2-core machine. The vehicles disarm 1 s after touchdown
(``tests.fleet_run.FLEET_TEST_PARAMS``; the default 10 s is idle time on the ground). The
head-on swap is the ``head_on_runs`` pair (tests/conftest.py), shared with the
same-summary-at-any-speed-up test of tests/test_fleet_behaviour.py.
"""

from __future__ import annotations

import pytest

from tests.fleet_run import MISSIONS, assert_converged, run_fleet, skip_unless_runslow, vehicle_errors

DEFAULT_TRANSPORT = {"s_h1": "zenoh", "s_h2": "udp", "s_h3": "udp", "wall": "zenoh"}
#: scenarios whose every transport is slow-only (budget of the default suite)
SLOW_ONLY = {"s_h3"}
MISSION_FILE = {"s_h1": "s_h1_line_to_triangle_moving.toml", "s_h2": "s_h2_circle_swap.toml",
                "s_h3": "s_h3_power_line.toml", "wall": "wall_trap.toml"}


def _cases(names):
    out = []
    for name in names:
        for transport in ("udp", "zenoh"):
            default = DEFAULT_TRANSPORT[name] == transport and name not in SLOW_ONLY
            marks = () if default else (pytest.mark.slow,)
            out.append(pytest.param(name, transport, marks=marks, id=f"{name}-{transport}"))
    return out


def _fly(request, tmp_path, name, transport):
    if request.node.get_closest_marker("slow"):
        skip_unless_runslow(request.config)
    # a trapped or stalled fleet gives up after 240 s of sim time (the missions need < 120 s)
    rc, out, summary = run_fleet(MISSIONS / MISSION_FILE[name], tmp_path, transport, extra=["--max-mission-s", "240"])
    assert summary is not None, f"no summary (exit {rc}):\n{out[-3000:]}\n{vehicle_errors(tmp_path)}"
    assert summary["transport"] == transport
    return rc, out, summary


@pytest.mark.parametrize(("name", "transport"), _cases(["s_h1", "s_h2"]))
def test_formation_changes_converge_without_close_passes(request, tmp_path, name, transport):
    """S-H1 (line -> triangle while moving) and S-H2 (circle rotated 180 deg): every step
    reached within F_min, no pair ever closer than 0.5 r_sav (truth)."""
    rc, out, summary = _fly(request, tmp_path, name, transport)
    assert_converged(summary, out)
    assert rc == 0, out[-2000:]


@pytest.mark.parametrize(("name", "transport"), _cases(["s_h3"]))
def test_power_line_is_passed_at_a_safe_distance(request, tmp_path, name, transport):
    """S-H3: the fleet crosses the power line and reaches the far side; no vehicle comes
    within 0.5 r_sav of a line point (truth)."""
    rc, out, summary = _fly(request, tmp_path, name, transport)
    assert_converged(summary, out)
    assert summary["min_obstacle_distance_m"] is not None
    assert summary["min_obstacle_distance_m"] >= 0.5 * summary["r_sav_m"], summary


@pytest.mark.parametrize(("name", "transport"), _cases(["wall"]))
def test_wall_fires_the_minimum_detector_and_the_escape_gets_past(request, tmp_path, name, transport):
    """The wall traps the fleet (the source's known limitation): the detector fires, the
    tangential escape leads the fleet around, and the destination behind the wall is reached."""
    rc, out, summary = _fly(request, tmp_path, name, transport)
    assert summary["local_minima"]["detections"] >= 1, summary["local_minima"]
    assert summary["local_minima"]["escapes"] >= 1, summary["local_minima"]
    assert_converged(summary, out)
    assert summary["min_obstacle_distance_m"] >= 0.5 * summary["r_sav_m"], summary


def test_head_on_swap_is_held_apart_by_the_default_field(head_on_runs):
    """Two real vehicles swapping places head-on (``tests.fleet_run.HEAD_ON_MISSION``, UDP) with
    the default [field] (closing-speed radius k_sav = 3 s, right-hand head-on term k_tan = 1):
    step reached, never closer than 0.5 r_sav (truth) - in the lockstep run and in its twin paced
    at real time (the ``head_on_runs`` pair, shared with the same-summary test)."""
    for speedup in (0.0, 1.0):
        rc, out, summary, d = head_on_runs[speedup]
        assert summary is not None, f"no summary (exit {rc}):\n{out[-3000:]}\n{vehicle_errors(d)}"
        assert summary["transport"] == "udp"
        assert_converged(summary, out)
        assert rc == 0, out[-2000:]
