"""``shearband forces CASE``: the wall-force PDF and power spectrum of a solved case."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ._common import add_case_arguments, check_forces, error_line, outdir, solve_or_report, summary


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
    add_case_arguments(p, "out/<case name>")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from ..forces import force_statistics
    from ..io import write_forces

    out = outdir(args, Path("out") / args.case.stem)
    solved = solve_or_report(args)
    if solved is None:
        return 1
    case, sol = solved
    check_forces(case, sol)
    try:
        stats = force_statistics(sol, case.model.dimension)
    except ValueError as exc:  # e.g. a profile that never decays: no finite force range
        sys.stderr.write(error_line(f"shearband forces: {exc}; nothing written"))
        summary(args, args.case, "no_statistics", f"{sol.method}; nothing written", None)
        return 1
    write_forces(stats, case, out)
    pdf, spec = stats.pdf, stats.spectrum
    summary(args, args.case, "success",
            f"{sol.method}; F0 = {pdf.F0:.10g}, max |rho/rho_exp - 1| = "
            f"{pdf.max_rel_departure:.3g}, KL = {pdf.kl_divergence:.3g}; Q0 = {spec.Q0:.10g}, "
            f"c_inf = {spec.c_inf:.10g}, w_c = {spec.crossover:.6g}", out)
    return 0
