#!/usr/bin/env python3
"""Benchmark of the vehicle's MAVLink services: command latency, parameter and mission transfers.

Starts one ``xcell-vehicle`` (SITL + autopilot, ``--speedup 1`` by default, state and logs in a
temporary directory, parked on the ground) and measures from a pymavlink client on its TCP
server (wall time, ``time.perf_counter``):

* the machine (CPU model, cores, Python, platform, date, load average before and after);
* **vehicle start**: process start to the first HEARTBEAT on TCP;
* **COMMAND_LONG -> COMMAND_ACK latency**: ``--commands`` REQUEST_MESSAGE(AUTOPILOT_VERSION)
  commands (harmless: the vehicle only answers), one at a time, twice: *back to back* (the
  next command leaves as soon as the ACK arrives, as a script issuing a sequence does) and
  *random phase* (a seeded uniform 0..25 ms pause before each command, so commands arrive at
  any point of the autopilot's MAVLink service period); p50 / p99 / max;
* **parameter download**: PARAM_REQUEST_LIST until every index 0..count-1 has arrived (missing
  ones are asked for with PARAM_REQUEST_READ after a 1 s silence), ``--param-repeats`` times;
* **mission upload**: a ``--mission-items`` MISSION list (home + waypoints) from MISSION_COUNT
  to the final MISSION_ACK, then its download (MISSION_REQUEST_LIST to the last item), with
  the mission protocol client of ``xcell-mission`` (:class:`autopilot.cli.mission.MissionClient`).

Instances start at ``--base-instance`` (default 160; busy ports are skipped).  Every process
the benchmark starts is stopped before it exits (SIGTERM, then SIGKILL).

Usage: ``.venv/bin/python scripts/bench_mavlink.py [--commands 500] [--param-repeats 5]
[--mission-items 500] [--speedup 1] [--json] [--quick]``.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import random
import sys
import tempfile
import time
from pathlib import Path

from benchlib import loadavg as _loadavg
from benchlib import machine_info

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

PHASE_PAUSE_MAX_S = 0.025
PHASE_SEED = 12345


# ----------------------------------------------------------------------------- machine







def percentile(values: list[float], q: float) -> float:
    """Nearest-rank percentile (q in 0..100) of a non-empty list."""
    s = sorted(values)
    k = max(0, min(len(s) - 1, math.ceil(q / 100.0 * len(s)) - 1))
    return s[k]


def summary_ms(values_s: list[float]) -> dict:
    ms = [v * 1e3 for v in values_s]
    return {"n": len(ms), "p50_ms": percentile(ms, 50), "p99_ms": percentile(ms, 99),
            "max_ms": max(ms), "min_ms": min(ms), "mean_ms": sum(ms) / len(ms)}


# ----------------------------------------------------------------------------- the vehicle

# ----------------------------------------------------------------------------- measurements

def command_latency(conn, target: tuple[int, int], n: int, pause_max_s: float, seed: int) -> dict:
    """``n`` REQUEST_MESSAGE(AUTOPILOT_VERSION), one at a time; wall seconds send -> ACK."""
    from pymavlink import mavutil

    mav = mavutil.mavlink
    rng = random.Random(seed)
    lat: list[float] = []
    versions = 0
    for _ in range(n):
        if pause_max_s > 0:
            time.sleep(rng.uniform(0.0, pause_max_s))
        t0 = time.perf_counter()
        conn.mav.command_long_send(target[0], target[1], mav.MAV_CMD_REQUEST_MESSAGE, 0,
                                   mav.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0)
        while True:
            m = conn.recv_match(type=["COMMAND_ACK", "AUTOPILOT_VERSION"], blocking=True, timeout=5.0)
            if m is None:
                raise TimeoutError("no COMMAND_ACK within 5 s")
            if m.get_type() == "AUTOPILOT_VERSION":
                versions += 1
                continue
            if m.command == mav.MAV_CMD_REQUEST_MESSAGE and m.get_srcSystem() == target[0]:
                lat.append(time.perf_counter() - t0)
                if m.result != mav.MAV_RESULT_ACCEPTED:
                    raise RuntimeError(f"REQUEST_MESSAGE answered {m.result}")
                break
    # the AUTOPILOT_VERSION of the last command follows its ACK
    while conn.recv_match(type="AUTOPILOT_VERSION", blocking=True, timeout=0.3) is not None:
        versions += 1
    return {**summary_ms(lat), "autopilot_versions_received": versions}


def param_download(conn, target: tuple[int, int]) -> dict:
    """PARAM_REQUEST_LIST until every index has arrived; wall seconds."""
    t0 = time.perf_counter()
    conn.mav.param_request_list_send(target[0], target[1])
    seen: set[int] = set()
    count = None
    rereads = 0
    t_last = t0
    deadline = t0 + 30.0
    while count is None or len(seen) < count:
        if time.perf_counter() > deadline:
            raise TimeoutError(f"parameter download incomplete: {len(seen)} of {count}")
        m = conn.recv_match(type="PARAM_VALUE", blocking=True, timeout=1.0)
        if m is None:
            if count is None:
                conn.mav.param_request_list_send(target[0], target[1])
                continue
            for i in sorted(set(range(count)) - seen):
                conn.mav.param_request_read_send(target[0], target[1], b"", i)
                rereads += 1
            continue
        if m.get_srcSystem() != target[0]:
            continue
        count = int(m.param_count)
        if 0 <= m.param_index < count:
            seen.add(int(m.param_index))
            t_last = time.perf_counter()
    return {"count": count, "wall_s": t_last - t0, "rereads": rereads}


def bench_mission(conn, target: tuple[int, int], n_items: int, home: tuple[float, float, float]) -> dict:
    """Upload then download an ``n_items`` MISSION list (home + waypoints); wall seconds."""
    from autopilot.cli.mission import MissionClient
    from autopilot.mavlink.mission import MISSION, NAV_WAYPOINT, MissionItem
    from autopilot.mavlink.missionfiles import home_item

    lat0, lon0, alt0 = home
    items = [home_item(lat0, lon0, alt0)]
    for k in range(1, n_items):
        # a lawnmower over ~200 m x 200 m, 20 m above home
        row, col = divmod(k, 20)
        items.append(MissionItem.at(k, NAV_WAYPOINT, lat0 + row * 8e-5, lon0 + col * 1e-4, 20.0))
    client = MissionClient(conn, target, retry_interval_s=1.0, retries=5)
    t0 = time.perf_counter()
    client.upload(MISSION, items)
    t_up = time.perf_counter() - t0
    t0 = time.perf_counter()
    back = client.download(MISSION)
    t_down = time.perf_counter() - t0
    if len(back) != n_items or [it.x for it in back[1:]] != [it.x for it in items[1:]]:
        raise RuntimeError("downloaded mission differs from the uploaded one")
    return {"items": n_items, "upload_s": t_up, "upload_ms_per_item": t_up * 1e3 / n_items,
            "download_s": t_down, "download_ms_per_item": t_down * 1e3 / n_items}


def home_of(conn, target: tuple[int, int], timeout_s: float = 60.0) -> tuple[float, float, float]:
    """The vehicle's home (lat, lon, alt AMSL), asked for with REQUEST_MESSAGE until it is set."""
    from pymavlink import mavutil

    mav = mavutil.mavlink
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        conn.mav.command_long_send(target[0], target[1], mav.MAV_CMD_REQUEST_MESSAGE, 0,
                                   mav.MAVLINK_MSG_ID_HOME_POSITION, 0, 0, 0, 0, 0, 0)
        m = conn.recv_match(type="HOME_POSITION", blocking=True, timeout=1.0)
        if m is not None:
            return m.latitude * 1e-7, m.longitude * 1e-7, m.altitude * 1e-3
    raise TimeoutError("the vehicle reported no home")


