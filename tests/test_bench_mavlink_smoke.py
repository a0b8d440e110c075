"""Smoke test of scripts/bench_mavlink.py: it runs with tiny settings, reports sane figures and
leaves no process behind.

No timing thresholds here: the figures depend on the machine and its load.
"""

import json
import math
import socket
import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "bench_mavlink.py"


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
    assert s["quick"] is True and s["speedup"] == 1.0
    assert s["commands"] == 30 and s["param_repeats"] == 2 and s["mission_items"] == 50
    assert _positive_finite(s["gcs_period_s"])


def test_command_latency_series_are_complete_and_ordered(report):
    for name in ("back_to_back", "random_phase"):
        r = report["command_latency"][name]
        assert r["n"] == report["settings"]["commands"], name
        assert _positive_finite(r["min_ms"])
        assert r["min_ms"] <= r["p50_ms"] <= r["p99_ms"] <= r["max_ms"], name
        assert r["autopilot_versions_received"] == r["n"], name  # every request was served


def test_parameter_download_and_mission_figures_are_positive(report):
    p = report["param_download"]
    assert p["count"] > 0 and p["repeats"] == 2
    for key in ("median_s", "min_s", "max_s", "params_per_s"):
        assert _positive_finite(p[key]), key
    assert p["min_s"] <= p["median_s"] <= p["max_s"]
    mi = report["mission"]
    assert mi["items"] == 50
    for key in ("upload_s", "upload_ms_per_item", "download_s", "download_ms_per_item"):
        assert _positive_finite(mi[key]), key


def test_the_vehicle_was_started_and_stopped(report):
    v = report["vehicle"]
    assert _positive_finite(v["start_s"]) and v["system_id"] == v["instance"] + 1
    assert v["exit_code"] is not None
    # its process is gone, its autopilot's TCP server and its SITL's HIL port are free again
    try:
        cmdline = Path(f"/proc/{v['pid']}/cmdline").read_bytes()
    except OSError:
        cmdline = b""
    assert b"autopilot.cli.vehicle" not in cmdline
    with socket.socket() as s:
        assert s.connect_ex(("127.0.0.1", 5760 + 10 * v["instance"])) != 0
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 4560 + v["instance"]))
