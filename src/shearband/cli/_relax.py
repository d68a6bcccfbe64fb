"""``shearband relax CASE -o OUT``: run the transient scene, write relax.nc and relax.png."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ._common import add_outdir_argument, error_line, outdir, summary


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "relax",
        help="run a case's [transient] scene and write relax.nc and relax.png",
        description="Run the transient dilatancy scene of a case file (its [transient] table, "
        "coupled density): phi(r, t) and V(r, t) from phi = phi_inf at t = 0. Writes "
        "OUTDIR/relax.nc (xarray/netCDF: phi and V over t and r, r_half and A over t) and "
        "OUTDIR/relax.png, each atomically. Exit code 0 on success, 1 when the time "
        "integration failed (outputs written, status recorded), 2 on bad input (nothing "
        "written).",
    )
    p.add_argument("case", type=Path, help="the case file (TOML) with a [transient] table")
    add_outdir_argument(p, "out/<case name>")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from .. import load_case
    from .._transient import relax
    from ..io._relax import write_relax

    out = outdir(args, Path("out") / args.case.stem)
    case = load_case(args.case)
    result = relax(case, throw=False)
    write_relax(result, case, out)
    r_half = (f"r_half {result.r_half[0]:.6g} to {result.r_half[-1]:.6g} d_g"
              if len(result.t) else "no snapshot")
    summary(args, args.case, result.status.name,
            f"pypde transient; {result.message}; {r_half}, {result.stats.wall_time_s:.3g} s", out)
    if not result.success:
        sys.stderr.write(error_line(f"shearband relax: the transient run failed: {result.message}"))
        return 1
    return 0
