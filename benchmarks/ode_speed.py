"""Warm time and accuracy of the ODE solvers vs quadrature on a prescribed profile.

Case: cases/dilatancy_exponential_3d.toml (3-D, flat kernel, exponential dilated layer).
Reference: ``quadrature`` at atol + rtol = 1e-14 (spectrally accurate). Each method runs at
rtol = 1e-6 and 1e-10; the table gives the min and median wall time of ``repeats`` warm solves
(after one warm-up), the ratio of the min to quadrature's at the same rtol, the true errors
of V (max over the output grid, wall speeds) and A (relative), and the method's own estimate.
diffrax's compile time (first call minus the warm median; JAX and diffrax already imported) is
listed separately: at rtol 1e-10 it is ~0 because the tolerances are traced arguments.

    PYTHONPATH=src python benchmarks/ode_speed.py [--repeats 7]
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import numpy as np

from shearband import load_case, solve

CASE = os.path.join(os.path.dirname(__file__), os.pardir, "cases", "dilatancy_exponential_3d.toml")

RUNS = [
    ("quadrature", "quadrature", {}),
    ("scipy_ivp DOP853", "scipy_ivp", {"method": "DOP853"}),
    ("scipy_ivp LSODA", "scipy_ivp", {"method": "LSODA"}),
    ("scipy_ivp Radau", "scipy_ivp", {"method": "Radau"}),
    ("diffrax tsit5", "diffrax", {"solver": "tsit5"}),
    ("diffrax dopri8", "diffrax", {"solver": "dopri8"}),
]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    args = parser.parse_args()
    case = load_case(CASE)
    ref = solve(case, "quadrature", 1e-14)
    start = time.perf_counter()
    import diffrax  # noqa: F401  (imported here so that "compile s" excludes the import)

    from shearband._jax import jax_modules

    jax_modules()
    print(f"import jax + diffrax: {time.perf_counter() - start:.2f} s")
    print(f"{os.path.basename(CASE)}: reference quadrature at 1e-14 (A = {ref.A:.15g}, "
          f"estimate {ref.error_estimate:.1e}); {args.repeats} warm repeats\n")
    header = (f"{'method':<18} {'rtol':>6} {'status':<15} {'min ms':>8} {'median ms':>9} "
              f"{'x quad':>7} {'err V':>9} {'err A':>9} {'estimate':>9} {'compile s':>9}")
    print(header)
    print("-" * len(header))
    for rtol in (1e-6, 1e-10):
        base = None
        for label, method, options in RUNS:
            start = time.perf_counter()
            sol = solve(case, method, rtol, options=options, throw=False)
            first = time.perf_counter() - start
            times = []
            for _ in range(args.repeats):
                start = time.perf_counter()
                sol = solve(case, method, rtol, options=options, throw=False)
                times.append(time.perf_counter() - start)
            median = statistics.median(times)
            base = min(times) if base is None else base
            compile_s = f"{first - median:9.2f}" if method == "diffrax" else f"{'':>9}"
            err_v = float(np.max(np.abs(sol.V - ref.V)))
            err_a = abs(sol.A / ref.A - 1.0)
            print(f"{label:<18} {rtol:>6.0e} {sol.status.name:<15} {min(times) * 1e3:8.2f} "
                  f"{median * 1e3:9.2f} {min(times) / base:7.1f} {err_v:9.1e} {err_a:9.1e} "
                  f"{sol.error_estimate:9.1e} {compile_s}")
        print()


if __name__ == "__main__":
    main()
