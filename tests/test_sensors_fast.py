"""The compiled IMU sample (``sitl.sensors._imu_c``) is bit-identical to the Python reference.

Each case runs two :class:`sitl.sensors.imu.Imu` from the same seed, one with
``compiled=False`` (the reference) and one with ``compiled=True``, on the same truth sequence,
across block refills, fault changes, vibration, the suspension isolator, saturation and
quantisation, and compares every sample bit for bit (and the introspection properties). The
whole sensor suite is compared the same way (``XCELL_PURE_PYTHON`` forces the reference).
"""

from __future__ import annotations

import math
import random
import struct
from dataclasses import replace

import pytest

from sitl.sensors import SensorSuite, SensorSuiteConfig
from sitl.sensors import imu as imu_mod
from sitl.sensors.config import ImuConfig
from sitl.sensors.imu import Imu

needs_c = pytest.mark.skipif(imu_mod._imu_c is None,
                             reason="sitl.sensors._imu_c is not built (test_extension_is_built fails)")


def _bits(values) -> tuple:
    return tuple(struct.pack("<d", v) for v in values)


def test_extension_is_built():
    assert imu_mod._imu_c is not None, (
        "sitl.sensors._imu_c is not importable: build it with `pip install -e .` (needs a C compiler); "
        "the IMU falls back to its Python per-sample path")


def _truth(rng: random.Random, k: int, big: bool = False) -> tuple[float, ...]:
    s = 50.0 if big else 1.0
    return (k * 0.0025, s * rng.uniform(-2, 2), s * rng.uniform(-2, 2), s * rng.uniform(-2, 2),
            s * rng.uniform(-5, 5), s * rng.uniform(-5, 5), -9.81 + s * rng.uniform(-3, 3),
            rng.choice([0.0, 120.0, rng.uniform(0, 200)]))


CONFIGS = {
    "default": ImuConfig(block_len=64),
    "vibration+suspension+mult": ImuConfig(
        block_len=50, gyro_mult_noise_std=0.01, accel_mult_noise_std=0.02,
        accel_vib_1p_m_s2=(0.3, 0.2, 0.5), accel_vib_2p_m_s2=(0.1, 0.05, 0.2),
        gyro_vib_1p_rad_s=(0.01, 0.02, 0.005), gyro_vib_2p_rad_s=(0.003, 0.001, 0.002),
        suspension_enabled=True),
    "no quantisation, saturating": ImuConfig(block_len=33, gyro_resolution_rad_s=0.0,
                                             accel_resolution_m_s2=0.0, gyro_range_rad_s=3.0,
                                             accel_range_m_s2=20.0),
    "coarse quantisation (ties, zeros)": ImuConfig(block_len=40, gyro_resolution_rad_s=0.5,
                                                   accel_resolution_m_s2=1.0),
    "ideal": replace(ImuConfig.ideal(), block_len=16),
}


@needs_c
@pytest.mark.parametrize("name", list(CONFIGS))
def test_compiled_samples_are_bit_identical(name):
    cfg = CONFIGS[name]
    ref, fast = Imu(cfg, 123, compiled=False), Imu(cfg, 123, compiled=True)
    assert fast.compiled and not ref.compiled
    rng = random.Random(7)
    for k in range(700):
        if k == 200:
            for m in (ref, fast):
                m.set_gyro_fault_bias(0.02, -0.01, 0.5)
                m.set_accel_fault_bias(0.3, 0.0, -0.2)
        if k == 400:
            for m in (ref, fast):
                m.add_gyro_bias_jump(0.01, 0.01, -0.6)
        args = _truth(rng, k, big=k % 97 == 0)
        a, b = ref.sample(*args), fast.sample(*args)
        assert _bits(a) == _bits(b), (name, k, a, b)
        if k % 50 == 0:
            assert ref.gyro_bias_rad_s == fast.gyro_bias_rad_s
            assert ref.accel_bias_m_s2 == fast.accel_bias_m_s2
            assert ref.rotor_phase_rad == fast.rotor_phase_rad


@needs_c
def test_compiled_sample_raises_like_the_reference_on_nan():
    for compiled in (False, True):
        m = Imu(ImuConfig(block_len=8), 1, compiled=compiled)
        with pytest.raises(ValueError):
            m.sample(0.0, math.nan, 0.0, 0.0, 0.0, 0.0, -9.8)


@needs_c
def test_the_whole_suite_is_bit_identical(monkeypatch):
    def run(pure: bool) -> list:
        if pure:
            monkeypatch.setenv("XCELL_PURE_PYTHON", "1")
        else:
            monkeypatch.delenv("XCELL_PURE_PYTHON", raising=False)
        suite = SensorSuite((42.0, -71.0, 5.0), SensorSuiteConfig(), seed=9)
        assert suite.imu.compiled is not pure
        rng = random.Random(3)
        out = []
        for k in range(5000):  # across the default 4096-sample block
            t = k * 0.0025
            out.append(tuple(suite.imu_sample(t, *[rng.uniform(-1, 1) for _ in range(15)], 120.0)))
            if suite.gps_due(t):
                out.append(suite.gps_sample(t))
        return out

    assert repr(run(True)) == repr(run(False))  # repr: exact floats, signed zeros
