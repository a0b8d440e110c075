"""Live online identification in the autopilot (ID_PROTOCOL §3, issue 10 item 4).

Control loop side (:class:`LiveIdentification`, 400 Hz, cheap): :meth:`push` copies one row of
the 15 identification inputs (body u v w, p q r, phi theta, the observer's a1 b1, the four
applied blade pitches, throttle) into a preallocated batch; every ``batch`` rows (0.1 s) the
batch goes to the worker in one message. :meth:`poll` applies the worker's results at a
**fixed sim-time delay**: the table computed from the samples up to t is applied when sim
time reaches t + ``delay_s`` (0.5 s). The tables' *content* depends only on the sample
stream (identical at any speed-up for a fixed-seed lockstep run), and so does the time each is
applied as long as the worker keeps within ``delay_s`` of sim time (it needs ~4 ms of CPU per
0.1 s batch with RLS on a quiet core: ~25x margin in real time). If a due table is not there,
the loop waits at most ``max_wait_s`` (2 ms) and goes on; the table is applied at the first
later step it has arrived by and counted in ``late_tables`` -- an overloaded machine delays
the estimates, never the 400 Hz loop. ``max_wait_s=None`` waits instead (strictly fixed
application times; tests). A table is never computed from data newer than its ``t_s``.

Worker side (:func:`process_batch`, in a separate *process*: its CPU never holds the control
loop's GIL): 400 -> 50 Hz decimation (:class:`autopilot.identification.Decimator`), outputs by
central differences of the decimated states (u_dot ... b1_dot, the sample in the middle),
:class:`autopilot.identification.OnlineIdentifier` updated at 50 Hz, and the gate
(:class:`Gate`): a derivative is ``valid`` when the core says so (its regressor persistently
excited in the window, finite, not saturated) *and* its 95 % half-width is below
``ci_max_frac`` x |value|; otherwise the last accepted value is kept with status ``hold``
(low confidence) or the core's status. Each applied table is written to a CSV beside the
.tlog (``estimates_path``) and the 50 Hz samples to ``samples_path`` (re-identification after
the flight, e.g. with truth a1/b1).

Exposed: :meth:`LiveIdentification.latest`, :meth:`LiveIdentification.on_table`,
:meth:`LiveIdentification.named_values` (NAMED_VALUE_FLOAT items) and :func:`estimates_json`
(the Zenoh ``xcell/<sysid>/estimates`` payload).
"""

from __future__ import annotations

import math
import multiprocessing as mp
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path

import numpy as np

from autopilot.identification import (
    DERIVATIVES,
    INPUT_NAMES,
    OUTPUT_NAMES,
    Decimator,
    DerivativeTable,
    Estimate,
    IdentifierConfig,
    OnlineIdentifier,
)

N_IN = len(INPUT_NAMES)  # 15
#: the states whose central differences are the outputs (OUTPUT_NAMES order)
_STATE_OF_OUTPUT = tuple(INPUT_NAMES.index(o[:-4]) for o in OUTPUT_NAMES)
METHOD_CODES = {0: "dm", 1: "mdm", 2: "rls"}
MAVLINK_NAMES = {d.name: d.mavlink for d in DERIVATIVES}
DT_50HZ = 0.02
#: longest wait (wall s) for a due result before the worker is given up (dead or hung)
WORKER_TIMEOUT_S = 120.0
#: the control loop waits at most this long (wall s) for a due result, then goes on (the
#: result is applied at the first later step it is in by): the 400 Hz loop is never held
#: up by an overloaded worker; None waits until it comes (strictly fixed application times)
MAX_WAIT_S = 0.002


