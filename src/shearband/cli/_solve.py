"""``shearband solve CASE``: solve one case and write its profile, summary and chart."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "solve",
        help="solve a case file and write profile.csv, summary.json and profile.png",
        description="Solve the velocity profile of a case file. Writes OUTDIR/profile.csv "
        "(r,V,P,phi,p0), OUTDIR/summary.json and OUTDIR/profile.png, each atomically. "
        "Exit code 0 on success, 1 when the solver did not converge or the steady state is not "
        "unique (outputs written, status recorded), 2 on bad input (nothing written).",
    )
    p.add_argument("case", type=Path, help="the case file (TOML)")
    p.add_argument("-o", "--outdir", type=Path, default=None,
                   help="output directory (default: out/<case name>)")
    p.add_argument("--method", default=None, help="override [solver] method (default: the case's)")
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
    from .. import Status, load_case, solve
    from ..io import write_profile

    case = load_case(args.case)
    sol = solve(case, method=args.method, rtol=args.rtol, throw=False)
    outdir = args.outdir if args.outdir is not None else Path("out") / args.case.stem
    write_profile(sol, case, outdir)
    line = (f"{args.case}: {sol.method} ({sol.method_reason}): {sol.status.name}; "
            f"A = {sol.A:.12g}, r_half = {sol.r_half:.10g}, r_1e = {sol.r_1e:.10g}, "
            f"error estimate {sol.error_estimate:.2g}, {sol.stats.wall_time_s * 1e3:.3g} ms -> {outdir}")
    print(line)
    if sol.status is Status.non_unique:
        sys.stderr.write(f"shearband solve: {sol.method}: {sol.message}\n")
        return 1
    if not sol.success:
        sys.stderr.write(f"shearband solve: {sol.method} did not converge: {sol.message}\n")
        return 1
    return 0
