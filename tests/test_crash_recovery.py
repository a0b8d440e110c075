"""Autopilot crash recovery on a real ``xcell-vehicle`` (issue 13 item 3): kill -9 of the
autopilot in a 10 m hover and during a 10 m/s leg; ``xcell-vehicle`` restarts it, the new
process restores the armed state and holds in LOITER with its filter aligned in motion, and the
SITL held sim time meanwhile (lockstep). The parameters, the mission and the signing key are the
same afterwards. Everything is judged on the SITL truth log.

One vehicle for the file (the tests run in order: hover, then the leg, then the stored state).
"""

from __future__ import annotations

import json
import math
import os
import signal
import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from autopilot.harness.link import DEFAULT_RATES, LinkError, VehicleLink
from autopilot.harness.vehicle import SimVehicle
from autopilot.mavlink.mission import MissionItem
from autopilot.mavlink.signing import KEY_FILE_NAME, passphrase_key

pytestmark = pytest.mark.skipif(not os.path.exists("/proc/self/task"), reason="needs Linux /proc")

KEY = passphrase_key("xcell-crash-recovery")
HOVER_M = 10.0


def _connect(v: SimVehicle, signed: bool = True) -> VehicleLink:
    """A link to the (possibly restarted) vehicle, signing with KEY; waits for the vehicle's clock."""
    link = VehicleLink.connect(f"tcp:127.0.0.1:{v.process.tcp_port}", target_system=v.process.sysid,
                               wall_timeout_s=90.0, alive=v.process.alive, diagnostics=v.diagnostics)
    if signed:
        link.mavlink.setup_signing(KEY, sign_outgoing=True, link_id=3)
        link.request_rates(DEFAULT_RATES)
    link.wait_until(lambda: link.sim_s > 0.0, 1e9, "first timed message", wall_timeout_s=90.0)
    v.link = link
    return link


def _state_files(run_dir: str, v: SimVehicle) -> dict:
    d = os.path.join(run_dir, "state", f"instance-{v.instance}")
    out = {}
    with open(os.path.join(d, "params.json"), encoding="utf-8") as f:
        out["params"] = json.load(f)
    missions = {}
    for name in sorted(os.listdir(os.path.join(d, "missions"))):
        if name.endswith(".json"):
            with open(os.path.join(d, "missions", name), encoding="utf-8") as f:
                missions[name] = json.load(f)
    out["missions"] = missions
    with open(os.path.join(d, KEY_FILE_NAME), encoding="utf-8") as f:
        out["key"] = json.load(f)["secret_key_hex"]
    return out


def _truth_ned(v: SimVehicle):
    _h, tr = v.truth()
    return tr["t_s"], np.column_stack([tr["x_n"], tr["y_e"], tr["z_d"]])


