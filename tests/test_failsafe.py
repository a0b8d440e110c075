"""Failsafe decisions (pure): EKF, GCS heartbeat loss, geofence."""

from autopilot.failsafe import FailsafeParams, Failsafes


def _eval(fs, t, **kw):
    args = dict(flying=True, mode="GUIDED", nav_healthy=True, last_gcs_heartbeat_s=t,
                height_above_home_m=10.0, distance_from_home_m=0.0)
    args.update(kw)
    return fs.evaluate(t, **args)


def test_unhealthy_navigation_lands_after_the_grace_time_once():
    fs = Failsafes()
    assert _eval(fs, 0.0, nav_healthy=False) == []
    out = _eval(fs, 1.1, nav_healthy=False)
    assert [a for a, _ in out] == ["LAND"] and "EKF" in out[0][1]
    assert _eval(fs, 1.2, nav_healthy=False) == []  # once
    assert _eval(fs, 1.3) == []
    assert [a for a, _ in _eval(fs, 1.3, nav_healthy=False) + _eval(fs, 2.5, nav_healthy=False)] == ["LAND"]


def test_gcs_loss_acts_per_fs_gcs_enable_and_only_when_enabled():
    off = Failsafes(FailsafeParams(fs_gcs_enable=0))
    assert _eval(off, 100.0, last_gcs_heartbeat_s=1.0) == []
    rtl = Failsafes(FailsafeParams(fs_gcs_enable=1, fs_gcs_timeout_s=5.0))
    assert _eval(rtl, 5.9, last_gcs_heartbeat_s=1.0) == []
    assert [a for a, _ in _eval(rtl, 6.1, last_gcs_heartbeat_s=1.0)] == ["RTL"]
    land = Failsafes(FailsafeParams(fs_gcs_enable=5))
    assert [a for a, _ in _eval(land, 20.0, last_gcs_heartbeat_s=1.0)] == ["LAND"]
    auto = Failsafes(FailsafeParams(fs_gcs_enable=2))
    assert [a for a, _ in _eval(auto, 20.0, mode="AUTO", last_gcs_heartbeat_s=1.0)] == [None]
    never = Failsafes(FailsafeParams(fs_gcs_enable=1))
    assert _eval(never, 100.0, last_gcs_heartbeat_s=None) == []  # no GCS ever heard


def test_fence_breaches_altitude_and_circle():
    fs = Failsafes(FailsafeParams(fence_enable=1, fence_type=3, fence_alt_max_m=50.0,
                                  fence_radius_m=100.0))
    assert _eval(fs, 1.0, height_above_home_m=49.0, distance_from_home_m=99.0) == []
    out = _eval(fs, 2.0, height_above_home_m=51.0)
    assert out[0][0] == "RTL" and "altitude" in out[0][1]
    fs2 = Failsafes(FailsafeParams(fence_enable=1, fence_type=2, fence_action=2, fence_radius_m=100.0))
    out = _eval(fs2, 1.0, distance_from_home_m=120.0, height_above_home_m=500.0)
    assert out[0][0] == "LAND" and "distance" in out[0][1] and "altitude" not in out[0][1]
    report = Failsafes(FailsafeParams(fence_enable=1, fence_action=0, fence_alt_max_m=10.0))
    assert _eval(report, 1.0, height_above_home_m=20.0)[0][0] is None
    assert _eval(Failsafes(), 1.0, height_above_home_m=1e4, distance_from_home_m=1e6) == []


def test_nothing_triggers_on_the_ground():
    fs = Failsafes(FailsafeParams(fs_gcs_enable=1, fence_enable=1, fence_alt_max_m=10.0))
    assert _eval(fs, 50.0, flying=False, nav_healthy=False, last_gcs_heartbeat_s=0.0,
                 height_above_home_m=20.0) == []


def _polygon_fence(fence_type=4, fence_action=1):
    from autopilot.fence import CircleZone, FenceGeometry, PolygonZone

    fs = Failsafes(FailsafeParams(fence_enable=1, fence_type=fence_type, fence_action=fence_action))
    fs.fence_geometry = FenceGeometry([
        PolygonZone([(-30.0, -30.0), (30.0, -30.0), (30.0, 30.0), (-30.0, 30.0)], True,
                    name="inclusion polygon 1"),
        CircleZone((10.0, 10.0), 5.0, False, name="exclusion circle 1")])
    return fs


def test_polygon_fence_breach_names_the_zone_acts_once_and_rearms_inside():
    fs = _polygon_fence()
    assert _eval(fs, 1.0, position_ne_m=(29.0, 0.0)) == []
    out = _eval(fs, 2.0, position_ne_m=(31.0, 0.0))
    assert out == [("RTL", "Fence breach: outside inclusion polygon 1, RTL")]
    assert _eval(fs, 3.0, position_ne_m=(35.0, 0.0)) == []  # once
    assert _eval(fs, 4.0, position_ne_m=(0.0, 0.0)) == [] and "fence" not in fs.active
    out = _eval(fs, 5.0, position_ne_m=(10.0, 12.0))
    assert [a for a, _ in out] == ["RTL"] and "inside exclusion circle 1" in out[0][1]
    land = _polygon_fence(fence_action=2)
    assert _eval(land, 1.0, position_ne_m=(-40.0, 0.0))[0][0] == "LAND"
    report = _polygon_fence(fence_action=0)
    assert _eval(report, 1.0, position_ne_m=(-40.0, 0.0)) == [
        (None, "Fence breach: outside inclusion polygon 1")]


def test_polygon_fence_needs_type_bit_4_a_position_and_flight():
    assert _eval(_polygon_fence(fence_type=3), 1.0, position_ne_m=(100.0, 0.0)) == []
    assert _eval(_polygon_fence(), 1.0) == []  # no position (no navigation origin)
    assert _eval(_polygon_fence(), 1.0, flying=False, position_ne_m=(100.0, 0.0)) == []
    no_zones = Failsafes(FailsafeParams(fence_enable=1, fence_type=4))
    assert _eval(no_zones, 1.0, position_ne_m=(1e5, 0.0)) == []
    off = _polygon_fence()
    off.p.fence_enable = 0
    assert _eval(off, 1.0, position_ne_m=(100.0, 0.0)) == []


def test_polygon_and_altitude_breaches_are_reported_together_and_the_old_fences_unchanged():
    fs = _polygon_fence(fence_type=7)
    fs.p.fence_alt_max_m = 50.0
    fs.p.fence_radius_m = 100.0
    out = _eval(fs, 1.0, height_above_home_m=60.0, distance_from_home_m=40.0, position_ne_m=(40.0, 0.0))
    assert out == [("RTL", "Fence breach: altitude 60.0 m > 50 m, outside inclusion polygon 1, RTL")]
    fs2 = _polygon_fence(fence_type=3)
    fs2.p.fence_radius_m = 100.0
    out = _eval(fs2, 1.0, distance_from_home_m=120.0, position_ne_m=(120.0, 0.0))
    assert out == [("RTL", "Fence breach: distance 120 m > 100 m, RTL")]
