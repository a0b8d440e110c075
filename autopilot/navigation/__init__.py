"""Navigation filter: a 16-state error-state EKF (attitude, NED velocity/position, IMU biases,
baro datum) with a delayed fusion horizon for GPS latency, heading-only magnetometer, baro
height and innovation gates, plus the health report behind MAVLink EKF_STATUS_REPORT.

Benchmark: ``python -m autopilot.navigation.bench``."""

from .config import NavConfig
from .ekf import N_ERR, NavFilter, NavSolution, strapdown_step
from .status import (
    EKF_ATTITUDE,
    EKF_CONST_POS_MODE,
    EKF_GPS_GLITCHING,
    EKF_POS_HORIZ_ABS,
    EKF_POS_HORIZ_REL,
    EKF_POS_VERT_ABS,
    EKF_POS_VERT_AGL,
    EKF_PRED_POS_HORIZ_ABS,
    EKF_PRED_POS_HORIZ_REL,
    EKF_UNINITIALIZED,
    EKF_VELOCITY_HORIZ,
    EKF_VELOCITY_VERT,
    HEALTH_REASONS,
    NavStatus,
    SensorCounters,
    ekf_status_flags,
    ekf_status_report_fields,
)

__all__ = [
    "EKF_ATTITUDE",
    "EKF_CONST_POS_MODE",
    "EKF_GPS_GLITCHING",
    "EKF_POS_HORIZ_ABS",
    "EKF_POS_HORIZ_REL",
    "EKF_POS_VERT_ABS",
    "EKF_POS_VERT_AGL",
    "EKF_PRED_POS_HORIZ_ABS",
    "EKF_PRED_POS_HORIZ_REL",
    "EKF_UNINITIALIZED",
    "EKF_VELOCITY_HORIZ",
    "EKF_VELOCITY_VERT",
    "HEALTH_REASONS",
    "N_ERR",
    "NavConfig",
    "NavFilter",
    "NavSolution",
    "NavStatus",
    "SensorCounters",
    "ekf_status_flags",
    "ekf_status_report_fields",
    "strapdown_step",
]
