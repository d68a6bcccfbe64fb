"""Outside baselines the benchmarks time beside the registered methods (not user methods).

``solve_bvp_local``: the coupled steady state as a user would write it from MODEL.md with
``scipy.integrate.solve_bvp``, the comparison issue 11 sets for ``spectral``. It is not in
:data:`~shearband.solvers.METHODS` (no ``auto`` choice, no case-file name): the project's own
wrapper of solve_bvp is ``scipy_bvp``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from .._result import Solution, Stats, Status
from ..model import CoupledDensity, Model
from ..numerics._output import OutputGrid, finish
from ..solvers._base import AbstractSolver

__all__ = ["BASELINES", "HandWrittenBVP"]

#: ln Pi at the truncation radius R, for the loosest packing the density allows.
LOG_PI_END = -40.0
INITIAL_MESH = 101
MAX_MESH = 100_000


@dataclass(frozen=True, kw_only=True)
class HandWrittenBVP(AbstractSolver):
    """A plain ``scipy.integrate.solve_bvp`` of the local ODE system with A as a parameter.

    Lengths in grain diameters, V in wall speeds, P in 1/tau0 (MODEL.md ``coupled``):

        2-D flat:        V' = -P,  phi' = psi,  psi' = (phi - phi_ss(P)) / smoothing^2,
                         P = A exp(r ln p0(phi))
        3-D hemisphere or uniform (w(s) = 1, so ln Pi = r^2 Integral_0^1 ln p0(phi(s r)) ds
                         = r L(r)): the same with L' = ln p0(phi), P = A r exp(r L)
        V(0) = 1, V(R) = 0, psi(0) = 0, phi(R) = phi_inf (and L(0) = 0),

    on [0, R] with ln Pi(R) = -40 at the loosest packing, from the uniform closed form at phi_inf
    on 101 points, solve_bvp's finite-difference Jacobians and ``tol = rtol`` (its relative
    residual tolerance; up to 100,000 mesh nodes). It has no error estimate of its own (NaN);
    solve_bvp's status 0 is ``success``, 1 (mesh exhausted) ``max_refinements``, else
    ``solver_failed``. Order 4 in the mesh width.
    """

    name: ClassVar[str] = "solve_bvp_local"
    order: ClassVar[str] = "4"

    @classmethod
    def unsupported(cls, model: Model) -> str | None:
        density = model.density
        if not isinstance(density, CoupledDensity) or density.smoothing <= 0.0:
            return "the hand-written local system needs the coupled density with smoothing > 0"
        if model.dimension == 2.0 and model.kernel == "flat":
            return None
        if model.dimension == 3.0 and model.kernel in ("hemisphere", "uniform"):
            return None
        return "the local system is written for D = 2 with the flat kernel and D = 3 with w(s) = 1"

    def solve(self, model: Model, grid: OutputGrid) -> Solution:
        from scipy.integrate import solve_bvp

        started = time.perf_counter()
        self.check(model)
        density = model.density
        assert isinstance(density, CoupledDensity)
        D, log_p0 = model.dimension, model.p0.log_p0
        s2, phi_inf = density.smoothing**2, density.phi_inf
        loosest = float(np.max(log_p0(np.linspace(*density.phi_range(), 65))))
        R = (LOG_PI_END / loosest) ** (1.0 / (D - 1.0))
        lp_inf = float(log_p0(np.float64(phi_inf)))
        r = np.linspace(0.0, R, INITIAL_MESH)
        flat = D == 2.0
        if flat:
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
        sol = solve_bvp(f, bc, r, y0, p=[-(D - 1.0) * lp_inf], tol=self.rtol, max_nodes=MAX_MESH)
        A = float(sol.p[0])
        i_phi = 1 if flat else 2

        def inside(r, k):
            r = np.asarray(r, dtype=float)
            return sol.sol(np.clip(r, 0.0, R))[k]

        def velocity(r):
            return np.where(np.asarray(r) <= R, inside(r, 0), 0.0)

        def phi(r):
            return np.where(np.asarray(r) <= R, inside(r, i_phi), phi_inf)

        def rate(r):
            r = np.asarray(r, dtype=float)
            log_pi = r * log_p0(inside(r, 1)) if flat else r * inside(r, 1)
            return np.where(r <= R, A * r ** (D - 2.0) * np.exp(log_pi), 0.0)

        status = (Status.success if sol.status == 0 else
                  Status.max_refinements if sol.status == 1 else Status.solver_failed)
        return finish(method=self.name, grid=grid, velocity=velocity, rate=rate, phi=phi,
                      log_p0=log_p0, A=A, r_scale=R / 40.0 ** (1.0 / (D - 1.0)), status=status,
                      message=f"{status.value} (solve_bvp: {sol.message}, {len(sol.x)} mesh nodes)",
                      error_estimate=math.nan,
                      stats=Stats(evaluations=0, nodes=len(sol.x), iterations=int(sol.niter)),
                      started=started)


BASELINES: dict[str, type[AbstractSolver]] = {HandWrittenBVP.name: HandWrittenBVP}
