"""HIL codec: byte identity with pymavlink, decoding, validation counters and the stale rule."""

from __future__ import annotations

import math
import random
import struct

import pytest

from sitl.common.hil import codec
from sitl.common.hil.codec import (
    DIALECT,
    HIL_SENSOR_ALL,
    HilEncoder,
    HilReceiver,
    SensorReceiver,
    autopilot_encoder,
    autopilot_identity,
    sitl_encoder,
    sitl_identity,
)


class _Sink:
    def __init__(self) -> None:
        self.frames: list[bytes] = []

    def write(self, buf: bytes) -> None:
        self.frames.append(bytes(buf))


def _reference(system_id: int, component_id: int):
    """pymavlink MAVLink object that records what ``send`` writes (the reference frames)."""
    sink = _Sink()
    return DIALECT.MAVLink(sink, srcSystem=system_id, srcComponent=component_id), sink


def _f32(x: float) -> float:
    return struct.unpack("<f", struct.pack("<f", x))[0]


def _rand_f(rng: random.Random) -> float:
    # mix of ordinary values, exact zeros (exercise MAVLink 2 zero truncation) and extremes
    k = rng.random()
    if k < 0.2:
        return 0.0
    if k < 0.25:
        return rng.choice([1e-30, -3.0e38, 3.0e38, -0.0])
    return rng.uniform(-1e3, 1e3)


def _pm_decode_all(frames: bytes) -> list:
    mav = DIALECT.MAVLink(None)
    mav.robust_parsing = True
    return [m for m in (mav.parse_buffer(frames) or []) if m.get_type() != "BAD_DATA"]


# --- identities ------------------------------------------------------------------------------

def test_identities_follow_the_contract_system_id_and_distinct_components():
    assert autopilot_identity(0) == (1, 1)
    assert autopilot_identity(3) == (4, 1)
    assert sitl_identity(3) == (4, DIALECT.MAV_COMP_ID_IMU)
    assert codec.hil_port_for_instance(2) == 4562
    with pytest.raises(ValueError):
        codec.system_id_for_instance(254)


# --- encoding: byte identity ----------------------------------------------------------------------

def test_hil_sensor_frames_are_byte_identical_to_pymavlink_send_over_seq_wrap():
    rng = random.Random(1)
    enc = sitl_encoder(2)
    ref, sink = _reference(*sitl_identity(2))
    for i in range(600):  # > 2 wraps of the sequence number
        args = [rng.randrange(0, 2**64) if i % 7 else 0] + [_rand_f(rng) for _ in range(13)]
        flags = rng.choice([0, HIL_SENSOR_ALL, codec.HIL_SENSOR_IMU, rng.randrange(0, 2**32)])
        sid = rng.choice([0, 0, 1, 255])
        mine = enc.hil_sensor(*args, fields_updated=flags, sensor_id=sid)
        ref.send(ref.hil_sensor_encode(*args, flags, sid))
        assert mine == sink.frames[-1], i
    assert enc.seq == 600 % 256


def test_hil_gps_frames_equal_pymavlink_with_the_documented_unit_conversions():
    rng = random.Random(2)
    enc = sitl_encoder(0)
    ref, sink = _reference(*sitl_identity(0))
    for _ in range(300):
        lat, lon, alt = rng.uniform(-90, 90), rng.uniform(-180, 180), rng.uniform(-100, 5000)
        vn, ve, vd = rng.uniform(-30, 30), rng.uniform(-30, 30), rng.uniform(-5, 5)
        hdop, vdop = rng.uniform(0.5, 5), rng.uniform(0.5, 5)
        yaw = rng.choice([None, 0.0, rng.uniform(-720, 720)])
        t = rng.randrange(0, 2**40)
        mine = enc.hil_gps(t, lat, lon, alt, vn, ve, vd, fix_type=3, hdop=hdop, vdop=vdop,
                           satellites_visible=11, yaw_deg=yaw, gps_id=1)
        cog = round((math.degrees(math.atan2(ve, vn)) % 360.0) * 100.0)
        cog = min(cog, 35999)
        yaw_w = 0 if yaw is None else (round((yaw % 360.0) * 100.0) or 36000)
        ref.send(ref.hil_gps_encode(
            t, 3, round(lat * 1e7), round(lon * 1e7), round(alt * 1000.0),
            round(hdop * 100), round(vdop * 100), round(math.hypot(vn, ve) * 100.0),
            round(vn * 100), round(ve * 100), round(vd * 100), cog, 11, 1, yaw_w))
        assert mine == sink.frames[-1]


