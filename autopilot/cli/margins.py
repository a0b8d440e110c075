"""``xcell-margins``: closed-loop checks (spec §5.5) of the autopilot's gain schedule.

At every scheduled speed, for the nominal design model and (``--estimates FILE``, the JSON of
ID_PROTOCOL §3: ``DerivativeTable.to_json_dict()``, one object, a JSON list of them or JSON
lines; the last is used) the model with those estimates written over its entries: the
closed-loop eigenvalues, gain and phase margins with the loop broken at each actuator,
crossover, attitude bandwidth (see :mod:`autopilot.control.margins`). Two designs are checked
against the estimated model: the nominal gains (what fixed gains fly) and gains redesigned on
the estimated model (what ``XC_RFC_MODE`` 1 would swap in).

Exit status: 0 every check passed, 1 a check failed, 2 bad input.
"""

from __future__ import annotations

import argparse
import json
import math
import sys

from autopilot.control.design import DEFAULT_SPEEDS, LqrWeights, NominalDesignModel, design
from autopilot.control.margins import IDEAL_ACTUATORS, ActuatorModel, CheckResult, Criteria, check_design


def _fmt(v: float, spec: str = "6.1f") -> str:
    return format(v, spec) if math.isfinite(v) else "   inf" if v > 0 else "   nan"


def format_table(title: str, res: CheckResult) -> str:
    """Plain-text table of one check."""
    lines = [f"== {title}: {'PASS' if res.ok else 'FAIL'}",
             " V m/s  max Re   bw roll  bw pitch | " + " | ".join(
                 f"{c:>3} PM deg  GM dB  wc r/s" for c in ("lon", "lat", "col", "ped"))]
    for p in res.points:
        loops = " | ".join(f"{_fmt(m.pm_deg, '10.1f')} {_fmt(m.gm_db, '6.1f')} {_fmt(m.crossover_rad_s, '7.2f')}"
                           for m in p.loops)
        lines.append(f"{p.speed_m_s:6.1f} {_fmt(p.max_real_eig, '7.3f')} {_fmt(p.att_bw_roll_rad_s, '8.2f')} "
                     f"{_fmt(p.att_bw_pitch_rad_s, '9.2f')} | {loops}")
    lines += [f"   - {r}" for r in res.reasons]
    return "\n".join(lines)


def load_estimates(path: str):
    """(name -> Estimate, speed or None) from the estimates file; ValueError if malformed."""
    from autopilot.control.estimated_model import table_from_json

    with open(path, encoding="utf-8") as f:
        text = f.read()
    try:
        obj = json.loads(text)
    except json.JSONDecodeError:
        lines = [ln for ln in text.splitlines() if ln.strip()]
        if not lines:
            raise ValueError("empty estimates file") from None
        try:
            obj = json.loads(lines[-1])
        except json.JSONDecodeError as exc:
            raise ValueError(f"not JSON: {exc}") from None
    if isinstance(obj, list):
        if not obj:
            raise ValueError("empty list of estimates")
        obj = obj[-1]
    return table_from_json(obj)


