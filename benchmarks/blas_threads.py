"""Coupled solves with BLAS limited to one thread (``numerics._threads.blas_limited``, what
``shearband.solve`` does) against BLAS left alone, with the machine otherwise idle and beside
CPU-bound competitors, in one run.

Scene (issue 11): cases/dilatancy_coupled_2d.toml with the flat kernel, smoothing = 1,
rate_scale = 0.1, delta_phi = 0.02; ``spectral`` and ``picard`` at rtol = 1e-10, and the dense
step the issue measured alone: 7 ``numpy.linalg.solve`` of 129 x 129 (a Newton). Competitors:
``--busy`` processes running ``while True: pass`` (default: one per core). Interleaved
repeats, min and median of each. Usage: python benchmarks/blas_threads.py [--repeats N]
[--busy K]
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

import shearband
from shearband.numerics._threads import blas_limited
from shearband.solvers import make_solver

ROOT = Path(__file__).resolve().parents[1]
CASE = ROOT / "cases" / "dilatancy_coupled_2d.toml"
SCENE = {"model.kernel": "flat", "density.smoothing": 1.0, "density.rate_scale": 0.1,
         "density.delta_phi": 0.02}


def measure(calls: dict[str, object], repeats: int) -> dict[str, list[float]]:
    """Each call ``repeats`` times, interleaved (so a load change hits every row alike)."""
    times: dict[str, list[float]] = {name: [] for name in calls}
    for _ in range(repeats):
        for name, fn in calls.items():
            start = time.perf_counter()
            fn()
            times[name].append(time.perf_counter() - start)
    return times


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=15)
    ap.add_argument("--busy", type=int, default=os.cpu_count() or 1)
    args = ap.parse_args()
    case = shearband.load_case(CASE).with_values(SCENE)
    calls = {}
    for method in ("spectral", "picard"):
        solver = make_solver(method, {"rtol": 1e-10})
        sol = solver.solve(case.model, case.output)  # warm-up (JIT compilation, caches)
        assert sol.success, sol.message
        calls[f"{method}, BLAS alone"] = (lambda s=solver: s.solve(case.model, case.output))
        calls[f"{method}, 1 BLAS thread"] = (
            lambda s=solver: blas_limited(s.solve, case.model, case.output))
    rng = np.random.default_rng(0)
    J = rng.standard_normal((129, 129)) + 129 * np.eye(129)
    b = rng.standard_normal(129)

    def newton() -> None:
        for _ in range(7):
            np.linalg.solve(J, b)

    calls["7 LU 129x129, BLAS alone"] = newton
    calls["7 LU 129x129, 1 BLAS thread"] = lambda: blas_limited(newton)
    rows = {"idle": measure(calls, args.repeats)}
    busy = [subprocess.Popen([sys.executable, "-c", "while True: pass"])
            for _ in range(args.busy)]
    try:
        time.sleep(0.5)
        rows[f"{args.busy} busy"] = measure(calls, args.repeats)
    finally:
        for proc in busy:
            proc.kill()
            proc.wait()
    print(f"{CASE.name} with {SCENE}, rtol 1e-10, {os.cpu_count()} cores, {args.repeats} "
          "interleaved repeats; the machine is shared, so 'idle' means no competitor of ours")
    print(f"{'call':<32}{'machine':>10}{'min ms':>10}{'median ms':>11}")
    for where, times in rows.items():
        for name, t in times.items():
            print(f"{name:<32}{where:>10}{min(t) * 1e3:>10.2f}{statistics.median(t) * 1e3:>11.2f}")


if __name__ == "__main__":
    main()
