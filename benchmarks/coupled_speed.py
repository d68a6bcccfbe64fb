"""Warm time and accuracy of spectral vs scipy_bvp vs picard on the smoothed coupled 3-D case.

    PYTHONPATH=src python benchmarks/coupled_speed.py [--repeats 20]

One run, side by side: each method's first call (for spectral it includes the JAX compile of its
node sizes, reported separately as first call - warm), then the min and median wall time over
repeated warm calls, and the accuracy against a reference (spectral at 129 nodes, where its
round-off floor is still ~1e-12, checked against scipy_bvp at rtol = 1e-11).
Accuracy = max(|A - A_ref| / A_ref, max_r |V - V_ref|) on 0 <= r <= 40 grain diameters.
Ratios are scipy_bvp's warm time over each method's, measured in this run.
"""

from __future__ import annotations

import argparse
import os

import numpy as np

from shearband import load_case
from shearband.bench._timing import time_call
from shearband.solvers import METHODS, OutputGrid

CASE = os.path.join(os.path.dirname(__file__), os.pardir, "cases",
                    "dilatancy_coupled_smoothed_3d.toml")
R = np.linspace(0.0, 40.0, 801)


def accuracy(sol, ref) -> float:
    return max(abs(sol.A - ref.A) / ref.A,
               float(np.max(np.abs(sol.velocity(R) - ref.velocity(R)))))


def timed(solver, model, grid, repeats: int):
    sol, t = time_call(lambda: solver.solve(model, grid), repeats=repeats, warmup=0)
    return sol, t.first, t.best, t.median


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=20)
    args = parser.parse_args()
    case = load_case(CASE)
    model, grid = case.model, case.output
    coarse = OutputGrid(r_max=30.0, n_points=301)

    ref = METHODS["spectral"](nodes=129).solve(model, coarse)
    check = METHODS["scipy_bvp"](rtol=1e-11).solve(model, coarse)
    print(f"case: {CASE}")
    print(f"reference: spectral at 129 nodes, A = {ref.A:.15g}, its estimate "
          f"{ref.error_estimate:.1e}; scipy_bvp(rtol=1e-11) differs by {accuracy(check, ref):.1e}")

    runs = [
        ("spectral", {"rtol": 1e-10}, args.repeats),
        ("picard", {"rtol": 1e-10}, args.repeats),
        ("picard", {"rtol": 1e-10, "anderson": 4}, args.repeats),
        ("scipy_bvp", {"rtol": 1e-6}, max(3, args.repeats // 5)),
        ("scipy_bvp", {"rtol": 1e-8}, max(3, args.repeats // 5)),
        ("scipy_bvp", {"rtol": 1e-10}, max(3, args.repeats // 5)),
    ]
    rows = []
    for name, opts, repeats in runs:
        sol, first, best, median = timed(METHODS[name](**opts), model, grid, repeats)
        label = name + "(" + ", ".join(f"{k}={v:g}" for k, v in opts.items()) + ")"
        rows.append((label, sol, first, best, median))
    bvp_best = {row[0]: row[3] for row in rows if row[0].startswith("scipy_bvp")}
    bvp_tight = bvp_best["scipy_bvp(rtol=1e-10)"]

    head = (f"{'method':34s} {'status':8s} {'nodes':>6s} {'accuracy':>9s} {'estimate':>9s} "
            f"{'first call':>11s} {'compile':>9s} {'warm min':>9s} {'warm med':>9s} "
            f"{'bvp(1e-10)/this':>15s}")
    print(head)
    print("-" * len(head))
    for label, sol, first, best, median in rows:
        compile_ms = f"{(first - best) * 1e3:7.0f}ms" if label.startswith("spectral") else "-"
        print(f"{label:34s} {sol.status.name[:8]:8s} {sol.stats.nodes:6d} "
              f"{accuracy(sol, ref):9.1e} {sol.error_estimate:9.1e} {first * 1e3:9.1f}ms "
              f"{compile_ms:>9s} {best * 1e3:7.2f}ms {median * 1e3:7.2f}ms "
              f"{bvp_tight / best:15.1f}")
    print("compile = first call - warm min (JAX tracing + XLA compile of spectral's node sizes); "
          "times are wall clock on this machine, ratios from this run.")


if __name__ == "__main__":
    main()
