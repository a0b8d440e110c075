"""Smoke test of scripts/bench_field.py and scripts/fly_kinematic.py with tiny settings.

No timing thresholds here: the figures depend on the machine and its load.
"""

import json
import math
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _run(script: str, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(ROOT / "scripts" / script), *args], capture_output=True, text=True,
                          timeout=120, cwd=ROOT)


def test_bench_field_reports_every_size_and_case():
    proc = _run("bench_field.py", "--repeats", "1", "--calls", "2", "--sizes", "3,30", "--json")
    assert proc.returncode == 0, proc.stderr
    rep = json.loads(proc.stdout)
    assert rep["machine"]["cpu_model"] and isinstance(rep["machine"]["loadavg_end"], list)
    assert rep["tick_budget_us"] == 1e5
    rows = rep["results"]
    assert {(r["vehicles"], r["case"].split(" N=")[0]) for r in rows} == \
        {(n, c) for n in (3, 30) for c in ("field", "planner.update")}
    assert len(rows) == 6
    for r in rows:
        assert math.isfinite(r["us_min"]) and 0 < r["us_min"] <= r["us_median"]


def test_fly_kinematic_flies_a_shipped_mission(tmp_path):
    png = tmp_path / "s_h2.png"
    proc = _run("fly_kinematic.py", "groundstation/missions/s_h2_circle_swap.toml", "--png", str(png))
    assert proc.returncode == 0, proc.stderr
    assert "done: True" in proc.stdout and png.stat().st_size > 10_000
    bad = tmp_path / "bad.toml"
    bad.write_text("[[step]]\nformation = 'hexagon'\n")
    proc = _run("fly_kinematic.py", str(bad))
    assert proc.returncode == 2 and "bad.toml:2" in proc.stderr
