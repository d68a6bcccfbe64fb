"""``shearband forces`` outputs: forces.csv, spectrum.csv, forces.json and forces.png."""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

import numpy as np

from .._case import Case
from .._interrupt import immediate
from ..forces import ForceStatistics
from ._atomic import output_set
from ._figure import png_bytes

__all__ = ["csv_text", "force_grid", "plot_forces", "write_forces"]

#: forces.csv runs up to the force whose survival probability is this small.
CSV_LEVEL = 1e-9


def csv_text(header: str, *columns: np.ndarray) -> str:
    """A CSV table of ``columns`` with a one-line ``header`` (full float64 precision)."""
    buf = io.StringIO()
    np.savetxt(buf, np.column_stack(columns), delimiter=",", header=header, comments="",
               fmt="%.17g")
    return buf.getvalue()


def force_grid(stats: ForceStatistics, n: int = 2001) -> np.ndarray:
    """Forces from 0 (kept only for D = 2, where rho(0) = P(0) is finite) to the 1e-9 quantile."""
    from ..forces._pdf import force_radius

    F_hi = force_radius(stats.solution, CSV_LEVEL) ** (stats.dimension - 1.0)
    F = np.linspace(0.0, F_hi, n)
    return F if stats.dimension == 2.0 else F[1:]


def write_forces(stats: ForceStatistics, case: Case, outdir: str | Path,
                 extra: dict[str, Any] | None = None) -> list[Path]:
    """Write forces.csv (F,rho), spectrum.csv (omega,Q), forces.json and forces.png."""
    from .. import __version__

    outdir = Path(outdir)
    F = force_grid(stats)
    spec = stats.spectrum
    summary = {
        "case": case.source,
        "dimension": stats.dimension,
        "kernel": case.model.kernel,
        "p0_law": case.model.p0.name,
        "density": case.model.density.name,
        **stats.summary(),
        "units": {"F": "force released by one slipping grain", "omega": "1/tau0",
                  "Q": "two-sided angular spectrum: Integral_{-inf}^{inf} Q dw = variance; "
                       "one-sided PSD in ordinary frequency G(f) = 4 pi Q(2 pi f)"},
        "version": __version__,
        **(extra or {}),
    }
    # Render everything first: a failure writes nothing.
    with immediate():
        texts = (csv_text("F,rho", F, stats.pdf.rho(F)), csv_text("omega,Q", spec.omega, spec.Q))
        png = plot_forces(stats, case)
        paths = [outdir / n for n in ("forces.csv", "spectrum.csv", "forces.json", "forces.png")]
        with output_set(outdir) as out:
            out.text("forces.csv", texts[0])
            out.text("spectrum.csv", texts[1])
            out.json("forces.json", summary)
            out.bytes("forces.png", png)
    return paths


def plot_forces(stats: ForceStatistics, case: Case) -> bytes:
    """PNG: rho(F) (log axis) with the same-mean exponential; Q(w) log-log with both asymptotes."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pdf, spec, lay = stats.pdf, stats.spectrum, stats.layers
    fig, (ax_f, ax_q) = plt.subplots(1, 2, figsize=(11, 4.5), layout="constrained")
    F = force_grid(stats)
    ax_f.semilogy(F, pdf.rho(F), label="rho(F) (integral over r)")
    ax_f.semilogy(F, pdf.rho_exp(F), "k--", lw=1, label=f"exp(-F/F0)/F0, F0 = {pdf.F0:.4g}")
    # The layer pmf as a density: mass of layer i spread over its force range [F(i), F(i+1)).
    widths = np.diff((np.arange(lay.n + 1.0)) ** (stats.dimension - 1.0))
    inside = lay.F <= F[-1]
    ax_f.semilogy(lay.F[inside], (lay.pmf / widths)[inside], ".", ms=4, color="C1",
                  label="grain layers (pmf / layer force width)")
    ax_f.set(xlabel="F (one-grain forces)", ylabel="rho(F)",
             title=f"force PDF: max |rho/rho_exp - 1| = {pdf.max_rel_departure:.2g}, "
                   f"KL = {pdf.kl_divergence:.2g}")
    ax_f.legend(fontsize=8)
    w = spec.omega
    ax_q.loglog(w, spec.Q, label="Q(w) = Integral Q_r dr")
    ax_q.loglog(w, lay.spectrum(w), ":", color="C1", label=f"sum over {lay.n} layers")
    ax_q.axhline(spec.Q0, color="k", ls="--", lw=1, label=f"Q(0) = {spec.Q0:.4g}")
    high = w > 0.1 * spec.crossover
    ax_q.loglog(w[high], spec.c_inf / w[high] ** 2, "k-.", lw=1,
                label=f"c/w^2, c = {spec.c_inf:.4g}")
    ax_q.axvline(spec.crossover, color="0.6", lw=1,
                 label=f"crossover w_c = {spec.crossover:.4g}")
    ax_q.set(xlabel="w (1/tau0)", ylabel="Q(w) (paper normalisation)", title="power spectrum",
             ylim=(spec.Q[-1] / 3, spec.Q0 * 3))
    ax_q.legend(fontsize=8)
    fig.suptitle(f"{Path(case.source).name}: D = {stats.dimension:g}, {case.model.kernel} "
                 f"kernel, {stats.solution.method}")
    return png_bytes(fig)
