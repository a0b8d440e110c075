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

from .effectiveness import NAME_OF_AXIS, EffectivenessIV
from .excitation import AutoExcitation, ExcitationConfig, axes_for_channel
from .monitor import FaultMonitor, MonitorConfig
from .redesign import (
    CYCLIC_EFFECTIVENESS,
    DEFAULT_ACTUATORS,
    DEFAULT_CRITERIA,
    RedesignWorker,
    normalised_weights,
    redesign_job,
)

SEV_ERROR, SEV_WARNING, SEV_NOTICE, SEV_INFO = 3, 4, 5, 6
MODE_NAMES = {0: "fixed gains", 1: "LQR redesign", 2: "NN-RFC"}
AVAILABLE_MODES = (0, 1)
#: flight modes the automatic excitation may run in (a hover; never AUTO legs, RTL, LAND)
EXCITE_MODES = ("GUIDED", "LOITER", "POSHOLD", "BRAKE", "ALT_HOLD")
_EXCITE_OFF = ExcitationConfig(0)  # policy 1 outside mode 1 (one object: no per-step dataclass)


class Reconfigurator:
    """See module docstring. ``weights``: callable returning the LQR weights in force."""

    _excite_applied: ExcitationConfig | None = None  # the config last given to self.excite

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
        self._excite_hold_until = 0.0
        self._leg_until = 0.0  # the excitation's own manoeuvre hold (its threshold is higher)
        #: a steady-hover position error above this (m) is an unexplained residual: excite
        #: (healthy and lon 50 %-effective hovers stay below 0.6 m in the campaign)
        self.hover_error_m = 1.5
        self.hover_error_holdoff_s = 10.0
        self._hover_error_next_t = 0.0
        self._after_fault = False
        self._live = None
        self._flight = None
        self._next_publish_t = 0.0
        #: what happened, for tests and the campaign: (t_s, event, detail)
        self.events: list[tuple[float, str, str]] = []
        self.last_bump_rad = 0.0
        #: automatic excitation (XC_RFC_EXCITE; autopilot/reconfig/excitation.py)
        self.excite = AutoExcitation()
        self._excite_key: tuple | None = None
        self._excite_cfg = ExcitationConfig()
        #: a gated cyclic-effectiveness estimate this far from nominal (relative) is a fault
        #: (the identification as a residual: what the innovations do not show in hover)
        self.param_fault_rel = 0.3
        self.param_clear_rel = 0.15
        self._param_faults: set[str] = set()
        self._next_param_t = 0.0
        #: the instrumental-variable estimate of the excited axis' effectiveness
        #: (effectiveness.py); accepted when its 95 % half-width is below ``iv_ci_max``
        self._iv: EffectivenessIV | None = None
        self._iv_t = 0.0
        self.iv_ci_max = 0.15
        self.iv_ratio_range = (0.08, 1.5)
        #: accepted IV estimates: (t_s, name, ratio, ci95)
        self.effectiveness: list[tuple[float, str, float, float]] = []

    # ------------------------------------------------------------------ inputs
    def on_table(self, table, speed_m_s: float) -> None:
        """An identification table applied at flight speed ``speed_m_s``. With the automatic
        excitation on (``XC_RFC_EXCITE`` > 0) the tables are not used: the design model takes
        the cyclic effectiveness from the excitation's own estimate only (effectiveness.py).
        In closed-loop flight the tables' entries are biased (N_dr 0.19x nominal when healthy;
        after a lon loss of effectiveness, M_a1 0.45x, A_lon 0.85x where the truth is 1x, 0.2x),
        and a redesign on them was refused as unstable three times in the lon 80 % flight,
        holding off the redesign on the measured effectiveness."""
        if self._excite_cfg.policy > 0:
            return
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
            self.excite.stop(t_s, "reboot")
            flight.excitation = self.excite
        self._register(proc)
        if proc.schedule is not self._nominal_schedule:  # new weights: nominal gains redesigned
            self._nominal_schedule = proc.schedule
            self._flying_schedule = None
            self._designed_from = self._nominal_frozen
        self._mode_logic(t_s, proc)
        self._excitation_step(t_s, proc)
        self._monitor_step(t_s, proc)
        if t_s >= self._next_param_t:
            self._next_param_t = t_s + self.check_period_s
            self._param_check(t_s, proc)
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
        alpha = getattr(proc.flight.p, "rfc_rnorm", 1.0)
        alpha = float(alpha) if isinstance(alpha, int | float) and math.isfinite(alpha) else 0.0
        weights = normalised_weights(self.weights(), self.estimated.corrections(0.0), alpha)
        self._worker.submit(self._key, self.job, model, weights, self.speeds,
                            list(proc.flight.ctl.schedule), DEFAULT_CRITERIA, DEFAULT_ACTUATORS,
                            tuple(proc.schedule))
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
        if self.excite.active:
            self._excite_hold_until = t_s + self.manoeuvre_hold_s  # our own injection is no fault
        if t_s < self._manoeuvre_until or t_s < self._excite_hold_until:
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
            if self.mode == 1 or self.excite.cfg.policy == 2:
                self.excite.request(axes_for_channel(mon.fault_channel), f"fault {ch}")
        elif ev == "cleared":
            self._after_fault = False
            self._text(proc, t_s, SEV_INFO, "RFC: fault cleared (residuals back in band)", "cleared")
        else:
            self._after_fault = False
            self._text(proc, t_s, SEV_INFO, "RFC: fault accommodated (residuals settled)", "accommodated")
        self._publish(proc, t_s, ev)

    def _excitation_config(self, p) -> ExcitationConfig:
        vals = (getattr(p, "rfc_excite", 0.0), getattr(p, "rfc_exc_magnitude", 0.005),
                getattr(p, "rfc_exc_period_s", 20.0))
        if vals != self._excite_key:
            self._excite_key = vals
            ok = all(isinstance(v, int | float) and math.isfinite(v) for v in vals)
            cfg = ExcitationConfig(int(vals[0]), float(vals[1]), float(vals[2])) if ok else ExcitationConfig()
            self._excite_cfg = cfg if not cfg.problems() else ExcitationConfig()
        return self._excite_cfg

    def _excitation_step(self, t_s: float, proc) -> None:
        """Automatic excitation (excitation.py): policy 1 only in mode 1 (the redesign is what
        needs it), policy 2 in any mode (detection)."""
        fl = proc.flight
        cfg = self._excitation_config(fl.p)
        if cfg.policy == 1 and self.mode != 1:
            cfg = _EXCITE_OFF
        if cfg is not self._excite_applied:  # once per config object (configure() ignores an equal one)
            self._excite_applied = cfg
            self.excite.configure(cfg)
        if cfg.policy == 0 and not self.excite.active:
            return
        nav = fl.nav
        steady = (fl.armed and not fl.landed and fl.phase == "fly" and fl.mode in EXCITE_MODES
                  and not fl.sysid.active and nav is not None and t_s >= self._leg_until
                  and math.hypot(nav.vel_ned_m_s[0], nav.vel_ned_m_s[1])
                  < cfg.max_speed_m_s * (cfg.continue_factor if self.excite.active else 1.0))
        acc = getattr(fl, "_acc_ff", (0.0, 0.0, 0.0))
        if max(abs(acc[0]), abs(acc[1]), abs(acc[2])) > cfg.manoeuvre_acc_m_s2 \
                or getattr(fl, "_turning_to_track", False):
            self._leg_until = t_s + self.manoeuvre_hold_s
            steady = False  # a leg is starting: never excite on top of it
        if steady and not self.excite.busy and t_s >= self._hover_error_next_t:
            self._hover_error_trigger(t_s, fl, nav)
        n = len(self.excite.events)
        self.excite.update(t_s, steady, nav.euler_rad if nav is not None else (0.0, 0.0, 0.0))
        for t, what, axis, why in self.excite.events[n:]:
            if what == "start":
                self._text(proc, t, SEV_INFO, f"RFC: excite {axis} 3211 {cfg.magnitude_rad:.3f} rad ({why})"[:50],
                           "excite")
                self._iv_start(t_s)
            elif what == "abort":
                self._text(proc, t, SEV_NOTICE, f"RFC: excitation {axis} stopped: {why}"[:50], "excite_abort")
                self._iv = None
            else:
                self.events.append((t, "excite_done", axis))
                self._iv_finish(proc, t_s)
        if self._iv is not None and self.excite.active and nav is not None:
            self._iv_step(t_s, fl, nav)

    def _hover_error_trigger(self, t_s: float, fl, nav) -> None:
        """An unexplained residual: in a steady hover the position error to the hold point
        exceeds ``hover_error_m``. Both cyclic axes are excited, the one along the larger
        body-axis error first (a lat loss of effectiveness diverges in ~10 s: SITL, 80 %)."""
        tgt = getattr(fl, "target_ned", None)
        if tgt is None:
            return
        pos = nav.pos_ned_m
        dn, de = pos[0] - tgt[0], pos[1] - tgt[1]
        if math.hypot(dn, de) < self.hover_error_m:
            return
        psi = nav.euler_rad[2]
        fwd = dn * math.cos(psi) + de * math.sin(psi)
        right = -dn * math.sin(psi) + de * math.cos(psi)
        self._hover_error_next_t = t_s + self.hover_error_holdoff_s
        self.excite.request((1, 2) if abs(fwd) >= abs(right) else (2, 1), "hover error")

    def _iv_start(self, t_s: float) -> None:
        m = self.excite.manoeuvre
        if m is None or m.cfg.axis not in NAME_OF_AXIS:
            self._iv = None
            return
        nominal = self.estimated.nominal
        a, b = nominal.linear_at(0.0)
        x0, d0 = nominal.trim_at(0.0)
        self._iv = EffectivenessIV(m.cfg.axis, a, b, x0, d0, DEFAULT_ACTUATORS)
        self._iv_t = t_s

    def _iv_step(self, t_s: float, fl, nav) -> None:
        """Feed the estimator the measured state and the blade pitches sent this step."""
        dt = t_s - self._iv_t
        self._iv_t = t_s
        phi, theta, psi = nav.euler_rad
        vn, ve, vd = nav.vel_ned_m_s
        sf, cf, st, ct = math.sin(phi), math.cos(phi), math.sin(theta), math.cos(theta)
        sp, cp = math.sin(psi), math.cos(psi)
        u = ct * cp * vn + ct * sp * ve - st * vd
        v = (sf * st * cp - cf * sp) * vn + (sf * st * sp + cf * cp) * ve + sf * ct * vd
        w = (cf * st * cp + sf * sp) * vn + (cf * st * sp - sf * cp) * ve + cf * ct * vd
        p, q, r = nav.body_rate_rad_s
        delta = [lo + 0.5 * (c + 1.0) * (hi - lo) for c, (lo, hi) in zip(fl.controls[:4], fl.hil_ranges)]
        m = self.excite.manoeuvre
        inj = m.injection(fl.t) if m is not None else 0.0
        self._iv.step(dt, (u, v, w, phi, theta, psi, p, q, r), delta, inj)

    def _iv_finish(self, proc, t_s: float) -> None:
        """A completed excitation: its effectiveness estimate, if tight, is pinned into the
        estimated model (the identification's A_lon/B_lat/M_a1/L_b1 are biased by the
        observer after such a fault: effectiveness.py) and triggers the redesign."""
        iv, self._iv = self._iv, None
        res = iv.result() if iv is not None else None
        if res is None:
            return
        lo, hi = self.iv_ratio_range
        ok = res.ci95 < self.iv_ci_max and lo <= res.ratio <= hi
        self.events.append((t_s, "effectiveness", f"{res.name} {res.ratio:.3f} +-{res.ci95:.3f} "
                            f"{'accepted' if ok else 'rejected'}"))
        self._text(proc, t_s, SEV_INFO if ok else SEV_NOTICE,
                   f"RFC: {res.name} {res.ratio:.2f}x +-{res.ci95:.2f} {'ok' if ok else 'unused'}", "effectiveness")
        if not ok:
            return
        self.effectiveness.append((t_s, res.name, res.ratio, res.ci95))
        self._holdoff_until = min(self._holdoff_until, t_s)  # new evidence ends a rejection hold-off
        flap = "M_a1" if res.name == "A_lon" else "L_b1"
        self.estimated.pin({res.name: res.ratio, flap: 1.0})

    def _param_check(self, t_s: float, proc) -> None:
        """The identification as a residual: a gated cyclic-effectiveness estimate more than
        ``param_fault_rel`` from nominal is announced as a fault (once; cleared below
        ``param_clear_rel``). A loss of cyclic effectiveness does not show in the hover
        innovations; with excitation it shows here."""
        ratios = self.estimated.corrections(0.0)
        for name in CYCLIC_EFFECTIVENESS:
            k = ratios.get(name)
            if k is None or not math.isfinite(k):
                continue
            if name not in self._param_faults and abs(k - 1.0) > self.param_fault_rel:
                self._param_faults.add(name)
                self._after_fault = True
                self._text(proc, t_s, SEV_WARNING, f"RFC: fault detected ({name} {k:.2f}x nominal)", "fault")
                self._publish(proc, t_s, "fault")
            elif name in self._param_faults and abs(k - 1.0) < self.param_clear_rel:
                self._param_faults.discard(name)
                self._text(proc, t_s, SEV_INFO, f"RFC: {name} back to {k:.2f}x nominal", "cleared")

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
