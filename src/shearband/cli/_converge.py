"""``shearband converge CASE [--method M] -o OUT``: the convergence study a user runs on a case."""

from __future__ import annotations

import argparse
from pathlib import Path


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
    p.add_argument("-o", "--outdir", type=Path, default=None,
                   help="output directory (default: out/<case name>/converge)")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from .. import load_case
    from ..bench._charts import convergence_png
    from ..bench._converge import converge, resolve_method
    from ..io import write_bytes, write_text

    case = load_case(args.case)
    method = resolve_method(case, args.method)
    result, _ = converge(case, method)
    outdir = args.outdir if args.outdir is not None else Path("out") / args.case.stem / "converge"
    x = np.array([r.value for r in result.rows])
    label = result.rows[0].setting.partition("=")[0] if result.kind != "exact" else "run"
    verdict = result.verdict if len(result.verdict) <= 90 else result.verdict[:87] + "..."
    png = convergence_png(f"{args.case.name}: {method}\n{verdict}", x,
                          np.array([max(r.change_A, r.change_V) for r in result.rows]),
                          np.array([r.error_estimate for r in result.rows]), label,
                          logx=result.kind == "tolerance" or result.rate_name == "order")
    print(f"{args.case}: {method}, refining its {result.kind}")
    print(result.table())
    print(result.verdict)
    write_text(outdir / "convergence.csv", result.csv())
    write_bytes(outdir / "convergence.png", png)
    print(f"-> {outdir}")
    return 0 if result.converging else 1
