#!/usr/bin/env python3
"""Determinism fingerprint of ``xcell-sitl``: one fixed-seed lockstep flight, hashed.

Runs one ``xcell-sitl --speedup 0 --truth-log-full`` with a turbulent, windy scenario and seed
``--seed`` (7), answered by a lockstep echo client with the open-loop flight stream of
``scripts/bench_sitl.py`` (spool-up, lift-off, hover trim: airborne, so the rotor, the
turbulence and every sensor are exercised). Prints one JSON object:

* ``frames_sha256``: SHA-256 of every HIL frame the client received, concatenated in arrival
  order (HIL_SENSOR, HIL_GPS, HIL_STATE_QUATERNION, BATTERY_STATUS: all sensor noise and the
  codec's bytes). It does not depend on how the frames are grouped into datagrams;
* ``truth_sha256``: SHA-256 of the truth log's records (not its header: the header holds the
  wall-clock start time);
* counts (frames, datagrams, records) and the settings.

Two runs of the same code give the same hashes; a change to the SITL that keeps its results
bit-identical keeps them too (the speed work of issue 12 was checked this way: run it before
and after, compare the two lines).

Usage: ``.venv/bin/python scripts/sitl_fingerprint.py [--seconds 8] [--seed 7] [--instance 75]``.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import select
import socket
import sys
import tempfile
import time

from bench_sitl import STEP_US, Sitl, flight_controls, free_instances

SCENARIO = """\
[wind]
speed = 3.0
direction = 200.0

[turbulence]
level = "moderate"
"""


def split_frames(data: bytes) -> list[bytes]:
    """The MAVLink 2 frames of one datagram (unsigned, as the SITL sends them)."""
    out, pos, n = [], 0, len(data)
    while pos + 12 <= n and data[pos] == 0xFD:
        flen = 12 + data[pos + 1] + (13 if data[pos + 2] & 1 else 0)
        out.append(data[pos:pos + flen])
        pos += flen
    if pos != n:
        raise ValueError(f"datagram of {n} bytes does not split into MAVLink 2 frames")
    return out


def fly(instance: int, n_steps: int, timeout_s: float = 300.0) -> dict:
    """Answer HIL_SENSOR k = 0 .. n_steps-1 with the flight stream; hash what arrives."""
    from sitl.common.hil.codec import MSG_ID_HIL_SENSOR, SensorReceiver, autopilot_encoder

    enc = autopilot_encoder(instance)
    stream = flight_controls(n_steps)
    addr = ("127.0.0.1", 4560 + instance)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    rx = SensorReceiver()
    h = hashlib.sha256()
    frames = datagrams = 0
    last_answered = -1
    answers: dict[int, bytes] = {}
    sock.sendto(enc.heartbeat(), addr)
    deadline = time.monotonic() + timeout_s
    try:
        while last_answered < n_steps - 1:
            if not select.select([sock], [], [], 0.5)[0]:
                if time.monotonic() > deadline:
                    raise TimeoutError(f"stuck after step {last_answered}")
                sock.sendto(answers.get(last_answered, enc.heartbeat()), addr)
                continue
            data = sock.recv(65536)
            datagrams += 1
            for f in split_frames(data):
                mid = f[7] | f[8] << 8 | f[9] << 16
                if mid == MSG_ID_HIL_SENSOR:
                    t_us = rx.feed(f)
                    if not t_us:  # a resent step (already answered): answer it again
                        sock.sendto(answers[last_answered], addr)
                        continue
                    k = t_us[0].time_usec // STEP_US
                    controls, armed = stream[k]
                    answers[k] = enc.hil_actuator_controls(k * STEP_US, controls, armed)
                    sock.sendto(answers[k], addr)
                    last_answered = k
                h.update(f)
                frames += 1
    finally:
        sock.close()
    return {"frames_sha256": h.hexdigest(), "frames": frames, "datagrams": datagrams}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=8.0)
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--instance", type=int, default=75, help="first instance number to try")
    args = ap.parse_args(argv)
    n = round(args.seconds * 1e6 / STEP_US)
    with tempfile.TemporaryDirectory(prefix="sitl_fingerprint-") as tmp:
        scen = os.path.join(tmp, "turbulent.toml")
        with open(scen, "w", encoding="utf-8") as f:
            f.write(SCENARIO)
        (inst,) = free_instances(1, args.instance)
        sitl = Sitl(inst, 0.0, n * STEP_US * 1e-6, os.path.join(tmp, "logs"),
                    extra=["--seed", str(args.seed), "--scenario", scen, "--truth-log-full"])
        try:
            sitl.wait_ready()
            out = fly(inst, n)
            summ = sitl.summary()
        finally:
            sitl.kill()
        from sitl.truthlog import load_truth

        header, rec = load_truth(summ["truth_log"])
        out["truth_sha256"] = hashlib.sha256(rec.tobytes()).hexdigest()
        out["records"] = int(header["n_records"])
        out["airborne_fraction"] = float((rec["on_ground"] == 0.0).mean())
    out["settings"] = {"seconds": args.seconds, "seed": args.seed, "scenario": SCENARIO}
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
