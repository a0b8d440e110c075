"""Linear study: how a loss of cyclic effectiveness degrades the fixed gains, and what each
redesign gets back. Pure numpy on the loop the autopilot flies (:func:`loop_system`: servos,
the one-step delay, the controller's open-loop a1/b1 estimate).

For a fault ``factor`` k on input ``channel`` (the SITL's ``actuator_loe``: the blade pitch is
k x the command, so the plant's B column is k B) it compares

* ``fixed``: the nominal gains on the faulted plant (``XC_RFC_MODE`` 0);
* ``redesign``: the integral LQR re-solved with the same weights on the model with the
  effectiveness estimated exactly (``XC_RFC_RNORM`` 0);
* ``normalised``: re-solved with the input weight scaled by k^2 (``XC_RFC_RNORM`` 1).

and gives the closed-loop max Re, the margins with the loop broken at that actuator, and the
response to a 1 m/s velocity error (the integrator of the velocity error is the position error
in hover): time until |u| stays below 0.1 m/s, the peak position error and the peak command.

``python -m autopilot.reconfig.loe_study [--speed V] [--channel lon|lat] [--factors ...]``
prints the table (docs/reconfiguration.md has it).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
from scipy.linalg import expm

from autopilot.control.design import DesignModel, GainPoint, LqrWeights, lqr_point
from autopilot.control.margins import ActuatorModel, loop_margin, loop_system

STRATEGIES = ("fixed", "redesign", "normalised")
SERVOS_AND_DELAY = ActuatorModel()


@dataclass(frozen=True)
class LoeRow:
    factor: float
    strategy: str
    max_re: float
    pm_deg: float
    gm_db: float
    crossover_rad_s: float
    settle_s: float  # |velocity error| below 0.1 m/s for good (horizon: the simulated span)
    peak_pos_m: float
    peak_cmd_rad: float
    gain_ratio: float  # largest |K| entry of the channel relative to the fixed gains


def _point(speed: float, x0, d0, a, b, w: LqrWeights) -> GainPoint:
    k, ki, e = lqr_point(a, b, w)
    return GainPoint(speed, x0, d0, k, ki, e, a, b)


def _response(closed: np.ndarray, c: np.ndarray, axis: int, span_s: float = 15.0, dt: float = 0.01):
    x = np.zeros(closed.shape[0])
    x[axis] = 1.0
    step = expm(closed * dt)
    xs = np.empty((int(span_s / dt), len(x)))
    for i in range(len(xs)):
        xs[i] = x
        x = step @ x
    return xs, xs @ c.T


def loe_rows(model: DesignModel, weights: LqrWeights, channel: int = 0, speed_m_s: float = 0.0,
             factors: Sequence[float] = (1.0, 0.5, 0.3, 0.2, 0.15, 0.1),
             actuators: ActuatorModel = SERVOS_AND_DELAY) -> list[LoeRow]:
    """The study's rows (module docstring). ``channel`` 0 lon, 1 lat."""
    x0, d0 = model.trim_at(speed_m_s)
    a, b = (np.array(m, float) for m in model.linear_at(speed_m_s))
    nominal = _point(speed_m_s, x0, d0, a, b, weights)
    axis = 0 if channel == 0 else 1  # the velocity error this cyclic mainly corrects (u or v)
    rows = []
    for k in factors:
        bk = b.copy()
        bk[:, channel] *= k
        r = list(weights.r_input)
        r[channel] *= k * k
        designs = {"fixed": nominal, "redesign": _point(speed_m_s, x0, d0, a, bk, weights),
                   "normalised": _point(speed_m_s, x0, d0, a, bk, replace(weights, r_input=tuple(r)))}
        for name in STRATEGIES:
            g = designs[name]
            sys_ = loop_system(g, a, bk, actuators)
            closed = sys_.closed()
            lm = loop_margin(sys_, channel)
            xs, cmd = _response(closed, sys_.C, axis)
            t = np.arange(len(xs)) * 0.01
            bad = np.nonzero(np.abs(xs[:, axis]) > 0.1)[0]
            rows.append(LoeRow(k, name, float(np.max(np.linalg.eigvals(closed).real)), lm.pm_deg, lm.gm_db,
                               lm.crossover_rad_s, float(t[bad[-1]] + 0.01) if len(bad) else 0.0,
                               float(np.max(np.abs(xs[:, 11 + axis]))), float(np.max(np.abs(cmd[:, channel]))),
                               float(np.max(np.abs(g.K[channel])) / np.max(np.abs(nominal.K[channel])))))
    return rows


def markdown(rows: Sequence[LoeRow]) -> str:
    out = ["| effectiveness | strategy | max Re | PM deg | GM dB | crossover rad/s | settle s | peak pos m "
           "| peak cmd rad | gain x |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        out.append(f"| {r.factor:.2f} | {r.strategy} | {r.max_re:+.3f} | {r.pm_deg:.1f} | {r.gm_db:.1f} | "
                   f"{r.crossover_rad_s:.2f} | {'>15' if r.settle_s >= 15.0 else f'{r.settle_s:.1f}'} | "
                   f"{r.peak_pos_m:.2f} | {r.peak_cmd_rad:.3f} | {r.gain_ratio:.2f} |")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m autopilot.reconfig.loe_study", description=__doc__.splitlines()[0])
    ap.add_argument("--speed", type=float, default=0.0, help="scheduled speed (m/s)")
    ap.add_argument("--channel", choices=("lon", "lat"), default="lon")
    ap.add_argument("--factors", type=float, nargs="+", default=[1.0, 0.5, 0.3, 0.2, 0.15, 0.1])
    args = ap.parse_args(argv)
    if any(not 0.0 < f <= 1.0 for f in args.factors):
        print("factors must be in (0, 1]", file=sys.stderr)
        return 2
    from autopilot.control.design import NominalDesignModel
    from autopilot.process import DEFAULT_WEIGHTS

    rows = loe_rows(NominalDesignModel(), DEFAULT_WEIGHTS, ("lon", "lat").index(args.channel), args.speed,
                    args.factors)
    print(f"{args.channel} cyclic loss of effectiveness at {args.speed:g} m/s (default weights, servos + delay)")
    print(markdown(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
