"""The compiled HIL framing (``sitl.common.hil._codec_c``) agrees with the Python reference.

``frame`` must build byte-identical frames to :func:`sitl.common.hil.codec.frame_py`, and a
receiver fed through the compiled ``split`` must return the same messages and the same
:class:`LinkStats` as with the Python scan, on valid datagrams (one frame, several frames, signed
frames, zero-truncated payloads) and on broken ones (junk, truncation, bad CRC, unknown ids,
MAVLink 1). Fixed-seed random cases, no timing.
"""

from __future__ import annotations

import random

import pytest

from sitl.common.hil import codec
from sitl.common.hil.codec import (
    DIALECT,
    HilReceiver,
    SensorReceiver,
    autopilot_encoder,
    frame_py,
    sitl_encoder,
)

needs_c = pytest.mark.skipif(codec._codec_c is None,
                             reason="sitl.common.hil._codec_c is not built (test_extension_is_built fails)")


def test_extension_is_built():
    assert codec._codec_c is not None, (
        "sitl.common.hil._codec_c is not importable: build it with `pip install -e .` (needs a C "
        "compiler, or XCELL_PURE_PYTHON is set); the codec falls back to its Python framing")


@needs_c
def test_frame_is_byte_identical_to_the_python_reference():
    rng = random.Random(12)
    payloads = [b"", b"\0", b"\0" * 40, b"\x01", b"\x01\0\0", bytes(range(256))[:255]]
    for _ in range(3000):
        n = rng.randrange(0, 256)
        p = bytearray(rng.getrandbits(8) for _ in range(n))
        for i in range(len(p) - rng.randrange(0, n + 1), len(p)):  # trailing zeros
            if i >= 0:
                p[i] = 0
        payloads.append(bytes(p))
    for p in payloads:
        args = (p, rng.randrange(256), rng.randrange(1, 256), rng.randrange(256),
                rng.choice([0, 93, 107, 113, 115, 147, 12345, 0xFFFFFF]), rng.randrange(256))
        assert codec._codec_c.frame(*args) == frame_py(*args), args


@needs_c
def test_frame_rejects_what_the_python_reference_rejects():
    for bad in [(b"x", 256, 1, 1, 0, 0), (b"x", 0, -1, 1, 0, 0), (b"x", 0, 1, 300, 0, 0),
                (b"x", 0, 1, 1, 1 << 24, 0), (b"x", 0, 1, 1, 0, 256)]:
        with pytest.raises(ValueError):
            frame_py(*bad)
        with pytest.raises(ValueError):
            codec._codec_c.frame(*bad)
    with pytest.raises(TypeError):
        codec._codec_c.frame("text", 0, 1, 1, 0, 0)


def _encoders_frames(monkeypatch, use_c: bool) -> list[bytes]:
    monkeypatch.setattr(codec, "_frame", codec._codec_c.frame if use_c else frame_py)
    s, a = sitl_encoder(3), autopilot_encoder(3)
    rng = random.Random(5)
    out = []
    for k in range(300):
        v = [rng.choice([0.0, rng.uniform(-50, 50)]) for _ in range(13)]
        out.append(s.hil_sensor(k * 2500, *v, fields_updated=rng.randrange(1 << 13)))
        out.append(s.hil_gps(k * 2500, 42.0 + v[0] * 1e-3, -71.0, 5.0 + v[1], v[2], v[3], v[4]))
        out.append(s.hil_state_quaternion(k * 2500, (1.0, v[0], 0.0, v[1]), *v[2:5], 42.0, -71.0, 5.0,
                                          *v[5:8], 3.0, 3.0, *v[8:11]))
        out.append(s.fuel_flow(abs(v[0]), abs(v[1]) * 100))
        n = rng.randrange(0, 17)
        out.append(a.hil_actuator_controls(k * 2500, [rng.choice([0.0, rng.uniform(-1, 1)]) for _ in range(n)],
                                           rng.random() < 0.5))
    return out


@needs_c
def test_encoders_give_the_same_bytes_with_and_without_the_extension(monkeypatch):
    assert _encoders_frames(monkeypatch, True) == _encoders_frames(monkeypatch, False)