def gcs_period_s() -> float:
    """The autopilot's MAVLink service period (sim s), the default of AutopilotProcess."""
    import inspect

    from autopilot.process import AutopilotProcess

    return float(inspect.signature(AutopilotProcess.__init__).parameters["gcs_period_s"].default)


def run(args) -> dict:
    from autopilot.cli.mission import open_link
    from autopilot.harness.launch import VehicleConfig, VehicleProcess, free_instances

    rep: dict = {"machine": machine_info(),
                 "settings": {"commands": args.commands, "param_repeats": args.param_repeats,
                              "mission_items": args.mission_items, "speedup": args.speedup,
                              "base_instance": args.base_instance, "quick": args.quick,
                              "phase_pause_max_ms": PHASE_PAUSE_MAX_S * 1e3,
                              "gcs_period_s": gcs_period_s()}}
    with tempfile.TemporaryDirectory(prefix="bench_mavlink-") as work:
        (n,) = free_instances(1, start=args.base_instance)
        veh = VehicleProcess(VehicleConfig(instance=n, speedup=args.speedup, log_dir=os.path.join(work, "logs"),
                                           state_dir=os.path.join(work, "state"), cwd=work))
        t_start = time.perf_counter()
        veh.start()
        url = f"tcp:127.0.0.1:{veh.tcp_port}"
        rep["vehicle"] = {"instance": n, "url": url, "pid": veh.pid}
        conn = None
        try:
            try:
                conn, hb = open_link(url, 60.0)
            except Exception as exc:
                raise RuntimeError(f"vehicle did not start: {exc}\n{veh.stderr_tail(2000)}") from None
            rep["vehicle"]["start_s"] = time.perf_counter() - t_start
            target = (hb.get_srcSystem(), hb.get_srcComponent())
            rep["vehicle"]["system_id"] = target[0]
            home = home_of(conn, target)
            rep["command_latency"] = {
                "back_to_back": command_latency(conn, target, args.commands, 0.0, PHASE_SEED),
                "random_phase": command_latency(conn, target, args.commands, PHASE_PAUSE_MAX_S,
                                                PHASE_SEED),
            }
            runs = [param_download(conn, target) for _ in range(args.param_repeats)]
            walls = [r["wall_s"] for r in runs]
            rep["param_download"] = {"count": runs[0]["count"], "repeats": len(runs),
                                     "median_s": percentile(walls, 50), "min_s": min(walls),
                                     "max_s": max(walls), "rereads": sum(r["rereads"] for r in runs),
                                     "params_per_s": runs[0]["count"] / percentile(walls, 50)}
            rep["mission"] = bench_mission(conn, target, args.mission_items, home)
        finally:
            if conn is not None:
                conn.close()
            rep["vehicle"]["exit_code"] = veh.stop()
    rep["machine"]["loadavg_end"] = _loadavg()
    return rep


