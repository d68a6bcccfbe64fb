"""Generate the charts and numbers of docs/studies/fronts.md (strong dilatancy, sharp-edged bands).

    PYTHONPATH=src python docs/studies/fronts.py [PART ...]

PARTs (default: all, in this order): ``map``, ``smoothing``, ``branch``, ``rate_branch``,
``hysteresis``, ``forces``, ``timing``. Writes the PNG charts into docs/studies/ and prints the
tables the study quotes; the numbers go to out/studies/fronts.json (a partial run updates its
parts). The scene (MODEL.md units: r in grain diameters, rates in 1/tau0) is the 3-D flat-kernel
coupled density of issue 13: free-volume law p0 = 0.946 at phi = 0.62, phi_max = 0.64,
phi_inf = 0.62, with delta_phi = 0.05 and rate_scale = 0.02, inside the region where the local
equation has three roots.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
HERE = Path(__file__).resolve().parent
OUT = ROOT / "out" / "studies"

P0 = {"law": "free_volume", "p0_ref": 0.946, "phi_ref": 0.62, "phi_max": 0.64}
PHI_INF = 0.62
DELTA_PHI, RATE_SCALE = 0.05, 0.02
SMOOTHINGS = (2.0, 1.0, 0.5, 0.25)
#: The study's tolerance: the fronts need ~1e-4 grains, and 1e-6 keeps the 0.25-grain front
#: within 513 nodes.
RTOL = 1e-6
NUMBERS: dict = {}


def scene(smoothing: float, delta_phi: float = DELTA_PHI, rate_scale: float = RATE_SCALE, *,
          dimension: float = 3.0, kernel: str = "flat"):
    from shearband import parse_case

    return parse_case({
        "model": {"dimension": dimension, "kernel": kernel},
        "p0": dict(P0),
        "density": {"profile": "coupled", "phi_inf": PHI_INF, "delta_phi": delta_phi,
                    "rate_scale": rate_scale, "smoothing": smoothing},
        "solver": {"method": "spectral", "rtol": RTOL, "options": {"max_nodes": 513}},
        "output": {"r_max": 30.0, "n_points": 601},
    }, source=f"fronts(D={dimension:g}, {kernel}, s={smoothing:g})", base_dir=None)


# -- the local equation -------------------------------------------------------------------------
# h(phi; r, A) = phi - phi_ss(A K(r, phi)),  K = r^(D-2) exp(r^(D-1) ln p0(phi)): with the flat
# kernel and smoothing = 0 the steady density solves h = 0 at each r (MODEL.md, non-uniqueness).

def log_p0(phi):
    b = -np.log(P0["p0_ref"]) * (P0["phi_max"] - P0["phi_ref"]) / P0["phi_ref"]
    return -b * phi / (P0["phi_max"] - phi)


def local_h(phi, r, A, D, delta_phi, rate_scale):
    P = A * r ** (D - 2.0) * np.exp(r ** (D - 1.0) * log_p0(phi))
    return phi - (PHI_INF - delta_phi * P / (P + rate_scale))


def loop_gain(phi, r, A, D, delta_phi, rate_scale):
    """d phi_ss(P(phi)) / d phi = delta_phi rate_scale P / (P + rate_scale)^2 * r^(D-1) |ln p0'|."""
    b = -np.log(P0["p0_ref"]) * (P0["phi_max"] - P0["phi_ref"]) / P0["phi_ref"]
    dlp = -b * P0["phi_max"] / (P0["phi_max"] - phi) ** 2
    P = A * r ** (D - 2.0) * np.exp(r ** (D - 1.0) * log_p0(phi))
    return delta_phi * rate_scale * P / (P + rate_scale) ** 2 * r ** (D - 1.0) * -dlp


def root_count(D, delta_phi, rate_scale, A_values, r, n_phi=401):
    """The most roots of h(.; r, A) in [phi_inf - delta_phi, phi_inf] over r and the A values
    (sign changes on n_phi points), and the largest loop gain at a root. A single root has gain
    < 1 (h rises through it); three roots have a middle one with gain > 1; so the boundary of the
    several-roots region is where the largest gain at a root is 1 (a fold of the local equation)."""
    phi = np.linspace(PHI_INF - delta_phi, PHI_INF, n_phi)[None, None, :]
    A = np.asarray(A_values)[None, :, None]
    rr = r[:, None, None]
    h = local_h(phi, rr, A, D, delta_phi, rate_scale)
    change = np.diff(np.sign(h), axis=-1) != 0
    count = int(change.sum(-1).max())
    mid = 0.5 * (phi[..., 1:] + phi[..., :-1])
    gain = np.where(change, loop_gain(mid, rr, A, D, delta_phi, rate_scale), 0.0)
    return count, float(np.max(gain))