def test_hil_state_quaternion_and_actuator_controls_equal_pymavlink():
    rng = random.Random(3)
    enc = sitl_encoder(1)
    ref, sink = _reference(*sitl_identity(1))
    ap = autopilot_encoder(1)
    ap_ref, ap_sink = _reference(*autopilot_identity(1))
    k = 1000.0 / 9.80665
    for _ in range(300):
        t = rng.randrange(0, 2**50)
        q = tuple(rng.uniform(-1, 1) for _ in range(4))
        rates = [rng.uniform(-3, 3) for _ in range(3)]
        lat, lon, alt = rng.uniform(-90, 90), rng.uniform(-180, 180), rng.uniform(-10, 900)
        v = [rng.uniform(-40, 40) for _ in range(3)]
        ias, tas = rng.uniform(0, 40), rng.uniform(0, 40)
        acc = [rng.uniform(-50, 50) for _ in range(3)]
        mine = enc.hil_state_quaternion(t, q, *rates, lat, lon, alt, *v, ias, tas, *acc)
        ref.send(ref.hil_state_quaternion_encode(
            t, q, *rates, round(lat * 1e7), round(lon * 1e7), round(alt * 1000),
            *(round(x * 100) for x in v), round(ias * 100), round(tas * 100),
            *(round(a * k) for a in acc)))
        assert mine == sink.frames[-1]

        ctl = [_rand_f(rng) for _ in range(rng.randrange(0, 17))]
        armed = rng.random() < 0.5
        mine = ap.hil_actuator_controls(t, ctl, armed=armed)
        ap_ref.send(ap_ref.hil_actuator_controls_encode(
            t, ctl + [0.0] * (16 - len(ctl)), 128 if armed else 0, 1))
        assert mine == ap_sink.frames[-1]


def test_zero_valued_trailing_fields_are_truncated_as_mavlink2_requires():
    enc = autopilot_encoder(0)
    frame = enc.hil_actuator_controls(5, [], armed=False, lockstep=False)
    # payload: time_usec (8 bytes, only the low byte non-zero) then zeros -> 1 byte left
    assert frame[1] == 1 and len(frame) == 12 + 1
    rx = HilReceiver()
    (msg,) = rx.feed(frame)
    assert msg.time_usec == 5 and msg.controls == (0.0,) * 16 and not msg.armed


def test_integer_fields_saturate_and_nan_in_an_integer_field_raises():
    enc = sitl_encoder(0)
    rx = SensorReceiver()
    (fix,) = rx.feed(enc.hil_gps(1, 10.0, 20.0, 1e9, 500.0, -500.0, 0.0))
    assert fix.vn_m_s == pytest.approx(327.67) and fix.ve_m_s == pytest.approx(-327.68)
    assert fix.alt_msl_m == pytest.approx((2**31 - 1) / 1000)
    assert fix.vel_m_s == pytest.approx(655.34)
    with pytest.raises(ValueError, match="vd"):
        enc.hil_gps(2, 10.0, 20.0, 0.0, 0.0, 0.0, math.nan)


# --- decoding: agreement with pymavlink ------------------------------------------------------