# ----------------------------------------------------------------------------- report

def print_text(rep: dict) -> None:
    m, s, v = rep["machine"], rep["settings"], rep["vehicle"]
    print("MAVLink services benchmark (one xcell-vehicle, pymavlink client on TCP)")
    print(f"machine   {m['cpu_model']}; {m['cores_logical']} logical cores ({m['cores_usable']} usable); "
          f"{m['python']}; {m['platform']}")
    print(f"date      {m['date_utc']}; load average start {m['loadavg_start']} end {m['loadavg_end']}")
    print(f"settings  --speedup {s['speedup']:g}; {s['commands']} commands per series; "
          f"{s['param_repeats']} parameter downloads; {s['mission_items']}-item mission; "
          f"autopilot MAVLink service period {s['gcs_period_s'] * 1e3:g} ms sim"
          + ("; QUICK" if s["quick"] else ""))
    print(f"vehicle   instance {v['instance']} ({v['url']}, system {v['system_id']}): "
          f"first HEARTBEAT {v['start_s']:.2f} s after process start")
    print()
    print("COMMAND_LONG REQUEST_MESSAGE(AUTOPILOT_VERSION) -> COMMAND_ACK, wall ms")
    print("  series          n     p50     p99     max     min    mean")
    for name, r in rep["command_latency"].items():
        print(f"  {name:<13} {r['n']:>4} {r['p50_ms']:7.2f} {r['p99_ms']:7.2f} {r['max_ms']:7.2f} "
              f"{r['min_ms']:7.2f} {r['mean_ms']:7.2f}")
    p = rep["param_download"]
    print()
    print(f"parameter download (PARAM_REQUEST_LIST until all {p['count']} indices): median "
          f"{p['median_s'] * 1e3:.1f} ms, min {p['min_s'] * 1e3:.1f} ms, max {p['max_s'] * 1e3:.1f} ms "
          f"over {p['repeats']} runs ({p['params_per_s']:.0f} parameters/s; {p['rereads']} re-reads)")
    mi = rep["mission"]
    print(f"mission upload   {mi['items']} items (MISSION_COUNT .. MISSION_ACK): {mi['upload_s']:.2f} s "
          f"({mi['upload_ms_per_item']:.1f} ms per item)")
    print(f"mission download {mi['items']} items (MISSION_REQUEST_LIST .. last item): "
          f"{mi['download_s']:.2f} s ({mi['download_ms_per_item']:.1f} ms per item)")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--commands", type=int, default=500, help="commands per latency series")
    ap.add_argument("--param-repeats", type=int, default=5)
    ap.add_argument("--mission-items", type=int, default=500, help="mission length, home included")
    ap.add_argument("--speedup", type=float, default=1.0)
    ap.add_argument("--base-instance", type=int, default=160)
    ap.add_argument("--quick", action="store_true", help="tiny settings (smoke test)")
    ap.add_argument("--json", action="store_true", help="print one JSON object instead of text")
    args = ap.parse_args(argv)
    if args.quick:
        args.commands, args.param_repeats, args.mission_items = 30, 2, 50
    if args.commands < 1 or args.param_repeats < 1 or not 2 <= args.mission_items <= 1000:
        ap.error("--commands and --param-repeats must be >= 1, --mission-items 2..1000")
    if not 0 <= args.base_instance <= 200 or args.speedup < 0:
        ap.error("--base-instance must be 0..200 and --speedup >= 0")
    from autopilot.cli.mission import VehicleError

    try:
        rep = run(args)
    except (RuntimeError, TimeoutError, OSError, VehicleError) as exc:
        print(f"bench_mavlink: {exc}", file=sys.stderr)
        return 1
    if args.json:
        print(json.dumps(rep))
    else:
        print_text(rep)
    return 0


if __name__ == "__main__":
    sys.exit(main())
