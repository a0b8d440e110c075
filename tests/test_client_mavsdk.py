"""Acceptance: the real, unmodified MAVSDK (4.x, the native binding) flies a real ``xcell-vehicle``.

MAVSDK connects as a ground station over TCP (``tcpout://127.0.0.1:PORT``; ``tcp://`` is
deprecated in 4.x and the gRPC-era ``System().connect(system_address=...)`` is gone: a
``Mavsdk`` object adds the connection and hands out the ``System``).  Its library runs in
this process (``libcmavsdk.so`` in the wheel, no ``mavsdk_server``).  Each test starts its
own vehicle in real time (``--speedup 1``, MAVSDK's timeouts are wall-clock) with a second
pymavlink client beside it (``tests.clients.SideLink``) that gives the sim time and the
vehicle's own view; the SITL's truth log, read after the vehicle stopped, judges the flight.

Mission items go through ``mission_raw`` with the ArduPilot home slot at seq 0 (MAVSDK's
Mission plugin is PX4-style: its first item would land in the home slot).
"""

from __future__ import annotations

import asyncio
import json
import math
import time
from pathlib import Path

import numpy as np
import pytest

from sitl.common.geodesy import LocalFrame
from tests.clients import SideLink
from tests.vehicle_harness import MAV

pytest.importorskip("mavsdk", minversion="4.0", reason="MAVSDK-Python 4.x is not installed (test extra)")

from mavsdk.asyncio import Autopilot, ComponentType, Configuration, Mavsdk  # noqa: E402
from mavsdk.asyncio import Vehicle as VehicleType  # noqa: E402
from mavsdk.asyncio.plugins.action import ActionAsync, ActionError  # noqa: E402
from mavsdk.asyncio.plugins.mission_raw import MissionItem, MissionRawAsync  # noqa: E402
from mavsdk.asyncio.plugins.telemetry import FlightMode, LandedState, TelemetryAsync  # noqa: E402

SPEEDUP = 0.0
PLAN = Path(__file__).parent / "data" / "xcell_demo.plan"
REL_ALT = MAV.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT


@pytest.fixture
def link(tmp_path):
    side = SideLink(tmp_path, speedup=SPEEDUP, wall_timeout_s=200.0)
    try:
        yield side
    finally:
        side.stop()


