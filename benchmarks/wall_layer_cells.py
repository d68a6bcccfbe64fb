"""spectral, picard and scipy_bvp on the 8 smoothed 3-D wall-layer cells at rate_scale 1e-3, timed.

    PYTHONPATH=src python benchmarks/wall_layer_cells.py [--repeats 5]

The cells (issue 10; free-volume law, p0 at phi_ref = phi_inf = 0.60, phi_max = 0.64, flat
kernel, D = 3, rate_scale = 1e-3, where phi_ss(P) has a wall layer rate_scale / A ~ 4e-4 grains
wide): p0 = 0.3 with delta_phi in {0.01, 0.05, 0.08} and smoothing in {0.5, 2}, and p0 = 0.99
with delta_phi in {0.05, 0.08} at smoothing 0.5. Each method at its defaults (rtol 1e-10,
atol 0); error = max(|A / A_ref - 1|, max |V - V_ref|) against the Green's-function reference
(``bench._green``) on 100 radii to V_ref = 1e-10. Times: warm (one solve first, then the
minimum of ``--repeats``), all methods of a cell side by side in one process, so that their
ratio holds on a loaded machine, each with one BLAS thread as ``shearband solve`` runs them
(``numerics._threads.blas_limited``).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

CELLS = [(0.3, dphi, s) for dphi in (0.01, 0.05, 0.08) for s in (0.5, 2.0)] + [
    (0.99, 0.05, 0.5), (0.99, 0.08, 0.5)]
METHODS_RUN = ("spectral", "picard", "scipy_bvp")


def main() -> None:
    from shearband.bench._reference import green_reference
    from shearband.model import CoupledDensity, FreeVolumeP0, Model
    from shearband.numerics._threads import blas_limited
    from shearband.solvers import METHODS, OutputGrid

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    for p0, delta_phi, smoothing in CELLS:
        law = FreeVolumeP0(p0_ref=p0, phi_ref=0.60, phi_max=0.64)
        model = Model(3.0, "flat", law, CoupledDensity(0.60, delta_phi, 0.001, smoothing))
        ref = green_reference(model)
        grid = OutputGrid(r=tuple(ref.r))
        parts, times = [], {}
        for name in METHODS_RUN:
            solver = METHODS[name]()
            sol = blas_limited(solver.solve, model, grid)
            best = np.inf
            for _ in range(args.repeats):
                t0 = time.perf_counter()
                blas_limited(solver.solve, model, grid)
                best = min(best, time.perf_counter() - t0)
            times[name] = best
            error = max(ref.errors(sol.A, sol.V))
            parts.append(f"{name} {sol.status.name} n={sol.stats.nodes} est {sol.error_estimate:.1e} "
                         f"err {error:.1e} {1e3 * best:.1f} ms")
        ratio = times["scipy_bvp"] / times["spectral"]
        print(f"p0={p0:g} delta_phi={delta_phi:g} smoothing={smoothing:g} ({ref.label}):\n  "
              + "\n  ".join(parts) + f"\n  scipy_bvp / spectral = {ratio:.1f}", flush=True)


if __name__ == "__main__":
    main()
