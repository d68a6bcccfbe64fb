"""``diffrax``: the velocity ODE of a prescribed density integrated by diffrax under jax.jit.

Coupled densities (with smoothing > 0) are solved by shooting from the wall
(:func:`~shearband.numerics._shooting.solve_coupled_shooting`), which detects the growing mode.
"""

from __future__ import annotations

import dataclasses
import functools
import itertools
import time
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from .._jax import jax_modules
from .._result import Solution, Status
from ..model import Model, TableDensity, TableP0
from ..numerics._ode import RadialODE, Run, piecewise, solve_ode
from ..numerics._output import OutputGrid
from ..numerics._radial import radial_power
from ..numerics._shooting import shooting_unsupported, solve_coupled_shooting
from ._base import AbstractSolver

__all__ = ["Diffrax"]

DIFFRAX_SOLVERS = ("tsit5", "dopri8")
#: Below this the PID controller spends its steps on round-off.
_RTOL_FLOOR = 1e-13


@dataclass(frozen=True, kw_only=True)
class Diffrax(AbstractSolver):
    """diffrax (JAX, float64) on the velocity ODE of a prescribed phi(r).

    Solves dV/dr = -P(r) = -A K(r), V(0) = 1, V(inf) = 0, K = r^(D-2) Pi(r), as the inward
    integration of dI/dt = -g(t), g = q t^(a-1) Pi(t^q), on r = t^q from the quadrature bound T
    to the wall (:mod:`~shearband.numerics._ode`); A = 1/I(0), V = A I from diffrax's dense
    output. ``solver`` is ``tsit5`` (Tsitouras 5(4), order 5) or ``dopri8`` (Dormand-Prince
    8(7), order 8, the default), with a ``PIDController(rtol, atol)``. The kernel average uses
    a Gauss(-Jacobi) rule of ``kernel_nodes`` points (one for the flat kernel).

    The integration is jit-compiled once per (law and density type, D, kernel, kernel nodes,
    solver, max_steps) and cached at module level; the physical parameters, T and the
    tolerances are traced arguments, so new parameter values and the comparison runs do not
    recompile. Error estimate: comparison runs at tolerances atol + rtol, /16, ... until two
    agree to atol + rtol (plus, for a non-flat kernel, one run with twice the kernel nodes).
    Lengths in grain diameters, V in wall speeds, P in 1/tau0 per grain diameter.

    A run that does not finish (e.g. ``max_steps`` reached) returns ``Status.solver_failed``
    with diffrax's message. Table p0 laws and table densities are numpy-only: unsupported.
    """

    name: ClassVar[str] = "diffrax"
    order: ClassVar[str] = "8 (dopri8), 5 (tsit5)"

    solver: str = "dopri8"
    kernel_nodes: int = 48
    max_steps: int | None = None
    """Step cap per integration; None: 4096 for a prescribed profile, 100000 for shooting."""

    def __post_init__(self) -> None:
        if self.solver not in DIFFRAX_SOLVERS:
            raise ValueError(f"diffrax: solver = {self.solver!r}: expected one of: "
                             f"{', '.join(DIFFRAX_SOLVERS)}")
        if self.kernel_nodes < 1:
            raise ValueError(f"diffrax: kernel_nodes = {self.kernel_nodes}: expected >= 1")
        if self.max_steps is not None and self.max_steps < 1:
            raise ValueError(f"diffrax: max_steps = {self.max_steps}: expected >= 1")

    @classmethod
    def unsupported(cls, model: Model) -> str | None:
        if isinstance(model.p0, TableP0):
            return "the table p0 law is numpy-only (PCHIP), not available under JAX"
        if isinstance(model.density, TableDensity):
            return "the table density is numpy-only (PCHIP), not available under JAX"
        if not model.density.prescribed:
            return shooting_unsupported(model)
        return None

    def solve(self, model: Model, grid: OutputGrid) -> Solution:
        self.check(model)
        if not model.density.prescribed:
            return self._solve_coupled(model, grid)
        return self._solve_prescribed(model, grid)

    def _solve_coupled(self, model: Model, grid: OutputGrid) -> Solution:
        # Shooting integrates a long domain with tightened steps: more steps than the rate ODE.
        return solve_coupled_shooting(model, grid, rtol=self.rtol, atol=self.atol,
                                      solver=self.solver.capitalize(),
                                      max_steps=self.max_steps or 100_000, method=self.name)

    def _run(self, ode: RadialODE, tol: float) -> Run:
        _, jnp = jax_modules()
        model = ode.model
        integrate = _integrator(type(model.p0), type(model.density), model.dimension,
                                model.kernel, ode.n_kernel, self.solver, self.max_steps or 4096)
        evaluate = _evaluator()
        # Split at the density's features, each piece starting with a fresh step (as scipy_ivp
        # does): one controller started at T steps over a layer far thinner than the band, in
        # every comparison run alike, so the runs agree on a wrong answer.
        y = jnp.asarray(ode.tail(np.asarray(ode.T)), dtype=float)
        edges = ode.breakpoints()
        pieces, nfev = [], 0
        for t0, t1 in itertools.pairwise(edges):
            sol = integrate(_params(model.p0), _params(model.density), ode.T, t0, t1, y, tol,
                            tol * ode.i_scale)
            nfev += int(sol.stats["num_steps"]) * _new_stages(self.solver)
            if not bool(sol.result == _results().successful):
                message = f"diffrax ({self.solver}): {_result_message(sol.result)}"
                return Run(A=np.nan, I=lambda t: np.full_like(t, np.nan), nfev=nfev, ok=False,
                           message=message, tol=tol)

            def dense(t: np.ndarray, sol: Any = sol) -> np.ndarray:
                """I at the points t of this piece, shape (1, len(t)) like solve_ivp's."""
                t = np.atleast_1d(np.asarray(t, dtype=float))
                return np.asarray(evaluate(sol, jnp.asarray(t))).reshape(1, -1)

            pieces.append(dense)
            y = sol.ys[-1]
        return Run(A=1.0 / float(y), I=piecewise(edges, pieces), nfev=nfev, ok=True,
                   message=Status.success.value, tol=tol)

    def _solve_prescribed(self, model: Model, grid: OutputGrid) -> Solution:
        start = time.perf_counter()
        return solve_ode(self.name, self._run, model, grid, rtol=self.rtol, atol=self.atol,
                         kernel_nodes=self.kernel_nodes, floor=_RTOL_FLOOR, started=start)


