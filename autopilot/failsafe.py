"""Failsafes (ArduPilot Copter semantics where the parameters carry ArduPilot names).

Evaluated a few tens of times per sim second by the process with the vehicle status; each
returns an action (a mode name) once when it triggers, with a STATUSTEXT, and re-arms when the
condition clears:

* navigation filter: unhealthy for ``ekf_grace_s`` while flying -> LAND (FS_EKF_ACTION);
* GCS heartbeat loss: no heartbeat from a ground station for FS_GCS_TIMEOUT while flying, after
  one was heard -> RTL (1..3) or LAND (4, 5) per FS_GCS_ENABLE (0: off);
* geofence (FENCE_ENABLE, FENCE_TYPE bits 1 altitude / 2 circle): above FENCE_ALT_MAX or
  beyond FENCE_RADIUS from home -> RTL, or LAND if FENCE_ACTION = 2 (0: report only).
"""

from __future__ import annotations

import math
from dataclasses import dataclass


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


class Failsafes:
    """See module docstring."""

    def __init__(self, params: FailsafeParams | None = None) -> None:
        self.p = params or FailsafeParams()
        self._ekf_bad_since: float | None = None
        self.active: set[str] = set()

    def _trigger(self, name: str, action: str | None, text: str, out: list) -> None:
        if name not in self.active:
            self.active.add(name)
            out.append((action, text))

    def evaluate(self, t: float, flying: bool, mode: str, nav_healthy: bool,
                 last_gcs_heartbeat_s: float | None, height_above_home_m: float,
                 distance_from_home_m: float) -> list[tuple[str | None, str]]:
        """New triggers as (mode to switch to or None, STATUSTEXT)."""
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
            if breach:
                action = None if p.fence_action == 0 else ("LAND" if p.fence_action == 2 else "RTL")
                self._trigger("fence", action, "Fence breach: " + ", ".join(breach)
                              + (f", {action}" if action else ""), out)
            else:
                self.active.discard("fence")
        return out


def distance_2d(a, b) -> float:
    return math.hypot(a[0] - b[0], a[1] - b[1])
