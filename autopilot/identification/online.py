"""The online identifier: moving window, one RBF network per output, the learn / validate /
hold life-cycle and input elimination of spec §2.6, DM / MDM (§3) or the RLS baseline.

Call :meth:`OnlineIdentifier.add_sample` with each 50 Hz sample (time, the 15 inputs, the 8
outputs of :mod:`.signals`) and then :meth:`OnlineIdentifier.update`, which returns the
:class:`DerivativeTable`. Pure computation: no clocks, no I/O; the same samples give the
same table bit for bit.

Status of an :class:`Estimate`
------------------------------
``learning``   no estimate yet (window shorter than ``min_samples``, or nothing learnt yet);
``valid``      from the network that fits the current window (trained at this step or passed
               validation), regressor excited, finite;
``hold``       the current network gave no finite value for it: the last value is kept;
``unexcited``  its regressor was eliminated as non-informative in the current window (not
               persistently excited): the last value is kept;
``invalid``    the window holds non-finite or out-of-range (saturated sensor) samples of its
               inputs or output: nothing is learnt until they leave the window; the last value
               is kept. Bad samples never enter a network, so they cannot poison the table.

``value`` is NaN until a first estimate exists. ``ci95`` is the half-width of the 95 %
interval (§3.4); consumers gate on ``status == "valid"`` and ``ci95 / |value|``.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field, replace

import numpy as np

from .delta import DeltaResult, dm, mdm
from .rbf import SQRT_LN2, RBFNetwork, squared_distances, train_rbf
from .rls import ForgettingLS
from .signals import (
    DERIVATIVES,
    INPUT_INDEX,
    INPUT_LIMITS,
    INPUT_NAMES,
    INPUT_STD_FLOORS,
    OUTPUT_INDEX,
    OUTPUT_LIMITS,
    OUTPUT_NAMES,
    DerivativeSpec,
)

METHODS = ("dm", "mdm", "rls")
WINDOWS = (50, 100, 150)
STATUSES = ("learning", "valid", "hold", "unexcited", "invalid")


@dataclass(frozen=True)
class IdentifierConfig:
    """Settings of the identifier. The defaults are the thesis' values (spec §2.3-§2.6, §3)
    except three, chosen on the offline experiment (docs/identification-results.md) and
    documented in the closing note: inputs normalised to a small common std (normalize=0.01:
    the raw inputs differ by five orders of magnitude, u against a1, which is the "matrix
    ill-conditioning caused by input vector scaling" the thesis blames), a goal relative to
    the target's variance as well as the absolute one (goal_rel=1e-3), and at most 40 neurons
    (max_neurons; bounds the cost per update). :meth:`thesis` gives the literal settings.

    method: "dm", "mdm" or "rls"; window: moving-window length L in 50 Hz samples (the thesis
    uses 50, 100, 150; any 10..1000 is accepted); outputs: the output channels to identify.
    goal / goal_r_dot: training-MSE goal of the networks (r_dot has its own); spread: RBF
    spread (0.8326 -> b = 1); max_neurons: cap on centres (None = window size, newrb's).
    retrain_mse: absolute validation threshold (the thesis' 1e-5); None: retrain when the
    window MSE exceeds both ``retrain_factor`` x goal and ``retrain_growth`` x the network's
    own training MSE (a network that fits the new window about as well as its training window
    is kept: in noise that is what stops a retrain at every step).
    elim_std / elim_mean: input elimination on the differenced window (std < and |mean| <);
    mdm_mask: |Delta x_i| below which MDM drops a sample; dm_h_frac: DM step as a fraction of
    the input's window std; subtract_f0: MDM subtracts the zero-input response.
    forgetting: RLS forgetting factor (None: 1 - 1/window, memory ~ the window).
    min_samples: samples in the window before anything is learnt (the window grows to L).
    normalize: None (the thesis: raw inputs) or a target std: at each training every input is
    scaled to that std over the window (kept small, e.g. 0.05, so the network stays in the
    quasi-linear range of its Gaussians the delta methods rely on); derivatives are returned
    per physical unit.
    max_retrains: at most this many networks are (re)trained per update (the longest-waiting
    first; the others hold their estimates until their turn, status "hold"); None: no limit.
    """

    method: str = "mdm"
    window: int = 150
    outputs: tuple[str, ...] = OUTPUT_NAMES
    goal: float = 1e-7
    goal_r_dot: float = 1e-5
    goal_rel: float | None = 1e-3
    spread: float = SQRT_LN2
    max_neurons: int | None = 40
    retrain_mse: float | None = None
    retrain_factor: float = 10.0
    retrain_growth: float = 2.0
    elim_std: float = 1e-6
    elim_mean: float = 1e-7
    mdm_mask: float = 1e-5
    dm_h_frac: float = 0.01
    subtract_f0: bool = False
    forgetting: float | None = None
    min_samples: int = 10
    normalize: float | None = 0.01
    max_retrains: int | None = 3

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ValueError(f"method must be one of {METHODS}, not {self.method!r}")
        if not isinstance(self.window, int) or not 10 <= self.window <= 1000:
            raise ValueError(f"window must be an integer 10..1000, not {self.window!r}")
        bad = [o for o in self.outputs if o not in OUTPUT_INDEX]
        if bad or not self.outputs:
            raise ValueError(f"unknown outputs {bad}; choose from {OUTPUT_NAMES}")
        for name in ("goal", "goal_r_dot", "spread", "retrain_factor", "retrain_growth", "mdm_mask", "dm_h_frac"):
            v = getattr(self, name)
            if not (isinstance(v, int | float) and math.isfinite(v) and v > 0.0):
                raise ValueError(f"{name} must be a positive finite number, not {v!r}")
        if self.retrain_mse is not None and not self.retrain_mse > 0.0:
            raise ValueError("retrain_mse must be > 0 or None")
        if self.max_retrains is not None and self.max_retrains < 1:
            raise ValueError("max_retrains must be >= 1 or None")
        if self.max_neurons is not None and self.max_neurons < 1:
            raise ValueError("max_neurons must be >= 1 or None")
        if self.goal_rel is not None and not self.goal_rel > 0.0:
            raise ValueError("goal_rel must be > 0 or None")
        if self.normalize is not None and not self.normalize > 0.0:
            raise ValueError("normalize must be > 0 or None")
        if self.forgetting is not None and not 0.0 < self.forgetting < 1.0:
            raise ValueError("forgetting must be in (0, 1) or None")
        if not 3 <= self.min_samples <= self.window:
            raise ValueError("min_samples must be in 3..window")

    @classmethod
    def thesis(cls, **changes) -> IdentifierConfig:
        """The thesis' literal settings (spec §2.3-§2.6): raw inputs, absolute goals only,
        networks up to the window size, the absolute 1e-5 validation threshold."""
        kw = dict(goal_rel=None, max_neurons=None, normalize=None, retrain_mse=1e-5, max_retrains=None)
        kw.update(changes)
        return cls(**kw)

    def but(self, **changes) -> IdentifierConfig:
        return replace(self, **changes)

    def goal_for(self, output: str) -> float:
        return self.goal_r_dot if output == "r_dot" else self.goal


@dataclass(frozen=True)
class Estimate:
    """One derivative at one step. value in the units of its DerivativeSpec; ci95: 95 %
    half-width; n_neurons: size of the network it came from (0 for RLS); n_used: samples in
    its statistic; status: see the module docstring."""

    value: float
    ci95: float
    n_neurons: int
    status: str
    n_used: int = 0

    def to_json_dict(self) -> dict:
        return {"value": _json_float(self.value), "ci95": _json_float(self.ci95),
                "n_neurons": self.n_neurons, "status": self.status, "n_used": self.n_used}


LEARNING = Estimate(float("nan"), float("nan"), 0, "learning")


def _json_float(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


class DerivativeTable(Mapping):
    """The derivatives at one step, keyed by the spec's names (``X_u`` ... ``B_lat``).

    ``t_s``: time stamp of the newest sample (s); ``method``/``window`` of the identifier;
    ``networks``: per output, the number of neurons of its current network."""

    def __init__(self, t_s: float, estimates: dict[str, Estimate], method: str, window: int,
                 networks: dict[str, int] | None = None) -> None:
        self.t_s = float(t_s)
        self._est = dict(estimates)
        self.method = method
        self.window = window
        self.networks = dict(networks or {})

    def __getitem__(self, key: str) -> Estimate:
        return self._est[key]

    def __iter__(self) -> Iterator[str]:
        return iter(self._est)

    def __len__(self) -> int:
        return len(self._est)

    def values_array(self) -> np.ndarray:
        """The values in table order (NaN where none)."""
        return np.array([e.value for e in self._est.values()])

    def to_json_dict(self) -> dict:
        return {"t_s": self.t_s, "method": self.method, "window": self.window,
                "derivatives": {k: e.to_json_dict() for k, e in self._est.items()}}


@dataclass
class _Channel:
    """Life-cycle state of one output's network."""

    output: str
    net: RBFNetwork | None = None
    active: tuple[int, ...] = ()
    results: dict[int, DeltaResult] = field(default_factory=dict)
    scale: np.ndarray | None = None
    retrains: int = 0
    last_trained: int = -1


class OnlineIdentifier:
    """Moving-window online identification (see module docstring)."""

    def __init__(self, cfg: IdentifierConfig | None = None,
                 derivatives: tuple[DerivativeSpec, ...] = DERIVATIVES) -> None:
        self.cfg = cfg or IdentifierConfig()
        cfg = self.cfg
        self.derivatives = tuple(d for d in derivatives if d.output in cfg.outputs)
        self._out_idx = np.array([OUTPUT_INDEX[o] for o in cfg.outputs])
        self._in_lim = np.array(INPUT_LIMITS)
        self._out_lim = np.array(OUTPUT_LIMITS)
        self._std_floor = np.array(INPUT_STD_FLOORS)
        L = cfg.window
        self._u = np.zeros((L, len(INPUT_NAMES)))
        self._y = np.zeros((L, len(OUTPUT_NAMES)))
        self._bad_u = np.zeros(L, dtype=bool)
        self._bad_y = np.zeros((L, len(OUTPUT_NAMES)), dtype=bool)
        self._n = 0
        self._head = 0
        self._t = float("nan")
        self._channels = {o: _Channel(o) for o in cfg.outputs}
        self._last: dict[str, Estimate] = {d.name: LEARNING for d in self.derivatives}
        self._rls = None
        if cfg.method == "rls":
            lam = cfg.forgetting if cfg.forgetting is not None else 1.0 - 1.0 / L
            self._rls = ForgettingLS(len(INPUT_NAMES), len(OUTPUT_NAMES), lam)
        #: retrains at the last update (diagnostic, benchmark)
        self.last_retrains = 0
        self._step = 0

    # -- data in ----------------------------------------------------------------------------

    def add_sample(self, t_s: float, u: np.ndarray, y: np.ndarray) -> None:
        """Append one 50 Hz sample: ``u`` the 15 inputs, ``y`` the 8 outputs (units of
        :mod:`.signals`). Non-finite or out-of-range values are accepted and flagged."""
        u = np.asarray(u, dtype=float).reshape(-1)
        y = np.asarray(y, dtype=float).reshape(-1)
        if u.size != len(INPUT_NAMES) or y.size != len(OUTPUT_NAMES):
            raise ValueError(f"need {len(INPUT_NAMES)} inputs and {len(OUTPUT_NAMES)} outputs, "
                             f"got {u.size} and {y.size}")
        bad_u = bool(~np.all(np.isfinite(u) & (np.abs(u) <= self._in_lim)))
        bad_y = ~(np.isfinite(y) & (np.abs(y) <= self._out_lim))
        h = self._head
        self._u[h] = u
        self._y[h] = y
        self._bad_u[h] = bad_u
        self._bad_y[h] = bad_y
        self._head = (h + 1) % self.cfg.window
        self._n = min(self._n + 1, self.cfg.window)
        self._t = float(t_s)
        if self._rls is not None and not bad_u and not bad_y.any():
            self._rls.add(u, y)

    def reset(self) -> None:
        """Forget the window, the networks and the estimates."""
        self.__init__(self.cfg, self.derivatives)

    def _window(self) -> tuple[np.ndarray, ...]:
        n, L, h = self._n, self.cfg.window, self._head
        if n < L:
            sl = slice(0, n)
            return self._u[sl], self._y[sl], self._bad_u[sl], self._bad_y[sl]
        order = np.r_[h:L, 0:h]
        return self._u[order], self._y[order], self._bad_u[order], self._bad_y[order]

    # -- one step -----------------------------------------------------------------------------

    def update(self) -> DerivativeTable:
        """Run the life-cycle on the current window and return the table."""
        cfg = self.cfg
        self.last_retrains = 0
        if self._n < cfg.min_samples:
            return self._table()
        X, Y, bad_u, bad_y = self._window()
        bad_in = bool(bad_u.any())
        if bad_in:
            active = np.zeros(0, dtype=int)
        else:
            dX = np.diff(X, axis=0)
            elim = (dX.std(axis=0) < cfg.elim_std) & (np.abs(dX.mean(axis=0)) < cfg.elim_mean)
            active = np.flatnonzero(~elim)
        if cfg.method == "rls":
            self._update_rls(active, bad_in, bad_y)
        else:
            self._update_networks(X, Y, active, bad_in, bad_y)
        return self._table()

    def _update_networks(self, X, Y, active, bad_in, bad_y) -> None:
        cfg = self.cfg
        if cfg.method == "mdm":
            xt = np.diff(X[:, active], axis=0)
            yt = np.diff(Y, axis=0)
        else:
            xt = X[:, active]
            yt = Y
        act = tuple(int(i) for i in active)
        d2 = None
        self._step += 1
        need = []
        for out, ch in self._channels.items():
            j = OUTPUT_INDEX[out]
            if bad_in or bad_y[:, j].any():
                self._mark(out, "invalid", ch)
                continue
            if not act:
                ch.net, ch.active, ch.results = None, (), {}
                self._mark(out, "unexcited", ch)
                continue
            d = yt[:, j]
            retrain = ch.net is None or ch.active != act
            if not retrain:
                xs = xt if ch.scale is None else xt * ch.scale
                mse = float(np.mean((d - ch.net.predict(xs)) ** 2))
                if cfg.retrain_mse is not None:
                    thr = cfg.retrain_mse
                else:
                    thr = max(cfg.retrain_factor * self._goal(out, d), cfg.retrain_growth * ch.net.train_mse)
                retrain = not mse <= thr
            if retrain:
                need.append((ch.last_trained, out, ch, d))
            else:
                self._publish(out, ch, set(act))
        # the CPU budget: at most max_retrains networks per update, longest-waiting first; the
        # others keep their (stale) network and hold their estimates until their turn
        need.sort(key=lambda e: e[0])
        budget = len(need) if cfg.max_retrains is None else cfg.max_retrains
        for n_done, (_, out, ch, d) in enumerate(need):
            if n_done >= budget:
                if ch.net is not None and ch.active == act:
                    self._publish(out, ch, set(act), stale=True)
                else:
                    self._mark(out, "hold", ch)
                continue
            if d2 is None:
                if cfg.normalize is not None:
                    scale = cfg.normalize / np.maximum(xt.std(axis=0), self._std_floor[active])
                    xs_all = xt * scale
                else:
                    scale, xs_all = None, xt
                d2 = squared_distances(xs_all, xs_all)
            net = train_rbf(xs_all, d, self._goal(out, d), cfg.spread, cfg.max_neurons, d2)
            if cfg.method == "mdm":
                res = mdm(net, xt, cfg.mdm_mask, cfg.subtract_f0, scale)
            else:
                res = dm(net, xt, cfg.dm_h_frac, scale=scale)
            ch.net, ch.active, ch.scale = net, act, scale
            ch.results = {i: r for i, r in zip(act, res)}
            ch.retrains += 1
            ch.last_trained = self._step
            self.last_retrains += 1
            self._publish(out, ch, set(act))

    def _goal(self, out: str, d: np.ndarray) -> float:
        g = self.cfg.goal_for(out)
        if self.cfg.goal_rel is not None:
            g = min(g, self.cfg.goal_rel * float(np.var(d)))
        return max(g, 1e-30)

    def _update_rls(self, active, bad_in, bad_y) -> None:
        theta, ci, _ = self._rls.solve(active)
        act = [int(i) for i in active]
        pos = {i: k for k, i in enumerate(act)}
        for out, ch in self._channels.items():
            j = OUTPUT_INDEX[out]
            if bad_in or bad_y[:, j].any():
                self._mark(out, "invalid", ch)
                continue
            ch.active = tuple(act)
            ch.results = {i: DeltaResult(float(theta[pos[i], j]), float(ci[pos[i], j]), self._n, 0) for i in act}
            self._publish(out, ch, set(act))

    def _publish(self, out: str, ch: _Channel, active: set[int], stale: bool = False) -> None:
        nn = ch.net.n_neurons if ch.net is not None else 0
        for d in self.derivatives:
            if d.output != out:
                continue
            i = INPUT_INDEX[d.regressor]
            last = self._last[d.name]
            if i not in active:
                self._last[d.name] = replace(last, status="unexcited", n_neurons=nn) \
                    if last.status != "learning" else last
                continue
            r = ch.results.get(i)
            if r is not None and math.isfinite(r.value):
                self._last[d.name] = Estimate(r.value, r.ci95, nn, "hold" if stale else "valid", r.n_used)
            elif last.status != "learning":
                self._last[d.name] = replace(last, status="hold", n_neurons=nn)

    def _mark(self, out: str, status: str, ch: _Channel) -> None:
        nn = ch.net.n_neurons if ch.net is not None else 0
        for d in self.derivatives:
            if d.output == out:
                last = self._last[d.name]
                if status == "invalid" or last.status != "learning":
                    self._last[d.name] = replace(last, status=status, n_neurons=nn)

    def _table(self) -> DerivativeTable:
        nets = {o: (c.net.n_neurons if c.net is not None else 0) for o, c in self._channels.items()}
        return DerivativeTable(self._t, self._last, self.cfg.method, self.cfg.window, nets)

    def retrain_counts(self) -> dict[str, int]:
        """Networks trained so far, per output."""
        return {o: c.retrains for o, c in self._channels.items()}
