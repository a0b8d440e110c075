"""Wiring of the vehicle's persistent services: parameters, missions, the GCS server.

``make_gcs_factory(instance, state_dir, log_dir, urls)`` returns the factory the autopilot
process calls with itself: it loads the parameters (``state_dir/instance-N/params.json``) and
the missions (``state_dir/instance-N/missions/``), attaches them so every accepted change is
saved atomically, keeps the flight core's tunables in step with the parameters, and builds the
:class:`autopilot.mavlink.gcs.GcsServer` on the flight core.
"""

from __future__ import annotations

import math
from pathlib import Path

from autopilot.flight import FlightParams
from autopilot.mavlink.gcs import GcsServer
from autopilot.mavlink.mission import MissionStorage, MissionStore
from autopilot.mavlink.params import ParamFile, ParamRegistry, standard_registry

#: parameter -> (FlightParams field, scale to SI)
FLIGHT_PARAM_MAP = {
    "WPNAV_SPEED": ("wp_speed", 0.01),
    "WPNAV_SPEED_UP": ("speed_up", 0.01),
    "WPNAV_SPEED_DN": ("speed_down", 0.01),
    "WPNAV_ACCEL": ("accel", 0.01),
    "WPNAV_RADIUS": ("wp_radius", 0.01),
    "LAND_SPEED": ("land_speed", 0.01),
    "RTL_ALT": ("rtl_alt_m", 0.01),
    "RTL_SPEED": ("rtl_speed", 0.01),
    "DISARM_DELAY": ("disarm_delay_s", 1.0),
    "XC_GOV_RAMP_S": ("spool_time_s", 1.0),
}


FAILSAFE_PARAM_MAP = {
    "FS_GCS_ENABLE": ("fs_gcs_enable", int), "FS_GCS_TIMEOUT": ("fs_gcs_timeout_s", float),
    "FS_EKF_ACTION": ("fs_ekf_action", int), "FENCE_ENABLE": ("fence_enable", int),
    "FENCE_TYPE": ("fence_type", int), "FENCE_ACTION": ("fence_action", int),
    "FENCE_ALT_MAX": ("fence_alt_max_m", float), "FENCE_RADIUS": ("fence_radius_m", float),
}


def apply_failsafe_params(registry: ParamRegistry, fs) -> None:
    """Copy the failsafe and fence parameters into ``fs`` (a FailsafeParams)."""
    for name, (field, cast) in FAILSAFE_PARAM_MAP.items():
        if name in registry:
            setattr(fs, field, cast(registry.get(name)))


def apply_flight_params(registry: ParamRegistry, fp: FlightParams) -> None:
    """Copy the mapped parameters into ``fp`` (SI units)."""
    for name, (field, scale) in FLIGHT_PARAM_MAP.items():
        if name in registry:
            setattr(fp, field, float(registry.get(name)) * scale)
    if "PILOT_TKOFF_ALT" in registry and registry.get("PILOT_TKOFF_ALT") > 0:
        fp.takeoff_alt_m = float(registry.get("PILOT_TKOFF_ALT")) * 0.01
    if "ANGLE_MAX" in registry:
        fp.max_tilt_rad = math.radians(float(registry.get("ANGLE_MAX")) * 0.01)


class VehicleServices:
    """Parameters and missions of one instance, loaded and persisted."""

    def __init__(self, instance: int, state_dir: str | Path) -> None:
        self.dir = Path(state_dir) / f"instance-{instance}"
        self.dir.mkdir(parents=True, exist_ok=True)
        self.registry = standard_registry(system_id=instance + 1)
        self.param_file = ParamFile(self.dir / "params.json")
        self.param_report = self.param_file.load_into(self.registry)
        self.param_file.attach(self.registry)
        self.missions = MissionStore()
        self.mission_storage = MissionStorage(self.dir / "missions")
        self.mission_report = self.mission_storage.load_into(self.missions)
        self.mission_storage.attach(self.missions)


def make_gcs_factory(instance: int, state_dir: str | Path, log_dir: str | Path | None,
                     urls=()):
    """Factory ``f(process) -> GcsServer`` for :class:`autopilot.process.AutopilotProcess`."""
    services = VehicleServices(instance, state_dir)

    def factory(proc):
        proc.services = services
        fp = proc.flight_params
        apply_flight_params(services.registry, fp)
        services.registry.add_listener(lambda change: apply_flight_params(services.registry, fp))
        fs = proc.failsafes.p
        apply_failsafe_params(services.registry, fs)
        services.registry.add_listener(lambda change: apply_failsafe_params(services.registry, fs))
        proc.attach_missions(services.missions)
        return GcsServer(instance, proc.vehicle, services.registry, services.missions, log_dir,
                         extra_urls=urls, reboot_cb=proc.request_reboot)

    return factory
