"""Bounded logs (issue 13 item 7): the truth log at 50 Hz by default (full rate on request), the
size/count cap on the log directory with the oldest removed first, the low-disk warning, the
.tlog files under the same cap, and loaders that still read full-rate (old default) logs.

Real ``xcell-sitl`` processes (free-run, a couple of sim seconds, no autopilot needed), a real
``LinkManager`` writing real tlogs, real files."""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import numpy as np
import pytest

from autopilot.cli.vehicle import build_parser as vehicle_parser
from autopilot.cli.vehicle import child_commands
from autopilot.mavlink.links import LinkManager
from sitl.cli.sitl import truth_log_every
from sitl.logcap import LogCap, LogFile, plan_removals, prune_logs
from sitl.truthlog import TruthLogWriter, load_truth, standard_columns

STEP_S = 1.0 / 400.0


def _old_file(path: Path, size_bytes: int, age_s: float) -> Path:
    path.write_bytes(b"\0" * size_bytes)
    t = time.time() - age_s
    os.utime(path, (t, t))
    return path


def _summary(proc) -> dict:
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout.strip().splitlines()[-1])


def test_plan_removes_oldest_first_and_never_a_kept_file():
    files = [LogFile(f"/l/{k}.truth", 10**6, float(k)) for k in range(6)]  # 0 oldest
    out, over = plan_removals(files, max_mb=3.5, max_files=0, keep=["/l/0.truth"])
    assert out == ["/l/1.truth", "/l/2.truth", "/l/3.truth"] and not over
    out, over = plan_removals(files, max_mb=0, max_files=2)
    assert out == [f"/l/{k}.truth" for k in range(4)] and not over
    out, over = plan_removals(files[:1], max_mb=0.5, max_files=0, keep=["/l/0.truth"])
    assert out == [] and over  # the file being written alone breaks the cap: reported, kept
    assert plan_removals(files, 0, 0) == ([], False)  # no caps


def test_truth_log_rate_argument_is_checked():
    assert truth_log_every(50.0, False) == 8 and truth_log_every(400.0, False) == 1
    assert truth_log_every(50.0, True) == 1
    for bad in (0.0, -5.0, 401.0, 30.0, float("nan")):
        with pytest.raises(ValueError):
            truth_log_every(bad, False)


def test_sitl_truth_log_is_50_hz_by_default_and_full_on_request(run_sitl_cli_many, tmp_path):
    base = ["--free-run", "--speedup", "0", "--duration", "2"]
    res = run_sitl_cli_many({"default": [*base, "--log-dir", str(tmp_path / "a")],
                             "full": [*base, "--log-dir", str(tmp_path / "b"), "--truth-log-full"],
                             "bad": [*base, "--log-dir", str(tmp_path / "c"), "--truth-log-hz", "30"]},
                            tmp_path)
    h50, r50 = load_truth(_summary(res["default"])["truth_log"])
    hfull, rfull = load_truth(_summary(res["full"])["truth_log"])
    assert h50["decimation"] == 8 and hfull["decimation"] == 1
    assert len(r50) == 100 and len(rfull) == 800
    assert np.allclose(np.diff(r50["t_s"]), 8 * STEP_S) and r50["t_s"][0] == 0.0
    # the 50 Hz records are exactly every 8th full-rate record (same seed, same physics)
    assert np.array_equal(r50["t_s"], rfull["t_s"][::8])
    assert np.array_equal(r50["omega"], rfull["omega"][::8])
    size50 = os.path.getsize(_summary(res["default"])["truth_log"])
    sizefull = os.path.getsize(_summary(res["full"])["truth_log"])
    assert sizefull > 7 * size50
    assert res["bad"].returncode == 2 and "--truth-log-hz" in res["bad"].stderr


