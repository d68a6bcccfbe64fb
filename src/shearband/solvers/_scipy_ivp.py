"""``scipy_ivp``: the velocity ODE of a prescribed density integrated by scipy's solve_ivp."""

from __future__ import annotations

import itertools
import time
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from .._result import Solution
from ..model import Model
from ..numerics._ode import RadialODE, Run, piecewise, solve_ode
from ..numerics._output import OutputGrid
from ._base import AbstractSolver

__all__ = ["ScipyIVP"]

IVP_METHODS = ("DOP853", "LSODA", "Radau")
#: solve_ivp warns below rtol = 100 eps; stay just above it.
_RTOL_FLOOR = 2.5e-14


@dataclass(frozen=True, kw_only=True)
class ScipyIVP(AbstractSolver):
    """``scipy.integrate.solve_ivp`` on the velocity ODE of a prescribed phi(r).

    Solves dV/dr = -P(r) = -A K(r), V(0) = 1, V(inf) = 0, K = r^(D-2) Pi(r), as the inward
    integration of dI/dt = -g(t), g = q t^(a-1) Pi(t^q), on r = t^q from the quadrature bound T
    to the wall (:mod:`~shearband.numerics._ode`); A = 1/I(0), V = A I. The substitution removes
    the r^(D-2) singularity of K at the wall for 1 < D < 2. The kernel average in ln Pi uses a
    Gauss(-Jacobi) rule of ``kernel_nodes`` points (one for the flat kernel). The integration is
    split at the density's feature radii, each piece a fresh ``solve_ivp`` call, so that no step
    spans a layer far thinner than the band.

    Order: that of ``method``: ``DOP853`` (explicit Runge-Kutta 8(5,3), the default), ``Radau``
    (implicit Runge-Kutta, order 5) or ``LSODA`` (Adams/BDF switching, orders 1-12). Error
    estimate: comparison runs at integrator tolerances atol + rtol, /16, /256, ... until two
    consecutive runs agree to atol + rtol in A (relative) and V (wall speeds), plus the error of
    the returned run's dense output inside its steps (against a Gauss-Legendre integral of g
    from each step's start); for a non-flat kernel a last run with twice the kernel nodes is
    compared as well. Lengths in grain
    diameters, V in wall speeds, P in 1/tau0 per grain diameter.

    A failed ``solve_ivp`` returns ``Status.solver_failed`` with its status and message.
    """

    name: ClassVar[str] = "scipy_ivp"
    order: ClassVar[str] = "8 (DOP853), 5 (Radau), 1-12 (LSODA)"

    method: str = "DOP853"
    kernel_nodes: int = 48

    def __post_init__(self) -> None:
        if self.method not in IVP_METHODS:
            raise ValueError(f"scipy_ivp: method = {self.method!r}: expected one of: "
                             f"{', '.join(IVP_METHODS)}")
        if self.kernel_nodes < 1:
            raise ValueError(f"scipy_ivp: kernel_nodes = {self.kernel_nodes}: expected >= 1")

    @classmethod
    def unsupported(cls, model: Model) -> str | None:
        if not model.density.prescribed:
            return f"the {model.density.name!r} density is not a prescribed profile"
        return None

    def _run(self, ode: RadialODE, tol: float) -> Run:
        from scipy.integrate import solve_ivp

        def fun(t: float, y: np.ndarray) -> np.ndarray:
            return np.array([-ode.g(np.asarray(t))])

        def jac(t: float, y: np.ndarray) -> np.ndarray:
            return np.zeros((1, 1))  # g does not depend on I

        extra = {} if self.method == "DOP853" else {"jac": jac}
        y = np.array([float(ode.tail(np.asarray(ode.T)))])
        edges = ode.breakpoints()
        pieces, steps, nfev = [], [], 0
        for t0, t1 in itertools.pairwise(edges):
            sol = solve_ivp(fun, (t0, t1), y, method=self.method, rtol=tol,
                            atol=tol * ode.i_scale, dense_output=True, **extra)
            nfev += sol.nfev
            message = f"solve_ivp ({self.method}) status {sol.status}: {sol.message}"
            if not sol.success:
                return Run(A=np.nan, I=lambda t: np.full_like(t, np.nan), nfev=nfev,
                           ok=False, message=message, tol=tol)
            pieces.append(sol.sol)
            steps.append(sol.t if not steps else sol.t[1:])
            y = sol.y[:, -1]
        return Run(A=1.0 / float(y[0]), I=piecewise(edges, pieces), nfev=nfev, ok=True,
                   message=message, tol=tol, steps=np.concatenate(steps))

    def solve(self, model: Model, grid: OutputGrid) -> Solution:
        start = time.perf_counter()
        self.check(model)
        return solve_ode(self.name, self._run, model, grid, rtol=self.rtol,
                         atol=self.atol, kernel_nodes=self.kernel_nodes, floor=_RTOL_FLOOR,
                         started=start)