def test_receivers_decode_what_pymavlink_decodes_for_random_frames():
    rng = random.Random(4)
    enc = sitl_encoder(0)
    ap = autopilot_encoder(0)
    srx = SensorReceiver(*sitl_identity(0))
    arx = HilReceiver(*autopilot_identity(0))
    for i in range(400):
        t = i + 1
        vals = [_rand_f(rng) for _ in range(13)]
        sensor = enc.hil_sensor(t, *vals)
        gps = enc.hil_gps(t, rng.uniform(-90, 90), rng.uniform(-180, 180), rng.uniform(0, 99),
                          rng.uniform(-9, 9), rng.uniform(-9, 9), rng.uniform(-9, 9),
                          yaw_deg=rng.choice([None, 90.0, 0.0]), hdop=rng.choice([1.2, math.nan]))
        state = enc.hil_state_quaternion(
            t, (1.0, 0.0, 0.0, 0.0), *vals[:3], 42.0, -71.0, 10.0, *vals[3:6],
            3.0, 3.5, 0.1, 0.2, -9.8)
        ctl = [_f32(rng.uniform(-1, 1)) for _ in range(5)]
        controls = ap.hil_actuator_controls(t, ctl, armed=bool(i % 2))
        s_msg, g_msg, q_msg = _pm_decode_all(sensor + gps + state)
        (c_msg,) = _pm_decode_all(controls)

        s, g, q = srx.feed(sensor + gps + state)
        assert s.time_usec == s_msg.time_usec == t
        assert (s.xacc_m_s2, s.zgyro_rad_s, s.zmag_gauss, s.abs_pressure_hpa,
                s.pressure_alt_m, s.temperature_degc, s.fields_updated) == (
            s_msg.xacc, s_msg.zgyro, s_msg.zmag, s_msg.abs_pressure, s_msg.pressure_alt,
            s_msg.temperature, s_msg.fields_updated)
        assert g.lat_deg == pytest.approx(g_msg.lat * 1e-7, abs=1e-12)
        assert g.alt_msl_m == pytest.approx(g_msg.alt * 1e-3)
        assert g.vd_m_s == pytest.approx(g_msg.vd * 0.01)
        assert (math.isnan(g.hdop) if g_msg.eph == 65535 else g.hdop == pytest.approx(1.2))
        assert (math.isnan(g.yaw_deg) if g_msg.yaw == 0 else g.yaw_deg == g_msg.yaw * 0.01 % 360)
        assert list(q.q_wxyz) == q_msg.attitude_quaternion
        assert q.vn_m_s == pytest.approx(q_msg.vx * 0.01)
        assert q.zacc_m_s2 == pytest.approx(q_msg.zacc * 9.80665e-3)

        (c,) = arx.feed(controls)
        assert list(c.controls) == c_msg.controls and c.controls[:5] == tuple(ctl)
        assert c.mode == c_msg.mode and c.flags == c_msg.flags and c.armed == bool(i % 2)
        assert c.lockstep
    assert srx.stats.accepted == 1200 and arx.stats.accepted == 400
    assert srx.stats.malformed == srx.stats.bad_crc == arx.stats.malformed == 0


def test_mavlink1_and_signed_mavlink2_frames_are_accepted():
    t = 77
    ctl = [0.25, -0.5, 0.75, 0.0, 1.0] + [0.0] * 11
    v1 = DIALECT.MAVLink(None, srcSystem=1, srcComponent=1)
    frame1 = v1.hil_actuator_controls_encode(t, ctl, 128, 1).pack(v1, force_mavlink1=True)
    assert frame1[0] == 0xFE
    signer = DIALECT.MAVLink(None, srcSystem=1, srcComponent=1)
    signer.signing.secret_key = bytes(range(32))
    signer.signing.sign_outgoing = True
    signer.signing.link_id = 0
    signer.signing.timestamp = 1
    frame2 = signer.hil_actuator_controls_encode(t + 1, ctl, 0, 1).pack(signer)
    assert frame2[2] & 1 and len(frame2) == 12 + frame2[1] + 13
    rx = HilReceiver(*autopilot_identity(0))
    (a,) = rx.feed(frame1)
    (b,) = rx.feed(frame2)
    assert a.controls == b.controls == tuple(ctl) and a.armed and not b.armed


# --- robustness -----------------------------------------------------------------------------------

def test_garbage_never_raises_and_is_counted_once_per_run():
    rng = random.Random(5)
    rx = HilReceiver(*autopilot_identity(0))
    for _ in range(2000):
        data = bytes(rng.randrange(256) for _ in range(rng.randrange(0, 300)))
        assert rx.feed(data) == []
    s = rx.stats
    assert s.accepted == 0 and s.malformed + s.bad_crc > 0
    assert rx.feed(b"\x00" * 50) == [] and rx.stats.discarded_bytes >= 50
    before = rx.stats.malformed
    rx.feed(b"\x01\x02\x03\x04")
    assert rx.stats.malformed == before + 1


def test_receiver_resyncs_after_garbage_including_false_start_markers():
    ap = autopilot_encoder(0)
    rx = HilReceiver(*autopilot_identity(0))
    good1 = ap.hil_actuator_controls(10, [0.1], armed=True)
    good2 = ap.hil_actuator_controls(20, [0.2], armed=True)
    # a false v2 start marker claiming a 250-byte payload, and a v1 marker, right before frames
    junk = b"\x13\x37\xfd\xfa\x00\x00\x00\x01\x01\x5d\x00\x00\xfe\x40zz"
    got = rx.feed(junk + good1 + junk + good2 + b"\xfd\x05")
    assert [m.time_usec for m in got] == [10, 20]
    assert _pm_decode_all(junk + good1) == []  # a stream parser loses the frame behind the marker
    assert rx.stats.malformed == 3 and rx.stats.bad_crc == 0