def test_sitl_removes_the_oldest_logs_beyond_the_cap_and_leaves_other_files(run_sitl_cli_many, tmp_path):
    logs = tmp_path / "logs"
    logs.mkdir()
    old = [_old_file(logs / f"sitl-9-seed0-2026010{k}T000000Z.truth", 400_000, 1000.0 - k) for k in range(5)]
    tlog = _old_file(logs / "sys10_tcp5850-1.tlog", 400_000, 2000.0)  # the very oldest
    other = _old_file(logs / "vehicle-9.stderr", 900_000, 5000.0)   # not a log: never counted
    res = run_sitl_cli_many({"run": ["--free-run", "--speedup", "0", "--duration", "1",
                                     "--log-dir", str(logs), "--log-max-mb", "1.3"]}, tmp_path)
    new = Path(_summary(res["run"])["truth_log"])
    assert new.exists() and other.exists()
    # 6 x 0.4 MB > 1.3 MB: the three oldest go (the tlog first), 1.2 MB + the new ~25 KB stay
    assert not tlog.exists() and not old[0].exists() and not old[1].exists()
    assert old[2].exists() and old[3].exists() and old[4].exists()
    assert "log cap" in res["run"].stderr and "removed 3 oldest" in res["run"].stderr


def test_count_cap_and_low_disk_warning(tmp_path):
    for k in range(5):
        _old_file(tmp_path / f"x{k}.tlog", 10, 100.0 - k)
    warnings: list[str] = []
    cap = LogCap(tmp_path, max_mb=0, max_files=2, warn=warnings.append, min_free_mb=1e12)
    cap.check(0.0)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x3.tlog", "x4.tlog"]
    assert any("low disk space" in w for w in warnings)
    n = len(warnings)
    cap.check(10.0)  # within a minute of sim time: nothing checked again
    cap.check(70.0)  # checked, still low: not repeated
    assert len(warnings) == n
    with pytest.raises(ValueError):
        LogCap(tmp_path, max_mb=-1)


def test_tlogs_follow_the_same_cap_and_open_ones_are_kept(tmp_path):
    old = [_old_file(tmp_path / f"sys3_udpout1455{k}.tlog", 300_000, 500.0 - k) for k in range(4)]
    mgr = LinkManager(3, 1, tmp_path)
    mgr.add_url("udpin:127.0.0.1:0")
    mine = next(iter(mgr)).tlog.path
    mgr.log_cap = LogCap(tmp_path, max_mb=0.7, max_files=0)
    for t in (0.0, 1.0, 2.0):
        mgr.flush(t)
    assert mine.exists()
    assert [p.exists() for p in old] == [False, False, True, True]
    mgr.close()
    assert prune_logs(tmp_path, 0.0, 1) == [str(old[2]), str(old[3])]  # a later start: oldest first
    assert mine.exists()


def test_loaders_read_full_rate_logs_of_the_old_default(tmp_path):
    """A full-rate (decimation 1, the old default) log and a 50 Hz one of the same trajectory:
    both load, and the trajectory readers agree."""
    from groundstation.report import truth_track_fleet
    from sitl.common.geodesy import LocalFrame

    n_extra = 0
    cols = standard_columns()
    paths = {}
    for name, decimation in (("old", 1), ("new", 8)):
        path = tmp_path / f"{name}.truth"
        with TruthLogWriter(path, decimation=decimation, dt_s=STEP_S,
                            metadata={"home": [42.0, -71.0, 5.0, 0.0]}) as w:
            for k in range(800):
                t = k * STEP_S
                state = np.zeros(29)
                state[9], state[10], state[11] = 3.0 * t, -2.0 * t, -10.0
                w.write(t, state, np.zeros(6), np.zeros(5), np.zeros(3), 0, [0.0] * n_extra)
        paths[name] = path
    h_old, r_old = load_truth(paths["old"])
    h_new, r_new = load_truth(paths["new"])
    assert len(r_old) == 800 and len(r_new) == 100 and h_old["n_columns"] == len(cols)
    frame = LocalFrame(42.0, -71.0, 5.0)
    t_old, p_old = truth_track_fleet(str(paths["old"]), frame)
    t_new, p_new = truth_track_fleet(str(paths["new"]), frame)
    assert np.allclose(np.interp(t_new, t_old, p_old[:, 0]), p_new[:, 0], atol=1e-6)


def test_xcell_vehicle_passes_caps_to_both_and_the_truth_rate_to_the_sitl():
    args = vehicle_parser().parse_args(["--instance", "3", "--log-max-mb", "50", "--log-max-files", "9",
                                        "--truth-log-full"])
    sitl, ap = child_commands(args)
    for argv in (sitl, ap):
        i = argv.index("--log-max-mb")
        assert argv[i + 1] == "50" and argv[argv.index("--log-max-files") + 1] == "9"
    assert "--truth-log-full" in sitl and "--truth-log-full" not in ap
