"""Process test: a vehicle that goes silent is reported lost, the other flies on, and when it
comes back it is taken back into the fleet clock and rejoins its slot (issue 9, "a vehicle
that comes back rejoins its slot"; the rule: groundstation/process.py, docs/fleet-clock.md).

Two real vehicles (SITL + autopilot each) and ``xcell-fleet`` in lockstep, over UDP (the default
suite) and Zenoh (slow). When the
mission starts, the autopilot of the second vehicle is frozen with SIGSTOP: its SITL holds sim
time (lockstep), so it stops delivering its tick state and is declared lost after
``--loss-timeout`` wall seconds. The first vehicle flies on alone (the leader moves east). At
the first progress line 3 s of sim time after the loss the autopilot gets SIGCONT: it catches
up with the fleet clock, is re-admitted, and the last step can only be reached with it in its
slot. The slow case kills the autopilot instead: ``xcell-vehicle`` restarts it, and the
restarted autopilot is taken back the same way.
"""

from __future__ import annotations

import json
import os
import re
import signal

import numpy as np
import pytest

from groundstation.report import truth_track_fleet
from sitl.common.geodesy import LocalFrame
from tests.fleet_run import fleet_argv, fly_watching, pids_below, vehicle_errors

LOSS_TIMEOUT_WALL_S = 3.0
#: the frozen autopilot gets SIGCONT at the first progress line this much sim time after its loss
AWAY_AFTER_LOSS_S = 3.0
SIM_TIME = re.compile(r"\[fleet\] t=\s*([0-9.]+) s")

#: step 0: line abreast at the homes (reached at once); step 1: the leader moves 18 m east at
#: 1.5 m/s (12 s of sim time for the vehicle that is gone and comes back)
LEADER_MOVES_S = 12.0
MISSION = """
[mission]
name = "rejoin"
vehicles = 2

[[step]]
formation = "line"
leader = [0.0, 0.0, 8.0]
heading_deg = 0.0

[[step]]
formation = "line"
leader = [0.0, 18.0, 8.0]
heading_deg = 0.0
leader_speed = 1.5
"""


def _autopilot_pids(fleet_pid: int) -> dict[int, int]:
    """sysid -> pid of each ``xcell-autopilot`` process below the fleet process."""
    return {inst + 1: pid for inst, pid in pids_below(fleet_pid, b"autopilot.cli.autopilot").items()}


@pytest.mark.parametrize("transport", ["udp", pytest.param("zenoh", marks=pytest.mark.slow)])
def test_silent_vehicle_is_lost_the_other_flies_on_and_it_rejoins_its_slot(tmp_path, transport):
    fly_and_check(tmp_path, transport)


