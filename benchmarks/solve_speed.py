"""Warm time per solve and error: ``quadrature`` against ``scipy.integrate.solve_bvp``.

Scene: cases/dilatancy_exponential_3d.toml (D = 3, flat kernel, free-volume p0, exponential
dilatancy). Reference: mpmath at 30 digits (tests/reference.py). Error = max(|A/A_ref - 1|,
max |V - V_ref| on 5 radii across the band).

The baseline solves the same problem as a two-point BVP on a truncated domain [0, R]:
    V'(r) = -A K(r),  V(0) = 1,  V(R) = 0,   A an unknown parameter,
with R where ln Pi = -40 (the quadrature's own bound, so both see the same domain).

The "x quadrature" column is each solve_bvp run's time over that of the fastest quadrature run at
least as accurate. Both are timed in this one process (minimum of repeats after warm-up; on a
shared machine compare the ratios, not the absolute times). The last lines give quadrature's
fastest warm time at an error <= 1e-12 (the issue-11 target: <= 50 us) and its ratio to
solve_bvp at the best accuracy solve_bvp reaches. Run:  python benchmarks/solve_speed.py

``--profile`` prints instead where one warm rtol = 1e-10 solve spends its CPU time
(``time.process_time``, minimum of repeats): each stage timed alone on the solve's own
intermediate arrays (docs/benchmarks.md, "Where the quadrature's time goes").
"""

from __future__ import annotations

import sys
import time
import timeit
from pathlib import Path

import numpy as np
from scipy.integrate import solve_bvp

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT / "src"), str(ROOT / "tests")]

import shearband as sb  # noqa: E402
from reference import exponential_phi, flat_reference, free_volume_log_p0  # noqa: E402
from shearband.bench._timing import time_call  # noqa: E402
from shearband.numerics._radial import radial_power  # noqa: E402
from shearband.solvers import OutputGrid, Quadrature  # noqa: E402
from shearband.solvers._quadrature import truncation_radius  # noqa: E402

RADII = (0.5, 3.0, 8.0, 15.0, 25.0)


def best_time(fn, repeats: int = 30, warmup: int = 3) -> float:
    """The minimum of ``repeats`` timed calls after ``warmup`` untimed ones (seconds)."""
    return time_call(fn, repeats=repeats, warmup=warmup - 1)[1].best


def profile(case, grid) -> None:
    """The stages of one warm solve, each timed alone (CPU time, minimum of repeats), the front
    door ``shearband.solve`` around it, and the count of Python lines and C-function calls."""
    import dataclasses

    from shearband import _result
    from shearband.solvers import _quadrature as Q

    def cpu(fn):
        for _ in range(200):
            fn()
        return min(timeit.repeat(fn, number=300, repeat=15, timer=time.process_time)) / 300

    model = case.model
    solver = Quadrature(rtol=1e-10)
    q, a = radial_power(model.dimension)
    ranges = np.array([model.density.phi_range()])
    r = np.array(grid.r)
    T, r_p, exact, _ = Q._scan(model, q, a, 1, ranges)
    half_T = 0.5 * T[:, None]

    def level():
        t = half_T * Q._shifted_nodes(65)
        log_pi = Q._log_pi(model, t, q, a, 1)
        g = Q.integrand(log_pi, t, q, a)
        both = np.vecdot(Q._level_operators(65), g[:, None, :])
        return (log_pi, g, both, *Q._integrate(both[:, :65], g, log_pi, half_T, a))

    def outputs():
        phi = model.density.phi(r)
        log_p0 = model.p0.log_p0(phi)
        return Q._rate(1.0, model.dimension, model.n_grains(r) * log_p0, r), np.exp(log_p0)

    log_pi, g, both, A, V = level()
    frozen = np.array(r)
    frozen.setflags(write=False)
    front = dataclasses.replace(case, output=grid)
    stages = [
        ("the whole solve (`Quadrature.solve`)", lambda: solver.solve(model, grid)),
        ("`shearband.solve(case)` (auto: method choice, fallback chain, result)",
         lambda: sb.solve(front)),
        ("level loop (_refine), in all", lambda: Q._refine(solver, model, ranges, q, a)),
        ("  truncation T and ln Pi at the feature radii (_scan)",
         lambda: Q._scan(model, q, a, 1, ranges)),
        ("  the level: ln Pi at 65 nodes, g, one 130 x 65 product, A, V", level),
        ("  coefficient-tail estimate, standardChop (_estimate)",
         lambda: Q._estimate(both[:, 65:], A, half_T, V, 1e-10)),
        ("  feature-radius check (_unresolved)",
         lambda: Q._unresolved(model, q, log_pi, half_T, 1, r_p, exact)),
        ("band radii r_half, r_1e: Newton (_radii)", lambda: Q._radii(T, A, V, g)),
        ("V at the output radii (_velocity)", lambda: Q._velocity(model, q, a, T, A, V, 1, r)),
        ("phi, P and p0 at the output radii (one ln p0 evaluation)", outputs),
        ("the Solution (r and V copied; P, phi, p0 kept)", lambda: _result.Solution(
            r=r, V=r, P=frozen, phi=frozen, p0=frozen, A=1.0, r_half=1.0, r_1e=1.0,
            method="quadrature", status=_result.Status.success, message="", error_estimate=0.0,
            stats=_result.Stats())),
        ("one numpy ufunc call on 65 floats (np.exp)", lambda: np.exp(g)),
        ("one numpy binary operation on 2 floats", lambda: A + A),
    ]
    whole = None
    print("| stage | CPU time (us) | share of the solve |\n| --- | --- | --- |")
    for name, fn in stages:
        t = cpu(fn)
        whole = whole or t
        print(f"| {name} | {t * 1e6:.1f} | {t / whole:.0%} |")
    lines, calls = _count(lambda: solver.solve(model, grid))
    print(f"\none warm solve executes {lines} Python lines (numpy's own Python wrappers included) "
          f"and {calls} C-function calls (sys.settrace, sys.setprofile); numpy operators and "
          "ufunc calls are neither, and come on top")


