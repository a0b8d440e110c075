"""Process level: NAV_TAKEOFF and NAV_LAND over pymavlink follow the MAVLink command protocol.

One real vehicle (xcell-sitl + xcell-autopilot, lockstep, ``--speedup 0``): NAV_TAKEOFF sent at
once after arming, during the rotor run-up, is answered IN_PROGRESS 0 at once and every 0.5 s
of sim time until the rotor is at speed, then IN_PROGRESS with rising progress while it climbs, then one
ACCEPTED once it holds at the altitude; an identical retry during the climb is answered
IN_PROGRESS (not restarted, not refused as "already flying").  NAV_LAND likewise: IN_PROGRESS,
the descended fraction, one ACCEPTED after touchdown and the auto-disarm.
"""

from __future__ import annotations

from tests.vehicle_harness import MAV, Vehicle

INSTANCE = 180
ALT_M = 10.0
IN_PROGRESS, ACCEPTED = MAV.MAV_RESULT_IN_PROGRESS, MAV.MAV_RESULT_ACCEPTED


def _acks_until_final(v: Vehicle, cmd: int, sim_timeout_s: float, on_update=None,
                      texts: dict | None = None) -> list:
    """(sim time, local z, COMMAND_ACK) of ``cmd`` until the first non-IN_PROGRESS one;
    ``texts``: STATUSTEXT -> sim time it arrived, filled on the way."""
    got = []

    def pred(m) -> bool:
        if m.get_type() == "STATUSTEXT" and texts is not None:
            texts.setdefault(m.text, v.sim_s)
        if m.get_type() != "COMMAND_ACK" or m.command != cmd:
            return False
        got.append((v.sim_s, v.local_position()[2], m))
        if on_update is not None and m.result == IN_PROGRESS:
            on_update(got)
        return m.result != IN_PROGRESS

    v.wait_until(pred, sim_timeout_s, f"final COMMAND_ACK {cmd}")
    return got


def _no_more_acks(v: Vehicle, cmd: int, sim_s: float) -> bool:
    n = len(v.msgs.get("COMMAND_ACK", []))
    v.wait_sim(v.sim_s + sim_s)
    return not [m for m in v.msgs["COMMAND_ACK"][n:] if m.command == cmd]


def test_takeoff_and_land_report_progress_and_a_final_accepted(tmp_path):
    with Vehicle(INSTANCE, tmp_path) as v:
        assert v.set_mode("GUIDED") == 0
        v.wait_until(lambda m: m.get_type() == "SYS_STATUS"
                     and m.onboard_control_sensors_health & MAV.MAV_SYS_STATUS_AHRS, 30, "AHRS")
        t0 = v.sim_s
        while v.command(MAV.MAV_CMD_COMPONENT_ARM_DISARM, 1) != ACCEPTED:
            assert v.sim_s - t0 < 30, "arming refused\n" + v.errors()
            v.wait_sim(v.sim_s + 1.0)
        z_ground = v.local_position()[2]
        t_arm = v.sim_s
        # at once, during the rotor run-up (as MAVSDK's arm(); takeoff() does): accepted, IN_PROGRESS 0
        n0 = len(v.msgs.get("COMMAND_ACK", []))
        assert v.command(MAV.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, ALT_M) == IN_PROGRESS
        first = next(m for m in v.msgs["COMMAND_ACK"][n0:] if m.command == MAV.MAV_CMD_NAV_TAKEOFF)
        assert first.progress == 0 and v.sim_s - t_arm < 1.0, (first, v.sim_s - t_arm)
        retried = []

        def retry_once(got) -> None:  # half-way up, the client "lost" an ACK and resends
            if not retried and z_ground - got[-1][1] > ALT_M / 2:
                retried.append(v.sim_s)
                v.m.mav.command_long_send(v.m.target_system, 1, MAV.MAV_CMD_NAV_TAKEOFF, 1,
                                          0, 0, 0, 0, 0, 0, ALT_M)

        up = _acks_until_final(v, MAV.MAV_CMD_NAV_TAKEOFF, 40.0, retry_once)
        assert up[-1][2].result == ACCEPTED, up[-1][2]
        assert z_ground - up[-1][1] > ALT_M - 0.6  # at the altitude when the final ACK came
        assert retried, "never half-way up"
        updates = up[:-1]
        assert all(m.result == IN_PROGRESS for _, _, m in updates)
        # the run-up (SPOOL_TIME 8 s + 2 s settle): progress 0 every 0.5 s of sim time, still on the ground
        runup = [(t, z, m) for t, z, m in updates if t < t_arm + 8.0]
        assert len(runup) >= 12, [(round(t - t_arm, 2), m.progress) for t, _, m in updates]
        assert all(m.progress == 0 and abs(z - z_ground) < 0.2 for _, z, m in runup), runup
        gaps = [b[0] - a[0] for a, b in zip(runup, runup[1:])]
        assert all(0.3 < g < 0.8 for g in gaps), gaps
        # the climb starts when the rotor is at speed
        lift = next(t for t, z, _ in up if z_ground - z > 0.5)
        assert lift - t_arm > 9.5, lift - t_arm
        assert len(updates) >= 4, [(round(t, 2), m.progress) for t, _, m in updates]
        progress = [m.progress for _, _, m in updates]
        assert progress == sorted(progress) and progress[-1] - progress[0] >= 40, progress
        assert all(0 <= p <= 100 for p in progress)
        assert (up[-1][2].target_system, up[-1][2].target_component) == (v.m.mav.srcSystem,
                                                                         v.m.mav.srcComponent)
        assert _no_more_acks(v, MAV.MAV_CMD_NAV_TAKEOFF, 2.0)
        assert not [m for m in v.msgs.get("STATUSTEXT", []) if "already flying" in m.text]

        # land where it is
        assert v.command(MAV.MAV_CMD_NAV_LAND) == IN_PROGRESS
        texts: dict[str, float] = {}
        down = _acks_until_final(v, MAV.MAV_CMD_NAV_LAND, 60.0, texts=texts)
        assert down[-1][2].result == ACCEPTED, down[-1][2]
        assert abs(down[-1][1] - z_ground) < 0.5  # on the ground
        # not at touchdown: after the auto-disarm (DISARM_DELAY, default 10 s, after "Landed"),
        # whose STATUSTEXT and HEARTBEAT follow the ACK
        assert "Landed" in texts and down[-1][0] - texts["Landed"] > 5.0, (texts, down[-1][0])
        v.wait_until(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1
                     and not m.base_mode & MAV.MAV_MODE_FLAG_SAFETY_ARMED, 2.0, "disarmed HEARTBEAT")
        assert any("disarming" in m.text for m in v.msgs.get("STATUSTEXT", []))
        progress = [m.progress for _, _, m in down[:-1]]
        assert len(progress) >= 10 and progress == sorted(progress), progress
        assert progress[0] < 20 and progress[-1] >= 90, progress
        assert _no_more_acks(v, MAV.MAV_CMD_NAV_LAND, 2.0)
