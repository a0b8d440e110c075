"""Residual fault monitor: raises a fault flag when the model residuals leave their healthy
band, clears it when they settle. Pure computation on sim time; no I/O.

Residuals (``update(t_s, residual)``): the rotor-state observer's innovations of the measured
rates and specific forces (p q r f_x f_y f_z: what the nominal-model Kalman predictor got
wrong at this step, autopilot/observer) -- a loss of effectiveness, a servo bias, a mass or
c.g. change, a weak engine or tail rotor all make the nominal model's one-step prediction
biased -- and, optionally appended, any other residual channels (e.g. the identification's
validation error when it is exposed).

Each channel gives two features: its low-passed value (first order, ``tau_s``: a bias) and the
low-passed square of its deviation from that (its power: a loss of effectiveness makes the
prediction error larger but not biased). Healthy band: the mean and standard deviation of each
feature over the first ``learn_s`` of monitored flight
(:meth:`FaultMonitor.start`, called in a steady hover), with a floor ``sigma_floor`` per
channel. Score: the largest |feature - mean| / sigma over the features; ``fault_channel`` is the
feature's index (0..n-1 a bias of channel i, n..2n-1 a power increase of channel i - n).

* fault: score above ``k_on`` for ``t_on_s``;
* cleared: the score (low-passed, ``tau_clear_s``) back below ``k_off`` for ``t_off_s`` (the
  fault went away), or the features *settled* (over the last ``t_settle_s`` the mean of each
  feature's second half differs from its first half's by less than ``settle_sigma`` x sigma)
  at a new level after a reconfiguration: then the new level becomes the healthy band (the
  fault is accommodated; a further change raises a new fault).

:meth:`update` returns an event string ("fault", "cleared", "accommodated") on a transition,
else None; ``state`` is one of "idle", "learning", "healthy", "fault".
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class MonitorConfig:
    tau_s: float = 0.5
    learn_s: float = 5.0
    k_on: float = 6.0
    t_on_s: float = 0.5
    k_off: float = 3.0
    t_off_s: float = 3.0
    tau_clear_s: float = 1.0  # the clearing test uses the score low-passed with this
    t_settle_s: float = 4.0
    settle_sigma: float = 2.0
    #: per-channel floor of sigma (rad/s for p q r, m/s^2 for the specific forces)
    sigma_floor: tuple[float, ...] = (0.01, 0.01, 0.01, 0.05, 0.05, 0.05)
    min_dt_s: float = 0.02  # updates closer than this are skipped (50 Hz is plenty)


class FaultMonitor:
    """See module docstring."""

    def __init__(self, cfg: MonitorConfig = MonitorConfig()) -> None:
        self.cfg = cfg
        self.state = "idle"
        self.score = 0.0
        self.score_smooth: float | None = None
        self.worst_channel = -1
        self.t_fault_s: float | None = None
        self.fault_channel = -1  # worst channel when the fault was raised
        self._f: np.ndarray | None = None
        self._t: float | None = None
        self._learn: list[np.ndarray] = []
        self._t_start = 0.0
        self._mu: np.ndarray | None = None
        self._sigma: np.ndarray | None = None
        self._since: float | None = None  # start of the current over/under-threshold run
        self._hist: deque = deque()

    def start(self, t_s: float) -> None:
        """Begin learning the healthy band now (steady flight)."""
        self.state = "learning"
        self._t_start = t_s
        self._learn = []
        self._since = None
        self._hist.clear()

    def stop(self) -> None:
        """On the ground: nothing monitored, the band is forgotten."""
        self.__init__(self.cfg)

    def _floor(self, n: int) -> np.ndarray:
        """Floors of the n/2 mean features, then of the n/2 power features (floor^2)."""
        m = n // 2
        fl = list(self.cfg.sigma_floor) + [self.cfg.sigma_floor[-1]] * max(0, m - len(self.cfg.sigma_floor))
        fl = np.array(fl[:m])
        return np.concatenate([fl, fl ** 2])

    def _rebase(self, samples: np.ndarray) -> None:
        self._mu = samples.mean(axis=0)
        self._sigma = np.maximum(samples.std(axis=0), self._floor(samples.shape[1]))

    def update(self, t_s: float, residual) -> str | None:
        cfg = self.cfg
        if self._t is not None and t_s - self._t < cfg.min_dt_s:
            return None
        r = np.asarray(residual, float)
        if not np.all(np.isfinite(r)):
            return None  # a bad sample is not evidence either way
        dt = 0.0 if self._t is None else t_s - self._t
        self._t = t_s
        if self._f is None or self._f.shape != r.shape:
            self._f = r.copy()
            self._g = np.zeros_like(r)
        else:
            k = min(1.0, dt / cfg.tau_s)
            self._f += k * (r - self._f)
            self._g += k * ((r - self._f) ** 2 - self._g)
        f = np.concatenate([self._f, self._g])
        if self.state == "idle":
            return None
        self._hist.append((t_s, f.copy()))
        while self._hist and self._hist[0][0] < t_s - cfg.t_settle_s:
            self._hist.popleft()
        if self.state == "learning":
            if t_s - self._t_start >= cfg.tau_s * 3:  # let the filter forget the transient
                self._learn.append(f.copy())
            if t_s - self._t_start >= cfg.learn_s and len(self._learn) >= 10:
                self._rebase(np.array(self._learn))
                self.state = "healthy"
            return None
        z = np.abs(f - self._mu) / self._sigma
        i = int(np.argmax(z))
        self.score, self.worst_channel = float(z[i]), i
        k = min(1.0, dt / cfg.tau_clear_s)
        prev = self.score if self.score_smooth is None else self.score_smooth
        self.score_smooth = prev + k * (self.score - prev)
        if self.state == "healthy":
            if self.score > cfg.k_on:
                self._since = t_s if self._since is None else self._since
                if t_s - self._since >= cfg.t_on_s:
                    self.state = "fault"
                    self.t_fault_s = t_s
                    self.fault_channel = i
                    self._since = None
                    return "fault"
            else:
                self._since = None
            return None
        # fault: cleared, or accommodated at a new level
        if self.score_smooth < cfg.k_off:
            self._since = t_s if self._since is None else self._since
            if t_s - self._since >= cfg.t_off_s:
                self.state = "healthy"
                self._since = None
                return "cleared"
        else:
            self._since = None
        if self._settled(t_s):
            self._rebase(np.array([h[1] for h in self._hist]))
            self.state = "healthy"
            self._since = None
            return "accommodated"
        return None

    def _settled(self, t_s: float) -> bool:
        cfg = self.cfg
        if not self._hist or t_s - self._hist[0][0] < cfg.t_settle_s * 0.95:
            return False
        if self.t_fault_s is not None and t_s - self.t_fault_s < cfg.t_settle_s:
            return False
        x = np.array([h[1] for h in self._hist])
        half = len(x) // 2
        drift = np.abs(x[half:].mean(axis=0) - x[:half].mean(axis=0))
        return bool(np.all(drift <= cfg.settle_sigma * self._sigma))

    def summary(self) -> dict:
        """JSON-ready state (the Zenoh ``reconfig`` payload's monitor part)."""
        return {"state": self.state, "score": round(self.score, 3) if math.isfinite(self.score) else None,
                "worst_channel": self.worst_channel, "fault_channel": self.fault_channel,
                "t_fault_s": self.t_fault_s}
