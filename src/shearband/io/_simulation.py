"""``shearband simulate`` outputs: the streamed signal, sim_spectrum.csv, peaks.csv, json, png."""

from __future__ import annotations

import contextlib
import io
import zipfile
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from .._interrupt import immediate
from ..forces import Simulation
from ._atomic import OutputSet, output_set
from ._figure import png_bytes
from ._forces import csv_text

__all__ = ["npz_stream", "plot_simulation", "write_simulation"]


@contextlib.contextmanager
def npz_stream(target: str | Path, name: str, length: int,
               extras: Callable[[], Mapping[str, np.ndarray]] | None = None,
               ) -> Iterator[Callable[[np.ndarray], None]]:
    """Stream a 1-D float64 array ``name`` of ``length`` values into the .npz file ``target``.

    Yields ``write(chunk)``; the chunks must add up to ``length`` values. The .npy member is
    written piece by piece (memory stays bounded) and the small arrays ``extras()`` returns at
    the end are added (readable with ``numpy.load``). ``target`` is written in place: give it a
    staged path (:meth:`OutputSet.path`) for the file to appear atomically with its set.
    """
    written = 0
    with zipfile.ZipFile(target, "w", allowZip64=True) as zf:
        with zf.open(f"{name}.npy", "w", force_zip64=True) as member:
            header = {"descr": "<f8", "fortran_order": False, "shape": (length,)}
            np.lib.format.write_array_header_2_0(member, header)

            def write(chunk: np.ndarray) -> None:
                nonlocal written
                written += chunk.size
                member.write(np.ascontiguousarray(chunk, dtype="<f8").tobytes())

            yield write
        if written != length:
            raise ValueError(f"npz_stream: {written} values written, {length} declared")
        for key, value in (extras() if extras is not None else {}).items():
            buf = io.BytesIO()
            np.lib.format.write_array(buf, np.asarray(value))
            zf.writestr(f"{key}.npy", buf.getvalue())


def write_simulation(sim: Simulation, outdir: str | Path | OutputSet,
                     extra: dict[str, Any] | None = None) -> list[Path]:
    """Write sim_spectrum.csv (omega,Q_sim,Q_theory,...), peaks.csv, simulation.json and .png.

    ``Q_theory`` is the layer sum of the simulated pulse shape, bin-averaged and aliased like the
    sampled signal (what the Welch estimate converges to); ``Q_layers`` the same sum without
    sampling; ``Q_other`` the sampled layer sum of the other pulse shape, for comparison.
    Given an OutputSet, the files join it (published when the set is).
    """
    base = Path(outdir.outdir if isinstance(outdir, OutputSet) else outdir)
    other = "fixed" if sim.pulses == "exponential" else "exponential"
    lay = sim.layers
    with immediate():
        spectrum_csv = csv_text("omega,Q_sim,Q_theory,Q_layers,Q_other", sim.omega, sim.Q_sim,
                                sim.theory(), lay.spectrum(sim.omega, sim.pulses), sim.theory(other))
        expected = sim.counts.sum() * lay.pmf
        peaks_csv = csv_text("layer_r,F,P,count,expected", lay.r, lay.F, lay.P,
                             sim.counts.astype(float), expected)
        summary = {**sim.summary(), "other_pulses": other, **(extra or {})}
        png = plot_simulation(sim)
        paths = [base / n for n in ("sim_spectrum.csv", "peaks.csv", "simulation.json",
                                    "simulation.png")]
        with output_set(outdir) as out:
            out.text("sim_spectrum.csv", spectrum_csv)
            out.text("peaks.csv", peaks_csv)
            out.json("simulation.json", summary)
            out.bytes("simulation.png", png)
    return paths


def plot_simulation(sim: Simulation) -> bytes:
    """PNG: Welch spectrum vs theory (both pulse shapes), peak heights vs pmf, the signal."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    lay = sim.layers
    other = "fixed" if sim.pulses == "exponential" else "exponential"
    fig, (ax_q, ax_h, ax_s) = plt.subplots(1, 3, figsize=(15, 4.5), layout="constrained")
    # From bin 3 on (the lowest bins carry the dip of the per-segment mean removal).
    w, q_sim = sim.omega[3:], sim.Q_sim[3:]
    ax_q.loglog(w, q_sim, color="C0", lw=2.5, alpha=0.5, label=f"simulation ({sim.pulses} pulses)")
    ax_q.loglog(w, sim.theory()[3:], "k", lw=0.8, label="theory: layer sum (sampled)")
    ax_q.loglog(w, sim.theory(other)[3:], "--", color="C3", lw=1,
                label=f"theory for {other} pulses")
    # The fixed-pulse spectrum vanishes at w = 2 pi k: keep the axis on the simulated range.
    q = q_sim[q_sim > 0]
    ax_q.set(xlabel="w (1/tau0)", ylabel="Q(w) (paper normalisation)",
             title=f"Welch spectrum, K = {sim.n_segments} segments",
             ylim=(q.min() / 5, q.max() * 3))
    ax_q.legend(fontsize=8)
    total = sim.counts.sum()
    seen = sim.counts > 0
    ax_h.semilogy(lay.F[seen], sim.counts[seen] / total, "o", ms=4, label="simulated peaks")
    ax_h.semilogy(lay.F, lay.pmf, "k-", lw=1, label="layer pmf nu_i / sum nu")
    chi2, p, dof = sim.peak_test()
    ax_h.set(xlabel="peak height F (one-grain forces)", ylabel="fraction of peaks",
             title=f"{total} peaks; chi2 = {chi2:.1f} ({dof} dof), p = {p:.2g}",
             ylim=(0.3 / max(total, 1), 1.0),
             xlim=(0, 1.1 * lay.F[seen].max() if seen.any() else None))
    ax_h.legend(fontsize=8)
    t = np.arange(sim.head.size) * sim.dt
    ax_s.plot(t, sim.head, lw=0.6)
    ax_s.axhline(sim.expected_mean, color="k", ls="--", lw=1,
                 label=f"expected mean {sim.expected_mean:.4g}")
    ax_s.set(xlabel="t (tau0)", ylabel="F(t) (one-grain forces)",
             title=f"signal (time average {sim.mean_signal:.4g} +- {sim.mean_se:.2g})")
    ax_s.legend(fontsize=8)
    fig.suptitle(f"{lay.n} layers, duration {sim.duration:g} tau0, dt = {sim.dt:g}, "
                 f"seed {sim.seed}")
    return png_bytes(fig)
