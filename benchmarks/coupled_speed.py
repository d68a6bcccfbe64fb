"""Warm time and accuracy of spectral, picard, scipy_bvp and a hand-written solve_bvp, coupled.

    PYTHONPATH=src python benchmarks/coupled_speed.py [--rounds 30]

Cases (issue 11, item 4): ``cases/dilatancy_coupled_smoothed_2d.toml`` (2-D, flat kernel,
smoothing 1, rate_scale 0.1, delta_phi 0.02) and ``cases/dilatancy_coupled_smoothed_3d.toml``
(3-D, hemisphere kernel, smoothing 3).

The outside comparison is the solve a user would write from MODEL.md with
``scipy.integrate.solve_bvp``: the local ODE system with A as an unknown parameter, on [0, R]
with ln Pi(R) = -40 at the loosest packing, the uniform closed form at phi_inf as initial guess,
solve_bvp's own finite-difference Jacobians:

    2-D flat:        V' = -P, phi' = psi, psi' = (phi - phi_ss(P)) / smoothing^2,
                     P = A exp(r ln p0(phi));       V(0) = 1, V(R) = 0, psi(0) = 0, phi(R) = phi_inf
    3-D hemisphere:  the same with L' = ln p0(phi), P = A r exp(r L) (w(s) = 1 in 3-D, so
                     ln Pi = r^2 Integral_0^1 ln p0(phi(s r)) ds = r L(r)), and L(0) = 0.

Every call runs with one BLAS thread (``blas_limited``, as ``shearband.solve`` does). Rounds are
interleaved (each round calls every method once, so a change of load hits every row alike);
first call, then min and median over the rounds. ``first - min`` is each method's one-off cost
(caches; spectral has no JIT compile since its Newton core is numpy). Accuracy =
max(|A - A_ref| / A_ref, max_r |V - V_ref|) on 0 <= r <= 40 against the hand-written solve_bvp
at tol = 1e-13 (40,000-50,000 mesh nodes: an independent method at a much tighter tolerance;
spectral itself at 385 nodes is 1e-10 off, the round-off floor of its phi'' rows), checked
against the same at tol = 1e-12. Ratios are warm minima from this run, over spectral's.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np

from shearband import load_case
from shearband.model import CoupledDensity, Model
from shearband.numerics._threads import blas_limited
from shearband.solvers import METHODS, OutputGrid

CASES = Path(__file__).resolve().parents[1] / "cases"
SCENES = {"2-D flat, smoothing 1": "dilatancy_coupled_smoothed_2d.toml",
          "3-D hemisphere, smoothing 3": "dilatancy_coupled_smoothed_3d.toml"}
R_CHECK = np.linspace(0.0, 40.0, 801)
#: The hand-written solve_bvp's tolerances (its relative residual tolerance ``tol``).
BVP_TOLS = (1e-6, 1e-8, 1e-10)


class HandWritten:
    """The user's solve_bvp of the local ODE system (module docstring): A and V(r)."""

    def __init__(self, model: Model, tol: float) -> None:
        density = model.density
        assert isinstance(density, CoupledDensity) and density.smoothing > 0.0
        D, log_p0 = model.dimension, model.p0.log_p0
        if not ((D == 2.0 and model.kernel == "flat") or (D == 3.0 and model.kernel == "hemisphere")):
            raise ValueError("the hand-written baseline covers 2-D flat and 3-D hemisphere scenes")
        self.model, self.tol, self.D = model, tol, D
        loosest = float(np.max(log_p0(np.linspace(*density.phi_range(), 65))))
        self.R = (40.0 / -loosest) ** (1.0 / (D - 1.0))
        self.A = float("nan")

    def solve(self) -> HandWritten:
        from scipy.integrate import solve_bvp

        model, D, R = self.model, self.D, self.R
        density, log_p0 = model.density, model.p0.log_p0
        s2, phi_inf = density.smoothing**2, density.phi_inf
        lp_inf = float(log_p0(np.float64(phi_inf)))
        r = np.linspace(0.0, R, 101)
        if D == 2.0:
            def f(r, y, p):
                P = p[0] * np.exp(r * log_p0(y[1]))
                return np.vstack([-P, y[2], (y[1] - density.phi_ss(P)) / s2])

            def bc(ya, yb, p):
                return np.array([ya[0] - 1.0, yb[0], ya[2], yb[1] - phi_inf])

            y0 = np.vstack([np.exp(r * lp_inf), np.full_like(r, phi_inf), np.zeros_like(r)])
        else:
            def f(r, y, p):
                P = p[0] * r * np.exp(r * y[1])
                return np.vstack([-P, log_p0(y[2]), y[3], (y[2] - density.phi_ss(P)) / s2])

            def bc(ya, yb, p):
                return np.array([ya[0] - 1.0, yb[0], ya[1], ya[3], yb[2] - phi_inf])

            y0 = np.vstack([np.exp(r**2 * lp_inf), r * lp_inf, np.full_like(r, phi_inf),
                            np.zeros_like(r)])
        sol = solve_bvp(f, bc, r, y0, p=[-(D - 1.0) * lp_inf], tol=self.tol, max_nodes=100_000)
        self.success, self.A, self._sol, self.nodes = sol.success, float(sol.p[0]), sol.sol, len(sol.x)
        return self

    def velocity(self, r: np.ndarray) -> np.ndarray:
        r = np.asarray(r, dtype=float)
        return np.where(r <= self.R, self._sol(np.minimum(r, self.R))[0], 0.0)


