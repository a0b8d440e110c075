"""Long commands and the MAVLink command protocol: IN_PROGRESS, progress updates, one final ACK.

Pure tests of :class:`autopilot.mavlink.commands.CommandHandler` with its
:class:`autopilot.mavlink.progress.CommandProgress`: COMMAND_LONG / COMMAND_INT packed and
parsed as on the wire, the recording vehicle of the GCS tests, and status snapshots stepped
on sim time the way the flight core fills them (climb at 2.5 m/s, descent at 1 m/s).
"""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import ardupilotmega as mavlink2

from autopilot.mavlink import telemetry as tm
from autopilot.mavlink.commands import CommandHandler, Outbox
from autopilot.mavlink.progress import DEFAULT_UPDATE_PERIOD_S, PROGRESS_UNKNOWN
from autopilot.vehicle_api import CommandResult
from tests.test_gcs_harness import RecordingVehicle, healthy_status

M = mavlink2
SYSID = 7
GCS = (255, 190)
OTHER_GCS = (245, 190)
ACCEPTED, TEMP_REJECTED, DENIED, FAILED, IN_PROGRESS = 0, 1, 2, 4, 5
TAKEOFF, LAND, LAND_START, RTL = (M.MAV_CMD_NAV_TAKEOFF, M.MAV_CMD_NAV_LAND,
                                  M.MAV_CMD_DO_LAND_START, M.MAV_CMD_NAV_RETURN_TO_LAUNCH)
STEP_S = 0.01  # the GCS poll period of the process loop


class Gcs:
    """One ground station: messages packed with its ids and parsed on the vehicle side."""

    def __init__(self, ids: tuple[int, int] = GCS) -> None:
        self.mav = mavlink2.MAVLink(None, srcSystem=ids[0], srcComponent=ids[1])
        self._parser = mavlink2.MAVLink(None)

    def _wire(self, msg):
        return self._parser.parse_buffer(msg.pack(self.mav))[0]

    def command_long(self, cmd: int, *params: float, confirmation: int = 0):
        p = list(params) + [0.0] * (7 - len(params))
        return self._wire(self.mav.command_long_encode(SYSID, 1, cmd, confirmation, *p))

    def command_int(self, cmd: int, z: float):
        return self._wire(self.mav.command_int_encode(SYSID, 1, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                                                      cmd, 0, 0, 0, 0, 0, 0, 0, 0, z))


class Rig:
    """A command handler, its vehicle, a status and the sim clock."""

    def __init__(self, **status) -> None:
        self.vehicle = RecordingVehicle()
        self.handler = CommandHandler(self.vehicle, tm.Telemetry(SYSID), system_id=SYSID)
        self.st = healthy_status(**status)
        self.t = float(self.st.time_s)
        self.sent: list[tuple[float, object, object]] = []  # (sim time, route, ACK)
        self.texts: list[tuple[int, str]] = []

    def send(self, msg, route="link A") -> list:
        box = Outbox()
        assert self.handler.handle(msg, None, self.st, self.t, box, route=route)
        self.texts += box.texts
        return [m for m in box.reply if m.get_type() == "COMMAND_ACK"]

    def step(self, **status) -> None:
        """One poll STEP_S later: the flight core refreshed the status (``status`` changes)."""
        self.t += STEP_S
        self.st.time_s = self.t
        for k, v in status.items():
            setattr(self.st, k, v)
        out = self.handler.tick(self.st, self.t)
        self.sent += [(self.t, route, m) for route, m in out.sends]
        self.texts += out.texts

    def acks(self, command: int, result: int | None = None) -> list:
        return [(t, r, m) for t, r, m in self.sent
                if m.command == command and (result is None or m.result == result)]


def climb(rig: Rig, ground_down_m: float, alt_m: float, speed_m_s: float = 2.5) -> None:
    """Take-off as the flight core reports it: on the ground, climbing (landed state 3),
    then holding at the target (landed state 2)."""
    target = (1.0, 2.0, ground_down_m - alt_m)
    down = ground_down_m
    while down > target[2] + 0.3:
        down -= speed_m_s * STEP_S
        airborne = ground_down_m - down > 0.5
        rig.step(position_ned_m=(1.0, 2.0, down), target_position_ned_m=target,
                 landed=not airborne, landed_state=3 if airborne else 1, alt_rel_m=-down - 1.5)
    rig.step(position_ned_m=(1.0, 2.0, target[2]), landed_state=2)


