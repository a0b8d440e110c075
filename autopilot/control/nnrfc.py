"""NN-RFC attitude loop (for XC_RFC_MODE 2): dynamic inversion of the reduced quasi-steady-flap
model (spec §5.6 Option A) with an RBF network trained by OLS on the inversion's residual as
the adaptive element, and pseudo-control hedging at the actuator limits.

STATUS: a tested core, NOT wired into the autopilot (XC_RFC_MODE 2 is refused). On the linear
hover model (tests/test_rfc_nnrfc.py) the inversion with the velocity outer loop is stable and
tracks, also with 50 % and 70 % cyclic loss of effectiveness, and the adaptive element learns
no bias on the healthy plant (same tracking as without it); but under a loss of effectiveness
its closed-loop estimate of the control derivative is biased (it found -15..-65 % for a -50 %
loss, the regressors rate and command being correlated by the feedback) and its offset term is
noisy, so it made the tracking worse than the plain inversion. It is not flown until that is
solved (persistent excitation, or the effectiveness from the identification's A_lon/B_lat).

Choice: Option A (relative degree 1 in the rates after the quasi-steady flap reduction) rather
than Option B (relative degree 3, needs a1/b1 and their derivatives through the full model):
the flapping time constant (1/8.35 s) is fast against the 4 rad/s attitude loop, and Option A
inverts only the two numbers per axis the identification estimates best (M_a1, A_lon / L_b1,
B_lat).

Reduced model (per scheduled speed, from the design model's A, B; a1_dot = A[9,7] q + A_a1 a1
+ A_lon d_lon = 0 gives a1, then q_dot = M_a1 a1 + M_col d_col):
    q_dot = M_q q + M_d (d_lon - d_lon0) + M_col (d_col - d_col0)
    p_dot = L_p p + L_d (d_lat - d_lat0) + L_v v + L_col (d_col - d_col0)
with M_q = -M_a1 A[9,7] / A_a1, M_d = -M_a1 A_lon / A_a1 (hover: -25.8 1/s, 905 1/s^2), and
the same for roll.

Loop per axis (pitch shown; roll the same with p, phi):
* outer loop (velocity, the LQR's integrators): theta_cmd = theta0 + ff + (k_v e_u + k_i z_u)/g
  (u_dot ~ -g theta), phi_cmd = phi0 + ff - (k_v e_v + k_i z_v)/g (v_dot ~ g phi);
* reference model: theta_rm'' = w^2 (theta_cmd - theta_rm) - 2 zeta w theta_rm' - h, where h is
  the hedge (below);
* pseudo-control: nu = theta_rm'' + 2 zeta w (theta_rm' - q) + w^2 (theta_rm - theta);
* inversion: d_lon = d_lon0 + (nu - f_q - M_q q - M_col dd_col) / M_d;
* saturation to the servo range; hedge h = M_d (d_lon_cmd - d_lon_sat) (the pseudo-control the
  actuator could not deliver is taken out of the reference model, so the reference waits for
  the vehicle instead of winding up);
* adaptive element f_q: an RBF network (autopilot.identification.rbf.train_rbf: OLS centre
  selection) on a moving window of 50 Hz samples of the residual
  e_q = q_dot_meas - (M_q q + M_d dd_lon + M_col dd_col), inputs (q, dd_lon) normalised,
  retrained every ``train_period_s``; its output is clipped to ``f_max`` x |M_d| x 0.1 rad.

Bumpless engagement: at :meth:`engage` the reference model starts at the measured attitude and
rates and the difference between the command flying so far and the first NN-RFC command is
added and decays with ``blend_tau_s`` (the command is continuous; the offset decays
exponentially).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from autopilot.identification.rbf import RBFNetwork, train_rbf

G = 9.81


@dataclass(frozen=True)
class NnrfcGains:
    omega_rad_s: float = 4.0
    zeta: float = 0.7
    k_vel: float = 0.8  # 1/s: velocity error -> acceleration demand
    k_vel_i: float = 0.15  # 1/s^2
    att_max_rad: float = 0.35
    train_period_s: float = 0.5
    window: int = 60  # residual samples (6 s at 10 Hz)
    max_neurons: int = 8
    goal_frac: float = 0.05  # training goal: this fraction of the residual's variance
    f_max: float = 0.5  # f clipped to f_max x |M_d| x 0.1 rad
    blend_tau_s: float = 1.0
    adapt: bool = True
    learn_steps: int = 40  # 400 Hz steps per residual sample (10 Hz: the flapping lag averages out)
    min_ctrl_frac: float = 0.2  # the adapted control derivative never falls below this fraction


@dataclass(frozen=True)
class ReducedAxis:
    """One axis of the reduced model: rate damping, control and collective derivatives."""

    damp: float
    ctrl: float
    col: float
    side: float = 0.0  # L_v (roll only)
    tau_s: float = 0.12  # flapping time constant -1/A_a1 (-1/B_b1): the lag of the rate response


def reduced_model(a: np.ndarray, b: np.ndarray) -> tuple[ReducedAxis, ReducedAxis]:
    """(pitch, roll) reduced axes from the 11-state A, B (see module docstring)."""
    a_a1, b_b1 = a[9, 9], a[10, 10]
    m_a1, l_b1 = a[7, 9], a[6, 10]
    pitch = ReducedAxis(-m_a1 * a[9, 7] / a_a1, -m_a1 * b[9, 0] / a_a1, b[7, 2], 0.0, -1.0 / a_a1)
    roll = ReducedAxis(-l_b1 * a[10, 6] / b_b1, -l_b1 * b[10, 1] / b_b1, b[6, 2], a[6, 1], -1.0 / b_b1)
    return pitch, roll


class _Adaptive:
    """Moving-window RBF estimate of one axis' inversion residual."""

    def __init__(self, g: NnrfcGains, scale: tuple[float, float]) -> None:
        self.g = g
        self.scale = np.array(scale)
        self.x: deque = deque(maxlen=g.window)
        self.e: deque = deque(maxlen=g.window)
        self.net: RBFNetwork | None = None
        self.next_train_t = 0.0
        self.trainings = 0

    def add(self, x: tuple[float, float], e: float) -> None:
        if math.isfinite(e) and all(math.isfinite(v) for v in x):
            self.x.append(x)
            self.e.append(e)

    def train(self, t_s: float) -> None:
        if t_s < self.next_train_t or len(self.e) < self.g.window // 2:
            return
        self.next_train_t = t_s + self.g.train_period_s
        x = np.array(self.x) / self.scale
        d = np.array(self.e)
        var = float(np.var(d))
        self.net = train_rbf(x, d, goal=max(self.g.goal_frac * var, 1e-12), spread=1.0,
                             max_neurons=self.g.max_neurons)
        self.trainings += 1

    def predict(self, x: tuple[float, float]) -> float:
        if self.net is None:
            return 0.0
        return float(self.net.predict((np.array(x) / self.scale)[None, :])[0])

    def local(self, rate: float, dd: float) -> tuple[float, float]:
        """(f at (rate, 0) minus nothing, df/d(dd)) -- the network as offset + slope in the
        control about the origin of the control axis: f ~ f0 + slope * dd."""
        if self.net is None:
            return 0.0, 0.0
        h = 0.01
        pts = np.array([[rate, 0.0], [rate, h], [rate, -h]]) / self.scale
        y = self.net.predict(pts)
        return float(y[0]), float((y[1] - y[2]) / (2 * h))