def run_checks(weights: LqrWeights, speeds, estimates_path: str | None, speed: float | None,
               actuators: ActuatorModel, criteria: Criteria) -> list[tuple[str, CheckResult]]:
    """The checks the command prints: [(title, result)]."""
    from autopilot.control.estimated_model import EstimatedDesignModel, GateConfig, gate_reason

    nominal = NominalDesignModel()
    sched = design(nominal, speeds=speeds, weights=weights)
    out = [("nominal design on the nominal model", check_design(sched, None, criteria, actuators))]
    if estimates_path is None:
        return out
    table, file_speed = load_estimates(estimates_path)
    v = speed if speed is not None else (file_speed if file_speed is not None else 0.0)
    est = EstimatedDesignModel(nominal, speeds=speeds)
    s = min(speeds, key=lambda x: abs(x - v))
    accepted, rejected = {}, {}
    for e in est.entries:
        if e.name not in table:
            continue
        a, b = nominal.linear_at(s)
        nom = float((a if e.matrix == "A" else b)[e.row, e.col])
        why = gate_reason(table[e.name], nom, 150, GateConfig())
        if why is None:
            accepted[e.name] = table[e.name].value
        else:
            rejected[e.name] = why
    est.set_applied(s, accepted)
    title = f"estimates at {s:g} m/s: {len(accepted)} accepted " + \
        (f"({', '.join(sorted(accepted))})" if accepted else "") + \
        (f"; rejected: {', '.join(f'{k} ({r})' for k, r in sorted(rejected.items()))}" if rejected else "")
    out.append(("nominal design on the estimated model [" + title + "]",
                check_design(sched, est, criteria, actuators)))
    try:
        resched = design(est, speeds=speeds, weights=weights)
        out.append(("redesign on the estimated model", check_design(resched, est, criteria, actuators)))
    except (ValueError, ArithmeticError, np_linalg_error()) as exc:
        out.append(("redesign on the estimated model", CheckResult(False, (f"design failed: {exc}",))))
    return out


def np_linalg_error():
    import numpy as np

    return np.linalg.LinAlgError


def lqr_overrides(items: list[str]) -> LqrWeights:
    """The autopilot's default weights with ``XC_LQR_*=value`` overrides (ValueError if bad)."""
    from autopilot.mavlink.params import ParamError, standard_registry
    from autopilot.process import DEFAULT_WEIGHTS
    from autopilot.vehicle_services import LQR_PARAM_MAP, lqr_weights

    reg = standard_registry()
    for item in items:
        name, _, val = item.partition("=")
        if name not in LQR_PARAM_MAP:
            raise ValueError(f"unknown LQR parameter {name!r}; one of {', '.join(LQR_PARAM_MAP)}")
        try:
            reg.set(name, float(val))
        except (ValueError, ParamError) as exc:
            raise ValueError(f"bad value in {item!r}: {exc}") from None
    return lqr_weights(reg, DEFAULT_WEIGHTS)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="xcell-margins", description=__doc__.splitlines()[0])
    ap.add_argument("--estimates", help="estimates JSON (ID_PROTOCOL §3)")
    ap.add_argument("--speed", type=float, help="flight speed the estimates were taken at (m/s)")
    ap.add_argument("--speeds", default=",".join(f"{s:g}" for s in DEFAULT_SPEEDS),
                    help="scheduled speeds, comma separated (m/s)")
    ap.add_argument("--ideal-actuators", action="store_true",
                    help="no servo dynamics and no computational delay in the loop")
    ap.add_argument("--lqr", action="append", default=[], metavar="XC_LQR_NAME=VALUE",
                    help="override an LQR weight parameter (repeatable), e.g. XC_LQR_R_PED=1000")
    ap.add_argument("--json", action="store_true", help="JSON on stdout instead of tables")
    args = ap.parse_args(argv)
    try:
        speeds = tuple(float(x) for x in args.speeds.split(","))
        if not speeds or not all(math.isfinite(s) and 0.0 <= s <= 20.0 for s in speeds):
            raise ValueError("speeds must be in 0..20 m/s")
        weights = lqr_overrides(args.lqr)
        act = IDEAL_ACTUATORS if args.ideal_actuators else ActuatorModel()
        results = run_checks(weights, speeds, args.estimates, args.speed, act, Criteria())
    except (OSError, ValueError) as exc:
        print(f"xcell-margins: {exc}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps({"actuators": "ideal" if args.ideal_actuators else "servo+delay",
                          "checks": [{"title": t, **r.to_dict()} for t, r in results]}, indent=1))
    else:
        print("\n\n".join(format_table(t, r) for t, r in results))
    return 0 if all(r.ok for _, r in results) else 1


if __name__ == "__main__":
    sys.exit(main())
