"""Acceptance: MAVSDK's own take-off-and-land flow, as its examples write it, flies the vehicle.

MAVSDK-Python's ``examples/takeoff_and_land.py`` connects on ``udpin://0.0.0.0:14540`` (the
vehicle's API port, 14540+N), waits until connected and until the health says the global
position and home are OK, then ``arm()``, at once ``takeoff()``, ``asyncio.sleep(10)`` and
``land()`` -- no retries, no waiting for the rotor. The flow here is that one, in the API of
the installed MAVSDK 4.x native binding (``Mavsdk`` / ``first_autopilot`` / plugin objects
instead of the gRPC-era ``System().connect``); every call must succeed as it stands: the
take-off is accepted during the rotor run-up (IN_PROGRESS until the rotor is at speed and the
climb is done); after ``land()`` the vehicle lands and disarms by itself. A second pymavlink client
(``tests.clients.SideLink``) and the SITL truth log judge the flight.
"""

from __future__ import annotations

import asyncio

import numpy as np
import pytest

from tests.clients import SideLink

pytest.importorskip("mavsdk", minversion="4.0", reason="MAVSDK-Python 4.x is not installed (test extra)")

from mavsdk.asyncio import ComponentType, Configuration, Mavsdk  # noqa: E402
from mavsdk.asyncio.plugins.action import ActionAsync  # noqa: E402
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync  # noqa: E402


async def takeoff_and_land(address: str, marks: dict, link: SideLink) -> None:
    """The example's flow; ``marks`` gets the side link's sim time after each step."""
    async with Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION)) as mavsdk:
        await mavsdk.add_any_connection(address)
        drone = await mavsdk.first_autopilot(timeout_s=30.0)
        assert drone is not None, "MAVSDK found no autopilot\n" + link.errors()

        print("Waiting for drone to connect...")
        if not await drone.is_connected():
            async for connected in drone.is_connected_state():
                if connected:
                    break
        print("-- Connected to drone!")

        telemetry = TelemetryAsync(drone)
        print("Waiting for drone to have a global position estimate...")
        async for health in telemetry.subscribe_health():
            if health.is_global_position_ok and health.is_home_position_ok:
                print("-- Global position estimate OK")
                break

        action = ActionAsync(drone)
        print("-- Arming")
        await action.arm()
        marks["armed"] = link.sim_s

        print("-- Taking off")
        await action.takeoff()
        marks["took_off"] = link.sim_s

        await asyncio.sleep(10)

        print("-- Landing")
        await action.land()
        marks["landed"] = link.sim_s


def test_mavsdk_example_arm_then_takeoff_at_once_then_land(tmp_path):
    link = SideLink(tmp_path, speedup=0.0, wall_timeout_s=240.0)
    marks: dict[str, float] = {}
    try:
        asyncio.run(asyncio.wait_for(takeoff_and_land(f"udpin://0.0.0.0:{link.api_udp_port}", marks, link),
                                     timeout=200.0))
        # the example ends with land(): the vehicle lands and disarms by itself
        link.wait(lambda: not link.armed(), 60.0, "landed and disarmed after land()")
        texts = [m.text for m in link.msgs("STATUSTEXT")]
    finally:
        _, truth = link.stop()
    # the take-off was asked for during the rotor run-up and accepted (no TEMPORARILY_REJECTED)
    assert any("when the rotor is at speed" in t for t in texts), texts
    assert not any("refused" in t.lower() for t in texts), texts
    t = truth["t_s"]
    height = -(truth["z_d"] - truth["z_d"][0])
    # the climb began only once the rotor was up (~10 s of spool-up after arming) ...
    lift = t[np.argmax(height > 0.3)]
    assert lift - marks["armed"] > 9.0, (lift, marks)
    # ... and takeoff() returned at the altitude (MAVSDK's default take-off altitude, 2 m; the
    # vehicle ends its take-off within 0.5 m of the target)
    i = int(np.searchsorted(t, marks["took_off"]))
    assert 1.5 < height.max() < 3.0, height.max()  # it held there: the ten seconds were a hover
    assert height[i] > height.max() - 0.6, (height[i], height.max())
    # after land(): back on the ground where it took off
    assert abs(height[-1]) < 0.2 and marks["landed"] > marks["took_off"]
