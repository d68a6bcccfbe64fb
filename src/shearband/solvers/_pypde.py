"""``pypde``: the coupled steady state by py-pde time relaxation of the transient equation."""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from .._result import Solution, Stats, Status
from ..model import Model
from ..numerics._output import OutputGrid, finish
from ..numerics._relaxation import RadialGrid, dense_memory, domain_radius, make_pde
from ..numerics._uniqueness import check_unique, early_non_unique
from ._base import AbstractSolver

__all__ = ["PyPDE", "floor_error", "relax_to_steady"]

IVP_METHODS = ("BDF", "LSODA", "Radau")
#: The residual must fall to this fraction of atol + rtol: its effect on V then lies far below
#: the discretisation error that the estimate measures.
RESIDUAL_FRACTION = 1e-3
_RESIDUAL_FLOOR = 1e-13


def relax_to_steady(grid: RadialGrid, phi0: np.ndarray, residual_tol: float, max_time: float,
                    method: str) -> tuple[np.ndarray, float, bool, str, int]:
    """Relax ``phi0`` on ``grid`` in pseudo-time (relaxation_time = 1) until steady.

    py-pde's ``scipy`` solver (``solve_ivp`` with ``method``) advances the state; its
    ``SteadyStateTracker``, evaluated at the geometric times 0.1 * 4^k, stops the run once
    max |d phi/dt| <= ``residual_tol``. Returns phi, the final residual max |d phi/dt|, whether
    it is steady, a message and the evaluations of the evolution rate.
    """
    import pde
    eq, state = make_pde(grid, relaxation_time=1.0)
    state.data[:] = phi0
    tracker = pde.SteadyStateTracker(interrupts=pde.GeometricInterrupts(0.1, 4.0),
                                     atol=residual_tol, rtol=0.0, evolution_rate=eq.rate_data)
    try:
        final, info = eq.solve(state, t_range=max_time, tracker=[tracker], backend="scipy",
                               solver="scipy", method=method, jac=eq.jac, rtol=1e-8,
                               atol=0.1 * residual_tol, ret_info=True)
    except (RuntimeError, FloatingPointError) as exc:  # py-pde's solver errors, NaN in the rate
        return state.data, np.inf, False, f"py-pde scipy solver ({method}) failed: {exc}", 0
    phi = np.array(final.data)
    residual = float(np.max(np.abs(eq.rate_data(phi))))
    steady = residual <= residual_tol
    controller = info.get("controller", {})
    nfev = int(info.get("solver", {}).get("steps", 0))
    t_final = controller.get("t_final", max_time)
    message = (f"{controller.get('stop_reason', 'stopped')} at t = {t_final:.4g} relaxation "
               f"times; max |d phi/dt| = {residual:.3g} (tolerance {residual_tol:.3g})")
    return phi, residual, steady, message, nfev


def floor_error(model: Model, cells: int, R: float) -> float:
    """The error of the grid's V and A on ``cells`` cells of [0, R] for the uniform profiles.

    For phi = phi_inf and phi = phi_inf - delta_phi (the two ends of the coupled density's range)
    the discrete A and V at the faces (midpoint rule, :class:`RadialGrid`) against the closed
    form p0^(r^(D-1)): max(|A/A_exact - 1|, max |V - V_exact|), the smaller of the two. The
    coupled profile lies between them and adds layers, so its second-order error at that cell
    count is no smaller: a lower bound known before any relaxation (O(cells), ~0.1 ms).
    """
    D = model.dimension
    errors = []
    for phi in model.density.phi_range():
        grid = RadialGrid(model, cells, R)
        A, V = grid.velocity_faces(np.full(cells, phi))
        log_p0 = float(model.p0.log_p0(np.float64(phi)))
        exact = np.exp(grid.faces ** (D - 1.0) * log_p0)
        errors.append(max(abs(A / (-(D - 1.0) * log_p0) - 1.0), float(np.max(np.abs(V - exact)))))
    return min(errors)