def test_takeoff_answers_in_progress_then_rising_progress_then_accepted_at_the_altitude():
    rig = Rig(armed=True, mode="GUIDED", time_s=20.0)
    first = rig.send(Gcs().command_long(TAKEOFF, 0, 0, 0, 0, 0, 0, 10.0))
    assert [(a.result, a.progress, a.target_system, a.target_component) for a in first] == \
        [(IN_PROGRESS, 0, *GCS)]
    assert rig.vehicle.named("takeoff") == [(10.0,)]
    climb(rig, ground_down_m=-0.5, alt_m=10.0)
    for _ in range(100):  # one more sim second holding: nothing else is sent
        rig.step()
    updates = rig.acks(TAKEOFF, IN_PROGRESS)
    finals = [a for a in rig.acks(TAKEOFF) if a[2].result != IN_PROGRESS]
    assert len(finals) == 1 and finals[0][2].result == ACCEPTED
    assert (finals[0][2].target_system, finals[0][2].target_component) == GCS
    assert all(t < finals[0][0] for t, _, _ in updates)
    assert {r for _, r, _ in rig.sent} == {"link A"}  # every ACK on the link the command came on
    # about 4 s of climb: updates every DEFAULT_UPDATE_PERIOD_S of sim time, progress rising
    times = [t for t, _, _ in updates]
    assert len(times) >= 6
    gaps = [b - a for a, b in zip(times, times[1:])]
    assert all(abs(g - DEFAULT_UPDATE_PERIOD_S) < STEP_S + 1e-9 for g in gaps), gaps
    progress = [m.progress for _, _, m in updates]
    assert progress == sorted(progress) and progress[0] < 20 and progress[-1] > 80, progress
    assert all(0 <= p <= 100 for p in progress)
    # progress = height climbed / height to climb (10 m), to the percent
    t_first = times[0]
    expected = (t_first - 20.0) * 2.5 / 10.0 * 100.0
    assert updates[0][2].progress == pytest.approx(expected, abs=3.0)


def test_a_mode_change_during_takeoff_ends_it_failed_with_the_reason():
    rig = Rig(armed=True, mode="GUIDED", time_s=5.0)
    assert rig.send(Gcs().command_long(TAKEOFF, 0, 0, 0, 0, 0, 0, 10.0))[0].result == IN_PROGRESS
    for _ in range(100):
        rig.step(position_ned_m=(1.0, 2.0, rig.st.position_ned_m[2] - 0.025), landed=False,
                 landed_state=3, target_position_ned_m=(1.0, 2.0, -10.5))
    rig.step(mode="LOITER")  # the user (or a failsafe) takes over
    for _ in range(100):
        rig.step()
    finals = [m for _, _, m in rig.acks(TAKEOFF) if m.result != IN_PROGRESS]
    assert [m.result for m in finals] == [FAILED]
    assert rig.acks(TAKEOFF)[-1][2] is finals[0]  # nothing after the final ACK
    assert any("Takeoff failed" in text and "LOITER" in text for _, text in rig.texts)


def test_a_disarm_during_takeoff_ends_it_failed():
    rig = Rig(armed=True, mode="GUIDED", time_s=5.0)
    rig.send(Gcs().command_long(TAKEOFF, 0, 0, 0, 0, 0, 0, 10.0))
    rig.step(target_position_ned_m=(1.0, 2.0, -10.5))
    rig.step(armed=False)
    assert [m.result for _, _, m in rig.acks(TAKEOFF)] == [FAILED]


