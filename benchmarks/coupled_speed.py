"""Warm time and accuracy of spectral, picard, scipy_bvp and a hand-written solve_bvp, coupled.

    PYTHONPATH=src python benchmarks/coupled_speed.py [--rounds 30] [--profile]

Cases (issue 11, item 4): ``cases/dilatancy_coupled_smoothed_2d.toml`` (2-D, flat kernel,
smoothing 1, rate_scale 0.1, delta_phi 0.02) and ``cases/dilatancy_coupled_smoothed_3d.toml``
(3-D, hemisphere kernel, smoothing 3).

The outside comparison is the solve a user would write from MODEL.md with
``scipy.integrate.solve_bvp`` (``shearband.bench._baselines.HandWrittenBVP``, also in the
work-precision scenes as ``solve_bvp_local``): the local ODE system with A as an unknown
parameter, on [0, R] with ln Pi(R) = -40 at the loosest packing, the uniform closed form at
phi_inf as initial guess, solve_bvp's own finite-difference Jacobians:

    2-D flat:        V' = -P, phi' = psi, psi' = (phi - phi_ss(P)) / smoothing^2,
                     P = A exp(r ln p0(phi));       V(0) = 1, V(R) = 0, psi(0) = 0, phi(R) = phi_inf
    3-D hemisphere:  the same with L' = ln p0(phi), P = A r exp(r L) (w(s) = 1 in 3-D, so
                     ln Pi = r^2 Integral_0^1 ln p0(phi(s r)) ds = r L(r)), and L(0) = 0.

Every call runs with one BLAS thread (``blas_limited``, as ``shearband.solve`` does). Rounds are
interleaved (each round calls every method once, so a change of load hits every row alike);
first call, then min and median over the rounds ("spectral, new T every call" moves delta_phi
by 1e-12 relative per call, so that no per-T cache hits). ``first - min`` is each method's one-off cost
(caches; spectral has no JIT compile since its Newton core is numpy). Accuracy =
max(|A - A_ref| / A_ref, max_r |V - V_ref|) on 0 <= r <= 40 against the hand-written solve_bvp
at tol = 1e-12 (~4,500 mesh nodes: an independent method at a much tighter tolerance; spectral
itself at 385 nodes is 1e-10 off, the round-off floor of its phi'' rows), checked against the
same at tol = 1e-13 (40,000-50,000 nodes, where its mesh may run out). Ratios are warm minima
from this run, over spectral's; ``cpu min`` is the same minimum in CPU time of the thread
(time.thread_time: the time the process ran, which a loaded machine inflates less than the
wall clock, since waiting for a core is not in it), with its ratio.

``--profile`` prints instead where one warm ``spectral(rtol=1e-10)`` solve of each scene spends
its time: each piece run alone on the solve's own intermediates (its levels, the last level's
node values), CPU time of the thread, minimum of repeats, and the Python-level function calls
per solve (cProfile).
"""

from __future__ import annotations

import argparse
import cProfile
import dataclasses
import itertools
import pstats
import statistics
import time
import timeit
from pathlib import Path

import numpy as np

from shearband import load_case
from shearband.bench._baselines import HandWrittenBVP
from shearband.numerics._threads import blas_limited
from shearband.solvers import METHODS, OutputGrid

CASES = Path(__file__).resolve().parents[1] / "cases"
SCENES = {"2-D flat, smoothing 1": "dilatancy_coupled_smoothed_2d.toml",
          "3-D hemisphere, smoothing 3": "dilatancy_coupled_smoothed_3d.toml"}
R_CHECK = np.linspace(0.0, 40.0, 801)
#: The hand-written solve_bvp's tolerances (its relative residual tolerance ``tol``).
BVP_TOLS = (1e-6, 1e-8, 1e-10)


def accuracy(sol, ref) -> float:
    return max(abs(sol.A - ref.A) / ref.A,
               float(np.max(np.abs(sol.velocity(R_CHECK) - ref.velocity(R_CHECK)))))


