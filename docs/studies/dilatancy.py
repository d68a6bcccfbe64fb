"""Generate the charts and numbers of docs/studies/dilatancy.md.

    python docs/studies/dilatancy.py            # (PYTHONPATH=src from a source checkout)

Runs the sweeps in cases/sweeps/ (dilatancy_prescribed_3d, dilatancy_prescribed_2d and, when
its base case cases/dilatancy_coupled_3d.toml exists, dilatancy_coupled_3d) into out/studies/
(resuming a finished or interrupted store), then writes the PNG charts into docs/studies/ and
prints the tables the study quotes. Rate profiles and force PDFs come from single solves
(``Solution.rate``): rho(F) = P(r) / ((D-1) r^(D-2)) at F = r^(D-1) (MODEL.md, observables).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
HERE = Path(__file__).resolve().parent
OUT = ROOT / "out" / "studies"
SWEEPS = ROOT / "cases" / "sweeps"
PRESCRIBED = {2: "dilatancy_prescribed_2d", 3: "dilatancy_prescribed_3d"}
DIM, KER, LEN, DPHI, PROF = ("model.dimension", "model.kernel", "density.length",
                             "density.delta_phi", "density.profile")


def run(name: str):
    """The finished dataset of cases/sweeps/<name>.toml (computed or resumed)."""
    import shutil

    import xarray as xr

    from shearband.errors import DataFileError
    from shearband.study import load_sweep, run_sweep

    sweep = load_sweep(SWEEPS / f"{name}.toml")
    store = OUT / f"{name}.zarr"
    try:
        report = run_sweep(sweep, store, resume=True)
    except DataFileError:  # the sweep file changed since the store was made
        shutil.rmtree(store)
        report = run_sweep(sweep, store)
    print(f"{name}: {report.total} points, computed {report.computed}, failed {report.failed}")
    with xr.open_zarr(store, consolidated=False) as ds:
        return ds.load(), sweep


def shape_residual(r: np.ndarray, V: np.ndarray, D: float) -> float:
    """Max |V - V_fit| of the best one-width fit V_fit = exp(-(r/l)^(D-1)) (exponential in
    2-D, Gaussian in 3-D), least squares on the sweep's r grid."""
    from scipy.optimize import least_squares

    def res(p):
        return np.exp(-((r / np.exp(p[0])) ** (D - 1.0))) - V

    i = int(np.argmin(np.abs(V - np.exp(-1.0))))
    fit = least_squares(res, [np.log(max(r[i], 1e-3))], xtol=1e-14, ftol=1e-14)
    return float(np.max(np.abs(fit.fun)))


def style_axes(ax, title):
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3)


def width_charts(data, plt):
    """w(delta_phi)/w(0) against delta_phi (r_half) and against the length (r_half, r_1e)."""
    fig1, ax1 = plt.subplots(2, 2, figsize=(10, 7.5), layout="constrained")
    fig2, ax2 = plt.subplots(2, 2, figsize=(10, 7.5), layout="constrained", sharex="row")
    table = []
    for row, D in enumerate((2, 3)):
        ds, _ = data[D]
        lengths = ds[LEN].values
        colors = plt.cm.viridis(np.linspace(0.0, 0.9, len(lengths)))
        w0 = float(ds.r_half.isel({DPHI: 0}).values.ravel()[0])
        for col, kernel in enumerate(("flat", "hemisphere")):
            ax = ax1[row, col]
            for prof, ls in (("exponential", "-"), ("gaussian", "--")):
                sel = ds.sel({KER: kernel, PROF: prof})
                ratio = sel.r_half / sel.r_half.isel({DPHI: 0})
                ratio_1e = sel.r_1e / sel.r_1e.isel({DPHI: 0})
                a_ratio = sel.A / sel.A.isel({DPHI: 0})
                for j, L in enumerate(lengths):
                    ax.plot(ds[DPHI], ratio.sel({LEN: L}), ls, color=colors[j],
                            label=f"length {L:g}" if prof == "exponential" else None)
                last = {DPHI: -1}
                ax2[row, col].semilogx(lengths / w0, ratio.isel(last), "o" + ls, ms=3,
                                       label=f"{prof}: r_half")
                ax2[row, col].semilogx(lengths / w0, ratio_1e.isel(last), "s" + ls, ms=3,
                                       mfc="none", label=f"{prof}: r_1e")
                for L, w, w1, a in zip(lengths, ratio.isel(last).values,
                                       ratio_1e.isel(last).values, a_ratio.isel(last).values,
                                       strict=True):
                    table.append((D, kernel, prof, L, L / w0, w, w1, a))
            ax.axhline(1.0, color="k", lw=0.7)
            style_axes(ax, f"D = {D}, {kernel} kernel (solid exponential, dashed gaussian)")
            ax.set(xlabel="delta_phi (wall dilation)", ylabel="r_half(delta_phi) / r_half(0)")
            ax2[row, col].axhline(1.0, color="k", lw=0.7)
            style_axes(ax2[row, col], f"D = {D}, {kernel} kernel, delta_phi = "
                       f"{float(ds[DPHI][-1]):g}")
            ax2[row, col].set(xlabel="dilatancy length / r_half(0)",
                              ylabel="w(delta_phi) / w(0)")
        ax1[row, 0].legend(fontsize=7, ncol=2)
        ax2[row, 0].legend(fontsize=7)
    fig1.suptitle("Band width ratio against the wall dilation, prescribed profiles")
    fig2.suptitle("Band width ratio against the dilatancy length (r_half: filled, r_1e: open)")
    fig1.savefig(HERE / "dilatancy_width_vs_dphi.png", dpi=100)
    fig2.savefig(HERE / "dilatancy_width_vs_length.png", dpi=100)
    return table