def _kill_autopilot(run: dict) -> dict:
    """kill -9 the autopilot; wait for xcell-vehicle's restart and the new process's resumption;
    returns {'t_kill': sim time the SITL held at, 'wall_s': wall seconds down}."""
    v = run["v"]
    pid = v.process.child_pid("autopilot.cli.autopilot")
    assert pid is not None, v.diagnostics()
    n_events = len(v.process.restart_events())
    v.link.close()
    w0 = time.monotonic()
    os.kill(pid, signal.SIGKILL)
    deadline = time.monotonic() + 60.0
    while len(v.process.restart_events()) < n_events + 2:  # "died ..." and "restarted ..."
        assert time.monotonic() < deadline, f"no restart reported\n{v.diagnostics()}"
        assert v.process.alive(), v.diagnostics()
        time.sleep(0.05)
    t_held = v.sitl_status()["time_usec"] * 1e-6  # the SITL holds sim time until the new autopilot answers
    link = _connect(v)
    n_resumed = run.get("resumed", 0)
    # the autopilot's log line (the STATUSTEXT may go out before this new link is accepted)
    link.wait_until(lambda: v.process.stderr_tail(10**7).count("Autopilot restarted in flight") > n_resumed,
                    10.0, "in-flight restart")
    run["resumed"] = n_resumed + 1
    link.wait_sim(0.5)
    wall = time.monotonic() - w0
    events = v.process.restart_events()[n_events:]
    run["kills"] = run.get("kills", 0) + 1
    assert "killed by SIGKILL" in events[0] and f"restart {run['kills']} of 3" in events[0], events
    assert link.armed() and link.mode() == "LOITER", (link.mode(), link.statustexts()[-5:])
    # lockstep: the SITL said it held sim time while no autopilot answered
    held_notices = v.process.stderr_tail(10**7).count("waiting for the autopilot: sim time held at")
    assert held_notices > run.setdefault("held_notices", 1), v.process.stderr_tail(3000)
    run["held_notices"] = held_notices
    return {"t_kill": t_held, "wall_s": wall}


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    run_dir = str(tmp_path_factory.mktemp("crash"))
    v = SimVehicle.start(run_dir, connect=False, seed=5, wall_timeout_s=120.0)
    state = {"dir": run_dir, "v": v}
    try:
        link = _connect(v, signed=False)
        # the state that must survive: a parameter, a mission, a signing key
        link.send(link.mav.param_set_send, link.sysid, 1, b"WPNAV_SPEED", 1000.0, mavlink2.MAV_PARAM_TYPE_REAL32)
        link.wait_message("PARAM_VALUE", lambda m: m.param_id == "WPNAV_SPEED" and m.param_value == 1000.0, 5.0)
        home = link.wait_until(lambda: link.latest.get("GLOBAL_POSITION_INT"), 30.0, "position")
        items = [MissionItem(k, mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mavlink2.MAV_CMD_NAV_WAYPOINT,
                             x=home.lat + 1000 * k, y=home.lon, z=12.0) for k in range(3)]
        link.upload_mission(items)
        link.send(link.mav.setup_signing_send, link.sysid, 1, KEY, 0)
        link.wait_until(lambda: any("Signing key set" in s for s in link.statustexts()), 5.0, "signing key set")
        link.close()
        _connect(v)
        state["before"] = _state_files(run_dir, v)
        yield state
    finally:
        if v.link is not None:
            v.link.close()
        v.stop()


def test_kill_in_a_10m_hover_loses_under_2m_and_holds(run):
    v = run["v"]
    v.set_mode("GUIDED")
    v.arm()
    v.takeoff(HOVER_M)
    v.wait_sim(3.0)
    t, pos = _truth_ned(v)
    alt_before = -float(np.mean(pos[t > t[-1] - 1.0, 2]))
    ne_before = pos[-1, :2].copy()
    assert abs(alt_before - (-pos[0, 2]) - HOVER_M) < 1.0
    k = _kill_autopilot(run)
    v.wait_sim(8.0)
    t, pos = _truth_ned(v)
    after = t >= k["t_kill"]
    loss = alt_before - float(np.min(-pos[after, 2]))
    last = t > t[-1] - 3.0
    hold_h = float(np.max(np.hypot(*(pos[last, :2] - ne_before).T)))
    hold_v = float(np.max(np.abs(-pos[last, 2] - alt_before)))
    # the ground station, reconnected after the restart, was told (the STATUSTEXT is repeated)
    assert any("Autopilot restarted in flight: armed, LOITER" in s for s in v.link.statustexts()), \
        v.link.statustexts()[-8:]
    run["hover"] = {"alt_loss_m": loss, "hold_h_m": hold_h, "hold_v_m": hold_v, "down_wall_s": k["wall_s"]}
    print(f"\nhover kill at {k['t_kill']:.2f} s: altitude loss {loss:.2f} m, hold over the last 3 s within "
          f"{hold_h:.2f} m horizontally / {hold_v:.2f} m vertically of the kill point; "
          f"autopilot down {k['wall_s']:.1f} s wall")
    assert loss < 2.0
    assert hold_h < 2.0 and hold_v < 1.0