def fly_and_check(tmp_path, transport: str, away_s: float = AWAY_AFTER_LOSS_S) -> dict:
    """The run of the module docstring over ``transport``; returns the summary."""
    mission = tmp_path / "rejoin.toml"
    mission.write_text(MISSION)
    argv = fleet_argv(mission, tmp_path, transport, count=2, extra=["--loss-timeout", f"{LOSS_TIMEOUT_WALL_S:g}",
                                                                     "--max-mission-s", "120"])
    frozen: dict[str, float] = {}
    resumed: list[float] = []  # fleet sim time of the SIGCONT

    def on_line(line: str, fleet_pid: int) -> None:
        if "phase mission" in line and not frozen:
            pids = _autopilot_pids(fleet_pid)
            sysid = max(pids)
            os.kill(pids[sysid], signal.SIGSTOP)
            frozen.update(sysid=sysid, pid=pids[sysid])
        elif frozen and "t_lost" not in frozen and f"vehicle {frozen['sysid']} LOST" in line:
            frozen["t_lost"] = float(SIM_TIME.match(line).group(1))
        elif "t_lost" in frozen and not resumed and (m := SIM_TIME.match(line)) and \
                float(m.group(1)) >= frozen["t_lost"] + away_s:
            os.kill(frozen["pid"], signal.SIGCONT)
            resumed.append(float(m.group(1)))

    def wake_the_frozen() -> None:
        if "pid" in frozen:
            try:
                os.kill(frozen["pid"], signal.SIGCONT)
            except ProcessLookupError:
                pass

    rc, out = fly_watching(argv, on_line, 900, cleanup=wake_the_frozen)
    assert frozen, f"the mission never started:\n{out[-3000:]}\n{vehicle_errors(tmp_path)}"
    assert resumed, f"the frozen vehicle was never reported lost:\n{out[-3000:]}"
    sid = int(frozen["sysid"])
    summary = json.loads((tmp_path / "report" / "summary.json").read_text())
    log = json.loads((tmp_path / "report" / "fleet_log.json").read_text())
    f_min, r_sav = summary["f_min_m"], summary["r_sav_m"]

    # reported lost, then taken back: the frozen vehicle's loss, for silence, with its rejoin (a later
    # loss of any vehicle - a tick slower than the loss timeout on a loaded machine - must end in a
    # rejoin too, below)
    mine = [e for e in summary["vehicles_lost"] if e["sysid"] == sid]
    assert mine, (summary["vehicles_lost"], out[-3000:])
    loss = mine[0]
    assert "no state" in loss["reason"], loss
    assert loss["rejoined_t_s"] is not None and loss["rejoined_t_s"] >= resumed[0], (loss, resumed, out[-3000:])
    assert loss["in_slot_t_s"] is not None and loss["in_slot_t_s"] >= loss["rejoined_t_s"], loss
    assert f"vehicle {sid} REJOINED" in out and f"vehicle {sid} LOST" in out
    assert all(e["rejoined_t_s"] is not None for e in summary["vehicles_lost"]), summary["vehicles_lost"]
    assert summary["result"] == "completed", out[-3000:]
    assert rc == 0, out[-2000:]
    # the last step was reached with the rejoined vehicle active: every slot within F_min
    last = summary["steps"][-1]
    assert last["reached"] and last["t_reached_s"] > loss["rejoined_t_s"], (summary["steps"], loss)
    assert last["max_slot_error_m"] <= f_min + 1e-9, last

    # the others carried on while it was away: the fleet clock advanced without it (ticks in the
    # ground station's log where only the others have a state) and the other vehicle flew
    t_log = np.asarray(log["t_s"])
    away = [k for k, t in enumerate(t_log) if loss["t_s"] < t < loss["rejoined_t_s"]]
    assert away, "no tick while the vehicle was lost"
    assert all(str(sid) not in log["pos_ned_m"][k] for k in away)
    others = [s for s in summary["vehicles"] if s != sid]
    assert all(str(s) in log["pos_ned_m"][k] for k in away for s in others)

    frame = LocalFrame(summary["origin"]["lat_deg"], summary["origin"]["lon_deg"], summary["origin"]["alt_m"])
    tracks = {int(s): truth_track_fleet(p, frame) for s, p in summary["truth_logs"].items() if p}
    assert set(tracks) == set(summary["vehicles"])

    def at(s: int, t_s: float) -> np.ndarray:
        t, p = tracks[s]
        return np.array([np.interp(t_s, t, p[:, k]) for k in range(3)])

    moved = max(float(np.linalg.norm(at(s, loss["rejoined_t_s"]) - at(s, loss["t_s"]))) for s in others)
    sim_away = loss["rejoined_t_s"] - loss["t_s"]
    # the leader moves at 1.5 m/s: the other vehicle followed it while this one was gone
    assert moved > 0.5 * 1.5 * min(sim_away, LEADER_MOVES_S) - 1.0, (moved, sim_away)
    # truth: nobody came within 0.5 r_sav of anybody (the lost one's last position included)
    assert summary["min_separation_m"] >= 0.5 * r_sav, summary["min_separation_m"]
    # truth: it really was back in its slot - at the tick the ground station saw it within F_min
    # and when the last step was reached (0.5 m: the navigation filter's position error budget)
    for t_check in (loss["in_slot_t_s"], last["t_reached_s"]):
        k = int(np.argmin(np.abs(np.asarray(log["mission_t_s"]) - t_check)))
        slot = np.asarray(log["slots_ned_m"][k][str(sid)])
        err = float(np.linalg.norm(at(sid, log["mission_t_s"][k]) - slot))
        assert err <= f_min + 0.5, (t_check, err)
    return summary