def test_a_repeated_identical_takeoff_is_answered_in_progress_and_not_restarted():
    rig = Rig(armed=True, mode="GUIDED", time_s=5.0)
    gcs, other = Gcs(), Gcs(OTHER_GCS)
    rig.send(gcs.command_long(TAKEOFF, 0, 0, 0, 0, 0, 0, 10.0))
    for _ in range(150):  # 1.5 s: 3.75 m of 10 m
        rig.step(position_ned_m=(1.0, 2.0, rig.st.position_ned_m[2] - 0.025), landed=False,
                 landed_state=3, target_position_ned_m=(1.0, 2.0, -10.5))
    # the client lost an ACK and resends (confirmation counts up): same operation
    again = rig.send(gcs.command_long(TAKEOFF, 0, 0, 0, 0, 0, 0, 10.0, confirmation=1))
    assert [a.result for a in again] == [IN_PROGRESS]
    assert 30 <= again[0].progress <= 45, again[0].progress
    # a second ground station asks for the same take-off on another link: it joins
    joined = rig.send(other.command_long(TAKEOFF, 0, 0, 0, 0, 0, 0, 10.0), route="link B")
    assert [(a.result, a.target_system) for a in joined] == [(IN_PROGRESS, OTHER_GCS[0])]
    assert rig.vehicle.named("takeoff") == [(10.0,)]  # the vehicle was asked once
    climb(rig, ground_down_m=rig.st.position_ned_m[2], alt_m=rig.st.position_ned_m[2] + 10.5)
    finals = [(r, m.target_system) for _, r, m in rig.acks(TAKEOFF, ACCEPTED)]
    assert sorted(finals) == [("link A", GCS[0]), ("link B", OTHER_GCS[0])]
    # once it has ended, the same command is a new one for the vehicle again
    rig.vehicle.results["takeoff"] = CommandResult(DENIED, "already flying")
    assert [a.result for a in rig.send(gcs.command_long(TAKEOFF, 0, 0, 0, 0, 0, 0, 10.0))] == [DENIED]
    assert len(rig.vehicle.named("takeoff")) == 2


@pytest.mark.parametrize("result", [DENIED, TEMP_REJECTED, FAILED])
def test_a_refused_takeoff_stays_one_final_ack(result):
    rig = Rig(armed=True, mode="GUIDED", time_s=5.0)
    rig.vehicle.results["takeoff"] = CommandResult(result, "rotor running up")
    acks = rig.send(Gcs().command_long(TAKEOFF, 0, 0, 0, 0, 0, 0, 10.0))
    assert [(a.result, a.progress) for a in acks] == [(result, 0)]
    for _ in range(300):
        rig.step()
    assert rig.sent == []
    assert rig.handler.progress.active == []


def test_land_in_the_air_reports_the_descent_and_ends_accepted_once_landed_and_disarmed():
    rig = Rig(armed=True, mode="GUIDED", time_s=50.0, landed=False, landed_state=2,
              alt_rel_m=20.0, position_ned_m=(1.0, 2.0, -22.0))
    first = rig.send(Gcs().command_long(LAND, 0, 0, 0, float("nan")))  # MAVSDK's land()
    assert [(a.result, a.progress) for a in first] == [(IN_PROGRESS, 0)]
    assert rig.vehicle.named("land") == [()]
    h = 20.0
    while h > 0.0:
        h = max(0.0, h - 1.0 * STEP_S)
        rig.step(mode="LAND", landed_state=4, alt_rel_m=h)
    rig.step(landed=True, landed_state=1)  # touchdown: still armed until the disarm delay
    for _ in range(200):
        rig.step()
    assert rig.acks(LAND, ACCEPTED) == []
    assert rig.acks(LAND)[-1][2].progress == 100
    rig.step(armed=False)
    rig.step()
    finals = [m for _, _, m in rig.acks(LAND) if m.result != IN_PROGRESS]
    assert [m.result for m in finals] == [ACCEPTED]
    progress = [m.progress for _, _, m in rig.acks(LAND, IN_PROGRESS)]
    assert progress == sorted(progress) and len(progress) >= 40
    # half-way down (10 m of 20 m) the progress says 50 %
    t_half = 50.0 + 10.0
    near = min(rig.acks(LAND, IN_PROGRESS), key=lambda a: abs(a[0] - t_half))
    assert near[2].progress == pytest.approx(100.0 * (near[0] - 50.0) / 20.0, abs=3.0)


def test_land_without_a_known_height_reports_progress_unknown():
    rig = Rig(armed=True, mode="LOITER", time_s=50.0, landed=False, landed_state=2,
              home_set=False, alt_rel_m=0.0)
    rig.send(Gcs().command_long(LAND))
    for _ in range(120):
        rig.step(mode="LAND", landed_state=4)
    assert {m.progress for _, _, m in rig.acks(LAND, IN_PROGRESS)} == {PROGRESS_UNKNOWN}


