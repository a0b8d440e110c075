"""``xcell-report``: the trim and natural-mode report of both profiles at 0, 10 and 20 m/s.

The README's main command runs this until the fleet mission exists.
"""

from __future__ import annotations

import argparse
import sys

from sitl.cli.trim import format_modes
from sitl.model.linearise import linearise_thesis, modes
from sitl.model.options import profile
from sitl.model.trim import TrimError, trim

ROWS = ("w", "phi", "theta", "a1", "b1", "delta_lon", "delta_lat", "delta_col", "delta_r", "delta_t")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="xcell-report", description=__doc__.split("\n")[0])
    ap.add_argument("--speeds", type=float, nargs="+", default=[0.0, 10.0, 20.0])
    ap.add_argument("--profiles", nargs="+", default=["physical", "thesis"])
    args = ap.parse_args(argv)
    for name in args.profiles:
        opts = profile(name)
        print(f"=== X-Cell 60, {name} profile ===")
        results = []
        for v in args.speeds:
            try:
                tr = trim(opts, v)
            except TrimError as exc:
                print(f"  {v:g} m/s: {exc}")
                continue
            results.append((v, tr, modes(linearise_thesis(tr, opts).A)))
        print(f"{'trim':>10}" + "".join(f"{v:>12g} m/s" for v, _, _ in results))
        for k in ROWS:
            print(f"{k:>10}" + "".join(f"{tr.as_dict()[k]:>16.5f}" for _, tr, _ in results))
        for k in ("T_mr", "Q_mr", "lambda0", "V_imr", "Y_tr"):
            print(f"{k:>10}" + "".join(f"{tr.outputs[k]:>16.4f}" for _, tr, _ in results))
        for v, _, ms in results:
            print(f"\nNatural modes at {v:g} m/s ({name})")
            print(format_modes(ms))
        print()
    return 0


if __name__ == "__main__":
    sys.exit(main())
