"""Micro-benchmark of the HIL codec: ``python -m sitl.common.hil.bench [--n N]``.

Prints the machine, the inputs and us per call for plain pymavlink and for this package's
encoder and receivers, measured in the same run (ratios comparable, absolute values are not
across machines).
"""

from __future__ import annotations

import argparse
import platform
import sys
import timeit

from sitl.common.hil.codec import (
    DIALECT,
    HilReceiver,
    SensorReceiver,
    autopilot_encoder,
    autopilot_identity,
    sitl_encoder,
    sitl_identity,
)

SENSOR_ARGS = (123_456_789, 0.12, -0.05, -9.79, 0.011, -0.02, 0.3, 0.21, 0.02, 0.43,
               1013.25, 0.0, 12.3, 25.0)


def _us(fn, n: int) -> float:
    fn()
    return min(timeit.repeat(fn, number=n, repeat=5)) / n * 1e6


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=20000, help="calls per timing repeat")
    n = ap.parse_args(argv).n
    print(f"machine: {platform.machine()} {platform.processor() or ''} python "
          f"{sys.version.split()[0]} {platform.system()}; pymavlink dialect {DIALECT.__name__}")
    print(f"inputs: HIL_SENSOR {SENSOR_ARGS}; HIL_ACTUATOR_CONTROLS 16 controls; n={n} x5 (min)")

    mav = DIALECT.MAVLink(None, srcSystem=1, srcComponent=200)
    t_plain = _us(lambda: mav.hil_sensor_encode(*SENSOR_ARGS, 0x1FFF, 0).pack(mav), n)
    enc = sitl_encoder(0)
    t_enc = _us(lambda: enc.hil_sensor(*SENSOR_ARGS), n)
    t_gps = _us(lambda: enc.hil_gps(123_456_789, 42.36, -71.09, 12.5, 1.0, -0.5, 0.1), n)
    t_sq = _us(lambda: enc.hil_state_quaternion(
        123_456_789, (1.0, 0.0, 0.0, 0.0), 0.1, 0.2, 0.3, 42.36, -71.09, 12.5, 1.0, -0.5, 0.1,
        5.0, 5.1, 0.1, 0.2, -9.8), n)

    ap_enc = autopilot_encoder(0)
    frame = ap_enc.hil_actuator_controls(1000, [0.1, -0.2, 0.3, 0.0, 0.8], armed=True)
    rx_mav = DIALECT.MAVLink(None)
    rx_mav.robust_parsing = True
    t_pm_dec = _us(lambda: rx_mav.parse_buffer(frame), n)
    rx = HilReceiver(*autopilot_identity(0))
    t_dec = _us(lambda: (rx.reset(), rx.feed(frame)), n)

    sensor_frame = enc.hil_sensor(*SENSOR_ARGS)
    srx = SensorReceiver(*sitl_identity(0))
    t_sdec = _us(lambda: (srx.reset(), srx.feed(sensor_frame)), n)
    t_pm_sdec = _us(lambda: rx_mav.parse_buffer(sensor_frame), n)

    print(f"HIL_SENSOR encode, plain pymavlink hil_sensor_encode().pack(): {t_plain:6.2f} us")
    print(f"HIL_SENSOR encode, HilEncoder.hil_sensor:                      {t_enc:6.2f} us")
    print(f"HIL_GPS encode, HilEncoder.hil_gps (SI -> wire units):        {t_gps:6.2f} us")
    print(f"HIL_STATE_QUATERNION encode, HilEncoder.hil_state_quaternion: {t_sq:6.2f} us")
    print(f"HIL_ACTUATOR_CONTROLS decode, pymavlink parse_buffer:          {t_pm_dec:6.2f} us")
    print(f"HIL_ACTUATOR_CONTROLS decode, HilReceiver.feed (+reset):       {t_dec:6.2f} us")
    print(f"HIL_SENSOR decode, pymavlink parse_buffer:                     {t_pm_sdec:6.2f} us")
    print(f"HIL_SENSOR decode, SensorReceiver.feed (+reset):               {t_sdec:6.2f} us")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