def test_bad_crc_is_counted_and_the_next_frame_in_the_datagram_still_decodes():
    ap = autopilot_encoder(0)
    rx = HilReceiver(*autopilot_identity(0))
    bad = bytearray(ap.hil_actuator_controls(1, [0.5, 0.5], armed=True))
    bad[15] ^= 0x40  # a payload byte
    good = ap.hil_actuator_controls(2, [0.25], armed=True)
    got = rx.feed(bytes(bad) + good)
    assert [m.time_usec for m in got] == [2]
    assert rx.stats.bad_crc == 1 and rx.stats.malformed == 0
    assert rx.stats.discarded_bytes == len(bad)


def test_truncated_frame_is_dropped_and_not_glued_to_the_next_datagram():
    ap = autopilot_encoder(0)
    rx = HilReceiver(*autopilot_identity(0))
    frame = ap.hil_actuator_controls(1, [0.5] * 5, armed=True)
    assert rx.feed(frame[:30]) == []
    assert rx.stats.malformed == 1
    (m,) = rx.feed(ap.hil_actuator_controls(2, [0.5] * 5, armed=True))
    assert m.time_usec == 2


def test_random_corruption_of_valid_datagrams_never_accepts_altered_controls():
    rng = random.Random(6)
    ap = autopilot_encoder(0)
    for i in range(1500):
        rx = HilReceiver()
        ctl = [rng.uniform(-1, 1) for _ in range(5)]
        frame = bytearray(ap.hil_actuator_controls(i + 1, ctl, armed=True))
        for _ in range(rng.randrange(1, 4)):
            op = rng.random()
            j = rng.randrange(len(frame))
            if op < 0.5:
                frame[j] ^= 1 << rng.randrange(8)
            elif op < 0.75:
                del frame[j]
            else:
                frame.insert(j, rng.randrange(256))
        got = rx.feed(bytes(frame))
        for m in got:  # a CRC collision is possible in principle; then it must be self-consistent
            assert m.time_usec == i + 1 and m.controls[:5] == tuple(_f32(c) for c in ctl)


# --- routing: types, systems, heartbeats ---------------------------------------------------------

def test_multiple_messages_in_one_datagram_are_routed_and_counted():
    ap = autopilot_encoder(0)
    other_vehicle = autopilot_encoder(1)
    gcs = DIALECT.MAVLink(None, srcSystem=255, srcComponent=190)
    attitude = gcs.attitude_encode(1, 0.1, 0.2, 0.3, 0, 0, 0).pack(gcs)
    ardupilot_only = gcs.meminfo_encode(100, 200).pack(gcs)  # ardupilotmega-dialect message
    data = (ap.heartbeat(base_mode=128, custom_mode=4) + attitude + ardupilot_only
            + other_vehicle.hil_actuator_controls(7, [0.9], armed=True)
            + ap.hil_actuator_controls(7, [0.1, 0.2, 0.3, 0.4, 0.5], armed=True))
    rx = HilReceiver(*autopilot_identity(0))
    (m,) = rx.feed(data)
    assert m.controls[:5] == tuple(_f32(x) for x in (0.1, 0.2, 0.3, 0.4, 0.5))
    assert (m.system_id, m.component_id) == (1, 1)
    s = rx.stats
    assert (s.frames, s.heartbeats, s.foreign, s.wrong_system, s.accepted) == (5, 1, 2, 1, 1)
    hb = rx.last_heartbeat
    assert (hb.system_id, hb.type, hb.autopilot, hb.base_mode, hb.custom_mode) == (
        1, DIALECT.MAV_TYPE_HELICOPTER, DIALECT.MAV_AUTOPILOT_ARDUPILOTMEGA, 128, 4)


def test_component_filter_rejects_other_components_of_the_same_system():
    rx = HilReceiver(system_id=1, component_id=1)
    wrong = HilEncoder(1, 190)
    assert rx.feed(wrong.hil_actuator_controls(1, [0.0], armed=False)) == []
    assert rx.feed(wrong.heartbeat()) == [] and rx.last_heartbeat is None
    assert rx.stats.wrong_system == 2


def test_non_finite_controls_are_invalid_and_not_accepted():
    ap = autopilot_encoder(0)
    rx = HilReceiver()
    rx.expect(100)
    assert rx.feed(ap.hil_actuator_controls(100, [0.0, math.nan], armed=True)) == []
    assert rx.feed(ap.hil_actuator_controls(100, [math.inf, -math.inf], armed=True)) == []
    assert rx.stats.invalid == 2 and rx.waiting
    (m,) = rx.feed(ap.hil_actuator_controls(100, [0.0, 0.5], armed=True))
    assert not rx.waiting and m.controls[1] == 0.5


# --- the stale rule ---------------------------------------------------------------------------

