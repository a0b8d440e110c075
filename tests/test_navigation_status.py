"""Health report of the navigation filter and the MAVLink EKF_STATUS_REPORT built from it."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from pymavlink.dialects.v20 import ardupilotmega as apm

import autopilot.navigation as navmod
from autopilot.navigation import (
    EKF_ATTITUDE,
    EKF_POS_HORIZ_ABS,
    EKF_POS_HORIZ_REL,
    EKF_POS_VERT_ABS,
    EKF_UNINITIALIZED,
    EKF_VELOCITY_HORIZ,
    EKF_VELOCITY_VERT,
    HEALTH_REASONS,
    NavConfig,
    NavFilter,
    ekf_status_flags,
    ekf_status_report_fields,
)

try:  # tests/ on sys.path (rootdir-relative imports) or tests as a package
    import nav_synth as ns
except ImportError:  # pragma: no cover
    from tests import nav_synth as ns

FLAG_NAMES = ("EKF_ATTITUDE", "EKF_VELOCITY_HORIZ", "EKF_VELOCITY_VERT", "EKF_POS_HORIZ_REL",
              "EKF_POS_HORIZ_ABS", "EKF_POS_VERT_ABS", "EKF_POS_VERT_AGL", "EKF_CONST_POS_MODE",
              "EKF_PRED_POS_HORIZ_REL", "EKF_PRED_POS_HORIZ_ABS", "EKF_UNINITIALIZED",
              "EKF_GPS_GLITCHING")


@pytest.fixture(scope="module")
def aligned_filter():
    spec = ns.SensorSpec()
    truth = ns.build_truth(ns.stationary_plan(6.0, 0.4))
    sens = ns.make_sensors(truth, np.random.default_rng(21), spec)
    cfg = NavConfig(mag_declination_rad=spec.mag_declination_rad,
                    mag_inclination_rad=spec.mag_inclination_rad)
    run = ns.run_filter(NavFilter(cfg), truth, sens)
    return run.nav


@pytest.mark.parametrize("name", FLAG_NAMES)
def test_flag_values_match_the_ardupilotmega_dialect(name):
    assert getattr(navmod, name) == getattr(apm, name)


def test_new_filter_reports_uninitialised_and_not_aligned():
    nav = NavFilter()
    st = nav.status(t_s=0.0)
    assert not st.healthy and "not_aligned" in st.reasons
    assert ekf_status_flags(st) == EKF_UNINITIALIZED
    assert set(st.reasons) <= set(HEALTH_REASONS)


def test_aligned_filter_sets_attitude_velocity_and_position_flags(aligned_filter):
    st = aligned_filter.status()
    assert st.healthy
    flags = ekf_status_flags(st)
    for bit in (EKF_ATTITUDE, EKF_VELOCITY_HORIZ, EKF_VELOCITY_VERT, EKF_POS_HORIZ_REL,
                EKF_POS_HORIZ_ABS, EKF_POS_VERT_ABS):
        assert flags & bit
    assert not flags & EKF_UNINITIALIZED


def test_ekf_status_report_fields_encode_with_pymavlink(aligned_filter):
    fields = ekf_status_report_fields(aligned_filter.status())
    mav = apm.MAVLink(None, srcSystem=1, srcComponent=1)
    msg = mav.ekf_status_report_encode(**fields)
    decoded = mav.parse_char(msg.pack(mav))
    assert decoded.get_type() == "EKF_STATUS_REPORT"
    assert decoded.flags == fields["flags"]
    for key in ("velocity_variance", "pos_horiz_variance", "pos_vert_variance",
                "compass_variance"):
        # a healthy filter's test ratios are below the gate
        assert 0.0 <= getattr(decoded, key) < 1.0
        assert getattr(decoded, key) == pytest.approx(fields[key], rel=1e-6)


def test_report_variances_are_the_square_roots_of_the_test_ratios(aligned_filter):
    st = dataclasses.replace(aligned_filter.status(), vel_test_ratio=0.25,
                             pos_horiz_test_ratio=1.44, pos_vert_test_ratio=0.04,
                             mag_test_ratio=4.0)
    f = ekf_status_report_fields(st)
    assert f["velocity_variance"] == pytest.approx(0.5)
    assert f["pos_horiz_variance"] == pytest.approx(1.2)
    assert f["pos_vert_variance"] == pytest.approx(0.2)
    assert f["compass_variance"] == pytest.approx(2.0)


def test_status_timeouts_use_the_time_asked_for(aligned_filter):
    t_last = aligned_filter.status().t_s
    later = aligned_filter.status(t_s=t_last + 2.0)
    for reason in ("gps_timeout", "baro_timeout", "mag_timeout"):
        assert reason in later.reasons
    assert not later.healthy
    assert not ekf_status_flags(later) & EKF_POS_HORIZ_ABS
