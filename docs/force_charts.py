"""Regenerate the charts and the tables of docs/forces.md.

    PYTHONPATH=src python docs/force_charts.py

Writes docs/forces_pdf.png, docs/forces_spectrum.png, docs/forces_layers.png and
docs/forces_simulation.png, and prints the tables quoted in docs/forces.md (Markdown).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

import shearband as sb
from shearband.forces import force_statistics, simulate
from shearband.io import write_bytes
from shearband.io._figure import png_bytes

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
CASES = ["uniform_2d", "dilatancy_gaussian_2d_hemisphere", "uniform_3d",
         "dilatancy_exponential_3d"]
#: Each dilatancy case and the uniform case with the same bulk p0 (its p0_ref).
PAIRS = {"dilatancy_gaussian_2d_hemisphere": "uniform_2d",
         "dilatancy_exponential_3d": "uniform_3d"}


def save(fig, name: str) -> None:
    write_bytes(DOCS / name, png_bytes(fig, dpi=100))


def main() -> None:
    stats = {}
    omega = np.geomspace(1e-4, 1e4, 401)  # one grid for all cases, so that ratios make sense
    for name in CASES:
        case = sb.load_case(ROOT / "cases" / f"{name}.toml")
        stats[name] = force_statistics(sb.solve(case), case.model.dimension, omega)

    print("| case | method | F0 | max abs(rho/rho_exp - 1) (bulk) | L1 | KL (nats) | Q0 | c_inf "
          "| omega_c |")
    print("|---|---|---|---|---|---|---|---|---|")
    for name, s in stats.items():
        p, q = s.pdf, s.spectrum
        print(f"| {name} | {s.solution.method} | {p.F0:.6g} | {p.max_rel_departure:.3g} | "
              f"{p.l1_distance:.3g} | {p.kl_divergence:.3g} | {q.Q0:.6g} | {q.c_inf:.6g} | "
              f"{q.crossover:.5g} |")
    print()
    print("| case | layers | Q0 sum/int - 1 | c_inf | variance | max over w | F0 (peaks) "
          "| sum P_i - 1 | pulses per tau0 |")
    print("|---|---|---|---|---|---|---|---|---|")
    for name, s in stats.items():
        c = s.layer_vs_integral
        print(f"| {name} | {c['layers']} | {c['Q0']:.3g} | {c['c_inf']:.3g} | "
              f"{c['variance']:.3g} | {c['Q_max']:.3g} | {c['F0']:.3g} | {c['rate']:.3g} | "
              f"{c['pulse_rate']:.4g} |")
    print()
    print("| dilatancy case / uniform | F0 ratio | Q0 ratio | c_inf ratio | omega_c ratio |")
    print("|---|---|---|---|---|")
    for dil, uni in PAIRS.items():
        a, b = stats[dil], stats[uni]
        print(f"| {dil} / {uni} | {a.pdf.F0 / b.pdf.F0:.5f} | "
              f"{a.spectrum.Q0 / b.spectrum.Q0:.5f} | "
              f"{a.spectrum.c_inf / b.spectrum.c_inf:.5f} | "
              f"{a.spectrum.crossover / b.spectrum.crossover:.5f} |")

    # rho(F): the PDF on a log axis, and rho/rho_exp against F/F0.
    fig, (ax_l, ax_r) = plt.subplots(1, 2, figsize=(11, 4.2), layout="constrained")
    for i, (name, s) in enumerate(stats.items()):
        p = s.pdf
        F = np.linspace(0.0, p.F_bulk * 1.5, 1500)[1:]
        ax_l.semilogy(F / p.F0, p.F0 * p.rho(F), color=f"C{i}", label=name)
        ax_r.plot(F / p.F0, p.rho(F) / p.rho_exp(F) - 1.0, color=f"C{i}", label=name)
    x = np.linspace(0, 10, 50)
    ax_l.semilogy(x, np.exp(-x), "k--", lw=1, label="exp(-F/F0)")
    ax_l.set(xlabel="F / F0", ylabel="F0 rho(F)", title="force PDF (scaled by its mean)")
    ax_r.axhline(0.0, color="k", lw=0.8)
    ax_r.set(xlabel="F / F0", ylabel="rho / rho_exp - 1",
             title="departure from the same-mean exponential")
    ax_l.legend(fontsize=8)
    ax_r.legend(fontsize=8)
    save(fig, "forces_pdf.png")

    # Q(w): scaled spectra, and the dilatancy/uniform ratio.
    fig, (ax_l, ax_r) = plt.subplots(1, 2, figsize=(11, 4.2), layout="constrained")
    for i, (name, s) in enumerate(stats.items()):
        q = s.spectrum
        ax_l.loglog(q.omega, q.Q / q.Q0, color=f"C{i}", label=name)
    for i, (dil, uni) in enumerate(PAIRS.items()):
        a, b = stats[dil].spectrum, stats[uni].spectrum
        ax_r.semilogx(a.omega, a.Q / b.Q, color=f"C{2 * i + 1}", label=f"{dil} / {uni}")
    ax_l.set(xlabel="w (1/tau0)", ylabel="Q(w) / Q(0)", title="power spectrum (scaled)",
             ylim=(1e-6, 2))
    ax_r.set(xlabel="w (1/tau0)", ylabel="Q_dilatancy / Q_uniform",
             title="what dilatancy does to Q(w)")
    ax_l.legend(fontsize=8)
    ax_r.legend(fontsize=8)
    save(fig, "forces_spectrum.png")

    # The layer sum against the paper's integral.
    fig, ax = plt.subplots(figsize=(6.5, 4.2), layout="constrained")
    for i, (name, s) in enumerate(stats.items()):
        q = s.spectrum
        ax.semilogx(q.omega, s.layers.spectrum(q.omega) / q.Q - 1.0, color=f"C{i}", label=name)
    ax.set(xlabel="w (1/tau0)", ylabel="Q_sum / Q_integral - 1",
           title="sum over one-grain layers vs the integral over r")
    ax.legend(fontsize=8)
    save(fig, "forces_layers.png")

    # Simulation against theory, both pulse shapes (uniform 2-D, 4e5 tau0 each).
    lay = stats["uniform_2d"].layers
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2), layout="constrained")
    for ax, pulses in zip(axes, ("exponential", "fixed"), strict=True):
        sim = simulate(lay, 4e5, dt=0.05, seed=2026, pulses=pulses)
        # From bin 3 on: the lowest bins carry the dip of the per-segment mean removal.
        w = sim.omega[3:]
        ax.loglog(w, sim.Q_sim[3:], color="C0", lw=2.5, alpha=0.5,
                  label=f"simulation, {pulses} pulses")
        ax.loglog(w, sim.theory()[3:], "k", lw=0.8, label=f"layer sum, {pulses} pulses")
        other = "fixed" if pulses == "exponential" else "exponential"
        ax.loglog(w, sim.theory(other)[3:], "--", color="C3", lw=1,
                  label=f"layer sum, {other} pulses")
        q = sim.Q_sim[3:]
        ax.set(xlabel="w (1/tau0)", ylabel="Q(w) (paper normalisation)",
               title=f"uniform_2d, {sim.n_segments} Welch segments",
               ylim=(q.min() / 5, 3 * q.max()))
        ax.legend(fontsize=8)
    save(fig, "forces_simulation.png")


if __name__ == "__main__":
    main()
