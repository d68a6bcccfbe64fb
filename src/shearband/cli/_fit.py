"""``shearband fit CASE --data measured.csv --free KEYS -o OUT``: fit the model to a profile."""

from __future__ import annotations

import argparse
import io
import math
import sys
from pathlib import Path
from typing import Any

from ..errors import CaseFileError, ConvergenceError, DataFileError
from ._common import add_outdir_argument, error_line, outdir, summary


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "fit",
        help="least-squares fit of case parameters to a measured V(r)",
        description="Fit the free dotted keys of CASE to a measured velocity profile (CSV "
        "columns r,V or r,V,sigma). Writes OUT/fit.json (params, stderr, covariance, "
        "correlation, cost, nfev, the Jacobian used, success, residuals), OUT/fit.csv and "
        "OUT/fit.png. With sigma the uncertainties are absolute; without, scaled by the "
        "reduced chi-square. Exit 0 on a converged fit, 1 when the optimizer did not report "
        "success, 2 on bad input (nothing written).",
    )
    p.add_argument("case", type=Path, help="the case file (TOML) holding the starting values")
    p.add_argument("--data", type=Path, required=True, help="measured profile (CSV r,V[,sigma])")
    p.add_argument("--free", required=True,
                   help="comma-separated dotted keys to fit, e.g. p0.p0_ref,density.delta_phi")
    p.add_argument("--bounds", nargs="*", default=[], metavar="KEY=LO:HI",
                   help="bounds of free keys (default: the range the case validation allows)")
    add_outdir_argument(p, "", required=True)
    p.set_defaults(run=run)


#: The largest measured |V| (wall speeds) a fit accepts. The model gives 0 <= V <= 1; this allows
#: any noise, while V = 1e308 overflowed the least-squares cost (and the chart's axis).
MAX_VELOCITY = 1e3


def check_velocities(data: Any) -> None:
    """DataFileError naming the file, column, value and row (by its r) for |V| > MAX_VELOCITY."""
    import numpy as np

    big = np.flatnonzero(np.abs(data.V) > MAX_VELOCITY)
    if big.size:
        k = int(big[0])
        raise DataFileError(f"{data.source}: column V at r = {float(data.r[k])!r}: "
                            f"{float(data.V[k])!r}: "
                            f"expected a velocity in wall speeds, |V| <= {MAX_VELOCITY:g} (the "
                            "model gives 0 <= V <= 1)")


def parse_bounds(items: list[str]) -> dict[str, tuple[float, float]]:
    """``key=lo:hi`` items (either end may be empty or inf) -> {key: (lo, hi)}."""
    out = {}
    for item in items:
        key, eq, rest = item.partition("=")
        lo_s, colon, hi_s = rest.partition(":")
        try:
            if not (eq and colon and key):
                raise ValueError
            lo = float(lo_s) if lo_s.strip() else -math.inf
            hi = float(hi_s) if hi_s.strip() else math.inf
        except ValueError:
            raise CaseFileError(f"--bounds {item!r}: expected KEY=LO:HI, e.g. "
                                "density.delta_phi=0:0.05", key=key or item) from None
        out[key.strip()] = (lo, hi)
    return out


def run(args: argparse.Namespace) -> int:
    from .. import load_case
    from ..io import output_set
    from ..study._data import load_measured
    from ..study._fit import fit_profile

    out = outdir(args, "")
    case = load_case(args.case)
    data = load_measured(args.data)
    check_velocities(data)
    free = [k.strip() for k in args.free.split(",") if k.strip()]
    try:
        result = fit_profile(case, data, free, parse_bounds(args.bounds))
    except ConvergenceError as exc:
        sys.stderr.write(error_line(f"shearband fit: a model solve failed during the fit: {exc}"))
        summary(args, args.case, "solver_failed", f"fit to {args.data}; nothing written", None)
        return 1
    report = {"case": str(args.case), "data": str(args.data), **result.to_json()}
    table = _table(data, result)
    png = plot_fit(case, data, result)
    with output_set(out) as files:
        files.json("fit.json", report)
        files.text("fit.csv", table)
        files.bytes("fit.png", png)
    line = ", ".join(f"{k} = {v:.8g} +- {result.stderr[k]:.2g}" for k, v in result.params.items())
    summary(args, args.case, "success" if result.success else "not_converged",
            f"fit to {args.data} ({len(data.r)} points): {line}; chi2/dof = "
            f"{result.reduced_chi2:.3g}; jacobian: {result.jacobian.split(' (')[0]}", out)
    return 0 if result.success else 1


def _table(data: Any, result: Any) -> str:
    import numpy as np

    sigma = data.sigma if data.sigma is not None else np.full(len(data.r), np.nan)
    buf = io.StringIO()
    np.savetxt(buf, np.column_stack([data.r, data.V, sigma, result.V_fit, result.residuals]),
               delimiter=",", header="r,V,sigma,V_fit,residual", comments="", fmt="%.17g")
    return buf.getvalue()


def plot_fit(case: Any, data: Any, result: Any) -> bytes:
    """PNG: data (with error bars), the fitted V(r) and the normalised residuals."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from .. import solve

    best = case.with_values(result.params)
    r = np.linspace(0.0, float(data.r[-1]) * 1.05, 400)
    V = solve(best, throw=False).velocity(r)
    fig, (ax, ax_res) = plt.subplots(2, 1, figsize=(7, 6.5), sharex=True, layout="constrained",
                                     gridspec_kw={"height_ratios": [3, 1]})
    if data.sigma is not None:
        ax.errorbar(data.r, data.V, yerr=data.sigma, fmt="o", ms=3, label="data")
    else:
        ax.plot(data.r, data.V, "o", ms=3, label="data")
    label = "\n".join(f"{k} = {v:.6g} ± {result.stderr[k]:.2g}" for k, v in result.params.items())
    ax.plot(r, V, "-", label=f"fit ({result.method})\n{label}")
    ax.set(ylabel="V / V0", title=f"{Path(case.source).name}: fit to {Path(data.source).name}")
    ax.legend(fontsize=8)
    ax_res.axhline(0.0, color="k", lw=0.8)
    ax_res.plot(data.r, result.residuals, "o", ms=3)
    ax_res.set(xlabel="r / d_g", ylabel="(V_fit - V)/sigma" if data.sigma is not None
               else "V_fit - V")
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return buf.getvalue()