class Gate:
    """Per-derivative acceptance (see module docstring); keeps the last accepted estimates."""

    def __init__(self, ci_max_frac: float = 0.25) -> None:
        self.ci_max_frac = ci_max_frac
        self.accepted: dict[str, Estimate] = {}

    def apply(self, table: DerivativeTable) -> DerivativeTable:
        out = {}
        for name, e in table.items():
            ok = (e.status == "valid" and math.isfinite(e.value) and math.isfinite(e.ci95)
                  and e.ci95 <= self.ci_max_frac * abs(e.value))
            if ok:
                self.accepted[name] = e
                out[name] = e
                continue
            last = self.accepted.get(name)
            status = "hold" if e.status == "valid" else e.status
            if last is None:
                first = status if status != "hold" else "learning"
                out[name] = Estimate(float("nan"), float("nan"), e.n_neurons, first)
            else:
                out[name] = Estimate(last.value, last.ci95, last.n_neurons, status, last.n_used)
        return DerivativeTable(table.t_s, out, table.method, table.window, table.networks)


class WorkerState:
    """Everything the worker keeps between batches (pure computation)."""

    def __init__(self, cfg: IdentifierConfig, ci_max_frac: float = 0.25) -> None:
        self.cfg = cfg
        self.dec = Decimator(8)
        self.ident = OnlineIdentifier(cfg)
        self.gate = Gate(ci_max_frac)
        self.hist: deque = deque(maxlen=3)  # (t, decimated row)
        self.table: DerivativeTable | None = None
        self.samples: list[np.ndarray] = []  # 50 Hz (t, u 15, y 8) rows since the last batch


def process_batch(ws: WorkerState, t_s: np.ndarray, rows: np.ndarray) -> DerivativeTable | None:
    """Feed a batch of 400 Hz rows (times ``t_s``, rows N x 15): every 50 Hz sample enters the
    identifier's window, and the identifier is updated once, after the batch's last sample
    (a batch of 40 rows: 10 updates per second -- a 50 Hz update of the RBF/OLS core costs more
    than 20 ms today, see the note of issue 10). Returns the gated table (None before the
    first)."""
    added = False
    for tk, d in _decimate(ws.dec, t_s, rows):
        ws.hist.append((tk, d))
        if len(ws.hist) < 3:
            continue
        (t0, x0), (t1, x1), (t2, x2) = ws.hist
        u = x1
        y = np.array([(x2[i] - x0[i]) / (t2 - t0) for i in _STATE_OF_OUTPUT])
        ws.ident.add_sample(t1, u, y)
        ws.samples.append(np.concatenate([[t1], u, y]))
        added = True
    if added:
        ws.table = ws.gate.apply(ws.ident.update())
    return ws.table


def _decimate(dec: Decimator, t_s: np.ndarray, rows: np.ndarray) -> list[tuple[float, np.ndarray]]:
    """The 50 Hz (time, sample) pairs a batch of 400 Hz rows gives (:meth:`Decimator.push_batch`)."""
    return [(float(t_s[i]), d) for i, d in dec.push_batch(rows)]


def _worker_main(conn, cfg_kwargs: dict, ci_max_frac: float) -> None:
    ws = WorkerState(IdentifierConfig(**cfg_kwargs), ci_max_frac)
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            return
        if msg is None:
            return
        seq, t_end, t_s, rows = msg
        table = process_batch(ws, t_s, rows)
        samples, ws.samples = ws.samples, []
        try:
            conn.send((seq, t_end, None if table is None else _table_to_wire(table), samples))
        except (BrokenPipeError, EOFError, OSError):
            return  # the autopilot has closed its end


def _table_to_wire(table: DerivativeTable) -> tuple:
    return (table.t_s, table.method, table.window,
            [(k, e.value, e.ci95, e.n_neurons, e.status, e.n_used) for k, e in table.items()])


def _table_from_wire(w: tuple) -> DerivativeTable:
    t, method, window, items = w
    return DerivativeTable(t, {k: Estimate(v, c, n, s, u) for k, v, c, n, s, u in items}, method, window)