def part_map() -> None:
    """Root count and loop gain over (delta_phi, rate_scale) for A in [0.3, 2] x its uniform value
    (the protocol of issue 13), per D; markers: the count at the A of the coupled solution of each
    kernel (smoothing = 1, where the solve is well posed; rtol 1e-4 is ample for a root count)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    import shearband

    dphis = np.linspace(0.005, 0.08, 16)
    rates = np.geomspace(1e-3, 1.0, 13)
    fig, axes = plt.subplots(2, 2, figsize=(11, 8.5), layout="constrained", sharex=True, sharey=True)
    summary = {}
    for row, D in enumerate((2.0, 3.0)):
        A_uni = -(D - 1.0) * log_p0(PHI_INF)
        r = np.linspace(1e-3, (40.0 / -log_p0(PHI_INF - 0.08)) ** (1.0 / (D - 1.0)), 200)
        counts = np.zeros((len(rates), len(dphis)))
        gains = np.zeros_like(counts)
        for i, rs in enumerate(rates):
            for j, dp in enumerate(dphis):
                counts[i, j], gains[i, j] = root_count(D, dp, rs, A_uni * np.geomspace(0.3, 2.0, 12), r)
        summary[f"D={D:g}"] = {"multi_root_cells": int((counts > 1).sum()), "cells": counts.size,
                               "max_gain": float(gains.max())}
        for col, kernel in enumerate(("flat", "hemisphere")):
            ax = axes[row, col]
            ax.pcolormesh(dphis, rates, counts, shading="nearest", cmap="Greys", vmin=0, vmax=4)
            if gains.max() > 1.0 > gains.min():
                ax.contour(dphis, rates, gains, levels=[1.0], colors="C3", linewidths=2)
            ax.plot([], [], color="C3", lw=2, label="loop gain at a root = 1")
            marks = {"several": [], "one": [], "failed": []}
            for dp in dphis[1::3]:
                for rs in rates[::3]:
                    sol = shearband.solve(scene(1.0, dp, rs, dimension=D, kernel=kernel), rtol=1e-4,
                                          throw=False)
                    if not sol.success:
                        marks["failed"].append((dp, rs))
                        continue
                    n, _ = root_count(D, dp, rs, [sol.A], r)
                    marks["several" if n > 1 else "one"].append((dp, rs))
            for name, style in (("several", "o"), ("one", "."), ("failed", "x")):
                if marks[name]:
                    x, y = zip(*marks[name], strict=True)
                    ax.plot(x, y, style, color="C0" if name != "failed" else "C1", ms=6,
                            label={"several": "own A: several roots", "one": "own A: one root",
                                   "failed": "own A: solve failed"}[name])
            summary[f"D={D:g} {kernel}"] = {k: len(v) for k, v in marks.items()}
            ax.set(xscale="linear", yscale="log", title=f"D = {D:g}, {kernel} kernel",
                   xlabel="delta_phi", ylabel="rate_scale (1/tau0)")
            ax.legend(fontsize=7, loc="lower left")
    fig.suptitle("local equation phi = phi_ss(A K(r, phi)): grey = several roots for some r and "
                 "A in [0.3, 2] A_uniform")
    fig.savefig(HERE / "fronts_map.png", dpi=100)
    plt.close(fig)
    NUMBERS["map"] = summary
    print("map:", json.dumps(summary))


# -- profiles against smoothing -------------------------------------------------------------------

def front(sol, level: float) -> dict[str, float]:
    """The outer front of phi(r): where phi crosses ``level`` beyond the most dilated point, and
    its slope width (phi_inf - phi_min) / max phi'(r) there (grain diameters)."""
    from scipy.optimize import brentq

    r = np.linspace(0.0, 30.0, 30001)
    phi_of = sol_phi(sol)
    phi = phi_of(r)
    k = int(np.argmin(phi))
    j = k + int(np.argmax(phi[k:] >= level))
    position = float(brentq(lambda x: float(phi_of(np.asarray([x]))[0]) - level, r[j - 1], r[j]))
    slope = float(np.max(np.gradient(phi[k:], r[k:])))
    return {"position": position, "width": (PHI_INF - phi[k]) / slope, "phi_min": float(phi[k]),
            "r_phi_min": float(r[k])}