def test_kill_during_a_10m_s_leg_stops_and_holds(run):
    v = run["v"]
    v.set_mode("GUIDED")
    t, pos = _truth_ned(v)
    lp = v.latest["LOCAL_POSITION_NED"]
    v.goto_local(lp.x + 300.0, lp.y, lp.z)
    v.wait_until(lambda: math.hypot(v.latest["LOCAL_POSITION_NED"].vx, v.latest["LOCAL_POSITION_NED"].vy) > 9.5,
                 40.0, "10 m/s on the leg")
    v.wait_sim(0.5)
    t, pos = _truth_ned(v)
    alt_before = -float(pos[-1, 2])
    k = _kill_autopilot(run)
    v.wait_sim(12.0)
    t, pos = _truth_ned(v)
    after = t >= k["t_kill"]
    i_kill = int(np.argmax(after))
    speed_kill = float(np.hypot(*(pos[i_kill, :2] - pos[i_kill - 8, :2])) / (t[i_kill] - t[i_kill - 8]))
    last = t > t[-1] - 3.0
    spread = float(np.max(np.hypot(*(pos[last, :2] - pos[last][-1, :2]).T)))
    stop_dist = float(np.hypot(*(pos[-1, :2] - pos[i_kill, :2])))
    dt_end = t[-1] - t[-9]
    speed_end = float(np.hypot(*(pos[-1, :2] - pos[-9, :2])) / dt_end)
    loss = alt_before - float(np.min(-pos[after, 2]))
    print(f"\nleg kill at {k['t_kill']:.2f} s at {speed_kill:.1f} m/s: stopped {stop_dist:.1f} m on, "
          f"speed at the end {speed_end:.2f} m/s, last 3 s within {spread:.2f} m, altitude loss {loss:.2f} m; "
          f"autopilot down {k['wall_s']:.1f} s wall")
    assert speed_kill > 9.0
    assert speed_end < 0.5 and spread < 1.5
    assert stop_dist < 60.0
    assert loss < 2.0


def test_params_mission_and_signing_key_intact(run):
    v = run["v"]
    after = _state_files(run["dir"], v)
    assert after == run["before"]
    link = v.link
    link.send(link.mav.param_request_read_send, link.sysid, 1, b"WPNAV_SPEED", -1)
    got = link.wait_message("PARAM_VALUE", lambda m: m.param_id == "WPNAV_SPEED", 5.0)
    assert got.param_value == 1000.0  # the signed link is still accepted: the key is in force
    # an unsigned write is still refused by the restarted autopilot
    plain = VehicleLink.connect(f"tcp:127.0.0.1:{v.process.tcp_port}", target_system=v.process.sysid,
                                wall_timeout_s=60.0, alive=v.process.alive, rates={})
    try:
        plain.send(plain.mav.param_set_send, plain.sysid, 1, b"WPNAV_SPEED", 500.0, mavlink2.MAV_PARAM_TYPE_REAL32)
        link.wait_sim(1.0)
    finally:
        plain.close()
    link.send(link.mav.param_request_read_send, link.sysid, 1, b"WPNAV_SPEED", -1)
    assert link.wait_message("PARAM_VALUE", lambda m: m.param_id == "WPNAV_SPEED", 5.0).param_value == 1000.0
    events = v.process.restart_events()
    assert sum("autopilot restarted" in e for e in events) == 2, events
    with pytest.raises(LinkError):
        link.wait_until(lambda: not link.armed(), 0.5, "still armed")  # still flying, armed


def test_restarts_are_bounded(run):
    """Restart 3 of 3 still recovers; the 4th crash is not restarted: xcell-vehicle reports it,
    stops the SITL and exits with the autopilot's status."""
    v = run["v"]
    _kill_autopilot(run)
    v.link.close()
    pid = v.process.child_pid("autopilot.cli.autopilot")
    os.kill(pid, signal.SIGKILL)
    rc = v.process.wait_exit(60.0)
    assert rc is not None and rc != 0, v.diagnostics()
    events = v.process.restart_events()
    assert "3 restart(s) used of 3: giving up" in events[-1], events
    assert "giving up" in v.process.stderr_tail()


