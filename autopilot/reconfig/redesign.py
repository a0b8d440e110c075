"""One LQR redesign on an estimated model, checked before it may be swapped in; and the worker
thread that runs it off the 400 Hz path. The job is a pure function of frozen inputs, so the
same estimates give the same gains whatever the machine's speed."""

from __future__ import annotations

import math
import queue
import threading
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from autopilot.control.design import DesignModel, GainPoint, LqrWeights, design
from autopilot.control.margins import ActuatorModel, CheckResult, Criteria, check_design

DEFAULT_CRITERIA = Criteria()
DEFAULT_ACTUATORS = ActuatorModel()


@dataclass(frozen=True)
class RedesignOutcome:
    """``schedule`` None: rejected, ``reason`` says why (one line, STATUSTEXT-sized)."""

    schedule: tuple[GainPoint, ...] | None
    reason: str
    check: CheckResult | None = None


#: the estimated control-effectiveness entries of the two cyclic inputs (B[a1, lon], B[b1, lat])
CYCLIC_EFFECTIVENESS = ("A_lon", "B_lat")


def normalised_weights(weights: LqrWeights, ratios: dict[str, float], alpha: float = 1.0,
                       bounds: tuple[float, float] = (0.1, 1.0)) -> LqrWeights:
    """The LQR weights with the cyclic input weights scaled for a loss of effectiveness:
    ``R_j' = R_j k_j^(2 alpha)`` with ``k_j`` the estimated / nominal effectiveness of input j
    (``ratios``: :meth:`EstimatedDesignModel.corrections`; A_lon for lon, B_lat for lat),
    clipped to ``bounds`` (an *increase* of effectiveness is left to the plain redesign).

    Why: the LQR penalises the servo command, so on a plant whose input column is k B the
    re-solved gains rise only partly (hover lon, k = 0.2: the gain on pitch x1.6 where x5 would
    restore the loop, crossover 3.3 -> 1.9 rad/s). With ``R k^2`` the cost is on the produced
    flapping (k delta) as before, and the design on (A, k B) is exactly the nominal one with
    K / k: the nominal closed loop and margins, for 1/k the servo travel. ``alpha`` 0: the
    plain redesign."""
    if not (math.isfinite(alpha) and alpha > 0.0):
        return weights
    r = list(weights.r_input)
    for j, name in enumerate(CYCLIC_EFFECTIVENESS):
        k = ratios.get(name)
        if k is None or not math.isfinite(k) or k <= 0.0:
            continue
        k = min(max(k, bounds[0]), bounds[1])
        r[j] *= k ** (2.0 * min(alpha, 1.0))
    return replace(weights, r_input=tuple(r))


def _finite_model(model: DesignModel, speeds: Sequence[float]) -> str | None:
    for v in speeds:
        a, b = model.linear_at(v)
        if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
            return f"estimated model not finite at {v:g} m/s"
    return None


def redesign_job(model: DesignModel, weights: LqrWeights, speeds: Sequence[float],
                 current: Sequence[GainPoint], criteria: Criteria = DEFAULT_CRITERIA,
                 actuators: ActuatorModel = DEFAULT_ACTUATORS,
                 healthy: Sequence[GainPoint] | None = None) -> RedesignOutcome:
    """Integral-augmented LQR on ``model`` at ``speeds``, then the §5.5 checks on ``model``
    relative to ``current`` (the gains flying now, checked on the same model): a candidate must
    be closed-loop stable and no worse than the current controller where that one misses §5.5,
    or (``healthy``: the nominal schedule, checked on its own model) no worse than the healthy
    vehicle's loop. Never raises: a CARE failure, a non-finite model or a failed check is a
    rejection."""
    why = _finite_model(model, speeds)
    if why is not None:
        return RedesignOutcome(None, why)
    try:
        sched = design(model, speeds=speeds, weights=weights)
    except (ValueError, np.linalg.LinAlgError, ArithmeticError) as exc:
        return RedesignOutcome(None, f"LQR failed: {str(exc)[:60]}")
    baseline = check_design(current, model, criteria, actuators)
    ref = check_design(healthy, None, criteria, actuators) if healthy else None
    res = check_design(sched, model, criteria, actuators, baseline=baseline, healthy=ref)
    if not res.ok:
        return RedesignOutcome(None, f"check failed: {res.reasons[0]}", res)
    return RedesignOutcome(tuple(sched), "ok", res)


def _guarded(fn, *args):
    try:
        return fn(*args)
    except Exception as exc:  # noqa: BLE001 -- a job must never kill the worker
        return RedesignOutcome(None, f"redesign crashed: {type(exc).__name__}: {str(exc)[:50]}")


class RedesignWorker:
    """Runs submitted jobs in order, off the control thread. ``submit(key, fn, *args)``;
    ``result(key, timeout_s)`` blocks until that job is done (None on timeout).

    ``kind`` "process" (default): one spawned worker process (its CPU never holds the control
    loop's GIL: scripts/bench_rfc_redesign.py measured a thread worker pushing the 400 Hz
    loop's p99 lateness from 10 to 79 ms on a loaded 2-core machine); ``fn`` and its arguments
    must pickle (module-level functions, frozen models). "thread": a daemon thread (tests, or
    jobs that do not pickle)."""

    def __init__(self, kind: str = "process") -> None:
        if kind not in ("process", "thread"):
            raise ValueError("kind must be 'process' or 'thread'")
        self.kind = kind
        self._done: dict = {}
        self._cv = threading.Condition()
        self._futures: dict = {}
        self._pool = None
        if kind == "process":
            import multiprocessing as mp
            from concurrent.futures import ProcessPoolExecutor

            self._pool = ProcessPoolExecutor(max_workers=1, mp_context=mp.get_context("spawn"))
            return
        self._q: queue.Queue = queue.Queue()
        self._thread = threading.Thread(target=self._run, name="xcell-rfc-redesign", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while True:
            item = self._q.get()
            if item is None:
                return
            key, fn, args = item
            out = _guarded(fn, *args)
            with self._cv:
                self._done[key] = out
                self._cv.notify_all()

    def submit(self, key, fn, *args) -> None:
        if self._pool is not None:
            try:
                self._futures[key] = self._pool.submit(_guarded, fn, *args)
            except Exception as exc:  # noqa: BLE001 -- a dead pool or an unpicklable job
                self._futures[key] = RedesignOutcome(None, f"redesign not started: {type(exc).__name__}")
            return
        self._q.put((key, fn, args))

    def result(self, key, timeout_s: float = 60.0):
        if self._pool is not None:
            fut = self._futures.pop(key, None)
            if fut is None or isinstance(fut, RedesignOutcome):
                return fut
            try:
                return fut.result(timeout_s)
            except TimeoutError:
                return None
            except Exception as exc:  # noqa: BLE001 -- the worker died or the result did not pickle
                return RedesignOutcome(None, f"redesign failed: {type(exc).__name__}")
        with self._cv:
            if not self._cv.wait_for(lambda: key in self._done, timeout_s):
                return None
            return self._done.pop(key)

    def ready(self, key) -> bool:
        if self._pool is not None:
            fut = self._futures.get(key)
            return fut is not None and (isinstance(fut, RedesignOutcome) or fut.done())
        with self._cv:
            return key in self._done

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)
            return
        self._q.put(None)