class LiveIdentification:
    """The control-loop side (see module docstring). ``worker``: "process" (default, off the
    control path) or "inline" (same computation in the calling thread: tests, benchmarks)."""

    def __init__(self, cfg: IdentifierConfig | None = None, delay_s: float = 0.5, batch: int = 40,
                 worker: str = "process", estimates_path: str | Path | None = None,
                 samples_path: str | Path | None = None, ci_max_frac: float = 0.25,
                 reference: Callable[[float], dict] | None = None,
                 max_wait_s: float | None = MAX_WAIT_S) -> None:
        self.cfg = cfg or IdentifierConfig(method="rls")  # XC_ID_METHOD's default
        self.delay_s = float(delay_s)
        self.batch = int(batch)
        self._t = np.zeros(self.batch)
        self._rows = np.zeros((self.batch, N_IN))
        self._n = 0
        self._seq = 0
        self._pending: deque = deque()  # (seq, t_end) sent, result not applied yet
        self._results: dict[int, tuple] = {}
        self._latest: DerivativeTable | None = None
        self._callbacks: list[Callable[[DerivativeTable], None]] = []
        self.reference = reference
        self.condition_speed_m_s = 0.0
        self.waits = 0  # times the loop waited (max_wait_s None) for a due table
        self.applied = 0
        self.max_wait_s = max_wait_s
        self.late_tables = 0  # tables applied after their due step (the worker was behind)
        self._late_seq: set[int] = set()
        self._ws = None
        self._proc = None
        self._conn = None
        if worker == "inline":
            self._ws = WorkerState(self.cfg, ci_max_frac)
        elif worker == "process":
            ctx = mp.get_context("spawn")
            a, b = ctx.Pipe()
            kw = {f: getattr(self.cfg, f) for f in self.cfg.__dataclass_fields__}
            self._proc = ctx.Process(target=_worker_main, args=(b, kw, ci_max_frac), daemon=True,
                                     name="xcell-identification")
            self._proc.start()
            b.close()
            self._conn = a
        else:
            raise ValueError("worker must be 'process' or 'inline'")
        self._est_f = self._open_csv(estimates_path, self._estimates_header())
        self._smp_f = self._open_csv(samples_path, ["t_s", *INPUT_NAMES, *OUTPUT_NAMES])

    # ---------------------------------------------------------------- control side
    def push(self, t_s: float, row) -> None:
        """One 400 Hz row of the 15 inputs (INPUT_NAMES order) at sim time ``t_s``."""
        i = self._n
        self._t[i] = t_s
        self._rows[i] = row
        self._n = i + 1
        if self._n == self.batch:
            self._send()

    def _send(self) -> None:
        n = self._n
        self._n = 0
        t_end = float(self._t[n - 1])
        seq = self._seq
        self._seq += 1
        t, rows = self._t[:n].copy(), self._rows[:n].copy()
        if self._ws is not None:
            table = process_batch(self._ws, t, rows)
            samples, self._ws.samples = self._ws.samples, []
            self._results[seq] = (t_end, None if table is None else _table_to_wire(table), samples)
        else:
            try:
                self._conn.send((seq, t_end, t, rows))
            except (OSError, ValueError):
                return  # worker gone: nothing more is applied
        self._pending.append((seq, t_end))

    def poll(self, t_s: float) -> DerivativeTable | None:
        """Apply every result due at sim time ``t_s``; returns the table now in force. A due
        result not there yet is waited for up to ``max_wait_s`` (None: until it comes), then
        left pending -- applied at the first later step it has arrived by, counted in
        ``late_tables``."""
        while self._pending and self._pending[0][1] + self.delay_s <= t_s:
            seq, _ = self._pending[0]
            if seq not in self._results:
                got = self._receive(seq)
                if got is None:  # not yet: the loop goes on
                    self._late_seq.add(seq)
                    break
                if not got:
                    self._pending.popleft()  # worker died: skip
                    continue
            if seq in self._late_seq:
                self._late_seq.discard(seq)
                self.late_tables += 1
            self._pending.popleft()
            t_end, wire, samples = self._results.pop(seq)
            self._write_samples(samples)
            if wire is not None:
                self._apply(_table_from_wire(wire), t_s)
        return self._latest

    def _receive(self, seq: int) -> bool | None:
        """Read results until ``seq``'s is in: True; worker gone: False; still computing after
        ``max_wait_s``: None."""
        conn = self._conn
        if conn is None:
            return False
        waited = False
        while seq not in self._results:
            if not conn.poll(0.0):
                if self.max_wait_s is not None:
                    if not conn.poll(self.max_wait_s):
                        if self._proc is not None and not self._proc.is_alive():
                            return False
                        return None
                else:
                    waited = True
                    t_end = time.monotonic() + WORKER_TIMEOUT_S  # the worker's start-up included
                    while not conn.poll(0.5):
                        if (self._proc is not None and not self._proc.is_alive()) or time.monotonic() > t_end:
                            return False
            try:
                s, t_end, wire, samples = conn.recv()
            except (EOFError, OSError):
                return False
            self._results[s] = (t_end, wire, samples)
        self.waits += waited
        return True

    def _apply(self, table: DerivativeTable, t_now_s: float) -> None:
        self._latest = table
        self.applied += 1
        self._write_estimates(table, t_now_s)
        for cb in self._callbacks:
            cb(table)

    def latest(self) -> DerivativeTable | None:
        """The table applied at the current sim time (None before the first)."""
        return self._latest

    def on_table(self, callback: Callable[[DerivativeTable], None]) -> None:
        """``callback(table)`` in the control thread whenever a table is applied."""
        self._callbacks.append(callback)

    def named_values(self, a1_rad: float, b1_rad: float) -> list[tuple[str, float]]:
        """(NAMED_VALUE_FLOAT name, value) for every derivative (NaN before an estimate) and
        the observer's a1, b1."""
        t = self._latest
        out = [(d.mavlink, float("nan") if t is None or d.name not in t else t[d.name].value)
               for d in DERIVATIVES]
        return out + [("a1", a1_rad), ("b1", b1_rad)]

    def close(self) -> None:
        if self._conn is not None:
            try:
                self._conn.send(None)
            except (OSError, ValueError):
                pass
            self._conn.close()
            self._conn = None
        if self._proc is not None:
            self._proc.join(timeout=2.0)
            if self._proc.is_alive():
                self._proc.terminate()
            self._proc = None
        for f in (self._est_f, self._smp_f):
            if f is not None:
                f.close()
        self._est_f = self._smp_f = None

    # ---------------------------------------------------------------- logs
    @staticmethod
    def _open_csv(path, header):
        if path is None:
            return None
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        f = open(p, "w", buffering=65536)  # noqa: SIM115 - long-lived log
        f.write(",".join(header) + "\n")
        return f

    @staticmethod
    def _estimates_header() -> list[str]:
        cols = ["t_applied_s", "t_s", "method", "window", "condition_speed_m_s"]
        for d in DERIVATIVES:
            cols += [d.name, f"{d.name}_ci95", f"{d.name}_status"]
        return cols

    def _write_estimates(self, table: DerivativeTable, t_now_s: float) -> None:
        f = self._est_f
        if f is None:
            return
        vals = [f"{t_now_s:.4f}", f"{table.t_s:.4f}", table.method, str(table.window),
                f"{self.condition_speed_m_s:.2f}"]
        for d in DERIVATIVES:
            e = table.get(d.name)
            vals += ["", "", ""] if e is None else [f"{e.value:.6g}", f"{e.ci95:.4g}", e.status]
        f.write(",".join(vals) + "\n")

    def _write_samples(self, samples) -> None:
        f = self._smp_f
        if f is None or not samples:
            return
        for r in samples:
            f.write(",".join(f"{v:.7g}" for v in r) + "\n")


