"""Warm time and accuracy of spectral vs scipy_bvp on the hardest coupled cell of each family.

    PYTHONPATH=src python benchmarks/coupled_layers_speed.py [--repeats 10]

Families (flat kernel and no smoothing unless said; free-volume law, phi_max = 0.64):

- wall layer, 3-D: p0 = 0.3 at phi_ref = phi_inf = 0.60, delta_phi = 0.01, rate_scale = 0.01
  (P ~ A r crosses rate_scale at r ~ 0.005 grains);
- wall layer, D = 1.5: p0 = 0.999, delta_phi = 0.05, rate_scale = 1 (at r ~ 2.5e-7 grains);
- D = 1.5 hemisphere kernel, same scene (the singular wall rate and the nonlocal kernel);
- internal front, 3-D: p0 = 0.946 at phi_ref = phi_inf = 0.62, delta_phi = 0.024,
  rate_scale = 0.01 (the hardest point of issue 10's 16 x 8 sweep with a unique local root: a
  front of ~0.01 grains at r ~ 11, loop gain 0.9).

Each method at rtol = 1e-10 (atol = 0), with one BLAS thread as ``shearband.solve`` runs it
(``blas_limited``; the CPU time of the thread then holds all of the call's work): its first
call and a warm-up, then ``--repeats`` rounds
that time each method once in turn (interleaved, so that a load change on the shared machine
touches both), and the min and median over the rounds.
Accuracy against spectral at rtol = 1e-13 (up to 385 nodes), itself checked against scipy_bvp
at rtol = 1e-12 where scipy_bvp runs (it refuses D < 2: P is singular at the wall).
Accuracy = max(|A - A_ref| / A_ref, max_r |V - V_ref|) on 400 radii through the band.
The ratio is scipy_bvp's warm min over spectral's, in this run; ``cpu min`` and its ratio are
the same in CPU time of the thread (time.thread_time), which a loaded machine inflates less.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from shearband.bench._timing import Timing
from shearband.model import CoupledDensity, FreeVolumeP0, Model
from shearband.numerics._threads import blas_limited
from shearband.solvers import METHODS, OutputGrid

GRID = OutputGrid(r=(0.0,))


def _model(D, kernel, p0, phi, dphi, rate):
    law = FreeVolumeP0(p0_ref=p0, phi_ref=phi, phi_max=0.64)
    return Model(D, kernel, law, CoupledDensity(phi, dphi, rate, 0.0))


CELLS = {
    "wall layer 3-D": _model(3.0, "flat", 0.3, 0.60, 0.01, 0.01),
    "wall layer D=1.5": _model(1.5, "flat", 0.999, 0.60, 0.05, 1.0),
    "D=1.5 hemisphere": _model(1.5, "hemisphere", 0.999, 0.60, 0.05, 1.0),
    "front 3-D": _model(3.0, "flat", 0.946, 0.62, 0.024, 0.01),
}


def radii(ref) -> np.ndarray:
    """400 radii from the wall to where V_ref = 1e-10 (geometric for D < 2: bands 1e9 wide)."""
    r_end = ref.r_1e
    r = np.geomspace(1e-6, 40.0 * r_end, 400)
    V = ref.velocity(r)
    return np.concatenate([[0.0], r[V > 1e-10]])


def accuracy(sol, ref, r) -> float:
    if not sol.success:
        return float("nan")
    return max(abs(sol.A - ref.A) / ref.A, float(np.max(np.abs(sol.velocity(r) - ref.velocity(r)))))


def interleaved(calls: dict, repeats: int) -> dict:
    """{name: (first result, Timing, CPU min)}: each call once cold and once warm, then
    ``repeats`` rounds timing every call once per round (wall clock, and CPU time of the
    thread, which leaves out the waits for a core on a loaded machine)."""
    first, results = {}, {}
    for name, fn in calls.items():
        t0 = time.perf_counter()
        results[name] = fn()
        first[name] = time.perf_counter() - t0
        fn()
    times: dict = {name: [] for name in calls}
    cpu: dict = {name: [] for name in calls}
    for _ in range(repeats):
        for name, fn in calls.items():
            t0, c0 = time.perf_counter(), time.thread_time()
            fn()
            c1, t1 = time.thread_time(), time.perf_counter()
            times[name].append(t1 - t0)
            cpu[name].append(c1 - c0)
    return {name: (results[name], Timing(first=first[name], best=min(t), repeats=len(t),
                                         median=statistics.median(t)), min(cpu[name]))
            for name, t in times.items()}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=10)
    args = parser.parse_args()
    head = (f"{'cell':18s} {'method':10s} {'status':15s} {'nodes':>5s} {'accuracy':>9s} "
            f"{'estimate':>9s} {'first':>9s} {'warm min':>9s} {'warm med':>9s} {'bvp/spectral':>12s} "
            f"{'cpu min':>9s} {'cpu ratio':>9s}")
    print(head)
    print("-" * len(head))
    for label, model in CELLS.items():
        ref = METHODS["spectral"](rtol=1e-13, atol=0.0, max_nodes=385).solve(model, GRID)
        r = radii(ref)
        reasons, calls = {}, {}
        for name in ("spectral", "scipy_bvp"):
            reason = METHODS[name].unsupported(model)
            if reason is None and name == "scipy_bvp" and model.dimension < 2.0:
                reason = "P is singular at the wall for D < 2"
            if reason is not None:
                reasons[name] = reason
            else:
                solver = METHODS[name](rtol=1e-10, atol=0.0)
                calls[name] = lambda s=solver, m=model: blas_limited(s.solve, m, GRID)
        timed = interleaved(calls, args.repeats)
        rows = [(name, timed.get(name), reasons.get(name, "")) for name in ("spectral", "scipy_bvp")]
        spec_best = rows[0][1][1].best if rows[0][1] else float("nan")
        spec_cpu = rows[0][1][2] if rows[0][1] else float("nan")
        for name, run, reason in rows:
            if run is None:
                print(f"{label:18s} {name:10s} cannot run: {reason}")
                continue
            sol, t, cpu = run
            ratio = t.best / spec_best if name == "scipy_bvp" else 1.0
            cpu_ratio = cpu / spec_cpu if name == "scipy_bvp" else 1.0
            print(f"{label:18s} {name:10s} {sol.status.name:15s} {sol.stats.nodes:5d} "
                  f"{accuracy(sol, ref, r):9.1e} {sol.error_estimate:9.1e} {t.first * 1e3:7.0f}ms "
                  f"{t.best * 1e3:7.1f}ms {t.median * 1e3:7.1f}ms {ratio:12.1f} "
                  f"{cpu * 1e3:7.1f}ms {cpu_ratio:9.1f}")
        if METHODS["scipy_bvp"].unsupported(model) is None and model.dimension >= 2.0:
            check = METHODS["scipy_bvp"](rtol=1e-12).solve(model, GRID)
            print(f"{'':18s} reference: spectral(rtol=1e-13) {ref.status.name}, {ref.stats.nodes} nodes; "
                  f"scipy_bvp(rtol=1e-12) {check.status.name}, differs by {accuracy(check, ref, r):.1e}")
        else:
            print(f"{'':18s} reference: spectral(rtol=1e-13) {ref.status.name}, {ref.stats.nodes} nodes, "
                  f"estimate {ref.error_estimate:.1e}")
    print("Wall clock on a machine shared with other jobs; ratios are from this run.")


if __name__ == "__main__":
    main()