class Client:
    """A MAVSDK ground station on one vehicle, with its telemetry streams recorded."""

    def __init__(self, link: SideLink) -> None:
        self.link = link
        self.samples: dict[str, list] = {}
        self._tasks: list[asyncio.Task] = []

    async def __aenter__(self):
        config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
        self.mavsdk = Mavsdk(config)
        await self.mavsdk.__aenter__()
        try:
            await self.mavsdk.add_any_connection(f"tcpout://127.0.0.1:{self.link.port}")
            self.system = await self.mavsdk.first_autopilot(timeout_s=20.0)
            assert self.system is not None, "MAVSDK found no autopilot\n" + self.link.errors()
        except BaseException:
            await self.mavsdk.__aexit__(None, None, None)
            raise
        self.telemetry = TelemetryAsync(self.system)
        self.action = ActionAsync(self.system)
        self.mission = MissionRawAsync(self.system)
        for name, stream in (("position", self.telemetry.subscribe_position),
                             ("attitude", self.telemetry.subscribe_attitude_euler),
                             ("armed", self.telemetry.subscribe_armed),
                             ("in_air", self.telemetry.subscribe_in_air),
                             ("landed_state", self.telemetry.subscribe_landed_state),
                             ("flight_mode", self.telemetry.subscribe_flight_mode),
                             ("health_all_ok", self.telemetry.subscribe_health_all_ok),
                             ("mission_progress", self.mission.subscribe_mission_progress)):
            self._tasks.append(asyncio.create_task(self._record(name, stream())))
        return self

    async def _record(self, name: str, stream) -> None:
        sink = self.samples.setdefault(name, [])
        async for value in stream:
            sink.append((self.link.sim_s, value))

    async def __aexit__(self, *exc):
        for t in self._tasks:
            t.cancel()
        await asyncio.gather(*self._tasks, return_exceptions=True)
        await self.mavsdk.__aexit__(*exc)

    def latest(self, name: str):
        s = self.samples.get(name)
        return s[-1][1] if s else None

    async def until(self, pred, sim_timeout_s: float, what: str):
        """Await until ``pred()`` is truthy (returned), on the vehicle's sim time."""
        link = self.link
        t_end = link.sim_s + sim_timeout_s
        while True:
            r = pred()
            if r:
                return r
            assert link.vehicle.proc.poll() is None, f"vehicle exited waiting for {what}\n{link.errors()}"
            assert link.sim_s <= t_end, f"{what}: not within {sim_timeout_s} s of sim time\n{link.errors()}"
            assert time.monotonic() < link.vehicle.deadline, f"{what}: wall-clock safety timeout\n{link.errors()}"
            await asyncio.sleep(0.02)

    async def sim_sleep(self, dt_s: float) -> None:
        t = self.link.sim_s + dt_s
        await self.until(lambda: self.link.sim_s >= t, dt_s + 2.0, "sim time")

    async def retry(self, call, what: str, sim_timeout_s: float = 30.0) -> None:
        """``await call()`` once a sim second until it succeeds (arming waits for the EKF: the
        vehicle refuses it until then)."""
        t_end = self.link.sim_s + sim_timeout_s
        while True:
            try:
                await call()
                return
            except ActionError as exc:
                assert self.link.sim_s < t_end, f"{what} still refused ({exc.result.name})\n{self.link.errors()}"
            await self.sim_sleep(1.0)

    def position_ok(self, lat: float, lon: float, tol_m: float):
        p = self.latest("position")
        if p is None:
            return None
        n, e, _ = LocalFrame(lat, lon, 0.0).lla_to_ned(p.latitude_deg, p.longitude_deg, 0.0)
        return p if math.hypot(n, e) < tol_m else None

    async def take_off(self, alt_m: float) -> None:
        await self.until(lambda: self.latest("health_all_ok"), 30.0, "health all OK")
        await self.retry(self.action.arm, "arm")
        await self.until(lambda: self.latest("armed"), 5.0, "armed telemetry")
        await self.action.set_takeoff_altitude(alt_m)
        # takeoff() at once, during the rotor run-up: it returns with the final COMMAND_ACK, sent
        # once the vehicle holds at the altitude (IN_PROGRESS ACKs before that keep MAVSDK waiting)
        await self.action.takeoff()
        await self.until(lambda: (p := self.latest("position")) is not None and p.relative_altitude_m > alt_m - 0.5,
                         2.0, "take-off altitude when takeoff() returned")


def run(coro):
    return asyncio.run(coro)


