"""Time stepping of the full model: RK4 on the airframe, exact steps for the linear servos.

The servo commands are sampled and held for a step (they arrive at the 400 Hz loop rate),
so each servo channel -- a linear system -- is advanced exactly with its zero-order-hold
discretisation; its blade-pitch output at t, t + h/2 and t + h feeds the four RK4 stages of the
17 airframe states. Limits act per step: the output is clipped to the channel range, the
change of position over a step to rate * h, and a servo that reaches its end stop stops there.
The yaw gyro (if enabled) samples r, its integral and r_dot at the start of the step, like the
digital heading-hold gyros of model helicopters.

This is an exact rewrite of ``XCellModel.rhs`` for the servo states (tested against a fine
RK4 of the continuous servo equations) that costs one small update per step instead of four
derivative evaluations.

With a compiled airframe (``model.backend == "c"``) the whole step -- servo update, four
airframe evaluations, RK4 sums -- runs in C (:func:`sitl.model.fast.build_c_step`), a
transcription of the Python ``step`` below that gives the same result.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.linalg import expm

from .actuators import servo_channels
from .fast import build_c_step
from .state import SERVO0
from .xcell import XCellModel


def _zoh(wn2: float, tzw: float, pole: float, ratio: float, lead_lag: bool, h: float):
    """(Phi, Gamma) of one servo channel [z, y, y_dot] over h with the command held."""
    a = np.array([
        [-pole if lead_lag else 0.0, 0.0, 0.0],
        [0.0, 0.0, 1.0],
        [wn2 * (1.0 - ratio) if lead_lag else 0.0, -wn2, -tzw],
    ])
    b = np.array([pole if lead_lag else 0.0, 0.0, wn2 * (ratio if lead_lag else 1.0)])
    big = np.zeros((4, 4))
    big[:3, :3] = a * h
    big[:3, 3] = b * h
    e = expm(big)
    # plain floats: numpy scalars would leak into the state and slow every operation
    return (tuple(tuple(float(v) for v in row) for row in e[:3, :3]),
            tuple(float(v) for v in e[:3, 3]))


class Stepper:
    """``step(x, cmd, wind_ned) -> x_next`` for an :class:`XCellModel` with servos, step ``h_s``.

    ``x`` has all 29 states; ``cmd`` = 4 servo commands (rad) and the engine command.
    ``last_outputs`` (optional list) receives the model diagnostics at the start of the step.
    """

    def __init__(self, model: XCellModel, h_s: float = 0.0025) -> None:
        if model.actuators != "servo":
            raise ValueError("Stepper needs a model with servos; use rk4_step for direct actuators")
        self.model = model
        self.h_s = h_s
        o = model.options
        self._step, self._consts = _build_step(model, h_s, o.gyro_kp, o.gyro_ki, o.gyro_kd, o.s_tr)
        #: "c" when the whole step is compiled, else "python"
        self.backend = "c" if hasattr(self._step, "derivative") else "python"
        self._c_derivative = getattr(self._step, "derivative", None)

    def step(self, x: Sequence[float], cmd: Sequence[float], wind_ned: Sequence[float],
             out: list | None = None, k1: list | None = None) -> list[float]:
        """State after one step. ``k1``: the airframe derivative at ``x`` from
        :meth:`derivative` with the same engine command and wind (saves one evaluation; the
        result is bit-identical)."""
        return self._step(x, cmd, wind_ned, out, k1)

    def derivative(self, x: Sequence[float], engine_cmd: float, wind_ned: Sequence[float],
                   out: list | None = None) -> list[float]:
        """Airframe derivative at ``x`` with the servos where the state has them (the loads in
        ``out`` -- e.g. the specific force for the IMU -- do not depend on the next command)."""
        if self._c_derivative is not None:
            return self._c_derivative(x, engine_cmd, wind_ned, out)
        d = _positions_now(x, self._consts)
        return self.model.airframe(x, d[0], d[1], d[2], d[3], engine_cmd, wind_ned, out)


def _build_step(model: XCellModel, h: float, gkp: float, gki: float, gkd: float, s_tr: float,
                compiled: bool = True):
    """(step, servo consts). ``compiled=False`` keeps the Python step even over a compiled
    airframe (the reference the compiled step is tested against)."""
    airframe = model.airframe
    chans = servo_channels(model.params, model.options, model.faults.actuators)
    consts = []
    for eff, bias, stuck, lo, hi, rate, wn2, tzw, pole, ratio, lead_lag in chans:
        phi_h, gam_h = _zoh(wn2, tzw, pole, ratio, lead_lag, h)
        phi_m, gam_m = _zoh(wn2, tzw, pole, ratio, lead_lag, 0.5 * h)
        consts.append((eff, bias, stuck, lo, hi, rate * h, phi_h, gam_h, phi_m[1], gam_m[1]))
    consts = tuple(consts)
    c_step = build_c_step(airframe, consts, h, gkp, gki, gkd, s_tr) if compiled else None
    if c_step is not None:
        return c_step, consts
    gyro = (gkp != 0.0) or (gki != 0.0) or (gkd != 0.0)
    h2 = 0.5 * h
    h6 = h / 6.0

    def servo_update(x, cmds):
        """(positions at t, t+h/2, t+h, new servo states) for the 4 channels."""
        p0 = []
        pm = []
        p1 = []
        new = []
        i = SERVO0
        for (eff, bias, stuck, lo, hi, dmax, ph, gh, pmr, gmr), c in zip(consts, cmds):
            if stuck == stuck:
                # the servo sits at the stuck position: its state says so, so that clearing
                # the fault starts from there (no jump back to the pre-fault position)
                p0.append(stuck)
                pm.append(stuck)
                p1.append(stuck)
                new += (stuck, stuck, 0.0)
                i += 3
                continue
            c = eff * c + bias
            z, y, yd = x[i], x[i + 1], x[i + 2]
            r0, r1, r2 = ph
            z1 = r0[0] * z + r0[1] * y + r0[2] * yd + gh[0] * c
            y1 = r1[0] * z + r1[1] * y + r1[2] * yd + gh[1] * c
            yd1 = r2[0] * z + r2[1] * y + r2[2] * yd + gh[2] * c
            ym = pmr[0] * z + pmr[1] * y + pmr[2] * yd + gmr * c
            if y1 - y > dmax:
                y1 = y + dmax
                ym = y + 0.5 * dmax
                if yd1 > dmax / h:
                    yd1 = dmax / h
            elif y - y1 > dmax:
                y1 = y - dmax
                ym = y - 0.5 * dmax
                if yd1 < -dmax / h:
                    yd1 = -dmax / h
            if y1 > hi:
                y1, yd1 = hi, 0.0
            elif y1 < lo:
                y1, yd1 = lo, 0.0
            p0.append(lo if y < lo else (hi if y > hi else y))
            pm.append(lo if ym < lo else (hi if ym > hi else ym))
            p1.append(y1)
            new += (z1, y1, yd1)
            i += 3
        return p0, pm, p1, new

    def step(x, cmd, wind, out=None, k1=None):
        eng = cmd[4]
        if gyro:
            # the gyro needs r_dot at the start of the step: evaluate k1 first
            if k1 is None:
                d0 = _positions_now(x, consts)
                k1 = airframe(x, d0[0], d0[1], d0[2], d0[3], eng, wind, out)
            ped = cmd[3] + s_tr * (gkp * x[8] + gki * x[16] + gkd * k1[8])
            cmds = (cmd[0], cmd[1], cmd[2], ped)
        else:
            cmds = cmd
        p0, pm, p1, servo_new = servo_update(x, cmds)
        if k1 is None:
            k1 = airframe(x, p0[0], p0[1], p0[2], p0[3], eng, wind, out)
        x2 = [a + h2 * b for a, b in zip(x, k1)]
        k2 = airframe(x2, pm[0], pm[1], pm[2], pm[3], eng, wind)
        x3 = [a + h2 * b for a, b in zip(x, k2)]
        k3 = airframe(x3, pm[0], pm[1], pm[2], pm[3], eng, wind)
        x4 = [a + h * b for a, b in zip(x, k3)]
        k4 = airframe(x4, p1[0], p1[1], p1[2], p1[3], eng, wind)
        xn = [a + h6 * (b1 + 2.0 * (b2 + b3) + b4) for a, b1, b2, b3, b4 in zip(x, k1, k2, k3, k4)]
        xn += servo_new
        return xn

    return step, consts


def _positions_now(x, consts):
    out = []
    i = SERVO0 + 1
    for _eff, _bias, stuck, lo, hi, *_ in consts:
        if stuck == stuck:
            out.append(stuck)
        else:
            y = x[i]
            out.append(lo if y < lo else (hi if y > hi else y))
        i += 3
    return out
