#!/usr/bin/env python3
"""Benchmark: added latency of a setpoint delivered over Zenoh instead of UDP (loopback).

The vehicle side is the product's own link layer in a child process (this script with
``--receiver``): a :class:`autopilot.mavlink.links.LinkManager` with a ``udpin`` link and the
Zenoh link of :class:`autopilot.zenoh_side.ZenohSide` (client mode), polled like the autopilot
polls it (one ``select`` over all links). The ground-station side is this script: it opens an
in-process Zenoh **router** (``mode: "router"``, listening on a free loopback TCP port, as
``xcell-fleet`` embeds one), a Zenoh client session publishing on ``xcell/<sysid>/mavlink/rx``,
and a UDP socket. It sends ``--count`` SET_POSITION_TARGET_LOCAL_NED messages on each transport,
alternating (UDP, Zenoh, UDP, ...), with a seeded random pause of 0..``--pause-ms`` between
them; each carries its sequence number in ``x``.

One-way latency = the receiver's ``CLOCK_MONOTONIC`` when ``LinkManager.poll`` returned the
decoded message minus the sender's ``CLOCK_MONOTONIC`` just before the send call (one clock
for both processes on Linux). Printed: p50 / p99 / max per transport, the added latency
(Zenoh - UDP) at p50 and p99, lost messages, and the machine. This is the transport only: the
autopilot's GCS poll period (10 ms of sim time) comes on top, the same for both.

With ``--vehicle-ticks N`` (> 0) a second section measures the fleet clock on a real vehicle
(``xcell-vehicle --speedup 0 --fleet-sync 10`` with ``--zenoh-connect`` to the router): this
script is the clock master and releases N ticks as soon as each tick's state arrives, first
over the vehicle's UDP API link (127.0.0.1:14540+N), then over Zenoh; then, as the baseline,
it releases N ticks at once (the vehicle computes them without waiting). Printed: wall time
per tick (p50 / p99) per transport, the release -> next state time, and the clock's cost per
tick (p50 tick - baseline tick).

Usage: ``.venv/bin/python scripts/bench_zenoh.py [--count 2000] [--pause-ms 2]
[--vehicle-ticks 300] [--json] [--quick]``. Needs a quiet machine for meaningful figures: run
it once.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import socket
import subprocess
import sys
import time
from pathlib import Path

from benchlib import loadavg, machine_info

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

SYSID = 201
SEED = 20261221
WARMUP = 20  # messages per transport before the measured ones (not counted)


def _free_port(kind: int) -> int:
    s = socket.socket(socket.AF_INET, kind)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def _percentile(values: list[float], q: float) -> float:
    v = sorted(values)
    if not v:
        return float("nan")
    k = min(len(v) - 1, max(0, round(q / 100.0 * (len(v) - 1))))
    return v[k]


# ----------------------------------------------------------------------------- receiver
def receiver(udp_port: int, zenoh_endpoint: str, expect: int, wall_limit_s: float) -> int:
    """The vehicle's link layer: prints 'ready', then one JSON line {kind: {seq: t_ns}}."""
    from autopilot.mavlink.links import LinkManager
    from autopilot.zenoh_side import ZenohOptions, ZenohSide

    links = LinkManager(SYSID, 1, None)
    links.add_url(f"udpin:127.0.0.1:{udp_port}")
    side = ZenohSide(ZenohOptions.parse([zenoh_endpoint]), SYSID)
    side.attach_mavlink(links)
    got: dict[str, dict[int, int]] = {"udp": {}, "zenoh": {}}
    print("ready", flush=True)
    end = time.monotonic() + wall_limit_s
    try:
        while sum(len(v) for v in got.values()) < expect and time.monotonic() < end:
            for link, msg in links.poll(0.2, 0.0):
                t_ns = time.clock_gettime_ns(time.CLOCK_MONOTONIC)
                if msg.get_type() == "SET_POSITION_TARGET_LOCAL_NED":
                    got[link.kind].setdefault(int(msg.x), t_ns)
    finally:
        links.close()
        side.close()
    print(json.dumps(got), flush=True)
    return 0


