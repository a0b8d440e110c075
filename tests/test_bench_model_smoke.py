"""Smoke test of scripts/bench_model.py: it runs with tiny settings and reports sane numbers.

No timing thresholds here: the figures depend on the machine and its load.
"""

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "bench_model.py"
TINY = ["--seconds", "0.2", "--repeats", "1", "--no-jsbsim"]
TIMINGS = ("rhs_us", "airframe_us", "step_us", "loop_overhead_us")


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(SCRIPT), *args], capture_output=True, text=True,
                          timeout=120, cwd=SCRIPT.parents[1])


def _positive_finite(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v > 0


@pytest.fixture(scope="module")
def report():
    proc = _run(*TINY, "--json")
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)  # stdout is exactly one JSON object


def test_json_report_describes_the_machine_and_settings(report):
    m = report["machine"]
    for key in ("cpu_model", "python", "numpy", "platform", "date_utc"):
        assert isinstance(m[key], str) and m[key], key
    assert m["cores_logical"] >= 1 and m["cores_usable"] >= 1
    assert isinstance(m["loadavg_start"], list) and isinstance(m["loadavg_end"], list)
    assert report["settings"]["steps"] == 80 and report["settings"]["repeats"] == 1


def test_json_timings_are_positive_and_finite_at_both_trims(report):
    for cond in ("hover", "fwd20"):
        res = report["xcell"][cond]
        assert res["calls_per_repeat"] == 80
        for key in TIMINGS:
            for est in ("min", "median"):
                assert _positive_finite(res[key][est]), (cond, key, est)
        for est in ("best", "median"):
            assert _positive_finite(res["rtf"][est]), (cond, est)
        # the real-time factor is the step time seen from the other side
        assert res["rtf"]["best"] == pytest.approx(1e6 / (400 * res["step_us"]["min"]), rel=1e-9)


def test_json_trajectory_is_excited_not_a_frozen_trim(report):
    for cond in ("hover", "fwd20"):
        env = report["xcell"][cond]["envelope"]
        for name in ("q_deg_s", "omega_rad_s"):
            lo, hi = env[name]
            assert math.isfinite(lo) and math.isfinite(hi) and hi > lo, (cond, name)


def test_json_requirement_verdict_follows_the_worst_step_time(report):
    req = report["requirement"]
    worst = max(report["xcell"][c]["step_us"]["min"] for c in ("hover", "fwd20"))
    assert req["limit_us"] == 50.0
    assert req["worst_step_us"] == worst
    assert req["pass"] is (worst <= 50.0)


def test_no_jsbsim_flag_skips_the_comparison(report):
    assert "skipped" in report["jsbsim"] and "comparison" not in report


def test_text_report_ends_with_the_requirement_line():
    proc = _run(*TINY)
    assert proc.returncode == 0, proc.stderr
    last = proc.stdout.strip().splitlines()[-1]
    assert last.startswith("REQUIREMENT one 400 Hz RK4 step <= 50")
    assert ("PASS" in last) != ("FAIL" in last)


def test_strict_exit_code_matches_the_requirement_verdict():
    proc = _run(*TINY, "--json", "--strict")
    verdict = json.loads(proc.stdout)["requirement"]["pass"]
    assert proc.returncode == (0 if verdict else 1)


def test_jsbsim_comparison_reports_positive_finite_figures():
    pytest.importorskip("jsbsim")
    proc = _run("--seconds", "0.2", "--repeats", "1", "--json")
    assert proc.returncode == 0, proc.stderr
    rep = json.loads(proc.stdout)
    js = rep["jsbsim"]
    assert js["model"] == "c172x" and js["dt_s"] == pytest.approx(1 / 400)
    for est in ("min", "median"):
        assert _positive_finite(js["step_us"][est])
    assert _positive_finite(js["rtf"]["best"])
    for cond in ("hover", "fwd20"):
        assert _positive_finite(rep["comparison"]["step_ratio"][cond])


def test_missing_jsbsim_is_reported_and_skipped_with_exit_code_0():
    # sys.modules[name] = None makes `import jsbsim` raise ImportError, as on a machine without it
    shim = ("import runpy, sys; sys.modules['jsbsim'] = None; sys.argv = sys.argv[1:]; "
            "runpy.run_path(sys.argv[0], run_name='__main__')")
    proc = subprocess.run([sys.executable, "-c", shim, str(SCRIPT), "--seconds", "0.2", "--repeats", "1",
                           "--json"], capture_output=True, text=True, timeout=120, cwd=SCRIPT.parents[1])
    assert proc.returncode == 0, proc.stderr
    assert "jsbsim" in proc.stderr.lower() and "skipped" in proc.stderr
    assert "cannot import jsbsim" in json.loads(proc.stdout)["jsbsim"]["skipped"]