def test_leaving_land_in_the_air_ends_it_failed():
    rig = Rig(armed=True, mode="GUIDED", time_s=50.0, landed=False, landed_state=2, alt_rel_m=20.0)
    rig.send(Gcs().command_long(LAND))
    for _ in range(100):
        rig.step(mode="LAND", landed_state=4, alt_rel_m=rig.st.alt_rel_m - 0.01)
    rig.step(mode="RTL", landed_state=2)
    finals = [m for _, _, m in rig.acks(LAND) if m.result != IN_PROGRESS]
    assert [m.result for m in finals] == [FAILED]
    assert any("Land failed" in text and "RTL" in text for _, text in rig.texts)


def test_a_status_older_than_the_command_cannot_end_it():
    """The snapshot the command was handled with (mode GUIDED) predates the LAND mode change;
    until the flight core refreshes the status only progress updates go out."""
    rig = Rig(armed=True, mode="GUIDED", time_s=50.0, landed=False, landed_state=2, alt_rel_m=20.0)
    rig.send(Gcs().command_long(LAND))
    for _ in range(160):  # the poll runs, the status does not move on (a paused SITL)
        rig.t += STEP_S
        out = rig.handler.tick(rig.st, rig.t)
        rig.sent += [(rig.t, r, m) for r, m in out.sends]
    assert [m.result for _, _, m in rig.acks(LAND)] == [IN_PROGRESS] * 3
    rig.step(mode="LAND", landed_state=4)
    assert rig.handler.progress.operation(LAND) is not None


def test_sim_time_going_back_ends_the_operation_failed():
    rig = Rig(armed=True, mode="GUIDED", time_s=50.0)
    rig.send(Gcs().command_long(TAKEOFF, 0, 0, 0, 0, 0, 0, 10.0))
    rig.t = 1.0  # the SITL restarted
    rig.step()
    assert [m.result for _, _, m in rig.acks(TAKEOFF)] == [FAILED]
    assert rig.handler.progress.active == []


def test_command_int_takeoff_and_do_land_start_are_tracked_and_land_on_the_ground_is_immediate():
    rig = Rig(armed=True, mode="GUIDED", time_s=5.0)
    # on the ground a land command has nothing to wait for: one ACCEPTED, as before
    assert [(a.command, a.result) for a in rig.send(Gcs().command_long(LAND))] == [(LAND, ACCEPTED)]
    assert [(a.command, a.result) for a in rig.send(Gcs().command_long(LAND_START))] == \
        [(LAND_START, ACCEPTED)]
    assert [(a.command, a.result) for a in rig.send(Gcs().command_int(TAKEOFF, 7.0))] == \
        [(TAKEOFF, IN_PROGRESS)]
    assert rig.vehicle.named("takeoff") == [(7.0,)]
    climb(rig, ground_down_m=-0.5, alt_m=7.0)
    assert [m.result for _, _, m in rig.acks(TAKEOFF) if m.result != IN_PROGRESS] == [ACCEPTED]
    # in the air MAVProxy's "land" (DO_LAND_START) is a tracked landing like NAV_LAND
    rig.st.alt_rel_m = 7.0
    assert [(a.command, a.result) for a in rig.send(Gcs().command_long(LAND_START))] == \
        [(LAND_START, IN_PROGRESS)]
    while rig.st.alt_rel_m > 0.0:
        rig.step(mode="LAND", landed_state=4, alt_rel_m=max(0.0, rig.st.alt_rel_m - 0.01))
    rig.step(landed=True, landed_state=1, armed=False)
    assert [m.result for _, _, m in rig.acks(LAND_START) if m.result != IN_PROGRESS] == [ACCEPTED]


def test_return_to_launch_is_a_mode_change_with_one_ack():
    rig = Rig(armed=True, mode="GUIDED", time_s=5.0, landed=False, landed_state=2, alt_rel_m=10.0)
    assert [a.result for a in rig.send(Gcs().command_long(RTL))] == [ACCEPTED]
    for _ in range(300):
        rig.step(mode="RTL")
    assert rig.sent == []