@pytest.mark.slow
def test_crashed_autopilot_restarted_by_its_vehicle_flies_its_slot_again(tmp_path):
    """SIGKILL of the second vehicle's autopilot when the mission starts: ``xcell-vehicle``
    restarts it (warm start, armed in LOITER), a vehicle that comes back. The ground station takes
    it back into the fleet clock - lost and rejoined when the restart took longer than the loss
    timeout, else it never left - switches it back to GUIDED, and the last step is reached with it
    in its slot (truth)."""
    mission = tmp_path / "rejoin.toml"
    mission.write_text(MISSION)
    argv = fleet_argv(mission, tmp_path, "udp", count=2, extra=["--loss-timeout", f"{LOSS_TIMEOUT_WALL_S:g}",
                                                                 "--max-mission-s", "120"])
    killed: dict[str, int] = {}

    def on_line(line: str, fleet_pid: int) -> None:
        if "phase mission" in line and not killed:
            pids = _autopilot_pids(fleet_pid)
            sysid = max(pids)
            os.kill(pids[sysid], signal.SIGKILL)
            killed["sysid"] = sysid

    rc, out = fly_watching(argv, on_line, 900)
    assert killed, f"the mission never started:\n{out[-3000:]}\n{vehicle_errors(tmp_path)}"
    sid = killed["sysid"]
    summary = json.loads((tmp_path / "report" / "summary.json").read_text())
    log = json.loads((tmp_path / "report" / "fleet_log.json").read_text())
    assert summary["autopilot_restarts"][str(sid)] >= 1, (summary["autopilot_restarts"], vehicle_errors(tmp_path))
    assert summary["result"] == "completed" and rc == 0, out[-3000:]
    assert all(e["rejoined_t_s"] is not None and e["in_slot_t_s"] is not None for e in summary["vehicles_lost"]), \
        summary["vehicles_lost"]
    last = summary["steps"][-1]
    assert last["reached"] and last["max_slot_error_m"] <= summary["f_min_m"] + 1e-9, last
    assert summary["min_separation_m"] >= 0.5 * summary["r_sav_m"], summary["min_separation_m"]
    frame = LocalFrame(summary["origin"]["lat_deg"], summary["origin"]["lon_deg"], summary["origin"]["alt_m"])
    t_truth, p_truth = truth_track_fleet(summary["truth_logs"][str(sid)], frame)
    k = int(np.argmin(np.abs(np.asarray(log["mission_t_s"]) - last["t_reached_s"])))
    here = np.array([np.interp(log["mission_t_s"][k], t_truth, p_truth[:, i]) for i in range(3)])
    err = float(np.linalg.norm(here - np.asarray(log["slots_ned_m"][k][str(sid)])))
    assert err <= summary["f_min_m"] + 0.5, err  # 0.5 m: the navigation filter's position error budget


def test_loss_episodes_pair_each_loss_with_its_rejoin_and_the_first_tick_back_in_slot():
    """summary.json ``vehicles_lost`` (groundstation/report.py): one entry per loss, in time order,
    with the rejoin that ended it and the first mission tick after it within F_min (pure)."""
    from groundstation.process import FleetRecord
    from groundstation.report import loss_episodes

    rec = FleetRecord(sysids=[1, 2, 3])
    rec.events = [{"t_s": 3.0, "type": "vehicle_lost", "sysid": 1, "reason": "no state"},
                  {"t_s": 4.0, "type": "vehicle_rejoined", "sysid": 1},
                  {"t_s": 5.0, "type": "vehicle_lost", "sysid": 2, "reason": "liveliness token gone"},
                  {"t_s": 8.0, "type": "vehicle_rejoined", "sysid": 2},
                  {"t_s": 12.0, "type": "vehicle_lost", "sysid": 2, "reason": "vehicle process exited"}]
    rec.lost = {2: 12.0, 3: 1.0}  # 3: an older record without the event
    rec.mission_t_s = [7.0, 8.0, 9.0, 10.0]
    rec.slot_error_m = [{1: 0.5, 2: 9.0}, {1: 0.5, 2: 4.0}, {1: 0.5, 2: 1.9}, {1: 0.5, 2: 0.5}]
    out = loss_episodes(rec, f_min_m=2.0)
    assert [(e["sysid"], e["t_s"], e["rejoined_t_s"], e["in_slot_t_s"]) for e in out] == [
        (3, 1.0, None, None), (1, 3.0, 4.0, 7.0), (2, 5.0, 8.0, 9.0), (2, 12.0, None, None)]
    assert out[2]["reason"] == "liveliness token gone" and out[3]["reason"] == "vehicle process exited"