def test_mavsdk_connects_over_tcp_and_sees_a_healthy_ardupilot_helicopter(link):
    async def scenario():
        async with Client(link) as c:
            assert await c.system.get_system_id() == link.sysid
            assert await c.system.autopilot_type() == Autopilot.ARDUPILOT
            assert await c.system.vehicle_type() == VehicleType.MULTICOPTER  # MAVSDK's class of a helicopter
            await c.until(lambda: c.latest("health_all_ok"), 30.0, "health all OK")
            health = await c.telemetry.health()
            assert health.is_global_position_ok and health.is_home_position_ok and health.is_armable
            home = await c.telemetry.home()
            side_home = link.home()
            assert home.latitude_deg == pytest.approx(side_home.latitude * 1e-7, abs=1e-7)
            assert home.longitude_deg == pytest.approx(side_home.longitude * 1e-7, abs=1e-7)
            # the position and attitude streams run, and say what the vehicle says
            t0 = link.sim_s
            n_pos, n_att = len(c.samples["position"]), len(c.samples["attitude"])
            await c.sim_sleep(3.0)
            pos_rate = (len(c.samples["position"]) - n_pos) / (link.sim_s - t0)
            att_rate = (len(c.samples["attitude"]) - n_att) / (link.sim_s - t0)
            assert pos_rate >= 2.0 and att_rate >= 2.0, (pos_rate, att_rate)
            p, att = c.latest("position"), c.latest("attitude")
            gp, sa = link.last("GLOBAL_POSITION_INT"), link.last("ATTITUDE")
            assert p.latitude_deg == pytest.approx(gp.lat * 1e-7, abs=2e-6)  # ~0.2 m: parked, noisy GPS
            assert p.longitude_deg == pytest.approx(gp.lon * 1e-7, abs=3e-6)
            assert p.relative_altitude_m == pytest.approx(gp.relative_alt * 1e-3, abs=0.3)
            assert att.roll_deg == pytest.approx(math.degrees(sa.roll), abs=1.0)
            assert att.pitch_deg == pytest.approx(math.degrees(sa.pitch), abs=1.0)
            assert c.latest("armed") is False and c.latest("in_air") is False
            assert c.latest("landed_state") == LandedState.ON_GROUND

    run(scenario())


def test_mavsdk_arms_takes_off_flies_goto_returns_to_launch_and_lands(link):
    rec = {}

    async def scenario():
        async with Client(link) as c:
            await c.take_off(10.0)
            home = await c.telemetry.home()  # set where it armed
            assert c.latest("in_air") is True
            # goto a point 20 m north at the same height
            p = c.latest("position")
            frame = LocalFrame(home.latitude_deg, home.longitude_deg, 0.0)
            lat, lon, _ = frame.ned_to_lla(20.0, 0.0, 0.0)
            await c.action.goto_location(lat, lon, p.absolute_altitude_m, 0.0)
            await c.until(lambda: c.position_ok(lat, lon, 1.5), 30.0, "the goto point")
            rec["goto"] = (link.sim_s, frame.lla_to_ned(lat, lon, 0.0))
            await c.action.return_to_launch()
            await c.until(lambda: c.latest("flight_mode") == FlightMode.RETURN_TO_LAUNCH, 5.0, "RTL mode")
            await c.until(lambda: c.position_ok(home.latitude_deg, home.longitude_deg, 2.0), 40.0, "back home")
            await c.action.land()  # returns with the final ACK: landed and disarmed
            await c.until(lambda: c.latest("flight_mode") == FlightMode.LAND, 5.0, "LAND mode")
            await c.until(lambda: c.latest("armed") is False, 3.0, "disarmed when land() returned")
            assert c.latest("landed_state") == LandedState.ON_GROUND
            assert c.latest("in_air") is False
            rec["modes"] = {m for _, m in c.samples["flight_mode"]}

    run(scenario())
    _, truth = link.stop()
    t_goto, (n_goto, e_goto, _) = rec["goto"]
    origin = np.array([truth["x_n"][0], truth["y_e"][0]])
    i = int(np.searchsorted(truth["t_s"], t_goto))
    assert math.hypot(truth["x_n"][i] - origin[0] - n_goto, truth["y_e"][i] - origin[1] - e_goto) < 3.0
    assert np.max(-truth["z_d"]) > 9.0
    assert math.hypot(truth["x_n"][-1] - origin[0], truth["y_e"][-1] - origin[1]) < 3.0  # landed at home
    assert {FlightMode.RETURN_TO_LAUNCH, FlightMode.LAND} <= rec["modes"]


def _item(seq, cmd, lat=0.0, lon=0.0, alt=0.0, p1=0.0, p2=0.0, frame=REL_ALT, current=0) -> MissionItem:
    return MissionItem(seq, frame, cmd, current, 1, p1, p2, 0.0, 0.0, round(lat * 1e7), round(lon * 1e7),
                       float(alt), MAV.MAV_MISSION_TYPE_MISSION)


