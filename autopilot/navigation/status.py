"""Health report of the navigation filter and the MAVLink EKF_STATUS_REPORT built from it.

EKF_STATUS_REPORT (ardupilotmega dialect, id 193) is what MAVProxy, QGroundControl and
MAVSDK read for the EKF "variances". As in ArduPilot, the four "variance" fields carry
innovation *test ratios*: sqrt(NIS / gate), so 0.5 is typical-good, 1.0 is the gate, and a
value above 1 means the last measurement of that kind was rejected.
"""

from __future__ import annotations

from dataclasses import dataclass

# EKF_STATUS_FLAGS (ardupilotmega dialect); checked against pymavlink in the tests.
EKF_ATTITUDE = 1
EKF_VELOCITY_HORIZ = 2
EKF_VELOCITY_VERT = 4
EKF_POS_HORIZ_REL = 8
EKF_POS_HORIZ_ABS = 16
EKF_POS_VERT_ABS = 32
EKF_POS_VERT_AGL = 64
EKF_CONST_POS_MODE = 128
EKF_PRED_POS_HORIZ_REL = 256
EKF_PRED_POS_HORIZ_ABS = 512
EKF_UNINITIALIZED = 1024
EKF_GPS_GLITCHING = 32768

#: every reason string NavStatus.reasons may contain
HEALTH_REASONS = (
    "not_aligned",
    "gps_timeout",
    "gps_rejected",
    "baro_timeout",
    "baro_rejected",
    "mag_timeout",
    "mag_rejected",
    "covariance_large",
)


@dataclass(frozen=True)
class SensorCounters:
    """Per-sensor bookkeeping: messages received, fused, rejected by the gate, fused late
    (older than the fusion horizon, fused at the horizon instead)."""

    received: int
    fused: int
    rejected: int
    late: int


@dataclass(frozen=True)
class NavStatus:
    """Snapshot of filter health at ``t_s`` (the caller's simulated time, s).

    Test ratios are NIS / chi-square gate of the last fused or rejected measurement of that
    kind (< 1 passes the gate); 0.0 before the first one. Standard deviations are 1 sigma
    from the filter covariance: attitude in rad (NED-frame rotation error; tilt = the larger
    of the north/east axes, heading = the down axis), velocity m/s, position m.
    """

    t_s: float
    initialised: bool
    aligned: bool
    healthy: bool
    reasons: tuple[str, ...]
    gps_ok: bool
    baro_ok: bool
    mag_ok: bool
    vel_test_ratio: float
    pos_horiz_test_ratio: float
    pos_vert_test_ratio: float
    mag_test_ratio: float
    tilt_std_rad: float
    heading_std_rad: float
    vel_std_m_s: float
    pos_horiz_std_m: float
    pos_vert_std_m: float
    gps: SensorCounters
    baro: SensorCounters
    mag: SensorCounters
    gps_resets: int
    imu_samples: int
    imu_dropped: int
    imu_gaps: int
    align_restarts: int


def ekf_status_flags(status: NavStatus) -> int:
    """EKF_STATUS_FLAGS bitmask for a NavStatus.

    Attitude is good once aligned with the attitude covariance in bounds and a heading
    source (mag) not failing; velocity and horizontal position need live, accepted GPS;
    vertical position needs live baro or GPS. POS_VERT_AGL is set with POS_VERT_ABS (the
    height is relative to the origin; no range finder). The PRED_* bits, which ground
    stations read before arming, follow the corresponding horizontal-position bits.
    """
    if not status.initialised:
        return EKF_UNINITIALIZED
    flags = 0
    cov_ok = "covariance_large" not in status.reasons
    if status.aligned and cov_ok and status.mag_ok:
        flags |= EKF_ATTITUDE
    if status.aligned and status.gps_ok and cov_ok:
        flags |= EKF_VELOCITY_HORIZ | EKF_VELOCITY_VERT
        flags |= EKF_POS_HORIZ_REL | EKF_POS_HORIZ_ABS
        flags |= EKF_PRED_POS_HORIZ_REL | EKF_PRED_POS_HORIZ_ABS
    if status.aligned and cov_ok and (status.baro_ok or status.gps_ok):
        flags |= EKF_POS_VERT_ABS | EKF_POS_VERT_AGL
    if "gps_rejected" in status.reasons:
        flags |= EKF_GPS_GLITCHING
    return flags


def ekf_status_report_fields(status: NavStatus) -> dict[str, float | int]:
    """Keyword arguments for pymavlink's ``ekf_status_report_encode`` / ``_send``.

    ``{'flags', 'velocity_variance', 'pos_horiz_variance', 'pos_vert_variance',
    'compass_variance', 'terrain_alt_variance', 'airspeed_variance'}``; the variances are
    sqrt(test ratio) as ArduPilot sends them (no terrain or airspeed estimate: 0).
    """
    return {
        "flags": ekf_status_flags(status),
        "velocity_variance": status.vel_test_ratio ** 0.5,
        "pos_horiz_variance": status.pos_horiz_test_ratio ** 0.5,
        "pos_vert_variance": status.pos_vert_test_ratio ** 0.5,
        "compass_variance": status.mag_test_ratio ** 0.5,
        "terrain_alt_variance": 0.0,
        "airspeed_variance": 0.0,
    }
