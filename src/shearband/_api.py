"""The Python entry points: :func:`solve` a :class:`~shearband.Case`."""

from __future__ import annotations

import dataclasses
from typing import Any

from ._case import Case
from ._result import Solution
from .errors import CaseFileError, ConvergenceError
from .numerics._threads import blas_limited
from .solvers import AUTO, METHODS, fallback_chain, make_solver, solve_auto

__all__ = ["solve"]


def solve(
    case: Case,
    method: str | None = None,
    rtol: float | None = None,
    *,
    atol: float | None = None,
    options: dict[str, Any] | None = None,
    throw: bool = True,
) -> Solution:
    """Solve ``case`` and return its :class:`Solution`.

    ``method``, ``rtol``, ``atol`` and ``options`` override the case file's ``[solver]`` table
    (options given here replace the file's). ``method="auto"`` (the default) runs the cheapest
    method adequate for the scene and, when it fails, the next adequate one
    (:func:`~shearband.solvers.fallback_chain`); ``Solution.method_reason`` says why and
    ``Solution.attempts`` lists every method run with its status and time.

    Failure policy: with ``throw=True`` a non-success status raises
    :class:`~shearband.errors.ConvergenceError` (its ``solution`` attribute holds the result);
    with ``throw=False`` the solution is returned with its status. Invalid arguments raise
    :class:`~shearband.errors.CaseFileError`.
    """
    settings = case.solver
    name = settings.method if method is None else method
    rtol = settings.rtol if rtol is None else rtol
    atol = settings.atol if atol is None else atol
    opts = dict(settings.options if options is None else options)
    if not (0.0 < rtol < 1.0):
        raise CaseFileError(f"rtol = {rtol!r}: expected a tolerance in (0, 1)", key="solver.rtol")
    if not (0.0 <= atol < 1.0):
        raise CaseFileError(f"atol = {atol!r}: expected a tolerance in [0, 1)", key="solver.atol")
    if name == AUTO:
        transient = case.transient is not None
        try:
            chain = fallback_chain(case.model, transient=transient)
        except ValueError as exc:
            raise CaseFileError(f"{case.source}: solver.method = 'auto': {exc}",
                                key="solver.method") from None
        if opts:
            raise CaseFileError("options need an explicit method", key="solver.options")
        # Each method of the chain runs with one BLAS thread if it uses BLAS (solve_auto).
        solution = solve_auto(case.model, case.output, rtol=rtol, atol=atol,
                              transient=transient, chain=chain)
        assert solution is not None  # the chain is not empty
    else:
        solution = _solve_with(name, case, rtol, atol, opts)
    if throw and not solution.success:
        raise ConvergenceError(solution)
    return solution


def _solve_with(name: str, case: Case, rtol: float, atol: float, opts: dict[str, Any]) -> Solution:
    """The explicit method ``name`` on ``case`` (its name, model and options checked first)."""
    if name not in METHODS:
        raise CaseFileError(
            f"{case.source}: method = {name!r}: expected one of: {AUTO}, {', '.join(METHODS)}",
            key="solver.method",
        )
    cls = METHODS[name]
    why_not = cls.unsupported(case.model)
    if why_not is not None:
        raise CaseFileError(f"{case.source}: method = {name!r} cannot solve this case: {why_not}",
                            key="solver.method")
    try:
        solver = make_solver(name, {"rtol": rtol, "atol": atol, **opts})
    except (TypeError, ValueError) as exc:
        raise CaseFileError(f"{case.source}: solver.options: {exc}", key="solver.options") from None
    solution = (blas_limited(solver.solve, case.model, case.output) if solver.dense_linear_algebra
                else solver.solve(case.model, case.output))
    return dataclasses.replace(solution, method_reason="requested")