# ----------------------------------------------------------------------------- sender
def run(count: int, pause_ms: float) -> dict:
    import zenoh
    from pymavlink.dialects.v20 import ardupilotmega as mav2

    info = machine_info()
    udp_port = _free_port(socket.SOCK_DGRAM)
    endpoint = f"tcp/127.0.0.1:{_free_port(socket.SOCK_STREAM)}"
    cfg = zenoh.Config()
    cfg.insert_json5("mode", '"router"')
    cfg.insert_json5("scouting/multicast/enabled", "false")
    cfg.insert_json5("listen/endpoints", json.dumps([endpoint]))
    router = zenoh.open(cfg)
    gcfg = zenoh.Config()
    gcfg.insert_json5("mode", '"client"')
    gcfg.insert_json5("scouting/multicast/enabled", "false")
    gcfg.insert_json5("connect/endpoints", json.dumps([endpoint]))
    gs = zenoh.open(gcfg)
    pub = gs.declare_publisher(f"xcell/{SYSID}/mavlink/rx")
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    enc = mav2.MAVLink(None, srcSystem=255, srcComponent=190)
    child = subprocess.Popen(
        [sys.executable, __file__, "--receiver", "--udp-port", str(udp_port), "--endpoint", endpoint,
         "--count", str(count)], stdout=subprocess.PIPE, text=True, cwd=ROOT)
    sent: dict[str, dict[int, int]] = {"udp": {}, "zenoh": {}}
    try:
        if child.stdout.readline().strip() != "ready":
            raise RuntimeError("receiver did not start")
        time.sleep(0.5)  # the receiver's subscription reaches the router
        rng = random.Random(SEED)

        def frame(seq: int) -> bytes:
            return enc.set_position_target_local_ned_encode(
                seq, SYSID, 1, 1, 0b0000_1111_1111_1000, float(seq), 0.0, -10.0,
                0, 0, 0, 0, 0, 0, 0, 0).pack(enc)

        # warm-up (not counted): connection set-up, first allocations
        for seq in range(count, count + WARMUP):
            sock.sendto(frame(seq), ("127.0.0.1", udp_port))
            pub.put(frame(seq))
            time.sleep(0.002)
        for seq in range(count):
            for kind in ("udp", "zenoh") if seq % 2 == 0 else ("zenoh", "udp"):
                data = frame(seq)
                time.sleep(rng.uniform(0.0, pause_ms * 1e-3))
                t_ns = time.clock_gettime_ns(time.CLOCK_MONOTONIC)
                if kind == "udp":
                    sock.sendto(data, ("127.0.0.1", udp_port))
                else:
                    pub.put(data)
                sent[kind][seq] = t_ns
        out, _ = child.communicate(timeout=30 + count * 0.01)
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
        sock.close()
        pub.undeclare()
        gs.close()
        router.close()
    got = json.loads(out.strip().splitlines()[-1])
    result: dict = {"machine": info, "settings": {"count": count, "pause_ms": pause_ms,
                                                  "seed": SEED, "sysid": SYSID}}
    for kind in ("udp", "zenoh"):
        recv = {int(k): v for k, v in got[kind].items()}
        lat_us = [(recv[s] - t) / 1e3 for s, t in sent[kind].items() if s in recv]
        result[kind] = {"received": len(lat_us), "lost": count - len(lat_us),
                        "p50_us": _percentile(lat_us, 50), "p99_us": _percentile(lat_us, 99),
                        "max_us": max(lat_us) if lat_us else float("nan")}
    result["added_zenoh_minus_udp_us"] = {
        "p50": result["zenoh"]["p50_us"] - result["udp"]["p50_us"],
        "p99": result["zenoh"]["p99_us"] - result["udp"]["p99_us"]}
    result["machine"]["loadavg_end"] = loadavg()
    return result


# ----------------------------------------------------------------------------- fleet ticks
TICK_MS = 100  # --fleet-sync 10


