"""``shearband converge CASE [--method M] -o OUT``: the convergence study a user runs on a case."""

from __future__ import annotations

import argparse
from pathlib import Path

from ._common import add_outdir_argument, outdir, summary


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "converge",
        help="refine a method's resolution or tolerance in steps and judge the convergence",
        description="Refine the method's resolution (or, without one, its tolerance) in steps. "
        "Prints and writes OUT/convergence.csv (A, r_half, max change of V against the finest "
        "run, error estimate, observed order or rate) and OUT/convergence.png, and says plainly "
        "when the sequence is not converging. Exit code 0 converging, 1 not converging, 2 bad "
        "input (nothing written).",
    )
    p.add_argument("case", type=Path, help="the case file (TOML)")
    p.add_argument("--method", default=None, help="the method (default: the case's, auto resolved)")
    add_outdir_argument(p, "out/<case name>/converge")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from .. import load_case
    from ..bench._charts import convergence_png
    from ..bench._converge import converge, resolve_method
    from ..io import output_set

    out = outdir(args, Path("out") / args.case.stem / "converge")
    case = load_case(args.case)
    method = resolve_method(case, args.method)
    result, _ = converge(case, method)
    x = np.array([r.value for r in result.rows])
    label = result.rows[0].setting.partition("=")[0] if result.kind != "exact" else "run"
    verdict = result.verdict if len(result.verdict) <= 90 else result.verdict[:87] + "..."
    png = convergence_png(f"{args.case.name}: {method}\n{verdict}", x,
                          np.array([max(r.change_A, r.change_V) for r in result.rows]),
                          np.array([r.error_estimate for r in result.rows]), label,
                          logx=result.kind == "tolerance" or result.rate_name == "order")
    with output_set(out) as files:
        files.text("convergence.csv", result.csv())
        files.bytes("convergence.png", png)
    print(result.table())
    status = "converging" if result.converging else "NOT CONVERGING"
    why = result.verdict.removeprefix(f"{status}: ")
    # An exact method has nothing to refine: its verdict says so ("refining its exact" did not).
    what = method if result.kind == "exact" else f"{method}, refining its {result.kind}"
    summary(args, args.case, status, f"{what}: {why}", out)
    return 0 if result.converging else 1
