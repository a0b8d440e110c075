"""Cyclic effectiveness from the automatic excitation, by instrumental variables (the
injected 3211 is the instrument). Pure numpy-free arithmetic at 400 Hz; no clocks, no I/O.

Why not the live identification's A_lon / B_lat: its regressors use the rotor-state
observer's a1, b1, and the observer predicts the flapping from the commanded pitch with the
*nominal* A_lon. After a loss of cyclic effectiveness the observer's a1 still follows the
command, so the identification puts the loss on M_a1 instead: with lon 20 % effective (SITL,
a 0.005 rad 3211 every 10 s), A_lon went to 0.85x and M_a1 to 0.45x nominal with 6-20 %
confidence intervals -- neither is the fault, and the gate (5 %) passes neither.

The estimate here uses only the measured body rates and the commands. With the design
model's hover rows (deviations from trim; ``A_ff`` = the flapping block ``A[9:11, 9:11]``)
the flapping splits into a part driven by the measured states and the non-cyclic controls,
``F_s' = A_ff F_s + A[9:11, :9] x + B[9:11, 2:4] d_cp``, and one per cyclic input,
``F_j' = A_ff F_j + B[9:11, j] d_j``; a loss of effectiveness k_j scales ``F_j``. The pitch
(roll) rate equation ``q' = A[7, :9] x + A[7, 9:11] (F_s + sum_j k_j F_j)`` is linear in
k_j: ``y = q' - A[7, :9] x - A[7, 9:11] (F_s + sum_{i != j} F_i) = k_j h_j`` with
``h_j = A[7, 9:11] F_j``. The instrument ``z_j = A[7, 9:11] Z_j`` is the same flapping filter
driven by the injection alone: it is uncorrelated with gusts, sensor noise and the
controller's answer to them, so ``k_j = cov(z, y) / cov(z, h)`` over the run is consistent in
closed loop (least squares on h would not be: h contains the controller's answer to the very
disturbances in y). Means are removed (the 3211 is not zero-mean; trims are not exact).

y, h and z go through the same first-order low-pass (``lp_tau_s`` 0.05 s: the 3211's content
is below ~15 rad/s) before the sums: a linear filter keeps ``y = k h`` and the instrument valid,
and removes the white noise of the differentiated rate.

Its 95 % interval: ``1.96 sqrt(var(e) sum z'^2) / |sum z' h'|`` with the residual ``e = y - k
h`` (primes: mean removed), times ``sqrt(corr_samples)`` for the correlation of neighbouring
400 Hz samples after the low-pass (20 samples = 50 ms).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

#: state indices (u v w phi theta psi p q r a1 b1)
_P, _Q = 6, 7
#: rate row and input per SYSTEMID axis (1 lon -> q, 2 lat -> p)
ROW_OF_AXIS = {1: _Q, 2: _P}
INPUT_OF_AXIS = {1: 0, 2: 1}
NAME_OF_AXIS = {1: "A_lon", 2: "B_lat"}


@dataclass(frozen=True)
class EffectivenessEstimate:
    axis: int
    ratio: float  # estimated / nominal effectiveness of the axis' input
    ci95: float  # 95 % half-width of ratio
    n: int  # samples used

    @property
    def name(self) -> str:
        return NAME_OF_AXIS[self.axis]


class EffectivenessIV:
    """One run of the estimator on one axis (module docstring). ``a``, ``b``: the design model
    at hover (11 x 11, 11 x 4); ``x0``, ``d0``: its trim; ``actuators``: the servo model the
    commands go through before the flapping (``autopilot.control.margins.ActuatorModel``;
    None: ideal); ``corr_samples``: see module docstring."""

    def __init__(self, axis: int, a: np.ndarray, b: np.ndarray, x0: Sequence[float], d0: Sequence[float],
                 actuators=None, corr_samples: float = 20.0, lp_tau_s: float = 0.05) -> None:
        if axis not in ROW_OF_AXIS:
            raise ValueError("the effectiveness estimator covers the cyclic axes (1 lon, 2 lat)")
        self.axis = axis
        self.row = ROW_OF_AXIS[axis]
        self.j = INPUT_OF_AXIS[axis]
        a = np.asarray(a, float)
        b = np.asarray(b, float)
        self._aff = a[9:11, 9:11]
        self._afx = a[9:11, :9].copy()
        self._afx[:, 5] = 0.0  # heading does not drive the flapping
        self._bf = b[9:11]
        self._arow = a[self.row, :9].copy()
        self._arow[5] = 0.0
        self._brow = b[self.row].copy()
        self._brow[self.j] = 0.0  # the excited input acts through the flapping only
        self._c = a[self.row, 9:11]
        self._x0 = np.asarray(x0, float)[:9]
        self._d0 = np.asarray(d0, float)[:4]
        self.corr_samples = corr_samples
        # servo state-space per channel (4 commands) and one for the injection
        self._servo = []
        if actuators is not None:
            from scipy.signal import tf2ss

            for ch in list(range(4)) + [self.j]:
                num, den = actuators.channel_tf(ch)
                sa, sb, sc, sd = tf2ss(num, den)
                self._servo.append([sa, sb[:, 0], sc[0], float(sd[0, 0]), np.zeros(sa.shape[0])])
        self._fs = np.zeros(2)  # flapping from the states and the non-excited inputs
        self._fj = np.zeros(2)  # from the excited input
        self._z = np.zeros(2)  # from the injection alone (the instrument)
        self._prev_rate: float | None = None
        self._sums = np.zeros(10)  # n, z, y, h, zz, zy, zh, yy, hh, yh
        self._lp = [0.0, 0.0, 0.0]  # y, h, z low-passed
        self.lp_tau_s = lp_tau_s

    def _through_servos(self, dd: np.ndarray, inj: float, dt: float) -> tuple[np.ndarray, float]:
        if not self._servo:
            return dd, inj
        out = np.empty(5)
        for i, (sa, sb, sc, sd, st) in enumerate(self._servo):
            u = dd[i] if i < 4 else inj
            out[i] = sc @ st + sd * u
            st += (sa @ st + sb * u) * dt
        return out[:4], float(out[4])

    def step(self, dt: float, x: Sequence[float], delta: Sequence[float], injection: float) -> None:
        """One control step: ``x`` the measured u v w phi theta psi p q r, ``delta`` the four
        blade pitches commanded (rad, the injection included), ``injection`` the excited
        axis' injection (rad)."""
        if not dt > 0.0:
            return
        dx = np.asarray(x, float)[:9] - self._x0
        dd, inj = self._through_servos(np.asarray(delta, float)[:4] - self._d0, float(injection), dt)
        rate = float(x[self.row])
        j = self.j
        if self._prev_rate is not None:
            rate_dot = (rate - self._prev_rate) / dt
            h = float(self._c @ self._fj)
            z = float(self._c @ self._z)
            y = rate_dot - float(self._arow @ dx + self._c @ self._fs + self._brow @ dd)
            # the same low-pass on y, h, z keeps y = k h and the instrument's validity, and
            # takes out the rate derivative's white noise
            f = self._lp
            a_lp = min(1.0, dt / self.lp_tau_s)
            f[0] += a_lp * (y - f[0])
            f[1] += a_lp * (h - f[1])
            f[2] += a_lp * (z - f[2])
            y, h, z = f
            self._sums += (1.0, z, y, h, z * z, z * y, z * h, y * y, h * h, y * h)
        self._prev_rate = rate
        others = dd.copy()
        others[j] = 0.0
        self._fs += (self._aff @ self._fs + self._afx @ dx + self._bf @ others) * dt
        self._fj += (self._aff @ self._fj + self._bf[:, j] * dd[j]) * dt
        self._z += (self._aff @ self._z + self._bf[:, j] * inj) * dt

    def result(self) -> EffectivenessEstimate | None:
        """The estimate over the run so far (None: too few samples or no excitation seen)."""
        n, sz, sy, sh, szz, szy, szh, syy, shh, syh = (float(v) for v in self._sums)
        if n < 200:
            return None
        czz = szz - sz * sz / n
        czy = szy - sz * sy / n
        czh = szh - sz * sh / n
        if not (czz > 0.0 and abs(czh) > 1e-9 * math.sqrt(czz * max(shh - sh * sh / n, 1e-300))):
            return None
        k = czy / czh
        cyy = syy - sy * sy / n
        chh = shh - sh * sh / n
        cyh = syh - sy * sh / n
        var_e = max(cyy - 2.0 * k * cyh + k * k * chh, 0.0) / n
        ci = 1.96 * math.sqrt(var_e * czz * self.corr_samples) / abs(czh)
        if not (math.isfinite(k) and math.isfinite(ci)):
            return None
        return EffectivenessEstimate(self.axis, k, ci, int(n))
