"""``shearband solve CASE``: solve one case and write its profile, summary and chart."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ._common import add_case_arguments, error_line, outdir, summary


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "solve",
        help="solve a case file and write profile.csv, summary.json and profile.png",
        description="Solve the velocity profile of a case file. Writes OUTDIR/profile.csv "
        "(r,V,P,phi,p0), OUTDIR/summary.json and OUTDIR/profile.png, each atomically. "
        "Exit code 0 on success, 1 when the solver did not converge or the steady state is not "
        "unique (outputs written, status recorded), 2 on bad input (nothing written).",
    )
    add_case_arguments(p, "out/<case name>")
    p.add_argument("--rtol", type=_tolerance, default=None, help="override [solver] rtol")
    p.set_defaults(run=run)


def _tolerance(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"invalid tolerance {text!r}: expected a number in (0, 1)") from None
    if not 0.0 < value < 1.0:
        raise argparse.ArgumentTypeError(f"invalid tolerance {text!r}: expected a number in (0, 1)")
    return value


def run(args: argparse.Namespace) -> int:
    from .. import load_case, solve
    from ..io import write_profile

    out = outdir(args, Path("out") / args.case.stem)
    case = load_case(args.case)
    sol = solve(case, method=args.method, rtol=args.rtol, throw=False)
    write_profile(sol, case, out)
    summary(args, args.case, sol.status.name,
            f"{sol.method} ({sol.method_reason}); A = {sol.A:.12g}, r_half = {sol.r_half:.10g}, "
            f"r_1e = {sol.r_1e:.10g}, error estimate {sol.error_estimate:.2g}, "
            f"{sol.stats.wall_time_s * 1e3:.3g} ms", out)
    if not sol.success:
        # non_unique is an answer (several steady states), not a failure to converge.
        what = "found no unique steady state" if sol.status.name == "non_unique" else "did not converge"
        sys.stderr.write(error_line(f"shearband solve: {sol.method} {what}: {sol.message}"))
        return 1
    return 0
