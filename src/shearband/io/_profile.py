"""``shearband solve`` outputs: profile.csv, summary.json and profile.png."""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

import numpy as np

from .._case import Case
from .._interrupt import immediate
from .._result import Solution
from ._atomic import output_set

__all__ = ["write_profile"]


def profile_csv(sol: Solution) -> str:
    """The profile table: columns r (d_g), V (V0), P (1/tau0 per d_g), phi, p0."""
    buf = io.StringIO()
    table = np.column_stack([sol.r, sol.V, sol.P, sol.phi, sol.p0])
    np.savetxt(buf, table, delimiter=",", header="r,V,P,phi,p0", comments="", fmt="%.17g")
    return buf.getvalue()


def write_profile(sol: Solution, case: Case, outdir: str | Path, extra: dict[str, Any] | None = None) -> list[Path]:
    """Write profile.csv, summary.json and profile.png into ``outdir``; return the paths."""
    from .. import __version__

    outdir = Path(outdir)
    summary = {
        "case": case.source,
        **sol.summary(),
        "dimension": case.model.dimension,
        "kernel": case.model.kernel,
        "p0_law": case.model.p0.name,
        "density": case.model.density.name,
        "version": __version__,
        **(extra or {}),
    }
    # Everything is rendered before the first file is written: a failure writes nothing.
    with immediate():
        csv_text, png = profile_csv(sol), plot_profile(sol, case)
        paths = [outdir / "profile.csv", outdir / "summary.json", outdir / "profile.png"]
        with output_set(outdir) as out:
            out.text("profile.csv", csv_text)
            out.json("summary.json", summary)
            out.bytes("profile.png", png)
    return paths


def plot_profile(sol: Solution, case: Case) -> bytes:
    """PNG: V on linear and log axes, P, and phi with p0, against r; the closed form overlaid."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    model = case.model
    r = sol.r
    fig, axes = plt.subplots(2, 2, figsize=(9, 6.5), layout="constrained")
    (ax_v, ax_log), (ax_p, ax_phi) = axes
    ax_v.plot(r, sol.V, label=sol.method)
    positive = sol.V > 0
    ax_log.semilogy(r[positive], sol.V[positive], label=sol.method)
    log_p0 = model.uniform_log_p0
    if log_p0 is not None:
        exact = np.exp(r ** (model.dimension - 1.0) * log_p0)
        for ax in (ax_v, ax_log):
            ax.plot(r, exact, "k--", lw=1, label="p0^(r^(D-1)) (closed form)")
    ax_v.set(xlabel="r / d_g", ylabel="V / V0", title="velocity")
    ax_log.set(xlabel="r / d_g", ylabel="V / V0", title="velocity (log)")
    finite = np.isfinite(sol.P)
    ax_p.plot(r[finite], sol.P[finite])
    ax_p.set(xlabel="r / d_g", ylabel="P  (1/tau0 per d_g)", title="fracture rate P(r)")
    if np.all(np.isfinite(sol.phi)):
        ax_phi.plot(r, sol.phi, color="C2")
        ax_phi.set_ylabel("phi", color="C2")
    else:
        ax_phi.text(0.5, 0.5, "no density given (constant p0)", ha="center", transform=ax_phi.transAxes)
    ax_p0 = ax_phi.twinx()
    ax_p0.plot(r, sol.p0, color="C3")
    ax_p0.set_ylabel("p0", color="C3")
    ax_phi.set(xlabel="r / d_g", title="packing fraction and p0")
    ax_v.legend(fontsize=8)
    fig.suptitle(f"{Path(case.source).name}: D = {model.dimension:g}, {model.kernel} kernel, "
                 f"{sol.method}, A = {sol.A:.6g}, r_half = {sol.r_half:.4g}")
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return buf.getvalue()