def measure(calls: dict[str, object], rounds: int
            ) -> dict[str, tuple[object, float, list[float], list[float]]]:
    """First call of each, then ``rounds`` interleaved rounds: (result, first, warm wall-clock
    times, warm CPU times of the thread)."""
    out = {}
    for name, fn in calls.items():
        t0 = time.perf_counter()
        result = blas_limited(fn)
        out[name] = (result, time.perf_counter() - t0, [], [])
    for k in range(rounds):
        for name, fn in calls.items():
            if k >= max(3, rounds // 5) and name.startswith(("scipy_bvp", "solve_bvp")):
                continue  # the slow rows: fewer rounds
            t0, c0 = time.perf_counter(), time.thread_time()
            blas_limited(fn)
            c1, t1 = time.thread_time(), time.perf_counter()
            out[name][2].append(t1 - t0)
            out[name][3].append(c1 - c0)
    return out


def scene(label: str, file: str, rounds: int) -> None:
    case = load_case(CASES / file)
    model = case.model
    grid = OutputGrid(r_max=30.0, n_points=301)
    ref = HandWrittenBVP(rtol=1e-12).solve(model, grid)
    check = HandWrittenBVP(rtol=1e-13).solve(model, grid)
    assert ref.success, ref.message
    print(f"\n## {label}: cases/{file}")
    print(f"reference: solve_bvp by hand(tol=1e-12), {ref.stats.nodes} mesh nodes, A = {ref.A:.15g}; "
          f"differs from tol=1e-13 ({check.stats.nodes} nodes, {check.status.name}) by "
          f"{accuracy(check, ref):.1e}")
    fresh = itertools.count(1)

    def spectral_new_T():
        # delta_phi moved by 1e-12 relative each call: a new truncation T, so none of the
        # per-(n, map, T) caches (Newton operators, output matrix) hit, as in a delta_phi sweep.
        d = dataclasses.replace(model.density, delta_phi=model.density.delta_phi * (1 + 1e-12 * next(fresh)))
        return METHODS["spectral"](rtol=1e-10).solve(dataclasses.replace(model, density=d), grid)

    calls: dict[str, object] = {
        "spectral(rtol=1e-10)": lambda: METHODS["spectral"](rtol=1e-10).solve(model, grid),
        "spectral, new T every call": spectral_new_T,
        "picard(rtol=1e-10)": lambda: METHODS["picard"](rtol=1e-10).solve(model, grid),
        "scipy_bvp(rtol=1e-10)": lambda: METHODS["scipy_bvp"](rtol=1e-10).solve(model, grid),
    }
    for tol in BVP_TOLS:
        calls[f"solve_bvp by hand(tol={tol:g})"] = (
            lambda tol=tol: HandWrittenBVP(rtol=tol).solve(model, grid))
    runs = measure(calls, rounds)
    spectral_min = min(runs["spectral(rtol=1e-10)"][2])
    spectral_cpu = min(runs["spectral(rtol=1e-10)"][3])
    head = (f"{'method':30s} {'status':8s} {'nodes':>6s} {'accuracy':>9s} {'first':>9s} "
            f"{'first-min':>9s} {'warm min':>10s} {'warm med':>10s} {'/spectral':>9s} "
            f"{'cpu min':>10s} {'/spectral':>9s}")
    print(head)
    print("-" * len(head))
    for name, (sol, first, times, cpu_times) in runs.items():
        status, nodes = sol.status.name[:8], sol.stats.nodes
        best, med, cpu_best = min(times), statistics.median(times), min(cpu_times)
        print(f"{name:30s} {status:8s} {nodes:6d} {accuracy(sol, ref):9.1e} {first * 1e3:7.2f}ms "
              f"{(first - best) * 1e3:7.2f}ms {best * 1e3:8.3f}ms {med * 1e3:8.3f}ms "
              f"{best / spectral_min:9.1f} {cpu_best * 1e3:8.3f}ms {cpu_best / spectral_cpu:9.1f}")


def cpu(fn) -> float:
    """The CPU time of the thread for one call of ``fn``: minimum over repeats, after warm-up."""
    for _ in range(20):
        fn()
    return min(timeit.repeat(fn, number=50, repeat=9, timer=time.thread_time)) / 50


def profile(label: str, file: str) -> None:
    """The pieces of one warm spectral(rtol=1e-10) solve of a smoothed scene, each timed alone."""
    from shearband.numerics import _coupled as C
    from shearband.numerics import _levels as L
    from shearband.solvers import _spectral as S

    model = load_case(CASES / file).model
    grid = OutputGrid(r_max=30.0, n_points=301)
    solver = METHODS["spectral"](rtol=1e-10)
    T = C.truncation(model)
    solved = []

    def newton_level(n, previous, node_map):
        return S._newton_level(model, T, n, previous, node_map)

    def record(n, previous, node_map):
        level = newton_level(n, previous, node_map)
        solved.append((n, previous, node_map, level))
        return level

    tol = solver.atol + solver.rtol

    def predicted():
        return C.predicted_nodes(model, T, tol, solver.max_nodes)

    def levels(solve_level=newton_level):
        return L.run_levels(solve_level, tol, None, solver.max_nodes,
                            remap=lambda level: C.level_map(model, T, level), first=predicted())

    run = blas_limited(levels, record)
    last = run.level
    q, _ = C.coupled_power(model)
    cgrid = C.coupled_grid(last.n, C.kernel_size(model.kernel, last.n), model.dimension,
                           model.kernel, q, last.node_map)
    r_nodes = (0.5 * T * cgrid.xi) ** q

    def radii():
        dense = C._DenseProfiles(model, cgrid, T, last.phi, last.A, last.V, last.P)
        return C.node_band_radii(dense.velocity, dense.rate, r_nodes, last.V, C.BAND_LEVELS,
                                 dense.both, last.P)

    rows = [("the whole solve", lambda: solver.solve(model, grid)),
            ("truncation T", lambda: C.truncation(model)),
            (f"first n predicted from the uniform state ({predicted()})", predicted)]
    for n, previous, node_map, level in solved:
        start = "the first guess" if previous is None else f"the {previous.n}-node solution"
        rows.append((f"Newton at {n} nodes from {start} ({level.iterations} steps)",
                     lambda a=(n, previous, node_map): newton_level(*a)))
        rows.append((f"coefficient-tail estimate at {n} nodes", lambda lv=level: L.tail_estimate(lv)))
    rows += [("level loop, all of the above but T", levels),
             ("output: band radii r_half, r_1e", radii),
             ("output in all: band radii, V, P, phi, p0 at 301 radii, the Solution",
              lambda: C.finish_coupled("spectral", model, grid, T, run, "", 0.0))]
    print(f"\n## {label}: cases/{file}, {last.n} nodes at the end")
    for name, fn in rows:
        print(f"{name:72s} {blas_limited(cpu, fn) * 1e6:8.0f} us")
    profiler = cProfile.Profile()
    profiler.enable()
    for _ in range(20):
        blas_limited(solver.solve, model, grid)
    profiler.disable()
    calls = pstats.Stats(profiler).total_calls / 20  # type: ignore[attr-defined]
    print(f"{'Python-level function calls per solve (cProfile)':72s} {calls:8.0f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=30)
    parser.add_argument("--profile", action="store_true", help=profile.__doc__)
    args = parser.parse_args()
    if args.profile:
        for label, file in SCENES.items():
            profile(label, file)
        print("\nCPU time of the thread on this machine (2 cores, shared); one BLAS thread.")
        return
    for label, file in SCENES.items():
        scene(label, file, args.rounds)
    print("\nwall clock and CPU time of the thread on this machine (2 cores, shared); one BLAS "
          "thread for every row; ratios from this run.")


if __name__ == "__main__":
    main()
