"""Smoke test of scripts/bench_sitl.py: it runs with tiny settings and reports sane figures.

No timing thresholds here: the figures depend on the machine and its load.
"""

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "bench_sitl.py"


def _positive_finite(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v > 0


@pytest.fixture(scope="module")
def report():
    proc = subprocess.run([sys.executable, str(SCRIPT), "--quick", "--json"], capture_output=True,
                          text=True, timeout=180, cwd=SCRIPT.parents[1])
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)  # stdout is exactly one JSON object


def test_report_describes_the_machine_and_the_settings(report):
    m = report["machine"]
    for key in ("cpu_model", "python", "platform", "date_utc"):
        assert isinstance(m[key], str) and m[key], key
    assert m["cores_logical"] >= 1 and m["cores_usable"] >= 1
    assert isinstance(m["loadavg_start"], list) and isinstance(m["loadavg_end"], list)
    s = report["settings"]
    assert s["quick"] is True and s["instances"] == [1, 2]
    assert _positive_finite(s["lockstep_seconds"]) and _positive_finite(s["pacing_seconds"])


def test_lockstep_figures_are_positive_for_both_profiles(report):
    for profile in ("parked", "flight"):
        r = report["lockstep"][profile]
        for key in ("sim_s", "wall_s", "rtf", "sitl_rtf"):
            assert _positive_finite(r[key]), (profile, key)
        assert r["rtf"] == pytest.approx(r["sim_s"] / r["wall_s"])
        assert r["steps"] == r["sitl_steps"] == round(r["sim_s"] * 400) + 1
    assert report["lockstep"]["parked"]["airborne_fraction"] == 0.0
    assert report["lockstep"]["flight"]["airborne_fraction"] > 0.0


def test_pacing_figures_come_from_every_instance(report):
    assert [r["instances"] for r in report["pacing"]] == [1, 2]
    for r in report["pacing"]:
        assert len(r["per_instance"]) == r["instances"]
        assert len({p["instance"] for p in r["per_instance"]}) == r["instances"]
        for p in r["per_instance"]:
            assert p["n"] > 0 and p["steps"] > 0
            assert 0 <= p["p50_ms"] <= p["p99_ms"] <= p["max_ms"]
        assert r["worst_p99_ms"] == max(p["p99_ms"] for p in r["per_instance"])
        assert _positive_finite(r["client_rtf_min"])


def test_requirement_verdict_follows_the_measured_rtf(report):
    (req,) = [r for r in report["requirements"] if "lockstep" in r["text"]]
    assert req["pass"] is (report["lockstep"]["parked"]["rtf"] >= 20.0)


def test_cpu_per_step_and_stage_costs_are_reported(report):
    cpu = report["cpu"]["this"]
    assert _positive_finite(cpu["cpu_us_per_step"]) and cpu["steps_measured"] > 0
    assert cpu["wakeups_per_step"] >= 0 and cpu["cpu_us_per_step_runs"] == [cpu["cpu_us_per_step"]]
    st = report["stages"]["this"]
    assert set(st["us_per_step"]) == {"physics", "sensors", "HIL encode", "socket send", "truth log",
                                      "socket receive", "HIL decode"}
    assert all(v >= 0 for v in st["us_per_step"].values())
    assert st["sum_us"] == pytest.approx(sum(st["us_per_step"].values()))
    assert st["steps"] == 400 and 0 <= st["steps_left_out"] < st["steps"]
    (goal,) = [r for r in report["requirements"] if r["text"].startswith("SITL us/step <= 40")]
    assert goal["pass"] is (cpu["cpu_us_per_step"] <= 40.0)
