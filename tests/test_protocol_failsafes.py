"""Failsafes in flight, over the real MAVLink link (process level; autopilot/failsafe.py).

* GCS heartbeat loss (``--speedup 1``: a ground station sends its heartbeat on wall-clock time,
  so the timeout is only meaningful when sim time runs at wall-clock rate): with
  FS_GCS_ENABLE = 1 and FS_GCS_TIMEOUT = 3 s the vehicle hovers for several seconds on the
  client's 1 Hz heartbeats without reacting, and once the client goes silent it switches to
  RTL (HEARTBEAT custom_mode 6) with a STATUSTEXT, not before the timeout and within
  timeout + 2 s of sim time of the last heartbeat sent.
* Geofence (``--speedup 0``): FENCE_ENABLE = 1, FENCE_TYPE = 1 (altitude), FENCE_ALT_MAX = 15 m
  (inside the parameter's range: the echo carries 15); hovering at 10 m does not trip it; a
  GUIDED climb to 20 m above home is cut off by a breach STATUSTEXT and RTL, the helicopter
  never gets near 20 m.
* EKF failsafe (``--speedup 0``): ``fault gps_loss`` on the SITL's control socket while flying;
  the filter reports unhealthy (SYS_STATUS AHRS bit), the vehicle says so and LANDs (custom
  mode 9), and it comes down.
"""

from __future__ import annotations

import math
import re

import numpy as np

from tests.hil_client import control_command
from tests.vehicle_harness import MAV, Vehicle

INSTANCE_GCS, INSTANCE_FENCE, INSTANCE_EKF = 134, 135, 136
RTL, LAND, GUIDED = 6, 9, 4


class SilenceableVehicle(Vehicle):
    """The harness vehicle whose client can stop sending its GCS heartbeat (``pump`` sends one
    every sim second while ``gcs_heartbeats`` is True)."""

    gcs_heartbeats = True

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.keep |= {"SYS_STATUS", "PARAM_VALUE"}

    def pump(self, timeout: float = 0.2):
        if not self.gcs_heartbeats:
            self._gcs_hb_t = math.inf  # never due
        return super().pump(timeout)

    @property
    def last_heartbeat_sent_s(self) -> float:
        return self._gcs_hb_t


def set_param(v: Vehicle, name: str, value: float) -> float:
    v.m.mav.param_set_send(v.m.target_system, 1, name.encode(), value, MAV.MAV_PARAM_TYPE_REAL32)
    echo = v.wait_until(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == name, 3.0, f"{name} echo")
    return echo.param_value


def stderr_text(v: Vehicle) -> str:
    with open(v.stderr.name) as f:
        return f.read()


def texts_since(v: Vehicle, n: int) -> list[str]:
    return [m.text for m in v.msgs.get("STATUSTEXT", [])[n:]]


def mode_now(v: Vehicle) -> int:
    return v.msgs["HEARTBEAT"][-1].custom_mode


def test_gcs_heartbeat_loss_triggers_rtl_after_the_timeout(tmp_path):
    with SilenceableVehicle(INSTANCE_GCS, tmp_path, speedup=1.0, wall_timeout_s=120.0) as v:
        v.wait_sim(1.0)
        assert set_param(v, "FS_GCS_ENABLE", 1) == 1
        assert set_param(v, "FS_GCS_TIMEOUT", 3) == 3.0
        v.take_off(10.0)
        # hovering on the client's 1 Hz heartbeats: no failsafe (timeout 3 s)
        n0 = len(v.msgs.get("STATUSTEXT", []))
        v.wait_sim(v.sim_s + 4.0)
        assert mode_now(v) == GUIDED
        assert not [t for t in texts_since(v, n0) if "failsafe" in t.lower()]
        # the ground station goes silent
        n1 = len(v.msgs.get("STATUSTEXT", []))
        t_last = v.last_heartbeat_sent_s
        v.gcs_heartbeats = False
        text = v.wait_until(lambda m: m.get_type() == "STATUSTEXT" and "GCS failsafe" in m.text, 3.0 + 2.0 + 1.0,
                            "GCS failsafe STATUSTEXT")
        t_text = v.sim_s
        hb = v.wait_until(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == RTL,
                          t_last + 3.0 + 2.0 - v.sim_s, "RTL within timeout + 2 s")
        t_rtl = v.sim_s
        v.stop()
    assert "Traceback" not in stderr_text(v)
    print(f"last GCS heartbeat at {t_last:.2f} s, STATUSTEXT '{text.text}' at {t_text:.2f} s, "
          f"RTL HEARTBEAT at {t_rtl:.2f} s (sim)")
    assert t_text - t_last >= 3.0 - 0.1  # not before the timeout (0.1 s: client clock resolution)
    assert t_rtl - t_last <= 3.0 + 2.0
    assert hb.base_mode & MAV.MAV_MODE_FLAG_SAFETY_ARMED
    silent_for = float(re.search(r"no heartbeat for ([\d.]+) s", text.text).group(1))
    assert 3.0 <= silent_for <= 3.2  # printed with one decimal
    assert not [t for t in texts_since(v, n1) if "EKF" in t or "Fence" in t]


