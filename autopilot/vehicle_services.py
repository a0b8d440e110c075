"""Wiring of the vehicle's persistent services: parameters, missions, the GCS server.

``make_gcs_factory(instance, state_dir, log_dir, urls)`` returns the factory the autopilot
process calls with itself: it loads the parameters (``state_dir/instance-N/params.json``) and
the missions (``state_dir/instance-N/missions/``), attaches them so every accepted change is
saved atomically, keeps the flight core's tunables in step with the parameters, and builds the
:class:`autopilot.mavlink.gcs.GcsServer` on the flight core.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path

from pymavlink.dialects.v20.common import MAV_SEVERITY_ERROR

from autopilot.flight import FlightParams
from autopilot.mavlink.gcs import GcsServer
from autopilot.mavlink.mission import MissionStorage, MissionStore
from autopilot.mavlink.params import ParamFile, ParamRegistry, standard_registry
from autopilot.mavlink.signing import attach_to_gcs as attach_signing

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
    "XC_YAWRATE_MAX": ("yaw_rate_max", math.pi / 180.0),
    "XC_GOV_RPM": ("rotor_setpoint", 2.0 * math.pi / 60.0 / 167.0),  # rpm -> fraction of 167 rad/s
    "ARMING_CHECK": ("arming_check", 1.0),
    "SID_AXIS": ("sid_axis", 1.0), "SID_MAGNITUDE": ("sid_magnitude", 1.0),
    "SID_T_FADE_IN": ("sid_t_fade_in_s", 1.0), "SID_T_REC": ("sid_t_rec_s", 1.0),
    "SID_T_FADE_OUT": ("sid_t_fade_out_s", 1.0), "SID_F_START_HZ": ("sid_f_start_hz", 1.0),
    "SID_F_STOP_HZ": ("sid_f_stop_hz", 1.0), "SID_WAVEFORM": ("sid_waveform", 1.0),
    "SID_T_UNIT": ("sid_t_unit_s", 1.0), "XC_SID_OPENLOOP": ("sid_open_loop", 1.0),
    "XC_ID_ENABLE": ("id_enable", 1.0), "XC_ID_METHOD": ("id_method", 1.0),
    "XC_ID_WINDOW": ("id_window", 1.0),
    "XC_RFC_MODE": ("rfc_mode", 1.0), "XC_RFC_THRESH": ("rfc_threshold", 1.0),
    "XC_RFC_EXCITE": ("rfc_excite", 1.0), "XC_RFC_EXC_MAG": ("rfc_exc_magnitude", 1.0),
    "XC_RFC_EXC_PER": ("rfc_exc_period_s", 1.0), "XC_RFC_RNORM": ("rfc_rnorm", 1.0),
}

#: parameter -> LqrWeights entry: (field, indices) in q_state / q_integral / r_input
LQR_PARAM_MAP = {
    "XC_LQR_Q_UV": ("q_state", (0, 1)), "XC_LQR_Q_W": ("q_state", (2,)),
    "XC_LQR_Q_TILT": ("q_state", (3, 4)), "XC_LQR_Q_YAW": ("q_state", (5,)),
    "XC_LQR_Q_PQ": ("q_state", (6, 7)), "XC_LQR_Q_R": ("q_state", (8,)),
    "XC_LQR_Q_FLAP": ("q_state", (9, 10)), "XC_LQR_QI_UV": ("q_integral", (0, 1)),
    "XC_LQR_QI_W": ("q_integral", (2,)), "XC_LQR_QI_YAW": ("q_integral", (3,)),
    "XC_LQR_R_CYC": ("r_input", (0, 1)), "XC_LQR_R_COL": ("r_input", (2,)),
    "XC_LQR_R_PED": ("r_input", (3,)),
}

#: parameter -> (NavConfig field, scale); applied when the filter is (re)built
NAV_PARAM_MAP = {
    "EK_GPS_P_NSE": ("gps_pos_h_std_m", 1.0), "EK_GPS_V_NSE": ("gps_vel_std_m_s", 1.0),
    "EK_GPS_DELAY": ("gps_latency_s", 1e-3), "EK_BARO_NSE": ("baro_std_m", 1.0),
    "EK_MAG_NSE": ("mag_std_gauss", 1.0), "EK_GYR_NSE": ("gyro_noise_rad_s", 1.0),
    "EK_MAG_DEC": ("mag_declination_rad", math.pi / 180.0),
}


def lqr_weights(registry: ParamRegistry, base):
    """``base`` (an LqrWeights) with the XC_LQR_* parameters applied."""
    from dataclasses import replace

    vals = {f: list(getattr(base, f)) for f in ("q_state", "q_integral", "r_input")}
    for name, (field, idx) in LQR_PARAM_MAP.items():
        if name in registry:
            for i in idx:
                vals[field][i] = float(registry.get(name))
    return replace(base, **{k: tuple(v) for k, v in vals.items()})


def nav_config(registry: ParamRegistry, base):
    """``base`` (a NavConfig) with the EK_* parameters applied (fusion delay covers the
    GPS delay)."""
    from dataclasses import replace

    kw = {field: float(registry.get(name)) * scale
          for name, (field, scale) in NAV_PARAM_MAP.items() if name in registry}
    if "gps_latency_s" in kw:
        kw["fusion_delay_s"] = max(base.fusion_delay_s, kw["gps_latency_s"] + 0.01)
    return replace(base, **kw)


FAILSAFE_PARAM_MAP = {
    "FS_GCS_ENABLE": ("fs_gcs_enable", int), "FS_GCS_TIMEOUT": ("fs_gcs_timeout_s", float),
    "FS_EKF_ACTION": ("fs_ekf_action", int), "FS_EKF_THRESH": ("fs_ekf_thresh", float),
    "FENCE_ENABLE": ("fence_enable", int),
    "FENCE_TYPE": ("fence_type", int), "FENCE_ACTION": ("fence_action", int),
    "FENCE_ALT_MAX": ("fence_alt_max_m", float), "FENCE_RADIUS": ("fence_radius_m", float),
    # fuel gauge and fuel failsafes (fuel-flow monitor: mAh = ml)
    "BATT_CAPACITY": ("batt_capacity_ml", float), "BATT_LOW_MAH": ("batt_low_ml", float),
    "BATT_CRT_MAH": ("batt_crt_ml", float), "BATT_FS_LOW_ACT": ("batt_fs_low_act", int),
    "BATT_FS_CRT_ACT": ("batt_fs_crt_act", int),
}


def apply_failsafe_params(registry: ParamRegistry, fs) -> None:
    """Copy the failsafe, fence and fuel (BATT_*) parameters into ``fs`` (a FailsafeParams;
    the process configures the fuel gauge from it)."""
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
        #: called with a text when a parameter or mission save fails (the GCS sets it to a
        #: STATUSTEXT sender); until then failures are only logged
        self.on_save_error: Callable[[str], None] | None = None
        self.save_errors = 0
        self.param_file.attach(self.registry, on_error=self._save_failed)
        self.missions = MissionStore()
        self.mission_storage = MissionStorage(self.dir / "missions")
        self.mission_report = self.mission_storage.load_into(self.missions)
        self.mission_storage.attach(self.missions, on_error=self._save_failed)

    def _save_failed(self, text: str) -> None:
        self.save_errors += 1
        if self.on_save_error is not None:
            self.on_save_error(text)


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
        # navigation filter settings: at start and at every reboot (which rebuilds the filter)
        def apply_restart_params(p):
            p.nav_config = nav_config(services.registry, p.nav_config)

        proc.config_hook = apply_restart_params
        # controller weights: design now, redesign in flight when one changes
        proc.set_weights(lqr_weights(services.registry, proc.weights))
        services.registry.add_listener(
            lambda change: proc.set_weights(lqr_weights(services.registry, proc.weights)),
            prefix="XC_LQR_")
        services.registry.add_listener(
            lambda change: proc.set_velocity_error_max(float(services.registry.get("XC_VEL_ERR_MAX"))),
            prefix="XC_VEL_ERR_MAX")
        proc.set_velocity_error_max(float(services.registry.get("XC_VEL_ERR_MAX")))
        proc.reset_vehicle()
        proc.attach_missions(services.missions)
        gcs = GcsServer(instance, proc.vehicle, services.registry, services.missions, log_dir,
                        extra_urls=urls, reboot_cb=proc.request_reboot)
        attach_signing(gcs, services.dir)  # MAVLink 2 signing key: services.dir/signing.json
        services.on_save_error = lambda text: gcs.send_statustext(MAV_SEVERITY_ERROR, text)
        return gcs

    return factory
