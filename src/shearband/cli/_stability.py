"""``shearband stability -o OUT``: the stability map of every method over a grid of scenes."""

from __future__ import annotations

import argparse
import time

from ._common import add_outdir_argument, outdir, summary


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "stability",
        help="stability map: per method and cell, correct / reported failure / silently wrong",
        description="Run every registered method with its default options on a grid of p0 "
        "(0.3 .. 0.999), delta_phi (0 .. 0.08), rate_scale (0.001 .. 1), smoothing (0, 0.5, 2), "
        "D in {1.5, 2, 3} and the kernels, for a prescribed and a coupled density; check each "
        "success against the closed form or an independent reference, and each non-unique cell "
        "for the status non_unique; derive auto's rows from its fallback chain and the coverage "
        "table. Writes OUT/stability.csv, OUT/stability_<method>.png and OUT/stability.md. "
        "Exit code 1 when any cell is silently wrong.",
    )
    add_outdir_argument(p, "out/stability")
    p.add_argument("--reduced", action="store_true", help="the small grid of the test suite")
    p.add_argument("--methods", default=None, help="comma-separated methods (default: all)")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from ..bench._stability import FULL, REDUCED, run_stability
    from ..bench._stability_io import write_stability
    from . import EXIT_USAGE
    from ._bench import parse_methods

    methods, ok = parse_methods("stability", args.methods)
    if not ok:
        return EXIT_USAGE
    out = outdir(args, "out/stability")
    grid = REDUCED if args.reduced else FULL
    started = time.perf_counter()
    cells = run_stability(grid, methods)
    print(write_stability(cells, grid, out))
    wrong = sum(c.cls == "silently wrong" for c in cells)
    summary(args, "reduced grid" if args.reduced else "full grid",
            "silently_wrong" if wrong else "success",
            f"{len(cells)} cells, {wrong} silently wrong, {time.perf_counter() - started:.0f} s", out)
    return 1 if wrong else 0
