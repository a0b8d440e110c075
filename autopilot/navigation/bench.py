"""Benchmark of the navigation filter's per-call cost (``python -m autopilot.navigation.bench``).

Feeds a synthetic hover with a slow yaw turn (IMU 400 Hz, mag 100 Hz, baro 50 Hz, GPS 4 Hz,
seeded noise) through :class:`NavFilter` and times every call with ``time.perf_counter``:

* ``predict``: every IMU call in the full stream (it includes the fusions that fall due at
  the delayed horizon), and split into calls that fused nothing / fused something;
* ``update_gps`` / ``update_mag`` / ``update_baro``: with ``fusion_delay_s = 0`` and zero
  latency, so each call fuses its measurement immediately and the time is the update cost.

Prints the machine, the inputs and the statistics (mean, p50, p99, max in microseconds).
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import sys
import time
from dataclasses import replace

import numpy as np

from .config import NavConfig
from .ekf import NavFilter


def _stream(duration_s: float, seed: int, cfg: NavConfig):
    """Hover at the origin, yawing at 0.2 rad/s after 5 s; yields per IMU tick
    (t, gyro, accel, mag or None, baro or None, (pos, vel) or None)."""
    rng = np.random.default_rng(seed)
    rate = cfg.imu_rate_hz
    n = int(duration_s * rate)
    g = cfg.gravity_m_s2
    inc, dec, b = cfg.mag_inclination_rad, cfg.mag_declination_rad, cfg.mag_field_gauss
    m_ned = (b * math.cos(inc) * math.cos(dec), b * math.cos(inc) * math.sin(dec),
             b * math.sin(inc))
    gyro_n = rng.normal(0.0, cfg.gyro_noise_rad_s, (n, 3))
    acc_n = rng.normal(0.0, cfg.accel_noise_m_s2, (n, 3))
    mag_n = rng.normal(0.0, cfg.mag_std_gauss, (n, 3))
    baro_n = rng.normal(0.0, cfg.baro_std_m, n)
    gps_n = rng.normal(0.0, 1.0, (n, 6))
    psi = 0.0
    for k in range(n):
        t = k / rate
        r = 0.2 if t > 5.0 else 0.0
        psi += r / rate
        c, s = math.cos(psi), math.sin(psi)
        gyro = (0.003 + gyro_n[k, 0], -0.002 + gyro_n[k, 1], r + 0.004 + gyro_n[k, 2])
        accel = (0.05 + acc_n[k, 0], -0.03 + acc_n[k, 1], -g + acc_n[k, 2])
        mag = None
        if k % 4 == 0:
            mag = (c * m_ned[0] + s * m_ned[1] + mag_n[k, 0],
                   -s * m_ned[0] + c * m_ned[1] + mag_n[k, 1], m_ned[2] + mag_n[k, 2])
        baro = 50.0 + baro_n[k] if k % 8 == 0 else None
        gps = None
        if k % 100 == 50:
            e = gps_n[k]
            gps = ((0.5 * e[0], 0.5 * e[1], 1.0 * e[2]), (0.1 * e[3], 0.1 * e[4], 0.1 * e[5]))
        yield t, gyro, accel, mag, baro, gps


def _stats(xs: list[float]) -> str:
    if not xs:
        return "n=0"
    a = np.array(xs) * 1e6
    return (f"n={len(a):6d} mean={a.mean():7.1f} p50={np.percentile(a, 50):7.1f} "
            f"p99={np.percentile(a, 99):7.1f} max={a.max():8.1f} us")


def run(duration_s: float = 30.0, seed: int = 1, config: NavConfig | None = None) -> dict:
    """Time the filter on the synthetic stream; returns {name: list of seconds per call}."""
    cfg = config or NavConfig()
    out: dict[str, list[float]] = {}
    for label, c in (("horizon", cfg), ("immediate", replace(cfg, fusion_delay_s=0.0))):
        nav = NavFilter(c)
        pc = time.perf_counter
        pred_all: list[float] = []
        pred_quiet: list[float] = []
        pred_fused: list[float] = []
        upd = {"gps": [], "mag": [], "baro": []}
        lat = 0.0 if label == "immediate" else c.gps_latency_s
        for t, gyro, accel, mag, baro, gps in _stream(duration_s, seed, c):
            n_fused = nav._gps.fused + nav._mag.fused + nav._baro.fused
            t0 = pc()
            nav.predict(t, gyro, accel)
            dt = pc() - t0
            if nav.aligned:
                pred_all.append(dt)
                if nav._gps.fused + nav._mag.fused + nav._baro.fused == n_fused:
                    pred_quiet.append(dt)
                else:
                    pred_fused.append(dt)
            if mag is not None:
                t0 = pc()
                nav.update_mag(t, mag)
                dt = pc() - t0
                if nav.aligned:
                    upd["mag"].append(dt)
            if baro is not None:
                t0 = pc()
                nav.update_baro(t, baro)
                dt = pc() - t0
                if nav.aligned:
                    upd["baro"].append(dt)
            if gps is not None:
                t0 = pc()
                nav.update_gps(t, gps[0], gps[1], latency_s=lat)
                dt = pc() - t0
                if nav.aligned:
                    upd["gps"].append(dt)
        out[f"{label}/predict all"] = pred_all
        out[f"{label}/predict no fusion"] = pred_quiet
        out[f"{label}/predict with fusion"] = pred_fused
        for k, v in upd.items():
            out[f"{label}/update_{k}"] = v
        out[f"{label}/status"] = [_time_call(nav.status) for _ in range(200)]
        out[f"{label}/solution"] = [_time_call(nav.solution) for _ in range(200)]
    return out


def _time_call(f) -> float:
    t0 = time.perf_counter()
    f()
    return time.perf_counter() - t0


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=30.0, help="simulated seconds")
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--cov-decimation", type=int, default=NavConfig.cov_decimation)
    args = ap.parse_args(argv)
    cfg = NavConfig(cov_decimation=args.cov_decimation)
    print(f"machine: {platform.platform()} | {platform.processor() or platform.machine()} | "
          f"cpus={os.cpu_count()} | python {sys.version.split()[0]} | numpy {np.__version__}")
    print(f"inputs: {args.duration} s simulated, seed {args.seed}, IMU {cfg.imu_rate_hz} Hz, "
          f"mag 100 Hz, baro 50 Hz, GPS 4 Hz, cov_decimation {cfg.cov_decimation}, "
          f"fusion_delay {cfg.fusion_delay_s} s ('horizon') or 0 ('immediate')")
    res = run(args.duration, args.seed, cfg)
    for k, v in res.items():
        print(f"{k:34s} {_stats(v)}")
    all_h = res["horizon/predict all"]
    if all_h:
        # CPU share at 400 Hz of predict + the updates of one second of data
        per_s = (np.mean(all_h) * cfg.imu_rate_hz
                 + np.mean(res["horizon/update_mag"]) * 100
                 + np.mean(res["horizon/update_baro"]) * 50
                 + np.mean(res["horizon/update_gps"]) * 4)
        print(f"filter CPU per simulated second (horizon mode): {per_s * 1e3:.1f} ms "
              f"({per_s * 100:.1f} % of one core in real time)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