def _datagrams() -> list[bytes]:
    """Valid, multi-frame, signed, truncated, corrupted and foreign datagrams."""
    rng = random.Random(99)
    s, a = sitl_encoder(0), autopilot_encoder(0)
    mav = DIALECT.MAVLink(None, srcSystem=1, srcComponent=1)
    out = []
    for k in range(400):
        t = k * 2500
        fr = [s.hil_sensor(t, *[rng.uniform(-9, 9) for _ in range(13)]),
              s.hil_gps(t, 42.0, -71.0, 5.0, 1.0, 0.5, -0.1),
              s.hil_state_quaternion(t, (1.0, 0.0, 0.0, 0.0), 0.1, 0.2, 0.3, 42.0, -71.0, 5.0, 1.0, 2.0, 3.0,
                                     4.0, 4.0, 0.0, 0.0, -9.8),
              s.fuel_flow(10.0, 300.0),
              a.hil_actuator_controls(t, [rng.uniform(-1, 1) for _ in range(5)], rng.random() < 0.7),
              a.hil_actuator_controls(t, [0.0] * 5, False),
              a.heartbeat(),
              mav.param_value_encode(b"X", 1.0, 9, 1, 0).pack(mav)]
        pick = rng.sample(fr, rng.randrange(1, 4))
        d = b"".join(pick)
        kind = rng.randrange(8)
        if kind == 1:  # truncated
            d = d[:rng.randrange(1, len(d))]
        elif kind == 2:  # one bit flipped
            i = rng.randrange(len(d))
            d = d[:i] + bytes((d[i] ^ (1 << rng.randrange(8)),)) + d[i + 1:]
        elif kind == 3:  # junk around
            d = bytes(rng.getrandbits(8) for _ in range(rng.randrange(1, 9))) + d + b"\xfd\x05"
        elif kind == 4:  # signed frame: incompat flag 1 and a 13-byte signature (CRC redone)
            f = bytearray(pick[0])
            f[2] = 1
            body = bytes(f[1:-2])
            c = codec.crc16_mcrf4xx(bytes((codec._CRC_EXTRA[f[7] | f[8] << 8 | f[9] << 16],)),
                                    codec.crc16_mcrf4xx(body))
            d = bytes(f[:-2]) + bytes((c & 0xFF, c >> 8)) + bytes(13) + b"".join(pick[1:])
        elif kind == 5:  # unknown message id (CRC cannot be checked)
            f = bytearray(pick[0])
            f[9] = 0x7F
            d = bytes(f)
        elif kind == 6:  # MAVLink 1 frame
            m1 = DIALECT.MAVLink(None, srcSystem=1, srcComponent=1)
            m1.WIRE_PROTOCOL_VERSION = "1.0"
            d = DIALECT.MAVLink_heartbeat_message(2, 3, 0, 0, 4, 3).pack(m1, force_mavlink1=True) + d
        out.append(d)
    return out


@needs_c
@pytest.mark.parametrize("make", [lambda: HilReceiver(1, 1), lambda: HilReceiver(), lambda: SensorReceiver(1, 200),
                                  lambda: SensorReceiver()])
def test_receivers_decode_the_same_with_and_without_the_extension(monkeypatch, make):
    results = []
    for split in (codec._codec_c.split, None):
        monkeypatch.setattr(codec, "_split", split)
        rx = make()
        got = []
        for k, d in enumerate(_datagrams()):
            if isinstance(rx, HilReceiver):  # lockstep on 2 of 3 datagrams, free run on the others
                last = rx.last_accepted_time_usec
                rx.expect(k * 2500 if k % 3 and (last is None or k * 2500 > last) else None)
            got.append(rx.feed(d))
        results.append((got, rx.stats.as_dict(), rx.last_heartbeat))
    (g_c, st_c, hb_c), (g_py, st_py, hb_py) = results
    assert st_c == st_py
    assert hb_c == hb_py
    assert len(g_c) == len(g_py)
    for a, b in zip(g_c, g_py):
        assert repr(a) == repr(b)  # NaN-safe comparison of the decoded tuples
    assert st_c["accepted"] > 50 and st_c["bad_crc"] > 0 and st_c["malformed"] > 0  # the corpus is mixed


@needs_c
def test_split_returns_none_for_anything_but_a_run_of_valid_frames():
    s = sitl_encoder(0)
    f = s.hil_sensor(0, *[1.0] * 13)
    ex = codec._CRC_EXTRA
    assert codec._codec_c.split(f + f, ex) == [(107, 1, 200, f[10:-2])] * 2
    assert codec._codec_c.split(memoryview(f), ex) == [(107, 1, 200, f[10:-2])]
    for bad in (b"", f[:-1], f + b"\0", b"\0" + f, f[:-2] + b"\0\0"):
        assert codec._codec_c.split(bad, ex) is None
    assert codec._codec_c.split(f, {}) is None  # unknown message id