def shape_chart(data, plt):
    """How far the dilated profile is from the best exponential (2-D) / Gaussian (3-D)."""
    fig, axes = plt.subplots(2, 2, figsize=(10, 7.5), layout="constrained")
    table = []
    for row, D in enumerate((2, 3)):
        ds, sweep = data[D]
        r = sweep.r
        lengths = ds[LEN].values
        colors = plt.cm.viridis(np.linspace(0.0, 0.9, len(lengths)))
        for col, kernel in enumerate(("flat", "hemisphere")):
            ax = axes[row, col]
            for prof, ls in (("exponential", "-"), ("gaussian", "--")):
                sel = ds.sel({KER: kernel, PROF: prof})
                for j, L in enumerate(lengths):
                    V = sel.V.sel({LEN: L}).values
                    res = [shape_residual(r, v, D) for v in V]
                    ax.semilogy(ds[DPHI][1:], res[1:], ls, color=colors[j],
                                label=f"length {L:g}" if prof == "exponential" else None)
                    table.append((D, kernel, prof, L, res[-1]))
            name = "exponential exp(-r/l)" if D == 2 else "Gaussian exp(-r^2/l^2)"
            style_axes(ax, f"D = {D}, {kernel}: distance to the best {name}")
            ax.set(xlabel="delta_phi", ylabel="max |V - V_fit|  (wall speeds)")
        axes[row, 0].legend(fontsize=7, ncol=2)
    fig.suptitle("Does the profile keep its uniform-p0 shape? (solid exponential, dashed "
                 "gaussian density profile)")
    fig.savefig(HERE / "dilatancy_shape.png", dpi=100)
    return table