def _bare_vehicle(tmp_path, autopilot_args=()):
    from autopilot.harness.launch import VehicleConfig, VehicleProcess, free_instances

    (n,) = free_instances(1)
    return VehicleProcess(VehicleConfig(instance=n, log_dir=str(tmp_path / "logs"), state_dir=str(tmp_path / "state"),
                                        autopilot_args=list(autopilot_args))).start()


def test_a_deliberate_stop_is_not_a_crash(tmp_path):
    """SIGTERM to the autopilot (its handler stops it, exit 0): xcell-vehicle does not restart
    it and exits 0; bad autopilot options (exit 2) are not restarted either."""
    p = _bare_vehicle(tmp_path / "term")
    try:
        deadline = time.monotonic() + 90.0
        while "X-Cell autopilot instance" not in p.stderr_tail():
            assert time.monotonic() < deadline and p.alive(), p.stderr_tail()
            time.sleep(0.1)
        os.kill(p.child_pid("autopilot.cli.autopilot"), signal.SIGTERM)
        assert p.wait_exit(30.0) == 0, p.stderr_tail()
        assert p.restart_events() == []
    finally:
        p.stop()
    p = _bare_vehicle(tmp_path / "usage", ["--no-such-option"])
    try:
        assert p.wait_exit(60.0) == 2, p.stderr_tail()
        assert p.restart_events() == []
    finally:
        p.stop()


def test_supervisor_rules():
    from autopilot.cli.vehicle import backoff_s, describe_exit, is_crash

    assert is_crash(-signal.SIGKILL) and is_crash(1) and is_crash(-signal.SIGSEGV)
    assert not any(is_crash(rc) for rc in (0, 2, -signal.SIGTERM, -signal.SIGINT))
    assert [backoff_s(0.5, k) for k in range(6)] == [0.5, 1.0, 2.0, 4.0, 8.0, 8.0]
    assert describe_exit(-9) == "killed by SIGKILL" and describe_exit(1) == "exit status 1"


def test_a_restarted_sitl_makes_the_autopilot_start_over(tmp_path):
    """The autopilot keeps running while its SITL is restarted (a new simulation at t = 0): it
    must follow the new clock ('sim time went back: restarting'), not drop every sample as stale
    and hold the lockstep for ever."""
    from autopilot.harness.children import DrainedChild, console_script
    from autopilot.harness.launch import free_instances, release_instance

    (n,) = free_instances(1)
    sitl = [*console_script("xcell-sitl", "sitl.cli.sitl"), "--instance", str(n), "--speedup", "0",
            "--log-dir", str(tmp_path)]
    ap = DrainedChild([*console_script("xcell-autopilot", "autopilot.cli.autopilot"), "--instance", str(n),
                       "--no-gcs"], cwd=tmp_path)
    try:
        for duration in ("3", "1"):
            s = DrainedChild([*sitl, "--duration", duration], cwd=tmp_path)
            try:
                assert s.wait_exit(120.0) == 0, s.stderr_tail() + "\n" + ap.stderr_tail()
            finally:
                s.kill()
        assert ap.wait_stderr("-> 0.000 s): restarting", 5.0), ap.stderr_tail()
    finally:
        ap.kill()
        release_instance(n)


def test_fleet_summary_counts_restarts(tmp_path):
    from groundstation.runner import autopilot_restarts

    (tmp_path / "autopilot-4-restarts.log").write_text(
        "t0 autopilot died (killed by SIGKILL) after 3.0 s; restart 1 of 3 in 0.5 s\nt1 autopilot restarted (pid 1)\n")
    assert autopilot_restarts({5: str(tmp_path / "sitl-4-x.truth"), 6: str(tmp_path / "sitl-5-x.truth"),
                               7: None}) == {"5": 1, "6": 0, "7": 0}
