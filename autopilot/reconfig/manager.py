"""The reconfiguration manager in the autopilot's control loop (``XC_RFC_MODE``).

Modes: 0 fixed gains (the nominal schedule; today's behaviour), 1 LQR redesign on the
estimated model, 2 NN-RFC (not available yet: asking for it is refused with a STATUSTEXT and
the current mode stays).

Every applied identification table (``live.on_table``) updates an
:class:`autopilot.control.estimated_model.EstimatedDesignModel` in any mode (so a switch to
mode 1 starts from the current estimates). In mode 1, every ``check_period_s`` of sim time the
estimated model is compared with the one the flying gains were designed from; when an entry
moved by more than ``XC_RFC_THRESH`` (relative; a fifth of it after a fault detection) -- a
redesign job (:func:`autopilot.reconfig.redesign.redesign_job`:
LQR + §5.5 checks relative to the flying gains) goes to the worker thread with a frozen copy
of the model (a spawned worker process by default: its CPU never holds the control loop's GIL).
Its result is applied at exactly ``apply_delay_s`` (5 s) of sim time after the submission (the
loop waits for it if it is late -- in lockstep that only slows the simulation; at real time a
job takes 0.5-3 s of CPU on a 2-core machine, so 5 s leaves room),
so a fixed-seed lockstep run swaps at the same step whatever the machine's speed. A rejected
redesign (CARE failure, non-finite model, a check failing) is announced by STATUSTEXT and the
flying controller stays.

Bumpless transfer: every swap (redesign, mode change) goes through
``Controller.redesign(bumpless=True)``: the integrators are re-initialised so that the command
for the current error state is unchanged. Bound: the command step at the swap is the returned
residual, 0 up to rounding (< 1e-9 rad) unless an integrator bound clips; the STATUSTEXT reports
it. After the swap the new gains act on the same error, so the transient is that of the new
closed loop from the current state (no step input).

Fault monitor (:class:`autopilot.reconfig.monitor.FaultMonitor`) on the rotor-state observer's
innovations (paused while the guidance commands more than ``manoeuvre_acc_m_s2`` or turns onto
a track, and ``manoeuvre_hold_s`` after: a manoeuvre is not a fault): learns its healthy band
in the first seconds of flight after take-off, announces "fault" / "cleared" / "accommodated"
(STATUSTEXT, Zenoh ``xcell/<sysid>/reconfig``); a fault restarts the estimate gate's
stability counts (re-identification from post-fault data) and lowers the redesign threshold
so the redesign follows the new estimates.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

from autopilot.control.design import DEFAULT_SPEEDS, DesignModel, GainPoint, LqrWeights
from autopilot.control.estimated_model import EstimatedDesignModel, FrozenDesignModel, GateConfig

from .monitor import FaultMonitor, MonitorConfig
from .redesign import RedesignWorker, redesign_job

SEV_ERROR, SEV_WARNING, SEV_NOTICE, SEV_INFO = 3, 4, 5, 6
MODE_NAMES = {0: "fixed gains", 1: "LQR redesign", 2: "NN-RFC"}
AVAILABLE_MODES = (0, 1)


class Reconfigurator:
    """See module docstring. ``weights``: callable returning the LQR weights in force."""

    def __init__(self, nominal: DesignModel, weights: Callable[[], LqrWeights],
                 speeds: Sequence[float] = DEFAULT_SPEEDS, gate: GateConfig | None = None,
                 monitor: MonitorConfig | None = None, threshold: float = 0.1,
                 check_period_s: float = 0.5,
                 apply_delay_s: float = 5.0, job=redesign_job, worker_kind: str = "process") -> None:
        self.speeds = tuple(speeds)
        self.weights = weights
        self.estimated = EstimatedDesignModel(nominal, self.speeds, gate or GateConfig())
        self._nominal_frozen = self.estimated.frozen()
        self.monitor = FaultMonitor(monitor or MonitorConfig())
        self.threshold = threshold
        self.check_period_s = check_period_s
        self.apply_delay_s = apply_delay_s
        self.job = job
        self.worker_kind = worker_kind
        self.mode = 0
        self._refused_mode: int | None = None
        self._worker: RedesignWorker | None = None
        self._pending: tuple[int, float, FrozenDesignModel, float] | None = None  # key, t_apply, model, change
        self._key = 0
        self._designed_from: FrozenDesignModel = self._nominal_frozen
        self._flying_schedule: tuple[GainPoint, ...] | None = None  # None: the nominal one
        self._nominal_schedule = None
        self._next_check_t = 0.0
        self._holdoff_until = 0.0
        #: after a rejection no new redesign for this long (s of sim time): no STATUSTEXT storm
        self.reject_holdoff_s = 10.0
        #: the monitor pauses while the commanded acceleration exceeds this (m/s^2)
        self.manoeuvre_acc_m_s2 = 1.0  # the legs accelerate at WPNAV_ACCEL (2.5 m/s^2)
        self.manoeuvre_hold_s = 2.0  # ... and for this long after
        self._manoeuvre_until = 0.0
        self._after_fault = False
        self._live = None
        self._flight = None
        self._next_publish_t = 0.0
        #: what happened, for tests and the campaign: (t_s, event, detail)
        self.events: list[tuple[float, str, str]] = []
        self.last_bump_rad = 0.0

    # ------------------------------------------------------------------ inputs
    def on_table(self, table, speed_m_s: float) -> None:
        """An identification table applied at flight speed ``speed_m_s``."""
        self.estimated.update(table, speed_m_s)

    def _register(self, proc) -> None:
        est = getattr(proc, "estimation", None)
        live = getattr(est, "live", None) if est is not None else None
        if live is not None and live is not self._live:
            self._live = live
            live.on_table(lambda table, lv=live: self.on_table(table, lv.condition_speed_m_s))

    # ------------------------------------------------------------------ the 400 Hz step
    def step(self, t_s: float, proc) -> None:
        """Called once per control step after the flight core (``proc``: the AutopilotProcess)."""
        flight = proc.flight
        if flight is not self._flight:  # (re)boot: a new flight core flies the nominal gains
            self._flight = flight
            self._flying_schedule = None
            self._designed_from = self._nominal_frozen
            self._pending = None
            self.mode = 0
            self.monitor.stop()
        self._register(proc)
        if proc.schedule is not self._nominal_schedule:  # new weights: nominal gains redesigned
            self._nominal_schedule = proc.schedule
            self._flying_schedule = None
            self._designed_from = self._nominal_frozen
        self._mode_logic(t_s, proc)
        self._monitor_step(t_s, proc)
        if self.mode == 1:
            self._redesign_logic(t_s, proc)
        elif self._pending is not None and t_s >= self._pending[1]:
            self._take_result()  # left mode 1 meanwhile: the result is dropped
        if t_s >= self._next_publish_t:
            self._next_publish_t = t_s + 1.0
            self._publish(proc, t_s, None)

    def _text(self, proc, t_s: float, sev: int, text: str, event: str) -> None:
        proc.flight._text(sev, text)
        self.events.append((t_s, event, text))

    def _mode_logic(self, t_s: float, proc) -> None:
        raw = getattr(proc.flight.p, "rfc_mode", 0.0)
        want = int(raw) if isinstance(raw, int | float) and math.isfinite(raw) else 0
        if want == self.mode:
            self._refused_mode = None
            return
        if want not in AVAILABLE_MODES:
            if self._refused_mode != want:
                self._refused_mode = want
                self._text(proc, t_s, SEV_WARNING, f"RFC: mode {want} ({MODE_NAMES.get(want, '?')}) not "
                           f"available, staying in mode {self.mode}", "mode_refused")
            return
        self.mode = want
        if want == 0 and self._flying_schedule is not None:
            self._swap(proc, t_s, list(proc.schedule), None, "fixed gains")
        self._text(proc, t_s, SEV_INFO, f"RFC: mode {want} ({MODE_NAMES[want]})", "mode")
        self._next_check_t = t_s

    def _swap(self, proc, t_s: float, schedule, flying: tuple | None, what: str) -> None:
        bump = proc.flight.ctl.redesign(schedule, bumpless=True)
        self.last_bump_rad = bump
        self._flying_schedule = flying
        # one STATUSTEXT (<= 50 characters): "RFC: redesign 25% swapped in, step 1e-17 rad"
        self._text(proc, t_s, SEV_INFO, f"RFC: {what} swapped in, step {bump:.0e} rad", "swap")

    def _redesign_logic(self, t_s: float, proc) -> None:
        if self._pending is not None:
            if t_s >= self._pending[1]:
                key, _, model, change = self._pending
                out = self._take_result()
                if out is None:
                    self._text(proc, t_s, SEV_ERROR, "RFC: redesign timed out, controller kept", "rejected")
                elif out.schedule is None:
                    self._text(proc, t_s, SEV_WARNING, f"RFC: redesign rejected: {out.reason}"[:50], "rejected")
                    self.events.append((t_s, "reject_reason", out.reason))
                    self._holdoff_until = t_s + self.reject_holdoff_s
                else:
                    self._swap(proc, t_s, list(out.schedule), out.schedule,
                               f"redesign {100 * change:.0f}%")
                self._designed_from = model
            return
        if t_s < self._next_check_t or t_s < self._holdoff_until:
            return
        self._next_check_t = t_s + self.check_period_s
        change = self.estimated.max_relative_change(self._designed_from)
        thr = getattr(proc.flight.p, "rfc_threshold", self.threshold)
        thr = thr if isinstance(thr, int | float) and math.isfinite(thr) and thr > 0 else self.threshold
        limit = thr / 5.0 if self._after_fault else thr
        if change <= limit:
            return
        model = self.estimated.frozen()
        if self._worker is None:
            self._worker = RedesignWorker(self.worker_kind)
        self._key += 1
        self._worker.submit(self._key, self.job, model, self.weights(), self.speeds,
                            list(proc.flight.ctl.schedule))
        self._pending = (self._key, t_s + self.apply_delay_s, model, change)
        self.events.append((t_s, "submit", f"{100 * change:.1f}%"))

    def _take_result(self):
        key = self._pending[0]
        self._pending = None
        return self._worker.result(key, 120.0) if self._worker is not None else None

    def _monitor_step(self, t_s: float, proc) -> None:
        fl = proc.flight
        mon = self.monitor
        flying = fl.armed and not fl.landed
        if not flying:
            if mon.state != "idle":
                mon.stop()
            return
        est = getattr(proc, "estimation", None)
        obs = getattr(est, "observer", None) if est is not None else None
        if obs is None:
            return
        if mon.state == "idle" and fl.phase == "fly":
            mon.start(t_s)
        acc = getattr(fl, "_acc_ff", (0.0, 0.0, 0.0))
        if max(abs(acc[0]), abs(acc[1]), abs(acc[2])) > self.manoeuvre_acc_m_s2 \
                or getattr(fl, "_turning_to_track", False):
            self._manoeuvre_until = t_s + self.manoeuvre_hold_s
        if t_s < self._manoeuvre_until:
            return  # a manoeuvre (and the vehicle's lag behind it): not evidence of a fault
        ev = mon.update(t_s, obs.est.innovation[:6])
        if ev is None:
            return
        names = ("p", "q", "r", "f_x", "f_y", "f_z")
        names = names + tuple(f"{n} power" for n in names)
        ch = names[mon.fault_channel] if 0 <= mon.fault_channel < len(names) else "?"
        if ev == "fault":
            self._after_fault = True
            self._holdoff_until = t_s
            self.estimated.restart_stability()
            self._text(proc, t_s, SEV_WARNING, f"RFC: fault detected ({ch} residual {mon.score:.0f} sigma)", "fault")
        elif ev == "cleared":
            self._after_fault = False
            self._text(proc, t_s, SEV_INFO, "RFC: fault cleared (residuals back in band)", "cleared")
        else:
            self._after_fault = False
            self._text(proc, t_s, SEV_INFO, "RFC: fault accommodated (residuals settled)", "accommodated")
        self._publish(proc, t_s, ev)

    def _publish(self, proc, t_s: float, event: str | None) -> None:
        z = getattr(proc, "zenoh", None)
        pub = getattr(z, "publish_json", None) if z is not None else None
        if pub is None:
            return
        pub("reconfig", {"t_s": t_s, "mode": self.mode, "event": event, "monitor": self.monitor.summary(),
                         "redesigned": self._flying_schedule is not None,
                         "corrections": {k: round(v, 4) for k, v in self.estimated.corrections(0.0).items()}})

    def close(self) -> None:
        if self._worker is not None:
            self._worker.close()