def _count(fn) -> tuple[int, int]:
    """(Python lines executed, C-function calls) of one call of ``fn``."""
    counts = [0, 0]

    def lines(frame, event, arg):
        if event == "line":
            counts[0] += 1
        return lines

    def calls(frame, event, arg):
        if event == "c_call":
            counts[1] += 1

    fn()
    sys.settrace(lines)
    sys.setprofile(calls)
    try:
        fn()
    finally:
        sys.settrace(None)
        sys.setprofile(None)
    return counts[0], counts[1]


def main() -> None:
    case = sb.load_case(ROOT / "cases" / "dilatancy_exponential_3d.toml")
    model = case.model
    if "--profile" in sys.argv[1:]:
        profile(case, OutputGrid(r=RADII))
        return
    A_ref, V_ref = flat_reference(
        3, lambda r: free_volume_log_p0(exponential_phi(r, 0.6, 0.02, 3.0), 0.99, 0.6, 0.64), RADII
    )
    A_ref, V_ref = float(A_ref), np.array(V_ref, dtype=float)

    def error(A, V):
        return max(abs(A / A_ref - 1.0), float(np.max(np.abs(V - V_ref))))

    grid = OutputGrid(r=RADII)
    rows = []
    for rtol in (1e-6, 1e-8, 1e-10, 1e-12, 1e-13):
        solver = Quadrature(rtol=rtol)
        sol = solver.solve(model, grid)
        t = best_time(lambda solver=solver: solver.solve(model, grid), repeats=200, warmup=20)
        rows.append(("quadrature", f"rtol={rtol:.0e}", error(sol.A, sol.V), t, sol.stats.nodes))

    q, a = radial_power(model.dimension)
    R = truncation_radius(model, q, a, 1) ** q

    def K(r):
        return r * np.exp(model.log_pi(r, 1))

    def fun(r, y, p):
        return -p[0] * K(r)[None, :]

    def bc(ya, yb, p):
        return np.array([ya[0] - 1.0, yb[0]])

    best_bvp = None
    # Down to 1e-13: below ~2.2e-14 solve_bvp raises the tolerance itself, and 1e-14 exhausts
    # max_nodes = 100000 after ~2 s without converging.
    for tol in (1e-3, 1e-4, 1e-5, 1e-6, 1e-7, 1e-8, 1e-9, 1e-10, 1e-11, 1e-12, 1e-13):
        def run(tol=tol):
            r0 = np.linspace(0.0, R, 11)
            return solve_bvp(fun, bc, r0, np.vstack([1.0 - r0 / R]), p=[0.02], tol=tol, max_nodes=100000)

        res = run()
        err = error(res.p[0], res.sol(np.array(RADII))[0]) if res.success else np.inf
        t = best_time(run, repeats=5, warmup=1)
        rows.append(("solve_bvp", f"tol={tol:.0e}" + ("" if res.success else f" ({res.message})"),
                     err, t, res.x.size))
        if res.success and (best_bvp is None or err < best_bvp[0]):
            best_bvp = (err, t)

    print(f"scene: {case.source}  (reference: mpmath, 30 digits)")
    print(f"{'method':<11} {'setting':<28} {'error':>9} {'time/solve':>12} {'nodes':>7}"
          f"  {'x quadrature':>12}")

    def as_fast(err):  # the fastest quadrature point at least as accurate as err
        q = [r for r in rows if r[0] == "quadrature" and r[2] <= max(err, 1e-12)]
        return min(q, key=lambda r: r[3]) if q else None

    for name, setting, err, t, nodes in rows:
        q = as_fast(err) if name == "solve_bvp" and np.isfinite(err) else None
        ratio = f"{t / q[3]:11.0f}x" if q else ""
        print(f"{name:<11} {setting:<28} {err:9.2e} {t * 1e6:9.1f} us {nodes:7d}  {ratio:>12}")
    target = min((r for r in rows if r[0] == "quadrature" and r[2] <= 1e-12), key=lambda r: r[3])
    print(f"\nquadrature at error <= 1e-12: {target[3] * 1e6:.1f} us warm ({target[1]}, "
          f"error {target[2]:.1e}, {target[4]} nodes)")
    # The quadrature point that is at least as accurate as solve_bvp's best.
    err_bvp, t_bvp = best_bvp
    q_best = as_fast(err_bvp)
    print(f"solve_bvp's best accuracy {err_bvp:.2e} takes {t_bvp * 1e3:.2f} ms; quadrature reaches "
          f"{q_best[2]:.2e} in {q_best[3] * 1e6:.1f} us: {t_bvp / q_best[3]:.0f}x faster")


if __name__ == "__main__":
    main()
