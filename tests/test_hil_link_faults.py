"""HIL link faults (issue 13 item 4): the ``[hil_link]`` scenario section, the seeded fate of
each datagram, a real ``xcell-sitl`` in lockstep that keeps going through 10 % loss in both
directions with a bit-identical truth log, free-run under loss, and a real ``xcell-vehicle``
that hovers through 5 % loss (via ``scripts/bench_hil_loss.py``, its hover figures from the
SITL truth)."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from sitl.linkfaults import FROM_AUTOPILOT, TO_AUTOPILOT, DelayLine, LinkFaults, frame_identity
from sitl.scenario import HilLink, ScenarioError, parse_scenario
from sitl.truthlog import load_truth
from sitl.world.airframe import STEP_US
from tests.hil_client import LockstepClient

REPO = Path(__file__).resolve().parents[1]
BENCH = REPO / "scripts" / "bench_hil_loss.py"
T_END_US = 1_500_000


def _frame(msg_id: int, time_usec: int) -> bytes:
    """A MAVLink 2 frame header + payload starting with time_usec (enough for the fate)."""
    payload = time_usec.to_bytes(8, "little") + b"\x01" * 8
    return bytes([0xFD, len(payload), 0, 0, 0, 1, 1, msg_id & 0xFF, 0, 0]) + payload + b"\0\0"


def test_section_is_parsed_and_every_key_checked():
    s = parse_scenario("[hil_link]\nloss = 0.05\nduplicate = 0.01\ndelay_ms = 5\nreorder = true\n")
    assert s.hil_link == HilLink(0.05, 0.01, 5.0, True, "both") and s.hil_link.active
    assert not parse_scenario("").hil_link.active
    for bad, key in (("loss = 0.6", "loss"), ("loss = -0.1", "loss"), ("duplicate = \"x\"", "duplicate"),
                     ("delay_ms = 2000", "delay_ms"), ("reorder = 1", "reorder"),
                     ("reorder = true", "reorder"), ("direction = \"up\"", "direction"),
                     ("jitter = 1", "jitter")):
        with pytest.raises(ScenarioError) as ei:
            parse_scenario(f"[hil_link]\n{bad}\n", path="bad.toml")
        assert key in str(ei.value) and "bad.toml" in str(ei.value)
    with pytest.raises(ScenarioError):
        parse_scenario("hil_link = 3\n")


def test_fates_are_seeded_deterministic_and_at_the_configured_rates():
    cfg = HilLink(loss=0.1, duplicate=0.05, delay_ms=4.0, reorder=True)
    a, b, c = LinkFaults(cfg, seed=1), LinkFaults(cfg, seed=1), LinkFaults(cfg, seed=2)
    frames = [_frame(107, k * STEP_US) for k in range(20000)]
    fa = [a.fate(TO_AUTOPILOT, f) for f in frames]
    assert fa == [b.fate(TO_AUTOPILOT, f) for f in frames]       # same seed: same fates
    assert fa != [c.fate(TO_AUTOPILOT, f) for f in frames]       # another seed: others
    n = len(frames)
    lost = sum(f.lost for f in fa)
    dup = sum(len(f.delays_s) == 2 for f in fa)
    # binomial: 5 standard deviations
    assert abs(lost - 0.1 * n) < 5 * math.sqrt(n * 0.1 * 0.9)
    assert abs(dup - 0.05 * 0.9 * n) < 5 * math.sqrt(n * 0.045)
    delays = np.array([d for f in fa for d in f.delays_s])
    assert delays.min() >= 0.004 and delays.max() <= 0.008 and delays.std() > 0.0005  # reorder jitter
    assert a.counts[TO_AUTOPILOT]["offered"] == n and a.counts[TO_AUTOPILOT]["lost"] == lost
    # a resend of the same datagram is a new attempt: not lost for ever
    again = LinkFaults(HilLink(loss=0.5), seed=1)
    f = _frame(107, 12345)
    assert any(not again.fate(TO_AUTOPILOT, f).lost for _ in range(40))


def test_direction_and_frame_identity():
    only_up = LinkFaults(HilLink(loss=0.5, direction="from_autopilot"), seed=0)
    assert all(not only_up.fate(TO_AUTOPILOT, _frame(107, k)).lost for k in range(200))
    assert any(only_up.fate(FROM_AUTOPILOT, _frame(93, k)).lost for k in range(200))
    assert frame_identity(_frame(107, 777)) == (107, 777)
    assert frame_identity(b"\x00garbage") == (-1, None)
    line = DelayLine()
    line.push(2.0, b"b")
    line.push(1.0, b"a")
    line.push(2.0, b"c")
    assert line.next_due_s() == 1.0 and line.pop_due(1.5) == [b"a"] and line.pop_due(3.0) == [b"b", b"c"]


def _controls(t_usec: int) -> tuple:
    t = t_usec * 1e-6
    return (0.05 * math.sin(3.0 * t), 0.03 * math.cos(2.0 * t), 0.1, 0.0, 0.7)


def _fly_lockstep(start_sitl, tmp_path: Path, section: str, name: str):
    scen = tmp_path / f"{name}.toml"
    scen.write_text(section)
    run = start_sitl("--scenario", str(scen), speedup=0.0, seed=4)
    client = LockstepClient(run.instance)
    try:
        client.fly(T_END_US, _controls, True, wall_timeout_s=120)
        status = run.status()
        summary = run.stop()
    finally:
        client.close()
    _h, rec = load_truth(run.truth_path)
    return client, status, summary, rec


def test_lockstep_goes_through_10_percent_loss_with_a_bit_identical_truth_log(start_sitl, tmp_path):
    clean = _fly_lockstep(start_sitl, tmp_path, "", "clean")
    lossy = _fly_lockstep(start_sitl, tmp_path, "[hil_link]\nloss = 0.1\nduplicate = 0.02\n", "lossy")
    _c, status, summary, rec = lossy
    counts = summary["hil_link_faults"]
    assert counts[TO_AUTOPILOT]["lost"] > 50 and counts[FROM_AUTOPILOT]["lost"] > 30
    assert summary["resends"] > 50 and status["hil_link_faults"] is not None
    # every step was simulated with the client's answer for it: the same physics, bit for bit
    assert len(rec) == len(clean[3]) == T_END_US // STEP_US
    assert np.array_equal(rec.view(np.uint8), clean[3].view(np.uint8))
    # every step's HIL_SENSOR reached the client (the resends made up for the losses)
    assert [s.time_usec for s in lossy[0].sensors] == [s.time_usec for s in clean[0].sensors]


def usec_of(t_s: float) -> int:
    return int(round(t_s * 1e6))


def test_free_run_holds_the_last_controls_through_loss_and_fails_safe_when_they_stop(start_sitl, tmp_path):
    scen = tmp_path / "fr.toml"
    scen.write_text("[hil_link]\nloss = 0.3\ndelay_ms = 3\nreorder = true\n")
    run = start_sitl("--scenario", str(scen), "--free-run", speedup=1.0, seed=4)
    client = LockstepClient(run.instance)
    try:
        client.fly(usec_of(1.5), _controls, True, wall_timeout_s=30)
        during = run.stderr_text
        client.listen(1.5)  # the autopilot falls silent: past the 0.5 s timeout
        status = run.status()
    finally:
        client.close()
    summary = run.stop()
    assert summary["hil_link_faults"][FROM_AUTOPILOT]["lost"] > 20
    assert status["link"]["accepted"] > 100
    # one fail-safe before the first controls, none while 30 % of them were lost, one at the end
    assert during.count("no controls: fail-safe") == 1 and "controls back" in during
    assert run.stderr_text.count("no controls: fail-safe") == 2


@pytest.mark.slow  # ~65-80 s of wall time on a quiet machine: --runslow
def test_vehicle_hovers_through_5_percent_loss():
    """A real xcell-vehicle, lockstep, 5 % loss both ways: it takes off and hovers within
    1.5 m horizontally and 0.5 m vertically of its hover point (the perfect link's hover of this
    seed: ~0.7 m and ~0.12 m at most, GPS-limited)."""
    out = subprocess.run([sys.executable, str(BENCH), "--loss", "0.05", "--hold", "8", "--json"],
                         capture_output=True, text=True, timeout=900, cwd=REPO)
    assert out.returncode == 0, out.stderr[-3000:]
    (r,) = json.loads(out.stdout)["runs"]
    assert r["loss"] == 0.05 and r["hold_sim_s"] >= 8.0
    assert r["horiz_max_m"] < 1.5 and r["vert_max_m"] < 0.5, r
    assert r["sitl_link"]["stale"] >= 0 and r["n_records"] >= 8 * 50
