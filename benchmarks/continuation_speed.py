"""Cost per point of ``shearband.continuation`` against an independent ``solve`` per point.

    PYTHONPATH=src python benchmarks/continuation_speed.py [--rounds 7] [--scene NAME ...]

Scenes (MODEL.md units: r in grain diameters, rates in 1/tau0):

- ``fronts``: the branch of docs/studies/fronts.md, 3-D flat kernel, free-volume p0 = 0.946 at
  phi = 0.62, phi_max = 0.64, coupled density phi_inf = 0.62, rate_scale = 0.02, smoothing 1,
  delta_phi 0.005 -> 0.05 (into the region where the local equation has three roots), rtol 1e-6,
  max_nodes 513;
- ``small_2d``: the 2-D flat-kernel case of tests/test_continuation.py (p0 = 0.7 at phi = 0.80,
  phi_max = 0.84, rate_scale 0.2, smoothing 1), delta_phi 0.01 -> 0.03, rtol 1e-9.

For each scene, in one process: the first continuation (cold: it compiles the corrector, the
tangent and the fold solve once per node count), then ``--rounds`` interleaved rounds of (a) the
continuation, (b) the same with ``stability=True``, (c) the continuation with the process's BLAS
thread pool left alone (``SHEARBAND_BLAS_THREADS=0``; the others run on one BLAS thread, as
``solve`` does), and (d) ``shearband.solve`` (``spectral``, adaptive from its first level,
nothing carried over) at every parameter value of the branch. Each
round calls every row once, so a change of load hits every row alike. Reported per branch point:
wall-clock min and median over the rounds, process CPU time min (all threads: XLA runs its own),
the ratio solve / continuation of the minima and of the medians, and the compile time apart
(first continuation minus the warm minimum). The last line checks that the two computations
agree: max over the points of |A_branch - A_solve| / (rtol A_solve).
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import numpy as np

import shearband
from shearband import parse_case

P0_FRONTS = {"law": "free_volume", "p0_ref": 0.946, "phi_ref": 0.62, "phi_max": 0.64}
SCENES = {
    "fronts": ({
        "model": {"dimension": 3, "kernel": "flat"}, "p0": P0_FRONTS,
        "density": {"profile": "coupled", "phi_inf": 0.62, "delta_phi": 0.005, "rate_scale": 0.02,
                    "smoothing": 1.0},
        "solver": {"method": "spectral", "rtol": 1e-6, "options": {"max_nodes": 513}},
    }, "density.delta_phi", 0.05, 513),
    "small_2d": ({
        "model": {"dimension": 2, "kernel": "flat"},
        "p0": {"law": "free_volume", "p0_ref": 0.7, "phi_ref": 0.80, "phi_max": 0.84},
        "density": {"profile": "coupled", "phi_inf": 0.80, "delta_phi": 0.01, "rate_scale": 0.2,
                    "smoothing": 1.0},
        "solver": {"method": "spectral", "rtol": 1e-9},
    }, "density.delta_phi", 0.03, 257),
}


def timed(fn):
    """(result, wall seconds, process CPU seconds) of fn()."""
    w, c = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - w, time.process_time() - c


def run_scene(name: str, rounds: int) -> dict:
    """Time one scene (module doc), print the table and return its numbers (seconds per point)."""
    data, key, to, max_nodes = SCENES[name]
    case = parse_case(data, source=name, base_dir=None)

    def branch(stability: bool = False):
        return shearband.continuation(case, key, to, stability=stability, max_nodes=max_nodes)

    first, cold, _ = timed(branch)
    assert first.success, first.message
    n = len(first.value)
    cases = [case.with_values({key: float(v)}) for v in first.value]

    def solves():
        return [shearband.solve(c) for c in cases]

    timed(lambda: branch(True))  # compiles nothing new; the eigenvalue path's first call
    sols, _, _ = timed(solves)  # the solve's caches (operators per node count)
    def unlimited():
        os.environ["SHEARBAND_BLAS_THREADS"] = "0"
        try:
            return branch()
        finally:
            os.environ.pop("SHEARBAND_BLAS_THREADS")

    calls = {"continuation": branch, "continuation + stability": lambda: branch(True),
             "continuation, BLAS pool": unlimited, "solve per point": solves}
    rows = {label: ([], []) for label in calls}
    for _ in range(rounds):
        for label, fn in calls.items():
            _, wall, cpu = timed(fn)
            rows[label][0].append(wall / n)
            rows[label][1].append(cpu / n)
    rtol = first.settings["rtol"]
    agree = max(abs(a - s.A) / (rtol * s.A) for a, s in zip(first.A, sols, strict=True))
    print(f"\n{name}: {key} {first.start:g} -> {to:g}, {n} points, nodes {sorted(set(first.nodes))}, "
          f"{first.stats['corrector_iterations']} corrector iterations; {rounds} warm rounds")
    print(f"{'per point':<26} {'wall min':>10} {'wall median':>12} {'cpu min':>10}")
    for label, (wall, cpu) in rows.items():
        print(f"{label:<26} {min(wall) * 1e3:>8.2f} ms {statistics.median(wall) * 1e3:>9.2f} ms "
              f"{min(cpu) * 1e3:>7.2f} ms")
    c_wall, s_wall = rows["continuation"][0], rows["solve per point"][0]
    print(f"solve / continuation: {min(s_wall) / min(c_wall):.2f} (min), "
          f"{statistics.median(s_wall) / statistics.median(c_wall):.2f} (median), "
          f"{min(rows['solve per point'][1]) / min(rows['continuation'][1]):.2f} (cpu min)")
    print(f"first (cold) continuation {cold:.2f} s: compile ~ {cold - min(c_wall) * n:.2f} s beyond the "
          f"warm branch ({min(c_wall) * n:.3f} s)")
    print(f"agreement: max |A_branch - A_solve| / (rtol A_solve) = {agree:.3g} (rtol {rtol:g}); "
          f"solve nodes {sorted({s.stats.nodes for s in sols})}")
    np.testing.assert_array_less(agree, 1.0)
    return {"points": n, "nodes": sorted(set(first.nodes)), "rounds": rounds, "cold_s": cold,
            "compile_s": cold - min(c_wall) * n, "agreement": agree,
            **{label: {"wall_min": min(wall), "wall_median": statistics.median(wall), "cpu_min": min(cpu)}
               for label, (wall, cpu) in rows.items()},
            "ratio_min": min(s_wall) / min(c_wall),
            "ratio_median": statistics.median(s_wall) / statistics.median(c_wall)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=7)
    parser.add_argument("--scene", nargs="*", choices=sorted(SCENES), default=sorted(SCENES))
    args = parser.parse_args()
    print("machine: shared; compare ratios within this run only")
    for name in args.scene:
        run_scene(name, args.rounds)


if __name__ == "__main__":
    main()