def rate_and_force_charts(data, plt):
    """P(r)/P_uniform(r) (the mechanism) and the force PDF rho(F) for a few delta_phi."""
    import shearband

    fig, axes = plt.subplots(2, 4, figsize=(15, 7), layout="constrained")
    picks = {2: (0.5, 8.0), 3: (2.0, 32.0)}  # a layer thinner and thicker than the band
    numbers = []
    for row, D in enumerate((2, 3)):
        ds, sweep = data[D]
        base = sweep.base.with_values({PROF: "exponential"})
        dphis = ds[DPHI].values[:: max(1, len(ds[DPHI]) // 4)]
        w0 = float(ds.r_half.isel({DPHI: 0}).values.ravel()[0])
        r = np.linspace(1e-6, 4.0 * w0, 400)
        F0 = -1.0 / base.model.far_log_p0
        for col, (kernel, L) in enumerate((("flat", picks[D][0]), ("flat", picks[D][1]),
                                           ("hemisphere", picks[D][0]),
                                           ("hemisphere", picks[D][1]))):
            ax = axes[row, col]
            ref = None
            for dphi, color in zip(dphis, plt.cm.plasma(np.linspace(0, 0.85, len(dphis))),
                                   strict=True):
                case = base.with_values({KER: kernel, LEN: float(L), DPHI: float(dphi)})
                sol = shearband.solve(case)
                P = sol.rate(r)
                if ref is None:
                    ref = P
                    continue
                ax.plot(r / w0, P / ref, color=color, label=f"delta_phi {dphi:g}")
                # rho(F) at F -> 0 and F = 3 F0, against the uniform exp(-F/F0)/F0.
                r_F = np.array([1e-9, 3.0 * F0]) ** (1.0 / (D - 1.0))
                rho = sol.rate(r_F) / ((D - 1.0) * r_F ** (D - 2.0)) * F0
                numbers.append((D, kernel, L, dphi, sol.A, rho[0], rho[1] * np.exp(3.0)))
            ax.axhline(1.0, color="k", lw=0.7)
            style_axes(ax, f"D = {D}, {kernel}, length {L:g} (r_half(0) = {w0:.3g})")
            ax.set(xlabel="r / r_half(0)", ylabel="P(r) / P(r) at delta_phi = 0")
        axes[row, 0].legend(fontsize=7)
    fig.suptitle("Where the fracture rate P = A K moves its weight (exponential density "
                 "profile)")
    fig.savefig(HERE / "dilatancy_rate.png", dpi=100)

    fig, axes = plt.subplots(2, 4, figsize=(15, 7), layout="constrained")
    for row, D in enumerate((2, 3)):
        ds, sweep = data[D]
        base = sweep.base.with_values({PROF: "exponential"})
        dphis = ds[DPHI].values[:: max(1, len(ds[DPHI]) // 4)]
        F0 = -1.0 / base.model.far_log_p0
        F = np.linspace(1e-6, 8.0 * F0, 400)
        r = F ** (1.0 / (D - 1.0))
        for col, (kernel, L) in enumerate((("flat", picks[D][0]), ("flat", picks[D][1]),
                                           ("hemisphere", picks[D][0]),
                                           ("hemisphere", picks[D][1]))):
            ax = axes[row, col]
            for dphi, color in zip(dphis, plt.cm.plasma(np.linspace(0, 0.85, len(dphis))),
                                   strict=True):
                sol = shearband.solve(base.with_values({KER: kernel, LEN: float(L),
                                                        DPHI: float(dphi)}))
                rho = sol.rate(r) / ((D - 1.0) * r ** (D - 2.0))
                ax.semilogy(F / F0, rho * F0, color=color, label=f"delta_phi {dphi:g}")
            ax.semilogy(F / F0, np.exp(-F / F0), "k:", lw=1, label="exp(-F/F0), bulk p0")
            style_axes(ax, f"D = {D}, {kernel}, length {L:g}")
            ax.set(xlabel="F / F0  (F0 = -1/ln p0 of the bulk)", ylabel="rho(F) F0")
        axes[row, 0].legend(fontsize=7)
    fig.suptitle("Force PDF rho(F) = P(r)/((D-1) r^(D-2)) at F = r^(D-1)")
    fig.savefig(HERE / "dilatancy_force_pdf.png", dpi=100)
    return numbers


def coupled_chart(plt):
    """The coupled sweep (its solver lands separately): skipped while its base is missing."""
    if not (ROOT / "cases" / "dilatancy_coupled_3d.toml").is_file():
        print("dilatancy_coupled_3d: skipped (cases/dilatancy_coupled_3d.toml not present)")
        return None
    ds, _ = run("dilatancy_coupled_3d")
    fig, axes = plt.subplots(1, 2, figsize=(10, 4), layout="constrained", sharey=True)
    scales = ds["density.rate_scale"].values
    colors = plt.cm.viridis(np.linspace(0.0, 0.9, len(scales)))
    for ax, kernel in zip(axes, ds[KER].values, strict=True):
        sel = ds.sel({KER: kernel})
        ratio = sel.r_half / sel.r_half.isel({DPHI: 0})
        for s, color in zip(scales, colors, strict=True):
            ok = sel.status.sel({"density.rate_scale": s}) == 0
            ax.plot(ds[DPHI][ok], ratio.sel({"density.rate_scale": s})[ok], "o-", ms=3,
                    color=color, label=f"rate_scale {s:.3g}")
        ax.axhline(1.0, color="k", lw=0.7)
        style_axes(ax, f"coupled, D = 3, {kernel} kernel")
        ax.set(xlabel="delta_phi", ylabel="r_half(delta_phi) / r_half(0)")
    axes[0].legend(fontsize=7)
    fig.savefig(HERE / "dilatancy_coupled.png", dpi=100)
    return ds


def main() -> int:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    data = {D: run(name) for D, name in PRESCRIBED.items()}
    widths = width_charts(data, plt)
    shapes = shape_chart(data, plt)
    forces = rate_and_force_charts(data, plt)
    coupled_chart(plt)
    print("\n| D | kernel | profile | length | length / r_half(0) | r_half ratio | r_1e ratio "
          "| A ratio |")
    print("|---|---|---|---|---|---|---|---|")
    for D, k, p, L, lw, w, w1, a in widths:
        print(f"| {D} | {k} | {p} | {L:g} | {lw:.3g} | {w:.4f} | {w1:.4f} | {a:.3f} |")
    print("\n| D | kernel | profile | length | max |V - best fit| at max delta_phi |")
    print("|---|---|---|---|---|")
    for D, k, p, L, res in shapes:
        print(f"| {D} | {k} | {p} | {L:g} | {res:.2e} |")
    print("\n| D | kernel | length | delta_phi | A | rho(0) F0 | rho(3 F0) F0 e^3 |")
    print("|---|---|---|---|---|---|---|")
    for D, k, L, dphi, A, rho0, rho3 in forces:
        print(f"| {D} | {k} | {L:g} | {dphi:g} | {A:.4g} | {rho0:.4f} | {rho3:.4f} |")
    plt.close("all")
    return 0


if __name__ == "__main__":
    sys.exit(main())