def _fields(it) -> tuple:
    """The fields an item must keep through upload and download (NaN params compare equal)."""
    params = tuple(None if math.isnan(p) else p for p in (it.param1, it.param2, it.param3, it.param4))
    return (it.seq, it.frame, it.command, it.autocontinue, *params, it.x, it.y, round(it.z, 3), it.mission_type)


def _home_item(home) -> MissionItem:
    """Seq 0, the ArduPilot home slot (the vehicle keeps its own home there)."""
    return _item(0, MAV.MAV_CMD_NAV_WAYPOINT, home.latitude_deg, home.longitude_deg, home.absolute_altitude_m,
                 frame=MAV.MAV_FRAME_GLOBAL_INT, current=1)


async def _fly_mission(c: Client, last_cmd: int, rec: dict, legs_m=((25.0, 0.0), (25.0, 20.0))) -> None:
    """Upload home/TAKEOFF 10 m/waypoints/``last_cmd`` (NAV_LAND at home or RTL) with mission_raw,
    read it back, arm, start it and wait until the vehicle has landed and disarmed."""
    await c.until(lambda: c.latest("health_all_ok"), 30.0, "health all OK")
    home = await c.telemetry.home()
    frame = LocalFrame(home.latitude_deg, home.longitude_deg, 0.0)
    wps = [frame.ned_to_lla(n, e, 0.0) for n, e in legs_m]
    items = [_home_item(home), _item(1, MAV.MAV_CMD_NAV_TAKEOFF, alt=10.0)]
    items += [_item(2 + k, MAV.MAV_CMD_NAV_WAYPOINT, lat, lon, 10.0, p2=2.0) for k, (lat, lon, _) in enumerate(wps)]
    if last_cmd == MAV.MAV_CMD_NAV_LAND:
        items.append(_item(len(items), last_cmd, home.latitude_deg, home.longitude_deg))
    else:
        items.append(_item(len(items), last_cmd))
    await c.mission.upload_mission(items)
    got = await c.mission.download_mission()
    rec["sent"], rec["got"] = items, got
    rec["side"] = c.link.download_mission()  # what the vehicle holds, read by the second client
    await c.retry(c.action.arm, "arm")
    await c.mission.start_mission()
    await c.until(lambda: c.latest("flight_mode") == FlightMode.MISSION, 5.0, "AUTO (MISSION) mode")
    await c.until(lambda: c.latest("in_air"), 40.0, "airborne in AUTO")
    await c.until(lambda: c.latest("armed") is False, 150.0, "mission flown, landed, disarmed")
    await c.sim_sleep(1.0)
    rec["progress"] = [p for _, p in c.samples["mission_progress"]]
    rec["modes"] = {m for _, m in c.samples["flight_mode"]}
    rec["finished"] = await c.mission.is_mission_finished()
    rec["reached"] = {m.seq for m in c.link.msgs("MISSION_ITEM_REACHED")}
    rec["wps_ned"] = [frame.lla_to_ned(*wp) for wp in wps]


def test_mavsdk_mission_raw_upload_download_and_run_to_landing(link):
    rec = {}

    async def scenario():
        async with Client(link) as c:
            await _fly_mission(c, MAV.MAV_CMD_NAV_LAND, rec)

    run(scenario())
    _, truth = link.stop()
    sent, got = rec["sent"], rec["got"]
    assert [_fields(it) for it in got[1:]] == [_fields(it) for it in sent[1:]]
    assert (got[0].x, got[0].y) == (sent[0].x, sent[0].y)  # the home slot
    assert [(m.command, m.x, m.y) for m in rec["side"]] == [(it.command, it.x, it.y) for it in got]
    assert {1, 2, 3} <= rec["reached"], rec["reached"]
    assert max(p.current for p in rec["progress"]) >= 4, [(p.current, p.total) for p in rec["progress"]]
    assert rec["finished"] is True
    pos = np.column_stack([truth["x_n"], truth["y_e"]])
    origin = pos[0]
    for n, e, _ in rec["wps_ned"]:
        assert np.min(np.hypot(pos[:, 0] - origin[0] - n, pos[:, 1] - origin[1] - e)) < 3.0, (n, e)
    assert math.hypot(*(pos[-1] - origin)) < 3.0  # NAV_LAND at home
    assert np.max(-truth["z_d"]) > 9.0