class NnRfcAttitude:
    """The cyclic (lon, lat) part of the NN-RFC; collective and pedal stay with the LQR."""

    def __init__(self, gains: NnrfcGains = NnrfcGains()) -> None:  # noqa: B008 (frozen)
        self.g = gains
        self.pitch_ad = _Adaptive(gains, (0.5, 0.05))
        self.roll_ad = _Adaptive(gains, (0.5, 0.05))
        self.engaged = False
        self.t = 0.0
        self._rm = [0.0, 0.0, 0.0, 0.0]  # theta_rm, theta_rm', phi_rm, phi_rm'
        self._blend = [0.0, 0.0]
        self._prev = None  # (q, p, dd_lon, dd_lat, dd_col, v) of the last step, for the residual
        self._acc = [0.0, 0.0, 0, 0.0]  # 50 Hz averaging: sum q, sum p, count, t0
        self._last50 = None
        self.hedge = [0.0, 0.0]
        self.f_hat = [0.0, 0.0]
        self._pred_f = [0.0, 0.0]
        self._dd_f = [0.0, 0.0]
        self._pred_sum = [0.0, 0.0, 0.0, 0.0]  # interval sums: pred pitch, roll, dd_f lon, lat

    def engage(self, euler, pqr, delta_flying: tuple[float, float]) -> None:
        """Start (bumpless) from the flying state and the command flying so far."""
        self.engaged = True
        self._rm = [euler[1], pqr[1], euler[0], pqr[0]]
        self._blend_from = tuple(delta_flying)
        self._need_blend = True

    def disengage(self) -> None:
        self.engaged = False

    def update(self, dt: float, pitch: ReducedAxis, roll: ReducedAxis, e_uv: tuple[float, float],
               z_uv: tuple[float, float], euler, pqr, v_body: float, att0: tuple[float, float],
               ff: tuple[float, float], delta0, delta_col: float,
               lim_lon: tuple[float, float], lim_lat: tuple[float, float]) -> tuple[float, float]:
        """(delta_lon, delta_lat) in rad (clipped to the limits)."""
        g = self.g
        self.t += dt
        w, zt = g.omega_rad_s, g.zeta
        phi, theta = euler[0], euler[1]
        p, q = pqr[0], pqr[1]
        dd_col = delta_col - delta0[2]
        # outer loop: velocity errors -> attitude commands
        amax = g.att_max_rad
        th_cmd = att0[1] + ff[1] + max(-amax, min(amax, (g.k_vel * e_uv[0] + g.k_vel_i * z_uv[0]) / G))
        ph_cmd = att0[0] + ff[0] - max(-amax, min(amax, (g.k_vel * e_uv[1] + g.k_vel_i * z_uv[1]) / G))
        # adaptive element: residual of the reduced model at 50 Hz
        # the reduced model's rate acceleration through the flapping lag (what the rates can
        # show of the commands so far), and the lagged commands: the residual's regressors
        if self._prev is not None:
            pr = self._prev
            for k, (ax, rate, side) in enumerate(((pitch, q, 0.0), (roll, p, roll.side * v_body))):
                kk = min(1.0, dt / ax.tau_s)
                pred = ax.damp * rate + ax.ctrl * pr[2 + k] + ax.col * pr[4] + side
                self._pred_f[k] += kk * (pred - self._pred_f[k])
                self._dd_f[k] += kk * (pr[2 + k] - self._dd_f[k])
        self._learn(dt, q, p, pitch, roll, v_body)
        if g.adapt:
            self.pitch_ad.train(self.t)
            self.roll_ad.train(self.t)
        out = []
        for k, (ax, cmd, ang, rate, ad, lim, side) in enumerate((
                (pitch, th_cmd, theta, q, self.pitch_ad, lim_lon, 0.0),
                (roll, ph_cmd, phi, p, self.roll_ad, lim_lat, roll.side * v_body))):
            i = 2 * k
            rm, rmd = self._rm[i], self._rm[i + 1]
            rmdd = w * w * (cmd - rm) - 2.0 * zt * w * rmd - self.hedge[k]
            nu = rmdd + 2.0 * zt * w * (rmd - rate) + w * w * (rm - ang)
            prev_dd = 0.0 if self._prev is None else self._prev[2 + k]
            # f(rate, dd) linearised in dd about the last command: the inversion solves
            # (ctrl + df/ddd) dd = nu - f0 - ... (no algebraic loop through the last command)
            f0, slope = (ad.local(rate, prev_dd) if g.adapt else (0.0, 0.0))
            fcap = g.f_max * abs(ax.ctrl) * 0.1
            f0 = max(-fcap, min(fcap, f0))
            ctrl = ax.ctrl + max(-(1.0 - g.min_ctrl_frac) * ax.ctrl, min(ax.ctrl, slope)) \
                if ax.ctrl > 0 else ax.ctrl
            self.f_hat[k] = f0
            d_cmd = delta0[k] + (nu - f0 - ax.damp * rate - ax.col * dd_col - side) / ctrl
            if self._need_blend:
                self._blend[k] = self._blend_from[k] - d_cmd
            d_cmd += self._blend[k]
            lo, hi = lim
            d_sat = min(hi, max(lo, d_cmd))
            self.hedge[k] = ax.ctrl * (d_cmd - d_sat)
            # integrate the (hedged) reference model
            self._rm[i] = rm + rmd * dt
            self._rm[i + 1] = rmd + rmdd * dt
            out.append(d_sat)
        self._need_blend = False
        decay = math.exp(-dt / g.blend_tau_s)
        self._blend = [b * decay for b in self._blend]
        self._prev = (q, p, out[0] - delta0[0], out[1] - delta0[1], dd_col, v_body)
        return out[0], out[1]

    def _learn(self, dt: float, q: float, p: float, pitch: ReducedAxis, roll: ReducedAxis, v: float) -> None:
        """Over intervals of ``learn_steps`` steps: the measured mean rate acceleration (the
        change of the rates) against the mean of the lagged reduced-model prediction; the
        residual goes to the networks with the interval's mean rate and lagged command."""
        a = self._acc
        if a[2] == 0:
            self._rate0 = (q, p)
        a[0] += q
        a[1] += p
        a[2] += 1
        a[3] += dt
        ps = self._pred_sum
        ps[0] += self._pred_f[0]
        ps[1] += self._pred_f[1]
        ps[2] += self._dd_f[0]
        ps[3] += self._dd_f[1]
        if a[2] < self.g.learn_steps:
            return
        n, span = a[2], a[3]
        q0, p0 = self._rate0
        e_q = (q - q0) / span - ps[0] / n
        e_p = (p - p0) / span - ps[1] / n
        self.pitch_ad.add((a[0] / n, ps[2] / n), e_q)
        self.roll_ad.add((a[1] / n, ps[3] / n), e_p)
        self._acc = [0.0, 0.0, 0, 0.0]
        self._pred_sum = [0.0, 0.0, 0.0, 0.0]
