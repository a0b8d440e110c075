"""Smoke test of scripts/bench_vehicle.py: it runs with tiny settings, reports sane figures and
leaves no process behind.

No timing thresholds here: the figures depend on the machine and its load.
"""

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "bench_vehicle.py"
BASE_INSTANCE = 90  # away from the benchmark's default 80.. so both may run at once
PHASES = ["guided+arm", "rotor run-up", "climb", "hover", "leg", "land+disarm"]


def _positive_finite(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v > 0


def _cmdline(pid: int) -> list[str] | None:
    """The argv of a live process, None if there is none (or it is a zombie)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            if f.read().rsplit(")", 1)[1].split()[0] == "Z":
                return None
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            return [a.decode(errors="replace") for a in f.read().split(b"\0") if a]
    except (OSError, IndexError):
        return None


def _vehicle_processes(instances: set[int]) -> list[tuple[int, list[str]]]:
    """Live xcell-sitl / xcell-autopilot processes of the given instance numbers."""
    out = []
    for name in os.listdir("/proc"):
        if not name.isdigit():
            continue
        argv = _cmdline(int(name))
        if not argv or not any("sitl" in a or "autopilot" in a for a in argv) or "--instance" not in argv:
            continue
        i = argv.index("--instance")
        if i + 1 < len(argv) and argv[i + 1].isdigit() and int(argv[i + 1]) in instances:
            out.append((int(name), argv))
    return out


@pytest.fixture(scope="module")
def report():
    proc = subprocess.Popen([sys.executable, str(SCRIPT), "--quick", "--json", "--base-instance", str(BASE_INSTANCE)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=SCRIPT.parents[1])
    try:
        stdout, stderr = proc.communicate(timeout=240)
    except subprocess.TimeoutExpired:
        proc.terminate()  # the script stops its children on SIGTERM
        stdout, stderr = proc.communicate(timeout=60)
        pytest.fail(f"bench_vehicle.py --quick did not finish in 240 s:\n{stderr[-3000:]}")
    assert proc.returncode == 0, stderr[-3000:]
    return json.loads(stdout)  # stdout is exactly one JSON object


def test_report_describes_the_machine_and_the_settings(report):
    m = report["machine"]
    for key in ("cpu_model", "python", "platform", "date_utc"):
        assert isinstance(m[key], str) and m[key], key
    assert m["cores_logical"] >= 1 and m["cores_usable"] >= 1
    assert isinstance(m["loadavg_start"], list) and isinstance(m["loadavg_end"], list)
    s = report["settings"]
    assert s["quick"] is True and s["fleet"] == [1, 2] and s["base_instance"] == BASE_INSTANCE
    for key in ("takeoff_alt_m", "leg_m", "leg_speed_m_s", "p99_limit_ms"):
        assert _positive_finite(s[key]), key
    assert all(_positive_finite(hz) for hz in s["stream_rates_hz"].values())


def test_single_flight_completes_every_phase_with_positive_figures(report):
    f = report["flight"]
    assert f["ok"] is True, f.get("error")
    assert f["instance"] >= BASE_INSTANCE
    for key in ("sim_s", "wall_s", "rtf"):
        assert _positive_finite(f[key]), key
    assert f["rtf"] == pytest.approx(f["sim_s"] / f["wall_s"])
    assert [p["phase"] for p in f["phases"]] == PHASES
    for p in f["phases"]:
        assert p["sim_s"] >= 0 and _positive_finite(p["wall_s"]), p
    assert sum(p["sim_s"] for p in f["phases"]) == pytest.approx(f["sim_s"])
    assert sum(p["wall_s"] for p in f["phases"]) == pytest.approx(f["wall_s"])
    # the rotor run-up alone is ~10 s of sim time; the landing from 2 m takes several seconds
    assert f["phases"][1]["sim_s"] > 5.0 and f["phases"][-1]["sim_s"] > 2.0
    assert f["phases"][4]["max_speed_m_s"] > 0
    assert _positive_finite(f["cpu_us_per_step"]["sitl"]) and _positive_finite(f["cpu_us_per_step"]["autopilot"])
    sitl = f["sitl"]
    assert sitl["steps"] > 0 and _positive_finite(sitl["rtf"]) and sitl["resends"] >= 0
    assert sitl["sim_s"] >= f["sim_s"]  # the SITL ran at least as long as the flight


def test_fleet_figures_come_from_every_instance(report):
    fleet = report["fleet"]
    runs = fleet["runs"]
    counts = report["settings"]["fleet"]
    assert [r["vehicles"] for r in runs] == counts[:len(runs)] and runs
    assert all(r["ok"] for r in runs[:-1])  # it stops at the first count that fails
    assert runs[-1]["ok"] is False or len(runs) == len(counts)
    for r in runs:
        per = r["per_instance"]
        assert len(per) == r["vehicles"] == len({p["instance"] for p in per})
        assert all(p["instance"] >= BASE_INSTANCE for p in per)
        for p in per:
            assert p["flew"] is True, p.get("error")
            assert p["n"] > 0 and p["steps"] > 0 and _positive_finite(p["rtf"])
            assert 0 <= p["p50_ms"] <= p["p99_ms"] <= p["max_ms"]
            assert p["reanchors"] >= 0 and p["resends"] >= 0
            assert p["extra_reanchors"] == max(0, p["reanchors"] - 1)
        assert r["worst_p99_ms"] == max(p["p99_ms"] for p in per)
        assert r["ok"] is (not r["reasons"])
        assert _positive_finite(r["cpu"]["sitl_s"]) and _positive_finite(r["cpu"]["autopilot_s"])
    ok = [r["vehicles"] for r in runs if r["ok"]]
    assert fleet["largest_ok"] == (max(ok) if ok else 0)


def test_requirement_verdicts_follow_the_figures(report):
    flight_req, fleet_req, fast_req, autopilot_req = report["requirements"]
    f = report["flight"]
    assert flight_req["pass"] is (f["ok"] and f["rtf"] >= 5.0)
    assert fleet_req["pass"] is (report["fleet"]["largest_ok"] >= 4)
    assert fleet_req["pass"] is False  # quick runs at most 2 vehicles
    assert fast_req["pass"] is (f["ok"] and f["rtf"] >= 30.0)
    st = report["stages"]
    assert autopilot_req["pass"] is (st["ok"] and st["staged"]["cpu_us_per_step"] <= 80.0)


def test_autopilot_stages_add_up(report):
    """The in-process autopilot's per-stage split: every stage ran, the stages and the loop's
    own share add up to the measured CPU per step, and the telemetry table is complete."""
    st = report["stages"]
    assert st["ok"] is True, st.get("error")
    staged = st["staged"]
    assert staged["kernels"] == {"navigation": "c", "controller": "c", "observer": "c"}
    assert staged["steps"] > 500 and _positive_finite(staged["cpu_us_per_step"])
    us, calls = staged["stages_us"], staged["stage_calls_per_step"]
    for key in ("socket_io", "hil_decode", "ekf_predict", "ekf_updates", "flight_core", "mavlink_services",
                "hil_encode"):
        assert _positive_finite(us[key]) and calls[key] > 0, key
    assert calls["ekf_predict"] == pytest.approx(1.0, abs=0.01)  # one IMU sample per step
    assert sum(us.values()) + staged["unattributed_us"] == pytest.approx(staged["cpu_us_per_step"])
    rows = staged["telemetry"]["rows"]
    assert {r["name"] for r in rows} >= {"HEARTBEAT", "ATTITUDE", "GLOBAL_POSITION_INT"}
    assert all(_positive_finite(r["us_per_s_one_link"]) for r in rows if "build_us" in r)


def test_no_process_is_left_behind(report):
    started = report["processes"]["started"]
    # single flight: a SITL and an autopilot; each fleet run: two per vehicle
    assert len(started) == 2 + 2 * sum(r["vehicles"] for r in report["fleet"]["runs"])
    assert report["processes"]["left_running"] == []
    alive = [(pid, argv) for pid in started if (argv := _cmdline(pid)) and any("xcell" in a or "sitl" in a
                                                                                for a in argv)]
    assert alive == []
    instances = {report["flight"]["instance"]} | {p["instance"] for r in report["fleet"]["runs"]
                                                  for p in r["per_instance"]}
    assert _vehicle_processes(instances) == []