def run_vehicle_ticks(ticks: int) -> dict:
    """The fleet clock on one real vehicle (see module docstring)."""
    import tempfile
    import threading

    import zenoh
    from pymavlink.dialects.v20 import ardupilotmega as mav2

    from autopilot.harness.launch import VehicleConfig, VehicleProcess, free_instances

    endpoint = f"tcp/127.0.0.1:{_free_port(socket.SOCK_STREAM)}"
    cfg = zenoh.Config()
    cfg.insert_json5("mode", '"router"')
    cfg.insert_json5("scouting/multicast/enabled", "false")
    cfg.insert_json5("listen/endpoints", json.dumps([endpoint]))
    router = zenoh.open(cfg)
    (n,) = free_instances(1)
    sysid = n + 1
    tmp = tempfile.mkdtemp(prefix="bench-zenoh-")
    v = VehicleProcess(VehicleConfig(
        instance=n, speedup=0.0, log_dir=os.path.join(tmp, "logs"), state_dir=os.path.join(tmp, "state"),
        autopilot_args=["--zenoh-connect", endpoint, "--fleet-sync", "10", "--fleet-timeout", "60"]))
    udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    udp.bind(("127.0.0.1", v.api_udp_port))
    udp.settimeout(0.05)
    enc = mav2.MAVLink(None, srcSystem=255, srcComponent=190)
    arrivals: dict[str, dict[int, float]] = {"udp": {}, "zenoh": {}}
    lock = threading.Lock()
    zparser = mav2.MAVLink(None)
    zparser.robust_parsing = True

    def note(kind: str, msgs) -> None:
        now = time.perf_counter()
        for m in msgs or []:
            if m.get_type() == "LOCAL_POSITION_NED" and m.time_boot_ms % TICK_MS == 0:
                arrivals[kind].setdefault(m.time_boot_ms // TICK_MS, now)

    def on_tx(sample) -> None:
        with lock:
            note("zenoh", zparser.parse_buffer(sample.payload.to_bytes()))

    sub = router.declare_subscriber(f"xcell/{sysid}/mavlink/tx", on_tx)
    rx = router.declare_publisher(f"xcell/{sysid}/mavlink/rx")
    uparser = mav2.MAVLink(None)
    uparser.robust_parsing = True
    peer: list = []
    deadline = time.monotonic() + 120.0 + ticks * 0.5

    def pump_udp() -> None:
        try:
            data, addr = udp.recvfrom(65536)
        except (TimeoutError, BlockingIOError):
            return
        if not peer:
            peer.append(addr)
        with lock:
            note("udp", uparser.parse_buffer(data))

    def wait_state(kind: str, j: int) -> float:
        while True:
            with lock:
                t = arrivals[kind].get(j)
            if t is not None:
                return t
            if time.monotonic() > deadline or not v.alive():
                raise RuntimeError(f"no state for tick {j} on {kind}")
            pump_udp()

    def release(kind: str, j: int) -> float:
        frame = enc.named_value_int_encode(j * TICK_MS, b"FLEET_TICK", j).pack(enc)
        t = time.perf_counter()
        if kind == "udp":
            udp.sendto(frame, peer[0])
        else:
            rx.put(frame)
        return t

    out: dict = {"ticks": ticks, "rate_hz": 10.0, "instance": n}
    try:
        v.start()
        wait_state("udp", 0)
        time.sleep(0.3)  # the Zenoh link is up (its state arrives too)
        j = 0
        for kind in ("udp", "zenoh"):
            period, turn = [], []
            t_prev = wait_state(kind, j)
            for _ in range(ticks):
                t_rel = release(kind, j)
                j += 1
                t_next = wait_state(kind, j)
                period.append(t_next - t_prev)
                turn.append(t_next - t_rel)
                t_prev = t_next
            out[kind] = {"tick_wall_p50_ms": 1e3 * _percentile(period, 50),
                         "tick_wall_p99_ms": 1e3 * _percentile(period, 99),
                         "release_to_state_p50_ms": 1e3 * _percentile(turn, 50),
                         "release_to_state_p99_ms": 1e3 * _percentile(turn, 99),
                         "sim_over_wall": TICK_MS * 1e-3 / _percentile(period, 50)}
        # baseline: all ticks released at once; the vehicle computes them without waiting
        t0 = wait_state("udp", j)
        release("udp", j + ticks - 1)
        t1 = wait_state("udp", j + ticks)
        base = (t1 - t0) / ticks
        out["baseline"] = {"tick_wall_ms": 1e3 * base, "sim_over_wall": TICK_MS * 1e-3 / base}
        for kind in ("udp", "zenoh"):
            out[kind]["clock_cost_per_tick_ms"] = out[kind]["tick_wall_p50_ms"] - 1e3 * base
    finally:
        v.stop()
        udp.close()
        sub.undeclare()
        rx.undeclare()
        router.close()
    return out


def _print_ticks(t: dict) -> None:
    print(f"fleet clock on one vehicle (--speedup 0, --fleet-sync 10, {t['ticks']} ticks per transport, "
          "released as soon as each state arrives):")
    for kind in ("udp", "zenoh"):
        k = t[kind]
        print(f"  {kind:6s} tick wall p50 {k['tick_wall_p50_ms']:7.2f} ms  p99 {k['tick_wall_p99_ms']:7.2f} ms"
              f"   release -> next state p50 {k['release_to_state_p50_ms']:7.2f} ms"
              f"  p99 {k['release_to_state_p99_ms']:7.2f} ms   sim/wall {k['sim_over_wall']:6.1f}x"
              f"   clock cost {k['clock_cost_per_tick_ms']:+.2f} ms/tick")
    b = t["baseline"]
    print(f"  baseline (no waiting): {b['tick_wall_ms']:.2f} ms per tick, sim/wall {b['sim_over_wall']:.1f}x")


def _print(r: dict) -> None:
    m = r["machine"]
    print(f"machine: {m['cpu_model']}, {m['cores_usable']}/{m['cores_logical']} cores, {m['python']}, "
          f"load {m['loadavg_start']} -> {m['loadavg_end']}, {m['date_utc']}")
    s = r["settings"]
    print(f"SET_POSITION_TARGET_LOCAL_NED one-way latency, sender -> LinkManager.poll, loopback, "
          f"{s['count']} per transport, random pause 0..{s['pause_ms']:g} ms")
    for kind, label in (("udp", "UDP (udpin link)"), ("zenoh", "Zenoh (client -> in-process router -> client)")):
        k = r[kind]
        print(f"  {label:48s} p50 {k['p50_us']:8.1f} us  p99 {k['p99_us']:8.1f} us  "
              f"max {k['max_us']:8.1f} us  lost {k['lost']}")
    a = r["added_zenoh_minus_udp_us"]
    print(f"  added by Zenoh: p50 {a['p50']:+.1f} us, p99 {a['p99']:+.1f} us "
          f"(ratio p50 {r['zenoh']['p50_us'] / r['udp']['p50_us']:.2f}x)")
    if "fleet_ticks" in r:
        _print_ticks(r["fleet_ticks"])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--count", type=int, default=2000, help="messages per transport")
    ap.add_argument("--pause-ms", type=float, default=2.0, help="max random pause between sends")
    ap.add_argument("--vehicle-ticks", type=int, default=0,
                    help="also measure the fleet clock on a real vehicle for this many ticks per transport")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    ap.add_argument("--quick", action="store_true", help="smoke run: 50 messages")
    ap.add_argument("--receiver", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--udp-port", type=int, help=argparse.SUPPRESS)
    ap.add_argument("--endpoint", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.receiver:
        return receiver(args.udp_port, args.endpoint, 2 * (args.count + WARMUP), 30 + args.count * 0.01)
    count = 50 if args.quick else args.count
    if count < 1 or not args.pause_ms >= 0 or args.vehicle_ticks < 0:
        ap.error("--count must be >= 1, --pause-ms >= 0, --vehicle-ticks >= 0")
    r = run(count, args.pause_ms)
    if args.vehicle_ticks:
        r["fleet_ticks"] = run_vehicle_ticks(args.vehicle_ticks)
        r["machine"]["loadavg_end"] = loadavg()
    if args.json:
        print(json.dumps(r))
    else:
        _print(r)
    return 0


if __name__ == "__main__":
    os.environ.setdefault("PYTHONUNBUFFERED", "1")
    sys.exit(main())