def test_altitude_fence_breach_reports_and_rtls(tmp_path):
    with SilenceableVehicle(INSTANCE_FENCE, tmp_path) as v:
        v.wait_sim(1.0)
        assert set_param(v, "FENCE_ALT_MAX", 15) == 15.0  # the minimum (10 m) allows 15 m
        assert set_param(v, "FENCE_TYPE", 1) == 1
        assert set_param(v, "FENCE_ENABLE", 1) == 1
        v.wait_until(lambda m: m.get_type() == "SYS_STATUS"
                     and m.onboard_control_sensors_enabled & MAV.MAV_SYS_STATUS_GEOFENCE, 3.0, "fence enabled")
        v.take_off(10.0)
        z_home = v.msgs["HOME_POSITION"][-1].z  # set at arming, same frame as LOCAL_POSITION_NED
        n0 = len(v.msgs.get("STATUSTEXT", []))
        v.wait_sim(v.sim_s + 4.0)
        assert not [t for t in texts_since(v, n0) if "Fence" in t]  # 10 m: inside
        n, e, _ = v.local_position()
        v.goto_local(n, e, z_home - 20.0)  # climb to 20 m above home
        t_cmd = v.sim_s
        text = v.wait_until(lambda m: m.get_type() == "STATUSTEXT" and "Fence breach" in m.text, 20.0,
                            "fence breach STATUSTEXT")
        v.wait_until(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == RTL, 3.0, "RTL after the breach")
        v.wait_sim(v.sim_s + 5.0)  # the climb at 2.5 m/s would have reached 20 m within 2 s
        assert mode_now(v) == RTL
        heights = [z_home - m.z for m in v.msgs["LOCAL_POSITION_NED"] if m.time_boot_ms * 1e-3 >= t_cmd]
        _, truth = v.stop()
    assert "Traceback" not in stderr_text(v)
    breach_alt = float(re.search(r"altitude ([\d.]+) m > 15 m", text.text).group(1))
    print(f"breach: '{text.text}'; highest nav height after the climb command {max(heights):.2f} m, "
          f"truth {np.max(-truth['z_d']) - 0.33:.2f} m")
    assert 15.0 <= breach_alt < 16.0  # printed with one decimal
    assert 14.5 < max(heights) < 18.0  # it climbed to the fence, and never got near the 20 m target
    assert np.max(-truth["z_d"]) - 0.33 < 18.0


def test_gps_loss_in_flight_makes_the_filter_unhealthy_and_the_vehicle_land(tmp_path):
    with SilenceableVehicle(INSTANCE_EKF, tmp_path) as v:
        v.take_off(10.0)
        v.wait_sim(v.sim_s + 3.0)
        assert mode_now(v) == GUIDED
        n0 = len(v.msgs.get("STATUSTEXT", []))
        height_at_fault = v.msgs["HOME_POSITION"][-1].z - v.local_position()[2]
        reply = control_command(INSTANCE_EKF, "fault gps_loss")
        assert reply.startswith("ok fault"), reply
        t_fault = v.sim_s
        v.wait_until(lambda m: m.get_type() == "SYS_STATUS"
                     and not m.onboard_control_sensors_health & MAV.MAV_SYS_STATUS_AHRS, 5.0, "filter unhealthy")
        t_unhealthy = v.sim_s
        v.wait_until(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == LAND, 5.0, "LAND")
        t_land = v.sim_s
        texts = texts_since(v, n0)
        v.wait_until(lambda m: m.get_type() == "EXTENDED_SYS_STATE"
                     and m.landed_state == MAV.MAV_LANDED_STATE_ON_GROUND, 60.0, "landed")
        v.wait_sim(v.sim_s + 1.0)
        _, truth = v.stop()
    stderr = stderr_text(v)
    print(f"gps_loss at {t_fault:.2f} s: AHRS unhealthy at {t_unhealthy:.2f} s, LAND at {t_land:.2f} s; {texts}")
    assert any("EKF failsafe" in t for t in texts), texts
    assert t_land - t_fault <= 1.0 + 1.0 + 2.0  # GPS timeout 1 s + failsafe grace 1 s + 2 s
    assert height_at_fault > 8.0  # it was flying (10 m) when the fault came
    assert truth["z_d"][-1] > -0.5  # on its skids (z_d = -0.32 on the ground)
    touchdowns = [line for line in stderr.splitlines() if "ground: touchdown" in line]
    assert touchdowns and float(touchdowns[-1].rsplit("vertical speed", 1)[1].split()[0]) <= 1.0, stderr
    assert "hard_landing" not in stderr and "Traceback" not in stderr
