"""Smoke test of scripts/bench_zenoh.py: it runs with tiny settings (and 5 fleet ticks on a real
vehicle), every message arrives on both transports and the report is complete. No timing
thresholds (machine-dependent)."""

import json
import math
import subprocess
import sys
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "bench_zenoh.py"


def test_bench_zenoh_quick_report():
    proc = subprocess.run([sys.executable, str(SCRIPT), "--quick", "--vehicle-ticks", "5", "--json"],
                          capture_output=True, text=True, timeout=240, cwd=SCRIPT.parents[1])
    assert proc.returncode == 0, proc.stderr
    r = json.loads(proc.stdout)
    assert r["settings"]["count"] == 50
    assert r["machine"]["cores_logical"] >= 1 and isinstance(r["machine"]["loadavg_end"], list)
    for kind in ("udp", "zenoh"):
        k = r[kind]
        assert k["received"] == 50 and k["lost"] == 0, k
        assert 0 < k["p50_us"] <= k["p99_us"] <= k["max_us"] and math.isfinite(k["max_us"])
    a = r["added_zenoh_minus_udp_us"]
    assert a["p50"] == r["zenoh"]["p50_us"] - r["udp"]["p50_us"]
    t = r["fleet_ticks"]  # the fleet clock on a real vehicle, 5 ticks per transport
    assert t["ticks"] == 5
    for kind in ("udp", "zenoh"):
        k = t[kind]
        assert 0 < k["release_to_state_p50_ms"] <= k["tick_wall_p50_ms"]  # each turn is inside its tick
        assert k["sim_over_wall"] > 0 and math.isfinite(k["clock_cost_per_tick_ms"])
    assert t["baseline"]["tick_wall_ms"] > 0
