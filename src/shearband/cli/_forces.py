"""``shearband forces CASE``: the wall-force PDF and power spectrum of a solved case."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "forces",
        help="force PDF rho(F) and power spectrum Q(w) of a case: forces.csv, spectrum.csv, ...",
        description="Solve a case and compute its wall-force statistics (paper section 3): "
        "OUTDIR/forces.csv (F,rho), OUTDIR/spectrum.csv (omega,Q; omega in 1/tau0, Q two-sided "
        "with Integral Q dw = variance), OUTDIR/forces.json (F0, Q0, c_inf, the crossover, the "
        "departure of rho from exponential, the layer-sum comparison, the solver used) and "
        "OUTDIR/forces.png, each atomically. Exit code 0 on success, 1 when the profile did not "
        "converge (nothing written), 2 on bad input (nothing written).",
    )
    p.add_argument("case", type=Path, help="the case file (TOML)")
    p.add_argument("-o", "--outdir", type=Path, default=None,
                   help="output directory (default: out/<case name>)")
    p.add_argument("--method", default=None, help="override [solver] method (default: the case's)")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from .. import load_case, solve
    from ..forces import force_statistics
    from ..io import write_forces

    case = load_case(args.case)
    sol = solve(case, method=args.method, throw=False)
    if not sol.success:
        sys.stderr.write(f"shearband forces: {sol.method} did not converge ({sol.status.name}): "
                         f"{sol.message}; nothing written\n")
        return 1
    stats = force_statistics(sol, case.model.dimension)
    outdir = args.outdir if args.outdir is not None else Path("out") / args.case.stem
    write_forces(stats, case, outdir)
    pdf, spec = stats.pdf, stats.spectrum
    print(f"{args.case}: {sol.method}; F0 = {pdf.F0:.10g}, max |rho/rho_exp - 1| = "
          f"{pdf.max_rel_departure:.3g}, KL = {pdf.kl_divergence:.3g}; Q0 = {spec.Q0:.10g}, "
          f"c_inf = {spec.c_inf:.10g}, w_c = {spec.crossover:.6g} -> {outdir}")
    return 0
