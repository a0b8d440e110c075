"""Failsafes (ArduPilot Copter semantics where the parameters carry ArduPilot names).

Evaluated a few tens of times per sim second by the process with the vehicle status; each
returns an action (a mode name) once when it triggers, with a STATUSTEXT, and re-arms when the
condition clears:

* navigation filter: unhealthy for ``ekf_grace_s`` while flying -> LAND (FS_EKF_ACTION);
* GCS heartbeat loss: no heartbeat from a ground station for FS_GCS_TIMEOUT while flying, after
  one was heard -> RTL (1..3) or LAND (4, 5) per FS_GCS_ENABLE (0: off);
* geofence (FENCE_ENABLE, FENCE_TYPE bits 1 altitude / 2 circle / 4 polygon): above
  FENCE_ALT_MAX, beyond FENCE_RADIUS from home, or (bit 4) outside any inclusion zone or inside
  any exclusion zone of the fence mission (``fence_geometry``, an
  :class:`autopilot.fence.FenceGeometry`, checked at ``position_ne_m``) -> RTL, or LAND if
  FENCE_ACTION = 2 (0: report only). The STATUSTEXT names each breached limit or zone
  ("Fence breach: outside inclusion polygon 1, RTL"). Without a geometry or a position
  (no navigation origin yet) the polygon fences are not evaluated.
* fuel (the gauge's remaining fuel, ``fuel_remaining_ml``, see :mod:`autopilot.fuel`): at or
  below BATT_LOW_MAH ml while flying -> BATT_FS_LOW_ACT, at or below BATT_CRT_MAH ->
  BATT_FS_CRT_ACT (0 warn only, 1 LAND, 2 RTL; a vehicle in LAND keeps landing), each once
  ("Low fuel: 38 ml remaining, RTL"); a threshold of 0 disables it. Fuel only goes down, so
  they stay latched (and the vehicle in failsafe) until refuelled.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from autopilot.fence import FenceGeometry


@dataclass
class FailsafeParams:
    fs_gcs_enable: int = 0
    fs_gcs_timeout_s: float = 5.0
    fs_ekf_action: int = 1
    fs_ekf_thresh: float = 0.8  # 0 disables the filter failsafe
    ekf_grace_s: float = 1.0
    fence_enable: int = 0
    fence_type: int = 7
    fence_action: int = 1
    fence_alt_max_m: float = 100.0
    fence_radius_m: float = 300.0
    # fuel (fuel-flow battery monitor: ArduPilot's BATT_* with 1 mAh = 1 ml)
    batt_capacity_ml: float = 500.0
    batt_low_ml: float = 100.0  # 0 disables the low-fuel failsafe and arming check
    batt_crt_ml: float = 50.0  # 0 disables the critical-fuel failsafe
    batt_fs_low_act: int = 2  # 0 warn only, 1 LAND, 2 RTL
    batt_fs_crt_act: int = 1


class Failsafes:
    """See module docstring."""

    def __init__(self, params: FailsafeParams | None = None) -> None:
        self.p = params or FailsafeParams()
        self._ekf_bad_since: float | None = None
        self.active: set[str] = set()
        #: zones of the fence mission (FENCE_TYPE bit 4), NE metres; None: no polygon fences
        self.fence_geometry: FenceGeometry | None = None
        #: the fuel gauge's remaining fuel (ml), set by the process before each evaluation;
        #: None: no gauge (the fuel failsafes are not evaluated)
        self.fuel_remaining_ml: float | None = None

    def _trigger(self, name: str, action: str | None, text: str, out: list) -> None:
        if name not in self.active:
            self.active.add(name)
            out.append((action, text))

    def evaluate(self, t: float, flying: bool, mode: str, nav_healthy: bool,
                 last_gcs_heartbeat_s: float | None, height_above_home_m: float,
                 distance_from_home_m: float, *,
                 position_ne_m: tuple[float, float] | None = None) -> list[tuple[str | None, str]]:
        """New triggers as (mode to switch to or None, STATUSTEXT).

        ``position_ne_m``: (north_m, east_m) in the frame of ``fence_geometry``, for the
        polygon/circle zones (FENCE_TYPE bit 4); None skips them."""
        out: list[tuple[str | None, str]] = []
        p = self.p
        # navigation filter
        if flying and not nav_healthy and p.fs_ekf_thresh > 0.0:
            if self._ekf_bad_since is None:
                self._ekf_bad_since = t
            if t - self._ekf_bad_since >= p.ekf_grace_s:
                self._trigger("ekf", "LAND", "EKF failsafe: navigation unhealthy, landing", out)
        else:
            self._ekf_bad_since = None
            self.active.discard("ekf")
        # GCS heartbeat loss
        if p.fs_gcs_enable and flying and last_gcs_heartbeat_s is not None and \
                t - last_gcs_heartbeat_s > p.fs_gcs_timeout_s:
            action = "LAND" if p.fs_gcs_enable in (4, 5) else "RTL"
            if p.fs_gcs_enable == 2 and mode == "AUTO":
                action = None
            self._trigger("gcs", action, f"GCS failsafe: no heartbeat for "
                          f"{t - last_gcs_heartbeat_s:.1f} s, {action or 'continuing mission'}",
                          out)
        elif last_gcs_heartbeat_s is not None and t - last_gcs_heartbeat_s <= p.fs_gcs_timeout_s:
            self.active.discard("gcs")
        # geofence
        if p.fence_enable and flying:
            breach = []
            if p.fence_type & 1 and height_above_home_m > p.fence_alt_max_m:
                breach.append(f"altitude {height_above_home_m:.1f} m > {p.fence_alt_max_m:g} m")
            if p.fence_type & 2 and distance_from_home_m > p.fence_radius_m:
                breach.append(f"distance {distance_from_home_m:.0f} m > {p.fence_radius_m:g} m")
            geometry = self.fence_geometry
            if p.fence_type & 4 and geometry is not None and position_ne_m is not None:
                breach.extend(geometry.breaches(position_ne_m[0], position_ne_m[1]))
            if breach:
                action = None if p.fence_action == 0 else ("LAND" if p.fence_action == 2 else "RTL")
                self._trigger("fence", action, "Fence breach: " + ", ".join(breach)
                              + (f", {action}" if action else ""), out)
            else:
                self.active.discard("fence")
        # fuel (``fuel_remaining_ml`` from the gauge): low, then critical, once each
        rem = self.fuel_remaining_ml
        if rem is not None:
            low = p.batt_low_ml > 0.0 and rem <= p.batt_low_ml
            crit = p.batt_crt_ml > 0.0 and rem <= p.batt_crt_ml
            if flying and low:
                # both at once (critical reached first): the critical action wins
                action, how = (None, "") if crit else _fuel_action(p.batt_fs_low_act, mode)
                self._trigger("fuel_low", action, f"Low fuel: {rem:.0f} ml remaining{how}", out)
            if flying and crit:
                action, how = _fuel_action(p.batt_fs_crt_act, mode)
                self._trigger("fuel_critical", action,
                              f"Critical fuel: {rem:.0f} ml remaining{how}", out)
            if not low:  # refuelled (or a threshold raised/disabled): re-arm
                self.active.discard("fuel_low")
            if not crit:
                self.active.discard("fuel_critical")
        return out


def _fuel_action(code: int, mode: str) -> tuple[str | None, str]:
    """(mode to switch to, text suffix) of BATT_FS_*_ACT: 0 warn only, 1 LAND, 2 RTL. A
    vehicle already landing keeps landing (ArduPilot: no RTL out of LAND)."""
    if code == 1:
        return "LAND", ", LAND"
    if code == 2:
        return (None, ", landing") if mode == "LAND" else ("RTL", ", RTL")
    return None, ""


def distance_2d(a, b) -> float:
    return math.hypot(a[0] - b[0], a[1] - b[1])