def accuracy(sol, ref) -> float:
    return max(abs(sol.A - ref.A) / ref.A,
               float(np.max(np.abs(sol.velocity(R_CHECK) - ref.velocity(R_CHECK)))))


def measure(calls: dict[str, object], rounds: int) -> dict[str, tuple[object, float, list[float]]]:
    """First call of each, then ``rounds`` interleaved rounds: (result, first, warm times)."""
    out = {}
    for name, fn in calls.items():
        t0 = time.perf_counter()
        result = blas_limited(fn)
        out[name] = (result, time.perf_counter() - t0, [])
    for k in range(rounds):
        for name, fn in calls.items():
            if k >= max(3, rounds // 5) and name.startswith(("scipy_bvp", "solve_bvp")):
                continue  # the slow rows: fewer rounds
            t0 = time.perf_counter()
            blas_limited(fn)
            out[name][2].append(time.perf_counter() - t0)
    return out


def scene(label: str, file: str, rounds: int) -> None:
    case = load_case(CASES / file)
    model = case.model
    grid = OutputGrid(r_max=30.0, n_points=301)
    ref = HandWritten(model, 1e-13).solve()
    check = HandWritten(model, 1e-12).solve()
    assert ref.success and check.success
    print(f"\n## {label}: cases/{file}")
    print(f"reference: solve_bvp by hand(tol=1e-13), {ref.nodes} mesh nodes, A = {ref.A:.15g}; "
          f"differs from tol=1e-12 ({check.nodes} nodes) by {accuracy(check, ref):.1e}")
    calls: dict[str, object] = {
        "spectral(rtol=1e-10)": lambda: METHODS["spectral"](rtol=1e-10).solve(model, grid),
        "picard(rtol=1e-10)": lambda: METHODS["picard"](rtol=1e-10).solve(model, grid),
        "scipy_bvp(rtol=1e-10)": lambda: METHODS["scipy_bvp"](rtol=1e-10).solve(model, grid),
    }
    for tol in BVP_TOLS:
        calls[f"solve_bvp by hand(tol={tol:g})"] = lambda tol=tol: HandWritten(model, tol).solve()
    runs = measure(calls, rounds)
    spectral_min = min(runs["spectral(rtol=1e-10)"][2])
    head = (f"{'method':30s} {'status':8s} {'nodes':>6s} {'accuracy':>9s} {'first':>9s} "
            f"{'first-min':>9s} {'warm min':>10s} {'warm med':>10s} {'/spectral':>9s}")
    print(head)
    print("-" * len(head))
    for name, (sol, first, times) in runs.items():
        status = ("success" if sol.success else "failed") if isinstance(sol, HandWritten) else (
            sol.status.name[:8])
        nodes = sol.nodes if isinstance(sol, HandWritten) else sol.stats.nodes
        best, med = min(times), statistics.median(times)
        print(f"{name:30s} {status:8s} {nodes:6d} {accuracy(sol, ref):9.1e} {first * 1e3:7.2f}ms "
              f"{(first - best) * 1e3:7.2f}ms {best * 1e3:8.3f}ms {med * 1e3:8.3f}ms "
              f"{best / spectral_min:9.1f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=30)
    args = parser.parse_args()
    for label, file in SCENES.items():
        scene(label, file, args.rounds)
    print("\nwall clock on this machine (2 cores, shared); one BLAS thread for every row; "
          "ratios from this run.")


if __name__ == "__main__":
    main()
