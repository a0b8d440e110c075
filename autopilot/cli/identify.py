"""``xcell-identify``: the thesis' online identification experiment on our model (issue 10).

    xcell-identify --condition hover|fwd10|fwd20 --case ideal|turbulence \
                   --method dm|mdm|rls --window 50|100|150 [--seed K] [--json]
    xcell-identify table [--out DIR] [--jobs N] [--seed K]

The first form runs the five single-axis 3211 runs of one flight condition and case
(:mod:`autopilot.identification.offline`), identifies with one method and window and prints
one JSON object ``{"condition", "case", "method", "window", "seed", "derivatives": {"X_u":
{"reference", "final", "n95", "n60", "n_steps"}, ...}}`` (``--json``: on one line; without it,
indented). The second runs the whole grid (3 conditions x 2 cases x 3 methods x 3 windows,
``--jobs`` worker processes, default 2; progress on stderr) and writes
``DIR/identification-results.md`` (our counts beside the thesis', spec §4.2) and PNGs of the
L = 150 estimate histories under ``DIR/identification/``. Exit status 2 on bad arguments.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import sys
import time

from autopilot.identification.offline import CASES, CONDITIONS, ExperimentSettings, run_condition
from autopilot.identification.online import METHODS, WINDOWS


def _run_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="xcell-identify", description=__doc__.split("\n")[0])
    ap.add_argument("--condition", required=True, choices=CONDITIONS)
    ap.add_argument("--case", required=True, choices=CASES)
    ap.add_argument("--method", required=True, choices=METHODS)
    ap.add_argument("--window", required=True, type=int, choices=WINDOWS)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", action="store_true", help="one compact JSON line")
    return ap


def _table_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="xcell-identify table", description="run the whole grid, write the tables")
    ap.add_argument("--out", default="docs", help="output directory (default docs)")
    ap.add_argument("--jobs", type=int, default=2, help="worker processes (default 2)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--windows", default="50,100,150", help=argparse.SUPPRESS)
    ap.add_argument("--conditions", default=",".join(CONDITIONS), help=argparse.SUPPRESS)
    ap.add_argument("--no-plots", action="store_true")
    return ap


def _grid_job(job: tuple) -> list[dict]:
    """One (condition, case): simulate its runs once, identify with every method and window."""
    condition, case, seed, windows = job
    runs: dict = {}
    out = []
    for method in METHODS:
        for window in windows:
            t0 = time.perf_counter()
            res = run_condition(condition, case, method, window, seed, ExperimentSettings(), runs,
                                keep_history=(window == max(windows)))
            res["cpu_s"] = round(time.perf_counter() - t0, 2)
            out.append(res)
    return out


def run_grid(seed: int = 0, jobs: int = 2, windows: tuple[int, ...] = WINDOWS,
             conditions: tuple[str, ...] = CONDITIONS, progress=None) -> list[dict]:
    """Every (condition, case, method, window) result (with histories at the largest window)."""
    work = [(c, k, seed, tuple(windows)) for c in conditions for k in CASES]
    results: list[dict] = []
    t0 = time.perf_counter()
    if jobs <= 1:
        it = map(_grid_job, work)
        pool = None
    else:
        pool = mp.get_context("spawn").Pool(min(jobs, len(work)))
        it = pool.imap_unordered(_grid_job, work)
    try:
        for i, res in enumerate(it, 1):
            results.extend(res)
            if progress is not None:
                progress(f"[{i}/{len(work)}] {res[0]['condition']} {res[0]['case']} done "
                         f"({time.perf_counter() - t0:.0f} s)")
    finally:
        if pool is not None:
            pool.close()
            pool.join()
    return results


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] == "table":
        args = _table_parser().parse_args(argv[1:])
        from autopilot.cli.identify_report import write_report

        windows = tuple(int(w) for w in args.windows.split(","))
        conditions = tuple(args.conditions.split(","))
        t0 = time.perf_counter()
        results = run_grid(args.seed, max(1, args.jobs), windows, conditions,
                           progress=lambda s: print(s, file=sys.stderr, flush=True))
        wall = time.perf_counter() - t0
        os.makedirs(args.out, exist_ok=True)
        path = write_report(results, args.out, plots=not args.no_plots, wall_s=wall, seed=args.seed,
                            command="xcell-identify " + " ".join(argv))
        print(path)
        return 0
    args = _run_parser().parse_args(argv)
    res = run_condition(args.condition, args.case, args.method, args.window, args.seed)
    print(json.dumps(res, indent=None if args.json else 1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
