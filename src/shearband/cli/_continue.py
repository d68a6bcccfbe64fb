"""``shearband continue CASE --param KEY --to VALUE``: follow a branch of the coupled steady state."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ._common import add_outdir_argument, error_line, outdir, summary


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "continue",
        help="follow the coupled steady state in one case key; write branch.csv, branch.json, branch.png",
        description="Pseudo-arclength continuation of the coupled steady state of a case file in one "
        "numeric key of [density] or [p0] (e.g. density.delta_phi), from the case's value to --to, "
        "on spectral's collocation nodes, turning around folds. Writes OUTDIR/branch.csv "
        "(value,A,r_half,r_1e,phi_wall,status[,stable]), OUTDIR/branch.json (case, key, folds, "
        "settings) and OUTDIR/branch.png, each atomically. Exit code 0 when the branch reached the "
        "target, 1 when it ended before (outputs written, the reason recorded), 2 on bad input "
        "(nothing written).",
    )
    p.add_argument("case", type=Path, help="the case file (TOML), with [density] profile = 'coupled'")
    p.add_argument("--param", required=True, metavar="KEY", help="the dotted key to follow, e.g. density.delta_phi")
    p.add_argument("--to", required=True, type=float, metavar="VALUE", help="the target value of KEY")
    p.add_argument("--step", type=float, default=None, metavar="H",
                   help="first step in units of KEY (default: |to - start| / 20)")
    p.add_argument("--max-steps", type=int, default=200, metavar="N", help="most steps, rejected ones included (200)")
    p.add_argument("--stability", action="store_true",
                   help="leading eigenvalue of the linearised transient equation at each point")
    p.add_argument("--rtol", type=float, default=None, help="override [solver] rtol")
    add_outdir_argument(p, "out/<case name>")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from .. import load_case
    from .._continuation import continuation
    from ..io._branch import write_branch

    out = outdir(args, Path("out") / args.case.stem)
    case = load_case(args.case)
    branch = continuation(case, args.param, args.to, step=args.step, max_steps=args.max_steps,
                          stability=args.stability, rtol=args.rtol)
    write_branch(branch, out)
    folds = ", ".join(f"{f.value:.10g}" for f in branch.folds) or "none"
    summary(args, args.case, branch.end.name,
            f"{args.param} {branch.start:g} -> {branch.to:g}, {len(branch.value)} points, folds at "
            f"{folds}, {branch.stats['wall_time_s']:.3g} s", out)
    if not branch.success:
        sys.stderr.write(error_line(f"shearband continue: the branch ended early: {branch.message}"))
        return 1
    return 0