def sol_phi(sol):
    from scipy.interpolate import CubicSpline

    spline = CubicSpline(sol.r, sol.phi)
    return lambda r: spline(np.asarray(r, dtype=float))


def maxwell_radius(A: float, D: float = 3.0) -> dict[str, float]:
    """Where the equal-area rule Integral_{phi_1}^{phi_3} h(phi; r, A) dphi = 0 holds (phi_1, phi_3
    the outer roots), and the r range with three roots: the front of smoothing -> 0 (a front
    of smoothing^2 phi'' = h(phi) at fixed r needs equal areas; MODEL.md)."""
    from scipy.integrate import quad
    from scipy.optimize import brentq

    lo = PHI_INF - DELTA_PHI
    phi = np.linspace(lo, PHI_INF, 40001)

    def roots(r):
        h = local_h(phi, r, A, D, DELTA_PHI, RATE_SCALE)
        idx = np.nonzero(np.diff(np.sign(h)))[0]
        return [brentq(local_h, phi[i], phi[i + 1], args=(r, A, D, DELTA_PHI, RATE_SCALE), xtol=1e-15)
                for i in idx]

    r_grid = np.linspace(1.0, 25.0, 961)
    three = [r for r in r_grid if len(roots(r)) == 3]
    if not three:
        return {"r_maxwell": float("nan"), "r_three_lo": float("nan"), "r_three_hi": float("nan")}

    def area(r):
        rt = roots(r)
        return quad(local_h, rt[0], rt[-1], args=(r, A, D, DELTA_PHI, RATE_SCALE), epsabs=1e-16,
                    epsrel=1e-12)[0]

    a, b = three[0], three[-1]
    if area(a) * area(b) >= 0:
        return {"r_maxwell": float("nan"), "r_three_lo": float(a), "r_three_hi": float(b)}
    r_m = brentq(area, a, b, xtol=1e-12)
    rt = roots(r_m)
    return {"r_maxwell": float(r_m), "r_three_lo": float(a), "r_three_hi": float(b),
            "phi_1": rt[0], "phi_2": rt[1], "phi_3": rt[2]}


def gaussian_band(r_half: float, D: float = 3.0):
    """The uniform-p0 band with the same r_half: V = p0^(r^(D-1)), p0 = 2^(-1 / r_half^(D-1))."""
    from shearband import parse_case, solve

    p0 = float(2.0 ** (-1.0 / r_half ** (D - 1.0)))
    case = parse_case({"model": {"dimension": D}, "p0": {"law": "constant", "value": p0},
                       "output": {"r_max": 30.0, "n_points": 601}}, source="gaussian", base_dir=None)
    return solve(case)


def band(sol, level: float) -> float:
    """The r where V = level (grain diameters)."""
    from shearband.numerics._output import band_radius

    return band_radius(sol.velocity, level, sol.r_half)


def log_slope(sol, r):
    """-d ln V / dr (1/grain) at r: P / V."""
    return sol.rate(np.asarray(r)) / sol.velocity(np.asarray(r))