def estimates_json(table: DerivativeTable, condition_speed_m_s: float, reference: dict | None) -> dict:
    """The Zenoh ``xcell/<sysid>/estimates`` payload (issue 10 item 4)."""
    ref = reference or {}
    ders = {}
    for name, e in table.items():
        r = ref.get(name)
        ders[name] = {"value": _jf(e.value), "ci95": _jf(e.ci95), "reference": _jf(r),
                      "n_neurons": int(e.n_neurons), "status": e.status}
    return {"t_s": table.t_s, "condition_speed_m_s": float(condition_speed_m_s), "window": table.window,
            "method": table.method, "derivatives": ders}


def _jf(v) -> float | None:
    return float(v) if v is not None and math.isfinite(v) else None


class EstimationHook:
    """What the autopilot process calls once per 400 Hz sample (after the flight core): the
    rotor-state observer (always: its a1, b1 are published) and, while ``XC_ID_ENABLE`` is 1
    and the vehicle flies, the live identification fed from the navigation solution, the
    observer's a1/b1 and the applied blade pitches. Publishing at ``publish_period_s`` of sim
    time: NAMED_VALUE_FLOAT through ``gcs.broadcast``, and the Zenoh payload through
    ``zenoh_publish(suffix, obj)`` when the process has one (``proc.zenoh_side.publish_json``;
    not wired when that module is absent)."""

    def __init__(self, flight_params, hil_ranges, log_dir: str | Path | None = None, system_id: int = 1,
                 worker: str = "process") -> None:
        from autopilot.observer import RotorStateObserver, design_schedule

        self.fp = flight_params
        self.hil_ranges = hil_ranges
        self.observer = RotorStateObserver(design_schedule("physical"))
        self.log_dir = None if log_dir is None else Path(log_dir)
        self.system_id = system_id
        self.worker = worker
        self.live: LiveIdentification | None = None
        self._live_key = None
        self._live_raw: tuple | None = None  # the XC_ID_* values of the last check (as given)
        self._delta_prev: list[float] | None = None
        self._row = np.zeros(N_IN)
        self.next_publish_t = 0.0
        self.publish_period_s = 0.2  # 5 Hz per derivative
        self._ref_cache: dict[float, dict] = {}
        self._callbacks: list[Callable[[DerivativeTable], None]] = []
        # the worker starts now, with the autopilot (its imports take ~1 s of CPU): a first
        # table due in flight must not wait for the worker's start-up
        self._ensure_live()

    def on_table(self, callback: Callable[[DerivativeTable], None]) -> None:
        """``callback(table)`` in the control thread at each applied table (kept when the
        XC_ID_* parameters rebuild the identification)."""
        self._callbacks.append(callback)
        if self.live is not None:
            self.live.on_table(callback)

    def latest(self) -> DerivativeTable | None:
        """The table in force now (None while off or before the first)."""
        return None if self.live is None else self.live.latest()

    def _ensure_live(self) -> LiveIdentification | None:
        fp = self.fp
        raw = (fp.id_enable, fp.id_method, fp.id_window)
        if raw == self._live_raw:  # called every step: the same values give the same key
            return self.live
        key = (int(raw[0]), int(raw[1]), int(raw[2]))
        self._live_raw = raw
        if key == self._live_key:
            return self.live
        if self.live is not None:
            self.live.close()
            self.live = None
        self._live_key = key
        if key[0] != 1:
            return None
        cfg = IdentifierConfig(method=METHOD_CODES.get(key[1], "mdm"), window=key[2])
        est = smp = None
        if self.log_dir is not None:
            est = self.log_dir / f"sys{self.system_id}_estimates.csv"
            smp = self.log_dir / f"sys{self.system_id}_idsamples.csv"
        self.live = LiveIdentification(cfg, worker=self.worker, estimates_path=est, samples_path=smp)
        for cb in self._callbacks:
            self.live.on_table(cb)
        return self.live

    def reference(self, speed_m_s: float) -> dict:
        from autopilot.identification.reference import reference_derivatives

        key = round(max(0.0, min(20.0, speed_m_s)) / 5.0) * 5.0
        if key not in self._ref_cache:
            self._ref_cache[key] = reference_derivatives("physical", key)
        return self._ref_cache[key]

    def step(self, t_s: float, dt_s: float, nav, flight, controls) -> None:
        """One sample: ``nav`` the NavFilter, ``flight`` the FlightCore, ``controls`` the HIL
        controls just sent (4 x -1..1 blade pitches, governor)."""
        delta = [lo + 0.5 * (c + 1.0) * (hi - lo) for c, (lo, hi) in zip(controls, self.hil_ranges)]
        prev = self._delta_prev if self._delta_prev is not None else delta
        self._delta_prev = delta
        flying = flight.armed and not flight.landed
        if not flying:
            self.observer.reset()
            return
        euler = flight.nav.euler_rad
        vb = getattr(flight, "vel_body_at", None)
        if vb is not None and vb[0] == t_s:  # the flight core rotated the same velocity this step
            u, v, w = vb[1]
        else:
            vn, ve, vd = nav.vel_ned_m_s
            sf, cf = math.sin(euler[0]), math.cos(euler[0])
            st, ct = math.sin(euler[1]), math.cos(euler[1])
            sp, cp = math.sin(euler[2]), math.cos(euler[2])
            u = ct * cp * vn + ct * sp * ve - st * vd
            v = (sf * st * cp - cf * sp) * vn + (sf * st * sp + cf * cp) * ve + sf * ct * vd
            w = (cf * st * cp + sf * sp) * vn + (cf * st * sp - sf * cp) * ve + cf * ct * vd
        g = nav.body_rate_rad_s
        fa, b = nav._last_accel, nav._bias  # the filter's newest specific force and its bias
        acc = (fa[0] - b[3], fa[1] - b[4], fa[2] - b[5])
        speed = max(0.0, u)
        est = self.observer.update(g, acc, prev, speed, dt_s, euler, (u, v, w))
        live = self._ensure_live()
        if live is None:
            return
        live.condition_speed_m_s = speed
        r = self._row
        r[0], r[1], r[2], r[3], r[4], r[5] = u, v, w, g[0], g[1], g[2]
        r[6], r[7], r[8], r[9] = euler[0], euler[1], est.a1_rad, est.b1_rad
        bp = est.blade_pitch_rad  # the applied pitches: commands through the servo model
        r[10], r[11], r[12], r[13], r[14] = bp[0], bp[1], bp[2], bp[3], controls[4]
        live.push(t_s, r)
        live.poll(t_s)

    def publish(self, t_s: float, gcs, zenoh_publish=None) -> None:
        """NAMED_VALUE_FLOAT (and Zenoh) at ``publish_period_s`` of sim time."""
        if t_s < self.next_publish_t:
            return
        self.next_publish_t = t_s + self.publish_period_s
        e = self.observer.est
        live = self.live
        items = (live.named_values(e.a1_rad, e.b1_rad) if live is not None
                 else [("a1", e.a1_rad), ("b1", e.b1_rad)])
        if gcs is not None and hasattr(gcs, "telemetry"):
            for m in gcs.telemetry.named_value_floats(items, t_s):
                gcs.broadcast(m)
        if zenoh_publish is not None and live is not None and live.latest() is not None:
            speed = live.condition_speed_m_s
            zenoh_publish("estimates", estimates_json(live.latest(), speed, self.reference(speed)))

    def close(self) -> None:
        if self.live is not None:
            self.live.close()
            self.live = None


def reidentify(samples: np.ndarray, cfg: IdentifierConfig, update_every: int = 5,
               ci_max_frac: float = 0.25) -> list[DerivativeTable]:
    """Run the identifier and the gate over logged 50 Hz samples (rows ``t, 15 inputs, 8
    outputs``, the ``*_idsamples.csv`` layout), updating every ``update_every`` samples as the
    worker does; returns the gated tables. After a flight: the same samples with a1/b1 (and
    their derivatives) replaced by the SITL's truth quantify the observer's bias."""
    ident = OnlineIdentifier(cfg)
    gate = Gate(ci_max_frac)
    out = []
    for k, row in enumerate(np.asarray(samples, dtype=float)):
        ident.add_sample(row[0], row[1:1 + N_IN], row[1 + N_IN:])
        if (k + 1) % update_every == 0:
            out.append(gate.apply(ident.update()))
    return out
