"""Warm time and accuracy of spectral's pointwise route vs picard on the flat coupled 3-D scene.

    PYTHONPATH=src python benchmarks/pointwise_speed.py [--repeats 30]

One process, side by side, at rtol = 1e-6, 1e-10, 1e-13 (atol = 1e-3 rtol): each method's first
call, the min and median over warm repeats (after one warm-up call), and compile = first call -
warm min (the pointwise route is numpy: no JIT; spectral runs first, so its first call also pays
for building the cached node operators of each new node count, which picard then reuses).
Accuracy = max(|A/A_ref - 1|, max_r |V - V_ref|) on 0 <= r <= 30 against picard at rtol = 1e-15
(iterated to its round-off floor on 257 nodes).
Ratio = picard's warm min over spectral's, measured in this run.
"""

from __future__ import annotations

import argparse

import numpy as np

from shearband.bench import SCENES
from shearband.bench._scenes import cases_dir
from shearband.bench._timing import time_call
from shearband.solvers import METHODS

R = np.linspace(0.0, 30.0, 601)


def accuracy(sol, ref) -> float:
    return max(abs(sol.A / ref.A - 1.0), float(np.max(np.abs(sol.velocity(R) - ref.velocity(R)))))


def timed(solver, model, grid, repeats: int):
    sol, t = time_call(lambda: solver.solve(model, grid), repeats=repeats, warmup=1)
    return sol, t.first, t.best, t.median


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=30)
    args = parser.parse_args()
    case = SCENES["coupled_3d"].load(cases_dir())
    model, grid = case.model, case.output
    ref = METHODS["picard"](rtol=1e-15, atol=0.0).solve(model, grid)
    print(f"scene coupled_3d; reference picard(rtol=1e-15): A = {ref.A:.16g}, {ref.stats.nodes} nodes, "
          f"estimate {ref.error_estimate:.1e}")
    head = (f"{'rtol':>6s} {'method':9s} {'status':8s} {'nodes':>5s} {'iters':>5s} {'accuracy':>9s} "
            f"{'estimate':>9s} {'first':>9s} {'compile':>9s} {'warm min':>9s} {'warm med':>9s} "
            f"{'picard/spectral':>15s}")
    print(head)
    print("-" * len(head))
    for rtol in (1e-6, 1e-10, 1e-13):
        rows = {name: timed(METHODS[name](rtol=rtol, atol=1e-3 * rtol), model, grid, args.repeats)
                for name in ("spectral", "picard")}
        ratio = rows["picard"][2] / rows["spectral"][2]
        for name, (sol, first, best, median) in rows.items():
            print(f"{rtol:6.0e} {name:9s} {sol.status.name[:8]:8s} {sol.stats.nodes:5d} "
                  f"{sol.stats.iterations:5d} {accuracy(sol, ref):9.1e} {sol.error_estimate:9.1e} "
                  f"{first * 1e3:7.2f}ms {max(first - best, 0.0) * 1e3:7.2f}ms {best * 1e3:7.2f}ms "
                  f"{median * 1e3:7.2f}ms {ratio if name == 'spectral' else 1.0:15.2f}")
    print("times are wall clock on this machine; ratios from this run.")


if __name__ == "__main__":
    main()