def part_smoothing() -> dict:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    import shearband

    uniform = shearband.solve(scene(1.0, delta_phi=0.0))
    sols = {}
    rows = []
    for s in SMOOTHINGS:
        t0 = time.perf_counter()
        sol = shearband.solve(scene(s), throw=False)
        wall = time.perf_counter() - t0
        if not sol.success:
            print(f"smoothing {s}: {sol.status.name}: {sol.message}")
            continue
        sols[s] = sol
        mx = maxwell_radius(sol.A)
        # The front: where phi crosses the middle of the two stable roots at the Maxwell radius.
        fr = front(sol, 0.5 * (mx["phi_1"] + mx["phi_3"]))
        gauss = gaussian_band(sol.r_half)
        beyond = fr["position"] + 1.0
        rows.append({
            "smoothing": s, "A": sol.A, "r_half": sol.r_half, "r_1e": sol.r_1e,
            "r_half_ratio": sol.r_half / uniform.r_half, "r_1e_ratio": sol.r_1e / uniform.r_1e,
            "front": fr["position"], "front_width": fr["width"], "phi_min": fr["phi_min"],
            **mx, "nodes": sol.stats.nodes, "wall_s": wall,
            "V_at_front": float(sol.velocity(np.asarray(fr["position"]))),
            "V_front_gauss": float(gauss.velocity(np.asarray(fr["position"]))),
            "slope_beyond": float(log_slope(sol, beyond)), "slope_gauss_beyond": float(log_slope(gauss, beyond)),
            "r_beyond": beyond,
            "r_at_V": {f"{v:g}": [band(sol, v), band(gauss, v)] for v in (0.1, 1e-2, 1e-3, 1e-4)},
        })
    NUMBERS["uniform"] = {"A": uniform.A, "r_half": uniform.r_half, "r_1e": uniform.r_1e}
    NUMBERS["smoothing"] = rows
    print(f"uniform (delta_phi = 0): A = {uniform.A:.6g}, r_half = {uniform.r_half:.5g}, r_1e = {uniform.r_1e:.5g}")
    print("| smoothing | nodes | A | r_half (ratio) | r_1e (ratio) | front | slope width | Maxwell r | "
          "3-root range | V(front) / Gaussian | -dlnV/dr at front + 1 / Gaussian | r(V=1e-3) / Gaussian |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for w in rows:
        print(f"| {w['smoothing']:g} | {w['nodes']} | {w['A']:.5f} | {w['r_half']:.4f} ({w['r_half_ratio']:.3f}) | "
              f"{w['r_1e']:.4f} ({w['r_1e_ratio']:.3f}) | {w['front']:.4f} | {w['front_width']:.4f} | "
              f"{w['r_maxwell']:.4f} | {w['r_three_lo']:.2f}-{w['r_three_hi']:.2f} | "
              f"{w['V_at_front']:.3g} / {w['V_front_gauss']:.3g} | "
              f"{w['slope_beyond']:.3f} / {w['slope_gauss_beyond']:.3f} | "
              f"{w['r_at_V']['0.001'][0]:.3f} / {w['r_at_V']['0.001'][1]:.3f} |")
    if len(rows) >= 3:
        s = np.array([w["smoothing"] for w in rows])
        d = np.array([w["front"] - w["r_maxwell"] for w in rows])
        fit = np.polyfit(np.log(s), np.log(np.abs(d)), 1)
        NUMBERS["front_convergence"] = {"order": float(fit[0]), "offsets": d.tolist()}
        print(f"front - Maxwell radius: {', '.join(f'{x:.4f}' for x in d)}; "
              f"log-log slope against smoothing {fit[0]:.3f}")

    fig, axes = plt.subplots(2, 2, figsize=(12, 8), layout="constrained")
    r = np.linspace(0.0, 25.0, 2001)
    for k, (s, sol) in enumerate(sols.items()):
        c = f"C{k}"
        axes[0, 0].plot(r, sol.velocity(r), color=c, label=f"smoothing {s:g}")
        axes[0, 1].semilogy(r, sol.velocity(r), color=c)
        phi = sol_phi(sol)(r)
        axes[1, 0].plot(r, phi, color=c)
        axes[1, 1].semilogy(r, np.maximum(PHI_INF - phi, 1e-12), color=c)
    g = gaussian_band(sols[min(sols)].r_half)
    for ax in axes[0]:
        ax.plot(r, g.velocity(r), "k--", lw=1, label="Gaussian, same r_half")
        ax.plot(r, uniform.velocity(r), "k:", lw=1, label="delta_phi = 0")
    mx = [w["r_maxwell"] for w in rows]
    for ax in axes[1]:
        for x in mx:
            ax.axvline(x, color="grey", lw=0.5)
    axes[0, 0].set(ylabel="V / V0", title="velocity")
    axes[0, 1].set(ylim=(1e-7, 1.5), title="velocity (semilog; the solves' noise floor is ~1e-8)")
    axes[1, 0].set(xlabel="r / d_g", ylabel="phi", title="packing fraction (grey: Maxwell radius)")
    axes[1, 1].set(xlabel="r / d_g", ylabel="phi_inf - phi", ylim=(1e-8, 0.1), title="dilation (semilog)")
    axes[0, 0].legend(fontsize=8)
    fig.suptitle(f"3-D flat kernel, delta_phi = {DELTA_PHI}, rate_scale = {RATE_SCALE}: smoothing -> 0")
    fig.savefig(HERE / "fronts_profiles.png", dpi=100)
    plt.close(fig)
    return sols


# -- continuation in delta_phi ------------------------------------------------------------------

def part_branch() -> dict:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    import shearband

    branches = {}
    for s in (1.0, 0.5, 0.25):
        case = scene(s, delta_phi=0.005)
        t0 = time.perf_counter()
        b = shearband.continuation(case, "density.delta_phi", 0.08, stability=True, max_nodes=513)
        wall = time.perf_counter() - t0
        branches[s] = b
        unstable = int(np.sum(~b.stable)) if b.stable is not None else 0
        NUMBERS[f"branch_s{s:g}"] = {"end": b.end.name, "message": b.message, "points": len(b.value),
                                     "folds": [f.__dict__ for f in b.folds], "unstable": unstable,
                                     "max_eigenvalue": float(np.max(b.eigenvalue)), "wall_s": wall,
                                     "last_value": float(b.value[-1]), "nodes": sorted(set(b.nodes)),
                                     "stats": b.stats}
        print(f"branch smoothing {s}: {b.end.name} ({b.message}); {len(b.value)} points to "
              f"delta_phi = {b.value[-1]:.4f}, folds {[(f.value, f.A) for f in b.folds]}, unstable points "
              f"{unstable}, largest eigenvalue {np.max(b.eigenvalue):.4f}, nodes {sorted(set(b.nodes))}, "
              f"{wall:.1f} s")
    # The mild-dilatancy trend: the slope of r_half / r_half(0) at small delta_phi (unique roots).
    uniform = shearband.solve(scene(1.0, delta_phi=0.0))
    fig, axes = plt.subplots(1, 3, figsize=(14, 4), layout="constrained")
    for k, (s, b) in enumerate(branches.items()):
        mild = b.value <= 0.015
        slope = np.polyfit(b.value[mild], b.r_half[mild] / uniform.r_half, 1)
        NUMBERS[f"branch_s{s:g}"]["trend"] = slope.tolist()
        # At delta_phi = 0.05 itself: linear between the two branch points around it.
        NUMBERS[f"branch_s{s:g}"]["ratio_at_0.05"] = {
            "branch": float(np.interp(DELTA_PHI, b.value, b.r_half) / uniform.r_half),
            "trend": float(np.polyval(slope, DELTA_PHI)),
            "spacing": float(np.max(np.diff(b.value)))}
        c = f"C{k}"
        axes[0].plot(b.value, b.A, "-o", ms=2, color=c, label=f"smoothing {s:g}")
        axes[1].plot(b.value, b.r_half / uniform.r_half, "-o", ms=2, color=c)
        axes[1].plot(b.value, np.polyval(slope, b.value), ":", color=c)
        axes[2].plot(b.value, b.eigenvalue, "-o", ms=2, color=c)
        for f in b.folds:
            axes[0].plot(f.value, f.A, "x", color="C3", ms=10)
    axes[0].set(xlabel="delta_phi", ylabel="A (1/tau0)", title="A along the branch")
    axes[1].set(xlabel="delta_phi", ylabel="r_half / r_half(0)", title="band width (dotted: mild trend)")
    axes[2].set(xlabel="delta_phi", ylabel="leading eigenvalue (1/relaxation_time)", title="stability")
    axes[0].legend()
    fig.suptitle(f"continuation in delta_phi, 3-D flat kernel, rate_scale = {RATE_SCALE}")
    fig.savefig(HERE / "fronts_branch.png", dpi=100)
    plt.close(fig)
    return branches


def part_rate_branch() -> None:
    """Continuation in rate_scale from 0.1 down to 0.003 at delta_phi = 0.05, smoothing 0.5:
    across the several-roots boundary of the map in the other direction."""
    import shearband

    t0 = time.perf_counter()
    b = shearband.continuation(scene(0.5, rate_scale=0.1), "density.rate_scale", 0.003, stability=True,
                               max_nodes=513)
    NUMBERS["rate_branch"] = {"end": b.end.name, "points": len(b.value), "folds": [f.__dict__ for f in b.folds],
                              "unstable": int(np.sum(~b.stable)), "max_eigenvalue": float(np.max(b.eigenvalue)),
                              "min_eigenvalue": float(np.min(b.eigenvalue)), "nodes": sorted(set(b.nodes)),
                              "r_half": [float(b.r_half[0]), float(b.r_half[-1])],
                              "wall_s": time.perf_counter() - t0}
    print("rate_scale branch:", json.dumps(NUMBERS["rate_branch"]))


# -- hysteresis: the transient equation from the branch states at the neighbouring delta_phi --------

def relax_from(model, phi_start, cells: int, t_end: float):
    """Integrate relaxation_time d phi/dt = smoothing^2 phi'' - (phi - phi_ss(P[phi])) (time in units
    of relaxation_time) from ``phi_start`` with ``shearband relax``'s grid and BDF settings; return
    (t, ||phi(t) - phi(t_end)||_inf, the grid, phi(t_end))."""
    from scipy.integrate import solve_ivp

    from shearband._transient import TIME_ATOL, TIME_RTOL
    from shearband.numerics._relaxation import RadialGrid, domain_radius, make_pde

    grid = RadialGrid(model, cells, domain_radius(model))
    eq, _ = make_pde(grid, 1.0)
    t_eval = np.linspace(0.0, t_end, 201)
    out = solve_ivp(lambda t, y: eq.rate_data(y), (0.0, t_end), phi_start(grid.x), method="BDF",
                    jac=lambda t, y: eq.jacobian(y), rtol=TIME_RTOL, atol=TIME_ATOL, t_eval=t_eval)
    final = out.y[:, -1]
    return out.t, np.max(np.abs(out.y - final[:, None]), axis=0), grid, final


def relax_check(case, value: float, steady, eigenvalue: float) -> dict:
    """``shearband relax`` itself (from phi = phi_inf, the start it always takes) at ``value`` on
    128 and 256 cells (its largest grid), 40 relaxation times: the distance of its last snapshot
    to the branch point, and the late decay rate of the distance to that snapshot (1/relaxation
    time), against the branch's eigenvalue."""
    import shearband
    from shearband import parse_case

    out = {}
    for cells in (128, 256):
        data = {**case.data, "density": {**case.data["density"], "delta_phi": value},
                "transient": {"relaxation_time": 1.0, "t_end": 40.0, "cells": cells,
                              "snapshots": [*(float(t) for t in np.arange(0.0, 20.0, 0.5)), 40.0]}}
        tr = shearband.relax(parse_case(data, source="fronts relax", base_dir=None))
        dist = np.max(np.abs(tr.phi - tr.phi[-1]), axis=1)
        late = (dist > 1e-8) & (dist < 1e-3)
        rate = float(np.polyfit(tr.t[late], np.log(dist[late]), 1)[0]) if late.sum() > 3 else float("nan")
        out[f"cells_{cells}"] = {"status": tr.status.name, "decay_rate": rate, "eigenvalue": eigenvalue,
                                 "end_vs_branch": float(np.max(np.abs(tr.phi[-1] - steady(tr.r))))}
    return out


def part_hysteresis(branches: dict) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    b = branches[1.0]
    target, below, above = DELTA_PHI, 0.04, 0.06
    idx = {v: int(np.argmin(np.abs(b.value - v))) for v in (target, below, above)}
    model = b.case.with_values({"density.delta_phi": float(b.value[idx[target]])}).model
    fig, ax = plt.subplots(figsize=(6, 4), layout="constrained")
    rows = {}
    steady = b.profiles(idx[target])[2]
    ends = []
    for name, v in (("from below", below), ("from above", above)):
        start = b.profiles(idx[v])[2]
        t, dist, grid, final = relax_from(model, start, 512, 40.0)
        diff = float(np.max(np.abs(final - steady(grid.x))))
        # Late-time decay rate of the distance to the end state against the leading eigenvalue.
        k = (dist > 1e-7) & (dist < 1e-4)
        rate = float(np.polyfit(t[k], np.log(dist[k]), 1)[0]) if k.sum() > 3 else float("nan")
        rows[name] = {"start": float(b.value[idx[v]]), "end_vs_branch": diff, "decay_rate": rate}
        ends.append(final)
        ax.semilogy(t, np.maximum(dist, 1e-16), label=f"{name} (delta_phi {b.value[idx[v]]:.4f})")
    rows["below_vs_above"] = float(np.max(np.abs(ends[0] - ends[1])))
    rows["eigenvalue"] = float(b.eigenvalue[idx[target]])
    rows["value"] = float(b.value[idx[target]])
    rows["relax"] = relax_check(b.case, rows["value"], steady, rows["eigenvalue"])
    NUMBERS["hysteresis"] = rows
    print("hysteresis:", json.dumps(rows))
    ax.set(xlabel="t / relaxation_time", ylabel="max |phi(t) - phi(t_end)|",
           title=f"relaxation at delta_phi = {rows['value']:.4f} (smoothing 1)")
    ax.legend(fontsize=8)
    fig.savefig(HERE / "fronts_hysteresis.png", dpi=100)
    plt.close(fig)


# -- forces --------------------------------------------------------------------------------------

def part_forces() -> None:
    """The sharp band at smoothing 0.5, solved to rtol 1e-8 (the force PDF reaches far into the
    tail, where the study's rtol = 1e-6 leaves a noise floor near 1e-8), against the Gaussian."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    import shearband
    from shearband.forces import force_pdf, spectrum

    s = 0.5
    sharp = shearband.solve(scene(s), rtol=1e-8)
    gauss = gaussian_band(sharp.r_half)
    fig, (ax_p, ax_q) = plt.subplots(1, 2, figsize=(11, 4), layout="constrained")
    rows = {}
    omega = np.geomspace(1e-4, 1e2, 241)
    for name, sol, style in (("sharp", sharp, "-"), ("gaussian", gauss, "--")):
        pdf = force_pdf(sol, 3.0)
        spec = spectrum(sol, 3.0, omega)
        rows[name] = {**pdf.summary(), **spec.summary()}
        F = np.linspace(1e-3, 8.0 * pdf.F0, 801)  # rho(0) is 0/0 in 3-D (r = 0)
        ax_p.semilogy(F, pdf.rho(F), style, label=f"{name} (F0 = {pdf.F0:.3g})")
        ax_q.loglog(spec.omega, spec.Q, style, label=name)
    NUMBERS["forces"] = rows
    NUMBERS["forces"]["sharp_nodes"] = sharp.stats.nodes
    NUMBERS["forces"]["r_half"] = sharp.r_half
    print(f"forces (smoothing {s}, rtol 1e-8, {sharp.stats.nodes} nodes, r_half {sharp.r_half:.4f}):")
    for name in ("sharp", "gaussian"):
        print(f"  {name}: " + ", ".join(f"{k} {v:.4g}" for k, v in rows[name].items()))
    ax_p.set(xlabel="F", ylabel="rho(F)", title="force PDF (MODEL.md: rho = P / ((D-1) r^(D-2)))")
    ax_q.set(xlabel="omega (1/tau0)", ylabel="Q(omega)", title="power spectrum")
    ax_p.legend()
    ax_q.legend()
    fig.suptitle(f"sharp-edged band (smoothing {s:g}) against the Gaussian band of the same r_half")
    fig.savefig(HERE / "fronts_forces.png", dpi=100)
    plt.close(fig)


# -- cost: continuation against a solve per point ------------------------------------------------

def part_timing(rounds: int = 7) -> None:
    """The cost per point of the smoothing-1 branch (delta_phi 0.005 -> 0.05) against an
    independent spectral solve per point, in this process: benchmarks/continuation_speed.py."""
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from continuation_speed import run_scene

    NUMBERS["timing"] = run_scene("fronts", rounds)


def main(parts: list[str]) -> None:
    parts = parts or ["map", "smoothing", "branch", "rate_branch", "hysteresis", "forces", "timing"]
    t0 = time.perf_counter()
    branches = None
    for part in parts:
        t = time.perf_counter()
        if part == "map":
            part_map()
        elif part == "smoothing":
            part_smoothing()
        elif part == "branch":
            branches = part_branch()
        elif part == "rate_branch":
            part_rate_branch()
        elif part == "hysteresis":
            part_hysteresis(branches if branches is not None else part_branch())
        elif part == "forces":
            part_forces()
        elif part == "timing":
            part_timing()
        else:
            raise SystemExit(f"unknown part {part!r}")
        print(f"[{part}: {time.perf_counter() - t:.1f} s]")
    OUT.mkdir(parents=True, exist_ok=True)
    path = OUT / "fronts.json"
    # A partial run updates the parts it ran.
    numbers = json.loads(path.read_text()) if path.exists() else {}
    numbers.update(NUMBERS)
    path.write_text(json.dumps(numbers, indent=2, default=str) + "\n")
    print(f"total {time.perf_counter() - t0:.1f} s; numbers in {OUT / 'fronts.json'}")


if __name__ == "__main__":
    main(sys.argv[1:])
