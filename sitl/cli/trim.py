"""``xcell-trim``: trim, linearise and modal analysis of the X-Cell at one forward speed.

    xcell-trim --profile {physical,thesis} --speed V [--climb C] [--json]

With ``--json`` prints one JSON object (an interface other tools rely on):
``trim`` (u v w phi theta psi p q r a1 b1 omega delta_lon delta_lat delta_col delta_r delta_t,
SI units and radians), ``A`` (11x11, states u v w phi theta psi p q r a1 b1), ``B`` (11x5,
inputs delta_lon delta_lat delta_col delta_r delta_t), ``modes`` (list of {re, im, zeta, wn}).
Without it, readable tables in the layout of the thesis' Tables 3.1-3.6 and Appendix A.
Exit status 2 on bad arguments, 3 when the trim does not converge.
"""

from __future__ import annotations

import argparse
import json
import math
import sys

from sitl.model.linearise import LinearModel, Mode, linearise_thesis, modes
from sitl.model.options import PROFILES, profile
from sitl.model.trim import TrimError, TrimResult, trim


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="xcell-trim", description=__doc__.split("\n")[0])
    ap.add_argument("--profile", choices=sorted(PROFILES), default="physical")
    ap.add_argument("--speed", type=float, default=0.0, help="body forward speed u, m/s (0..30)")
    ap.add_argument("--climb", type=float, default=0.0, help="climb rate, m/s (up positive)")
    ap.add_argument("--altitude", type=float, default=50.0, help="trim altitude, m (ISA density)")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    return ap


def result_json(tr: TrimResult, lin: LinearModel, ms: list[Mode]) -> dict:
    """The ``--json`` object."""
    return {
        "profile": tr.profile,
        "speed_m_s": tr.speed_m_s,
        "climb_m_s": tr.climb_m_s,
        "trim": tr.as_dict(),
        "states": list(lin.states),
        "inputs": list(lin.inputs),
        "A": lin.A.tolist(),
        "B": lin.B.tolist(),
        "modes": [m.as_dict() for m in ms],
        "residual": tr.residual,
    }


def _fmt(v: float) -> str:
    return "-" if not math.isfinite(v) else f"{v:.3f}"


def format_modes(ms: list[Mode]) -> str:
    """Table 3.4-style modal table (one row per eigenvalue or conjugate pair)."""
    rows = [f"{'eigenvalue':>24} {'damping':>8} {'wn rad/s':>9} {'period s':>9} {'t1/2|x2 s':>10}"]
    for m in ms:
        if m.im < 0.0:
            continue
        ev = f"{m.re:.4f} ± {m.im:.4f}i" if m.im > 0 else f"{m.re:.4f}"
        damp = _fmt(m.zeta) if m.im > 0 else "-"
        wn = _fmt(m.wn) if m.im > 0 else "-"
        rows.append(f"{ev:>24} {damp:>8} {wn:>9} {_fmt(m.period_s):>9} "
                    f"{_fmt(m.t_half_or_double_s):>10}{'' if m.stable or m.re == 0 else '  unstable'}")
    return "\n".join(rows)


def format_matrix(name: str, mat, rows: tuple[str, ...], cols: tuple[str, ...]) -> str:
    head = f"{name:>7}" + "".join(f"{c:>10}" for c in cols)
    body = [f"{r:>7}" + "".join(f"{v:10.4f}" for v in row) for r, row in zip(rows, mat)]
    return "\n".join([head, *body])


def format_report(tr: TrimResult, lin: LinearModel, ms: list[Mode]) -> str:
    d = tr.as_dict()
    out = [f"X-Cell 60 trim, {tr.profile} profile, u = {tr.speed_m_s:g} m/s, "
           f"climb {tr.climb_m_s:g} m/s (max residual {tr.residual:.1e})", ""]
    keys = list(d)
    for i in range(0, len(keys), 3):
        out.append("   ".join(f"{k:>10} = {d[k]:10.5f}" for k in keys[i:i + 3]))
    o = tr.outputs
    out += ["", f"main-rotor thrust {o['T_mr']:.2f} N, torque {o['Q_mr']:.2f} N m, "
            f"lambda0 {o['lambda0']:.5f}, V_imr {o['V_imr']:.3f} m/s, tail thrust {o['Y_tr']:.3f} N",
            "", "Natural modes (11-state model)", format_modes(ms), "",
            format_matrix("A", lin.A, lin.states, lin.states), "",
            format_matrix("B", lin.B, lin.states, ("d_lon", "d_lat", "d_col", "d_r", "d_t"))]
    return "\n".join(out)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    opts = profile(args.profile)
    try:
        tr = trim(opts, args.speed, args.climb, altitude_m=args.altitude)
    except TrimError as exc:
        print(f"xcell-trim: {exc}", file=sys.stderr)
        return 3
    lin = linearise_thesis(tr, opts)
    ms = modes(lin.A)
    if args.json:
        json.dump(result_json(tr, lin, ms), sys.stdout)
        sys.stdout.write("\n")
    else:
        print(format_report(tr, lin, ms))
    return 0


if __name__ == "__main__":
    sys.exit(main())