def test_lockstep_accepts_exactly_the_expected_step_once():
    ap = autopilot_encoder(0)
    rx = HilReceiver(*autopilot_identity(0))

    def send(t: int) -> list:
        return rx.feed(ap.hil_actuator_controls(t, [0.1], armed=True))

    rx.expect(2500)
    assert rx.waiting
    assert send(5000) == [] and rx.stats.ahead == 1
    assert len(send(2500)) == 1 and not rx.waiting
    assert send(2500) == [] and rx.stats.stale == 1  # duplicate
    rx.expect(5000)
    assert send(2500) == [] and rx.stats.stale == 2  # answer to an old step
    assert send(4999) == [] and rx.stats.stale == 3
    assert len(send(5000)) == 1
    assert rx.last_accepted_time_usec == 5000 and rx.last_controls.time_usec == 5000
    with pytest.raises(ValueError):
        rx.expect(5000)
    rx.reset()
    rx.expect(2500)
    assert len(send(2500)) == 1


def test_free_run_accepts_strictly_newer_controls_only():
    ap = autopilot_encoder(0)
    rx = HilReceiver()
    frames = b"".join(ap.hil_actuator_controls(t, [0.0], armed=False) for t in (3, 1, 3, 4, 2, 9))
    got = rx.feed(frames)
    assert [m.time_usec for m in got] == [3, 4, 9]
    assert rx.stats.stale == 3 and rx.stats.ahead == 0


def test_sensor_receiver_drops_stale_samples_per_type():
    enc = sitl_encoder(0)
    rx = SensorReceiver(*sitl_identity(0))
    vals = [0.0, 0.0, -9.8, 0.0, 0.0, 0.0, 0.2, 0.0, 0.4, 1013.0, 0.0, 10.0, 20.0]
    a = enc.hil_sensor(10, *vals)
    b = enc.hil_sensor(10, *vals)
    g = enc.hil_gps(10, 1.0, 2.0, 3.0, 0.0, 0.0, 0.0)
    got = rx.feed(a + g + b)
    assert [type(m).__name__ for m in got] == ["HilSensorSample", "HilGpsFix"]
    assert rx.stats.stale == 1
    bad = enc.hil_sensor(11, math.nan, *vals[1:])
    assert rx.feed(bad) == [] and rx.stats.invalid == 1


def test_crc_table_fallback_equals_fastcrc(monkeypatch):
    rng = random.Random(7)
    data = [bytes(rng.randrange(256) for _ in range(rng.randrange(0, 100))) for _ in range(50)]
    fast = [codec.crc16_mcrf4xx(d) for d in data]
    monkeypatch.setattr(codec, "_mcrf4xx", None)
    assert [codec.crc16_mcrf4xx(d) for d in data] == fast
    assert codec.crc16_mcrf4xx(b"123456789") == 0x6F91  # CRC-16/MCRF4XX check value


def test_lockstep_exchange_between_sitl_and_autopilot_sides():
    """The contract loop: sensor sample for step k -> controls echoing its time -> step k+1."""
    sitl_tx, sitl_rx = sitl_encoder(0), HilReceiver(*autopilot_identity(0))
    ap_tx, ap_rx = autopilot_encoder(0), SensorReceiver(*sitl_identity(0))
    applied = []
    for k in range(1, 401):
        t_usec = k * 2500
        sitl_rx.expect(t_usec)
        datagram = sitl_tx.hil_sensor(t_usec, 0.0, 0.0, -9.81, 0.0, 0.0, 0.01 * k, 0.2, 0.0, 0.4,
                                      1013.25, 0.0, 0.0, 15.0)
        if k % 100 == 0:
            datagram += sitl_tx.hil_gps(t_usec, 42.0, -71.0, 10.0, 0.0, 0.0, 0.0)
        (sample, *gps) = ap_rx.feed(datagram)
        assert len(gps) == (k % 100 == 0)
        reply = ap_tx.hil_actuator_controls(sample.time_usec, [0.0, 0.0, sample.zgyro_rad_s],
                                            armed=True)
        if k % 50 == 0:
            reply = ap_tx.heartbeat() + reply + reply  # a duplicate rides along
        (controls,) = sitl_rx.feed(reply)
        assert not sitl_rx.waiting
        applied.append(controls.controls[2])
    assert applied == [_f32(_f32(0.01 * k)) for k in range(1, 401)]
    assert sitl_rx.stats.accepted == 400 and sitl_rx.stats.stale == 8
    assert sitl_rx.stats.heartbeats == 8 and ap_rx.stats.accepted == 404
