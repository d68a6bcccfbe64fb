"""Cost of the py-pde machinery: steady solves, the transient scene, numba's compile time.

Case: cases/transient_3d.toml. Steady ``pypde`` at rtol 1e-3 and 1e-4 (min and median of
``repeats`` warm solves), their true V error against ``pypde`` at rtol 2e-6 (and against
``spectral`` at 1e-10 when it is registered), the transient run (``shearband relax``'s
computation) and, for the record, what py-pde's numba backend would cost: the compile time of
its Laplacian against the scipy-backend sparse operator used here.

BLAS is pinned to one thread (set before numpy loads): on a shared 2-core machine a threaded
dense LU (the implicit BDF steps) runs ~200x slower than a serial one.

    PYTHONPATH=src python benchmarks/pypde_speed.py [--repeats 3]
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import statistics
import time

import numpy as np

from shearband import METHODS, load_case, solve
from shearband._transient import relax

CASE = os.path.join(os.path.dirname(__file__), os.pardir, "cases", "transient_3d.toml")


def timed(fn, repeats):
    fn()  # warm-up
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - start)
    return out, min(times), statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    import pde

    grid = pde.CartesianGrid([[0.0, 80.0]], 256, periodic=False)
    bc = {"x-": {"derivative": 0.0}, "x+": {"value": 0.6}}
    data = np.full(256, 0.6)
    for backend in ("scipy", "numba"):
        start = time.perf_counter()
        op = grid.make_operator("laplace", bc=bc, backend=backend)
        op(data)
        first = time.perf_counter() - start
        _, warm, _ = timed(lambda op=op: op(data), 20)
        print(f"py-pde laplace, {backend:<6} backend: build + first call {first:.3f} s, "
              f"warm call {warm * 1e6:.1f} us")
    print()
    case = load_case(CASE)
    refs = {"pypde 2e-6": solve(case, "pypde", 2e-6)}
    if "spectral" in METHODS:
        refs["spectral 1e-10"] = solve(case, "spectral", 1e-10)
    print(f"{os.path.basename(CASE)}: references " + ", ".join(
        f"{k} (estimate {v.error_estimate:.1e}, {v.stats.nodes} nodes)" for k, v in refs.items()))
    header = (f"{'run':<22} {'min s':>7} {'median s':>8} {'cells':>6} {'estimate':>9} "
              + " ".join(f"{'err vs ' + k:>20}" for k in refs))
    print(header)
    print("-" * len(header))
    for rtol in (1e-3, 1e-4):
        sol, t_min, t_med = timed(lambda rtol=rtol: solve(case, "pypde", rtol), args.repeats)
        errs = " ".join(f"{np.max(np.abs(sol.V - ref.velocity(sol.r))):20.1e}"
                        for ref in refs.values())
        print(f"{'steady rtol ' + format(rtol, '.0e'):<22} {t_min:7.3f} {t_med:8.3f} "
              f"{sol.stats.nodes:6d} {sol.error_estimate:9.1e} {errs}")
    tr, t_min, t_med = timed(lambda: relax(case), args.repeats)
    print(f"{'transient (relax)':<22} {t_min:7.3f} {t_med:8.3f} {case.transient.cells:6d} "
          f"{'':>9} residual at t_end {tr.residual:.1e}, r_half {tr.r_half[0]:.4f} -> "
          f"{tr.r_half[-1]:.4f}")



if __name__ == "__main__":
    main()