@functools.cache
def _new_stages(solver: str) -> int:
    """Vector-field evaluations per step: the tableau's stages, less one when FSAL."""
    import diffrax

    tableau = {"tsit5": diffrax.Tsit5, "dopri8": diffrax.Dopri8}[solver].tableau
    return len(tableau.c) + 1 - int(tableau.fsal)


def _params(obj: Any) -> tuple[float, ...]:
    """The init fields of a law or density, as the traced arguments of the compiled run."""
    return tuple(float(getattr(obj, f.name)) for f in dataclasses.fields(obj) if f.init)


def _results() -> Any:
    import diffrax

    return diffrax.RESULTS


def _result_message(result: Any) -> str:
    text = str(result)  # "diffrax._solution.RESULTS<message>"
    return text[text.find("<") + 1 : -1] if "<" in text else text


@functools.lru_cache(maxsize=64)
def _integrator(p0_cls: type, density_cls: type, dimension: float, kernel: str, n_kernel: int,
                solver: str, max_steps: int) -> Any:
    """The jitted inward integration of one piece [t0 -> t1] for one static configuration
    (cached: compiled once; T, the piece's ends and its start value are traced)."""
    jax, jnp = jax_modules()
    import diffrax

    q, a = radial_power(dimension)
    solver_cls = {"tsit5": diffrax.Tsit5, "dopri8": diffrax.Dopri8}[solver]

    def run(p0_params, density_params, T, t0, t1, y0, rtol, atol):
        model = Model(dimension=dimension, kernel=kernel, p0=p0_cls(*p0_params),
                      density=density_cls(*density_params))
        ode = RadialODE(model=model, n_kernel=n_kernel, q=q, a=a, T=T)
        term = diffrax.ODETerm(lambda t, y, args: -ode.g(t, xp=jnp))
        return diffrax.diffeqsolve(
            term, solver_cls(), t0=t0, t1=t1, dt0=None, y0=y0,
            stepsize_controller=diffrax.PIDController(rtol=rtol, atol=atol),
            saveat=diffrax.SaveAt(t1=True, dense=True), max_steps=max_steps, throw=False)

    return jax.jit(run)


@functools.cache
def _evaluator() -> Any:
    """jit(vmap(sol.evaluate)): the dense output at many t in one call."""
    jax, _ = jax_modules()
    return jax.jit(lambda sol, t: jax.vmap(sol.evaluate)(t))
