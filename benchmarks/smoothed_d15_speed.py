"""spectral's Green's-function route on smoothed D = 1.5 coupled cells, against solve_bvp in t.

    PYTHONPATH=src python benchmarks/smoothed_d15_speed.py [--rounds 5]

Cells (the stability grid's, flat kernel, free-volume p0 at phi_ref = phi_inf = 0.60, phi_max
0.64): the strongest front (p0 0.3, delta_phi 0.08, rate_scale 1e-3, smoothing 0.5) and a wide
band (p0 0.99, delta_phi 0.05, rate_scale 0.01, smoothing 0.5). spectral and picard at rtol
1e-10 (atol 0), the baseline ``bench.smoothed_reference`` (scipy solve_bvp in t at tol 1e-12,
or 1e-11 where 1e-12 runs out of mesh; scipy_bvp itself refuses D < 2). One BLAS thread;
rounds interleaved, the minimum over rounds after a first (cold) call, which builds the
Green's operators (cached per grid, smoothing and T) and is reported apart. Accuracy:
max(|A / A_ref - 1|, max |V - V_ref|) against the baseline's solution.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

CELLS = {"strongest front": (0.3, 0.08, 0.001, 0.5), "wide band": (0.99, 0.05, 0.01, 0.5)}


def _model(p0: float, delta_phi: float, rate_scale: float, smoothing: float):
    from shearband.model import CoupledDensity, FreeVolumeP0, Model

    law = FreeVolumeP0(p0_ref=p0, phi_ref=0.60, phi_max=0.64)
    return Model(1.5, "flat", law, CoupledDensity(0.60, delta_phi, rate_scale, smoothing))


def main() -> None:
    from shearband.bench._reference import smoothed_reference
    from shearband.numerics._threads import blas_limited
    from shearband.solvers import METHODS, OutputGrid

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=5)
    args = parser.parse_args()
    grid = OutputGrid(r=(0.0,))
    print("| cell | method | nodes | accuracy | first call | warm (min) | baseline / method |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for label, cell in CELLS.items():
        model = _model(*cell)
        solvers = {name: METHODS[name](rtol=1e-10, atol=0.0) for name in ("spectral", "picard")}
        runs = {"baseline": lambda m=model: smoothed_reference(m)}
        runs.update({name: (lambda s=s, m=model: s.solve(m, grid)) for name, s in solvers.items()})
        first, best, out = {}, {name: np.inf for name in runs}, {}
        for name, run in runs.items():
            t0 = time.perf_counter()
            out[name] = blas_limited(run)
            first[name] = time.perf_counter() - t0
        for _ in range(args.rounds):
            for name, run in runs.items():
                t0 = time.perf_counter()
                blas_limited(run)
                best[name] = min(best[name], time.perf_counter() - t0)
        ref = out["baseline"]
        for name in runs:
            if name == "baseline":
                print(f"| {label} | solve_bvp in t | {ref.label.split('(')[-1].rstrip(')')} | - | "
                      f"{first[name]:.3f} s | {best[name]:.3f} s | 1 |")
                continue
            sol = out[name]
            err = max(abs(sol.A / ref.A - 1.0), float(np.max(np.abs(sol.velocity(ref.r) - ref.V))))
            print(f"| {label} | {name} | {sol.stats.nodes} | {err:.1e} | {first[name] * 1e3:.1f} ms | "
                  f"{best[name] * 1e3:.1f} ms | {best['baseline'] / best[name]:.0f}x |")


if __name__ == "__main__":
    main()