def test_mavsdk_imports_a_qgc_plan_and_round_trips_mission_fence_and_rally(link):
    async def scenario():
        async with Client(link) as c:
            await c.until(lambda: c.latest("health_all_ok"), 30.0, "health all OK")
            plan = await c.mission.import_qgroundcontrol_mission(str(PLAN))
            assert plan.mission_items and plan.geofence_items and plan.rally_items
            await c.mission.upload_mission(plan.mission_items)
            await c.mission.upload_geofence(plan.geofence_items)
            await c.mission.upload_rally_points(plan.rally_items)
            mission = await c.mission.download_mission()
            fence = await c.mission.download_geofence()
            rally = await c.mission.download_rallypoints()
            # the mission after the home slot, the fence and the rally points come back as sent
            assert [_fields(it) for it in mission[1:]] == [_fields(it) for it in plan.mission_items[1:]]
            assert [_fields(it) for it in fence] == [_fields(it) for it in plan.geofence_items]
            assert [_fields(it) for it in rally] == [_fields(it) for it in plan.rally_items]
            # MAVSDK put the plan's planned home at seq 0; the vehicle answers with its own home there
            planned_home = json.loads(PLAN.read_text())["mission"]["plannedHomePosition"]
            assert (plan.mission_items[0].x, plan.mission_items[0].y) == tuple(round(v * 1e7) for v in planned_home[:2])
            home = await c.telemetry.home()
            assert (mission[0].x, mission[0].y) == (round(home.latitude_deg * 1e7), round(home.longitude_deg * 1e7))
            assert len(link.download_mission(MAV.MAV_MISSION_TYPE_FENCE)) == len(plan.geofence_items)
            assert len(link.download_mission(MAV.MAV_MISSION_TYPE_RALLY)) == len(plan.rally_items)

    run(scenario())


# --- ArduPilot Copter profile details MAVSDK relies on (once deviations, fixed): lockstep at
# --speedup 0: they check protocol state, not timing, and MAVSDK copes with the faster sim.


@pytest.fixture
def fast_link(tmp_path):
    side = SideLink(tmp_path, speedup=0.0, wall_timeout_s=120.0)
    try:
        yield side
    finally:
        side.stop()


def test_mavsdk_mission_ending_in_rtl_stays_in_mission_mode_and_finishes(fast_link):
    rec = {}

    async def scenario():
        async with Client(fast_link) as c:
            await _fly_mission(c, MAV.MAV_CMD_NAV_RETURN_TO_LAUNCH, rec, legs_m=((15.0, 0.0),))

    run(scenario())
    assert FlightMode.RETURN_TO_LAUNCH not in rec["modes"], rec["modes"]
    assert rec["finished"] is True
    last = rec["progress"][-1]
    assert last.current == last.total, (last.current, last.total)


def test_mavsdk_parked_vehicle_reports_zero_relative_altitude(fast_link):
    async def scenario():
        async with Client(fast_link) as c:
            await c.until(lambda: c.latest("health_all_ok"), 30.0, "health all OK")
            await c.sim_sleep(5.0)
            p = c.latest("position")
            home = await c.telemetry.home()
            assert abs(p.relative_altitude_m) < 0.5, p.relative_altitude_m
            assert p.absolute_altitude_m == pytest.approx(home.absolute_altitude_m, abs=0.5)

    run(scenario())
