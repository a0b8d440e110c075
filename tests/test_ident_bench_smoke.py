"""Smoke test of scripts/bench_identify.py with tiny settings (no timing thresholds)."""

import json
import math
import subprocess
import sys
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "bench_identify.py"


def test_bench_identify_reports_every_method():
    proc = subprocess.run([sys.executable, str(SCRIPT), "--steps", "40", "--window", "50", "--json"],
                          capture_output=True, text=True, timeout=300, cwd=SCRIPT.parents[1])
    assert proc.returncode == 0, proc.stderr
    rep = json.loads(proc.stdout)
    assert rep["outputs"] == 8 and rep["window"] == 50
    for m in ("dm", "mdm", "rls"):
        row = rep["methods"][m]
        assert row["updates"] == 80
        for k in ("p50_ms", "p99_ms", "max_ms", "mean_ms", "core_share"):
            assert math.isfinite(row[k]) and row[k] >= 0.0
        assert row["p50_ms"] <= row["p99_ms"] <= row["max_ms"]
    assert isinstance(rep["pass"], bool) and rep["machine"]["cores_logical"] >= 1
