#!/usr/bin/env python3
"""GCS link load against the 400 Hz loop (issue 13 item 5): a real ``xcell-vehicle`` hovering at
``--speedup 1`` (lockstep, paced at real time) while ground-station load is added in phases.

    .venv/bin/python scripts/bench_gcs_load.py                  # 20 s of sim time per phase
    .venv/bin/python scripts/bench_gcs_load.py --phase-s 5 --json
    .venv/bin/python scripts/bench_gcs_load.py --poll-cost             # the link layer alone, ~20 s

Phases (the same flight, one after the other, each ``--phase-s`` seconds of sim time):

1. ``unloaded``: only the harness' TCP link and the default UDP outputs;
2. ``clients``: + 9 TCP clients (10 in all) and 3 UDP listeners (``udpin`` endpoints of the
   vehicle, which start sending when a listener says HEARTBEAT), all reading telemetry;
3. ``flood valid``: + one TCP client sending ``--flood-rate`` (10 000) valid frames per wall
   second (GCS HEARTBEAT, PARAM_REQUEST_READ, SYSTEM_TIME);
4. ``flood garbage``: the same client sends as many bytes of garbage instead, and one UDP
   listener sends garbage datagrams;
5. and 6. (unless ``--skip-unbudgeted``): the two floods again with the links' input budget off
   (``XC_GCS_RX_BPS`` 0), to show what the budget protects against.

Measured per phase: the 400 Hz loop's lateness -- the SITL's pacing lateness, how late each
step's sensor frames leave against the real-time schedule; in lockstep the SITL waits for the
autopilot's answer, so a late autopilot shows here (control command ``pacing``: the samples
since the last call) -- p50/p99/max in ms; the hover error from the SITL truth log against the
hover point (the truth position at the start of the first phase): horizontal and vertical RMS
and max; the autopilot's CPU (from /proc, cores); the fewest HEARTBEATs any client got; the
flood's bytes per second the flooding socket accepted ("offered": TCP buffers take megabytes
before flow control holds the sender back); the answers per second the flooding link got
(PARAM_VALUEs to its PARAM_REQUEST_READs: what the vehicle actually took in). Ratios against
``unloaded`` close the table. The figures mean something only on a quiet machine: run it once.

``--poll-cost`` measures the link layer alone instead (no flight): the wall time of one
``GcsServer.poll`` (what the 400 Hz loop pays per step while a link is busy) with 10 TCP
clients, without a flood and under each flood with the budget at 32768, 8192 and 0 B/s.
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import sys
import tempfile
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

import numpy as np  # noqa: E402
from bench_hil_loss import hover_error  # noqa: E402
from benchlib import loadavg, machine_info  # noqa: E402

from autopilot.harness.gcs_load import Flooder, LoadClients, udp_listeners, valid_frames  # noqa: E402
from autopilot.harness.sitl_control import control_command  # noqa: E402
from autopilot.harness.vehicle import SimVehicle  # noqa: E402

HOVER_ALT_M = 10.0
N_TCP_EXTRA = 9
N_UDP = 3


def _free_udp_ports(n: int) -> list[int]:
    socks = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(n)]
    for s in socks:
        s.bind(("127.0.0.1", 0))
    ports = [s.getsockname()[1] for s in socks]
    for s in socks:
        s.close()
    return ports


def _cpu_s(pid: int | None) -> float:
    """utime + stime of ``pid`` in seconds (0 when unknown)."""
    if pid is None:
        return 0.0
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return 0.0


def _pacing(v: SimVehicle) -> dict:
    return json.loads(control_command(v.instance, "pacing"))


def _set_param(v: SimVehicle, name: str, value: float) -> None:
    v.send(v.mav.param_set_send, v.sysid, 1, name.encode(), float(value), 6)  # INT32
    v.wait_message("PARAM_VALUE", lambda m: m.param_id == name and m.param_value == value,
                   sim_timeout_s=5.0)


def run(run_dir: str, phase_s: float, flood_rate: float, seed: int, unbudgeted: bool) -> dict:
    udp_ports = _free_udp_ports(N_UDP)
    v = SimVehicle.start(run_dir, speedup=1.0, seed=seed, wall_timeout_s=180.0,
                         mavlink=[f"udpin:127.0.0.1:{p}" for p in udp_ports])
    load = None
    floods: list[Flooder] = []
    phases = []
    try:
        ap_pid = v.process.child_pid("autopilot.cli.autopilot")
        v.set_mode("GUIDED")
        v.arm()
        v.takeoff(HOVER_ALT_M)
        v.wait_sim(3.0)  # settle after the climb
        _h, tr = v.truth()
        ref = np.array([tr["x_n"][-1], tr["y_e"][-1], tr["z_d"][-1]])

        def phase(name: str) -> None:
            _pacing(v)  # start the window
            t0, c0, w0 = v.sim_s, _cpu_s(ap_pid), time.monotonic()
            hb0 = load.snapshot() if load is not None else None
            msg0 = list(load.messages) if load is not None else None
            sent0 = [f.sent for f in floods]
            v.wait_sim(phase_s)
            t1, c1, w1 = v.sim_s, _cpu_s(ap_pid), time.monotonic()
            pacing = _pacing(v)
            hb1 = load.snapshot() if load is not None else None
            # what the vehicle took in from the flooding link: its answers (PARAM_VALUE for each
            # PARAM_REQUEST_READ) = messages on that link beyond a plain client's telemetry
            extra = None
            if load is not None:
                d = [b - a for a, b in zip(msg0, list(load.messages))][:N_TCP_EXTRA]
                extra = max(0, d[0] - int(np.median(d[1:])))
            _h, truth = v.truth()
            pos = np.column_stack([truth["x_n"], truth["y_e"], truth["z_d"]])
            err = hover_error(truth["t_s"], pos, ref, t0, t1)
            phases.append({
                "phase": name, "sim_s": round(t1 - t0, 3), "wall_s": round(w1 - w0, 3),
                "lateness": pacing, **{k: round(x, 4) if isinstance(x, float) else x for k, x in err.items()},
                "autopilot_cores": round((c1 - c0) / (w1 - w0), 3) if w1 > w0 else None,
                "min_heartbeats_per_client": min(b - a for a, b in zip(hb0, hb1)) if hb0 else None,
                "flood_link_answers_s": round(extra / (w1 - w0)) if extra is not None and w1 > w0 else None,
                "flood_bytes": sum(f.sent for f in floods) - sum(sent0),
                "flood_bytes_s": round((sum(f.sent for f in floods) - sum(sent0)) / (w1 - w0)) if w1 > w0 else 0})
            print(_row(phases[-1]), flush=True)

        phase("unloaded")
        listeners = udp_listeners(N_UDP)
        hello = valid_frames(v.sysid, 1)  # a GCS HEARTBEAT: the udpin endpoints start sending
        for s, p in zip(listeners, udp_ports):
            s.sendto(hello, ("127.0.0.1", p))
        load = LoadClients(v.process.tcp_port, N_TCP_EXTRA, listeners, v.sysid)
        phase("clients")
        floods.append(Flooder.tcp(load.tcp[0], flood_rate, "valid", v.sysid))
        phase("flood valid")
        floods[-1].stop()
        floods.append(Flooder.tcp(load.tcp[0], flood_rate, "garbage", v.sysid))
        floods.append(Flooder.udp(listeners[0], ("127.0.0.1", udp_ports[0]), flood_rate / 5, "garbage", v.sysid))
        phase("flood garbage")
        for f in floods:
            f.stop()
        if unbudgeted:
            _set_param(v, "XC_GCS_RX_BPS", 0)
            floods.append(Flooder.tcp(load.tcp[0], flood_rate, "valid", v.sysid))
            phase("flood valid, no budget")
            floods[-1].stop()
            floods.append(Flooder.tcp(load.tcp[0], flood_rate, "garbage", v.sysid))
            floods.append(Flooder.udp(listeners[0], ("127.0.0.1", udp_ports[0]), flood_rate / 5, "garbage",
                                      v.sysid))
            phase("flood garbage, no budget")
            for f in floods:
                f.stop()
        status = v.sitl_status()
    finally:
        for f in floods:
            f.stop()
        if load is not None:
            load.close()
        v.stop()
    return {"phases": phases, "crashed": status.get("crashed"), "resends": status.get("resends")}


def poll_cost(budget_bytes_s: int, kind: str | None, seconds: float = 3.0) -> dict:
    """The link layer alone: one ``GcsServer`` (real sockets, no vehicle behind it) polled
    every 2.5 ms of wall time as the 400 Hz loop does while a link is busy, with 10 TCP
    clients and ``kind`` ("valid", "garbage" or None) flooding on one of them at 10 000 frames/s;
    ``XC_GCS_RX_BPS`` = ``budget_bytes_s``. Returns the cost of one poll (ms)."""
    import threading

    from autopilot.mavlink.gcs import GcsServer
    from autopilot.mavlink.mission import MissionStore
    from autopilot.mavlink.params import standard_registry
    from autopilot.vehicle_api import VehicleStatus

    reg = standard_registry(201)
    reg.set("XC_GCS_RX_BPS", budget_bytes_s)
    srv = GcsServer(200, object(), reg, MissionStore(), None, extra_urls=["tcpin:127.0.0.1:0"],
                    default_links=False)  # (no commands are sent: the vehicle is never called)
    st, t = VehicleStatus(), 0.0
    got: list[LoadClients] = []
    th = threading.Thread(target=lambda: got.append(LoadClients(srv.links.servers[0].address[1], 10, [], 201)))
    th.start()
    while th.is_alive():  # accept while they connect (listen backlog)
        srv.poll(t, st)
        t += 0.0025
        time.sleep(0.002)
    load = got[0]
    flood = Flooder.tcp(load.tcp[0], 10_000, kind, 201) if kind else None
    times = []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        a = time.perf_counter()
        srv.poll(t, st)
        dt = time.perf_counter() - a
        times.append(dt)
        t += 0.0025
        time.sleep(max(0.0, 0.0025 - dt))
    rx = max(lk.rx_bytes for lk in srv.links.links)
    if flood is not None:
        flood.stop()
    load.close()
    srv.close()
    times.sort()
    n = len(times)
    return {"budget_bytes_s": budget_bytes_s, "flood": kind, "polls": n,
            "mean_ms": round(sum(times) / n * 1e3, 3), "p50_ms": round(times[n // 2] * 1e3, 3),
            "p99_ms": round(times[min(n - 1, int(0.99 * n))] * 1e3, 3), "max_ms": round(times[-1] * 1e3, 2),
            "flood_link_read_bytes_s": round(rx / seconds)}


def _row(p: dict) -> str:
    lat = p["lateness"]
    return (f"{p['phase']:>26} {lat.get('p50_ms', float('nan')):8.3f} {lat.get('p99_ms', float('nan')):8.3f} "
            f"{lat.get('max_ms', float('nan')):8.2f} {p['horiz_rms_m']:8.3f} {p['horiz_max_m']:8.3f} "
            f"{p['vert_rms_m']:7.3f} {p['vert_max_m']:7.3f} {p['autopilot_cores'] or 0:6.2f} "
            f"{p['min_heartbeats_per_client'] if p['min_heartbeats_per_client'] is not None else '-':>5} "
            f"{p['flood_bytes_s'] / 1e3:9.1f} "
            f"{p['flood_link_answers_s'] if p['flood_link_answers_s'] is not None else '-':>7}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--phase-s", type=float, default=20.0, help="sim seconds per phase (default 20)")
    ap.add_argument("--flood-rate", type=float, default=10_000.0, help="flood, frames per wall second")
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--skip-unbudgeted", action="store_true", help="no phases with XC_GCS_RX_BPS 0")
    ap.add_argument("--run-dir", help="where the run's logs go (default: a temporary directory)")
    ap.add_argument("--json", action="store_true", help="print one JSON object at the end")
    ap.add_argument("--poll-cost", action="store_true",
                    help="instead of the flight: the cost of one GcsServer.poll under each flood (about 20 s)")
    args = ap.parse_args(argv)
    machine = machine_info()
    m = machine
    if args.poll_cost:
        print(f"machine: {m['cpu_model']}, {m['cores_usable']} cores usable, load {m['loadavg_start']}, "
              f"{m['date_utc']}")
        print("GcsServer.poll alone (10 TCP clients, one flooding 10 000 frames/s), polled every 2.5 ms:")
        rows = []
        for budget, kind in ((32768, None), (32768, "valid"), (0, "valid"), (8192, "valid"),
                             (32768, "garbage"), (0, "garbage")):
            r = poll_cost(budget, kind)
            rows.append(r)
            print(f"  XC_GCS_RX_BPS {budget:>6}, flood {kind or '-':>7}: {r['polls']:4d} polls in 3 s, mean "
                  f"{r['mean_ms']:.3f} ms, p50 {r['p50_ms']:.3f}, p99 {r['p99_ms']:.3f}, max {r['max_ms']:.2f} ms; "
                  f"flood link read {r['flood_link_read_bytes_s'] / 1e3:.1f} kB/s", flush=True)
        if args.json:
            print(json.dumps({"machine": machine, "poll_cost": rows}))
        return 0
    print(f"GCS load vs the 400 Hz loop: {HOVER_ALT_M:g} m hover at --speedup 1, {args.phase_s:g} s of sim "
          f"time per phase, flood {args.flood_rate:g} frames/s, seed {args.seed}")
    print(f"machine: {m['cpu_model']}, {m['cores_usable']} cores usable, load {m['loadavg_start']}, {m['date_utc']}")
    print(f"{'phase':>26} {'late p50':>8} {'late p99':>8} {'late max':>8} {'h rms':>8} {'h max':>8} "
          f"{'v rms':>7} {'v max':>7} {'cores':>6} {'hb':>5} {'flood kB/s':>9} {'answers':>7}")
    print(f"{'':>26} {'ms':>8} {'ms':>8} {'ms':>8} {'m':>8} {'m':>8} {'m':>7} {'m':>7} {'AP':>6} {'min':>5} "
          f"{'offered':>9} {'/s':>7}", flush=True)
    run_dir = args.run_dir or tempfile.mkdtemp(prefix="bench_gcs_load_")
    result = run(run_dir, args.phase_s, args.flood_rate, args.seed, not args.skip_unbudgeted)
    base = result["phases"][0]
    for p in result["phases"][1:]:
        bl, pl = base["lateness"], p["lateness"]
        print(f"  {p['phase']} / unloaded: lateness p50 x{pl.get('p50_ms', 0) / max(bl.get('p50_ms', 0), 1e-6):.2f}, "
              f"p99 x{pl.get('p99_ms', 0) / max(bl.get('p99_ms', 0), 1e-6):.2f}; hover horizontal RMS "
              f"x{p['horiz_rms_m'] / max(base['horiz_rms_m'], 1e-9):.2f}, max "
              f"x{p['horiz_max_m'] / max(base['horiz_max_m'], 1e-9):.2f}; vertical max "
              f"x{p['vert_max_m'] / max(base['vert_max_m'], 1e-9):.2f}; autopilot CPU "
              f"x{(p['autopilot_cores'] or 0) / max(base['autopilot_cores'] or 0, 1e-9):.2f}")
    print(f"load average at the end: {loadavg()}; SITL crashed: {result['crashed']}")
    if args.json:
        print(json.dumps({"machine": machine, "args": vars(args), **result}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