@dataclass(frozen=True, kw_only=True)
class PyPDE(AbstractSolver):
    """Steady coupled density by time relaxation of the transient dilatancy equation (py-pde).

    Relaxes, from phi = phi_inf, in pseudo-time t (units of the relaxation time),

        d(phi)/dt = smoothing^2 phi'' - (phi - phi_ss(P[phi](r))),   phi'(0) = 0, phi(R) = phi_inf,

    whose steady state is the ``coupled`` solution (MODEL.md); P[phi] = A K[phi] with A = 1 /
    Integral K is recomputed from phi at every evaluation (:mod:`~shearband.numerics._relaxation`:
    cell-centred grid on [0, R], R where ln Pi <= -ln(1000 / (atol + rtol)) for any phi, midpoint
    rate integral, 3-point Laplacian). Time stepping: py-pde's ``scipy`` solver with ``method``
    (implicit BDF by default: the Laplacian makes the problem stiff). A level is steady when
    max |d phi/dt| <= 1e-3 (atol + rtol); not steady by ``max_time`` gives
    ``Status.max_iterations``.

    Order 2 in the cell size h. Error estimate: grid refinement. N cells (``cells``, then
    doubling up to ``max_cells``, each level started from the previous one) until V at the
    coarse faces and A (relative) of two levels differ by at most atol + rtol; that difference,
    a bound on the coarser level's error, is the estimate (so about 3 times the returned finer
    level's error). Lengths in grain diameters, V in wall speeds, P in 1/tau0 per grain.

    Unreachable tolerances are refused at once (``max_refinements``, with the tolerance that
    can be reached): :func:`floor_error` bounds the error at ``max_cells`` from below before any
    relaxation (the uniform profiles at the ends of the density's range; order 2 in h), unless
    ``cells = max_cells`` (a fixed-resolution run, which has no estimate to reach anyway). Flat
    kernel without smoothing: a non-unique steady state is reported as ``non_unique``, checked
    at a pilot A before relaxing and at the final A after (:mod:`~shearband.numerics._uniqueness`).
    """

    name: ClassVar[str] = "pypde"
    order: ClassVar[str] = "2"

    cells: int = 64
    max_cells: int = 2048
    max_time: float = 1e4
    method: str = "BDF"

    def __post_init__(self) -> None:
        if self.cells < 8:
            raise ValueError(f"pypde: cells = {self.cells}: expected an integer >= 8")
        if self.max_cells < self.cells:
            raise ValueError(f"pypde: max_cells = {self.max_cells}: expected >= cells = "
                             f"{self.cells}")
        if not self.max_time > 0.0:
            raise ValueError(f"pypde: max_time = {self.max_time}: expected > 0 (relaxation times)")
        if self.method not in IVP_METHODS:
            raise ValueError(f"pypde: method = {self.method!r}: expected one of: "
                             f"{', '.join(IVP_METHODS)}")

    def working_memory(self) -> int:
        """The dense matrices of the finest grid, ``max_cells`` cells (see ``dense_memory``)."""
        return dense_memory(self.max_cells)

    def _refused(self, model: Model, grid: OutputGrid, started: float, scale: float,
                 floor: float, tol: float) -> Solution:
        """``max_refinements`` at once: the tolerance is below the error at ``max_cells``."""
        reach = 3.0 * floor
        message = (f"pypde cannot reach atol + rtol = {tol:.3g} here: second-order finite volumes "
                   f"on max_cells = {self.max_cells} cells have an error of at least {floor:.2g} "
                   f"(the uniform profiles at the ends of the density's range), so its estimate "
                   f"would stop near {reach:.2g}. Use rtol >= {reach:.1g}, a larger max_cells "
                   f"(the error falls as 1/cells^2), or spectral or scipy_bvp. Refused before "
                   f"relaxing. {Status.max_refinements.value}")

        def nan(r: np.ndarray) -> np.ndarray:
            return np.full(np.shape(r), np.nan)

        return finish(method=self.name, grid=grid, velocity=nan, rate=nan, phi=nan,
                      log_p0=model.p0.log_p0, A=np.nan, r_scale=scale,
                      status=Status.max_refinements, message=message, error_estimate=np.inf,
                      stats=Stats(nodes=self.max_cells), started=started)

    @classmethod
    def unsupported(cls, model: Model) -> str | None:
        if model.density.prescribed:
            return (f"the {model.density.name!r} density is prescribed: there is nothing to relax "
                    "(use quadrature)")
        if model.dimension < 2.0:
            # Measured on the stability grid: the grid-refinement estimate stays at ~0.05 up to
            # 2048 cells, because K ~ r^(D-2) is infinite at the wall and the cells see its mean.
            return (f"D = {model.dimension:g} < 2: P is singular at the wall, which cell-centred "
                    "finite volumes do not resolve (use spectral)")
        return None

    def solve(self, model: Model, grid: OutputGrid) -> Solution:
        start = time.perf_counter()
        self.check(model)
        tol = self.atol + self.rtol
        R = domain_radius(model, truncation=float(np.log(1e3 / tol)))
        scale = R / np.log(1e3 / tol) ** (1.0 / (model.dimension - 1.0))
        # A front between the branches of a non-unique local root relaxes for tens of seconds.
        early = early_non_unique(self.name, model, grid, start, scale)
        if early is not None:
            return early
        floor = floor_error(model, self.max_cells, R)
        # The two-level estimate at max_cells is ~3 x its error, at least 3 x floor (order 2).
        # cells = max_cells is a fixed-resolution run (one level, no estimate): not refused.
        if 3.0 * floor > tol and self.cells < self.max_cells:
            return self._refused(model, grid, start, scale, floor, tol)
        residual_tol = max(RESIDUAL_FRACTION * tol, _RESIDUAL_FLOOR)

        previous = None
        evaluations, levels = 0, 0
        status, err, message = Status.max_refinements, np.inf, ""
        cells = self.cells
        phi = np.full(cells, model.density.phi_far)
        while cells <= self.max_cells:
            rg = RadialGrid(model, cells, R)
            if previous is not None:
                phi = previous[0].phi_at(previous[1], rg.x)
            phi, residual, steady, message, nfev = relax_to_steady(
                rg, phi, residual_tol, self.max_time, self.method)
            evaluations += nfev * cells
            levels += 1
            if not np.all(np.isfinite(phi)):
                status, message = Status.nonfinite, f"{Status.nonfinite.value} {message}"
                break
            if not steady:
                status = Status.max_iterations if np.isfinite(residual) else Status.solver_failed
                message = f"not steady on {cells} cells: {message}. {status.value}"
                break
            A, V = rg.velocity_faces(phi)
            if previous is not None:
                A_old, V_old = previous[2], previous[3]
                err = max(abs(A - A_old) / abs(A), float(np.max(np.abs(V[::2] - V_old))))
                if err <= tol:
                    status, message = Status.success, Status.success.value
                    break
            previous = (rg, phi, A, V)
            cells *= 2
        else:
            cells //= 2
            message = (f"grid refinement estimate {err:.3g} > atol + rtol = {tol:.3g} at "
                       f"{cells} cells. {status.value}")
        rg = RadialGrid(model, cells, R)
        A, velocity, rate, density = rg.dense(phi)
        return check_unique(finish(
            method=self.name,
            grid=grid,
            velocity=velocity,
            rate=rate,
            phi=density,
            log_p0=model.p0.log_p0,
            A=A,
            r_scale=scale,
            status=status,
            message=message,
            error_estimate=err,
            stats=Stats(evaluations=evaluations, nodes=cells, iterations=levels,
                        residual=residual),
            started=start,
        ), model, rg.x)
