"""The explicit registry of solvers, and the ``auto`` choice.

``auto`` models no more than the scene needs: the closed form where p0 is uniform, otherwise the
cheapest method adequate for the density model. It never gives up while another adequate method
may succeed: :func:`fallback_chain` orders the adequate methods of a scene, and
:func:`solve_auto` runs the next one whenever a method ends in a failure status (``RETRY``),
recording every attempt on the solution. ``non_unique`` is an answer, not a failure: not retried.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import numbers
import reprlib
import types
import typing
from collections.abc import Sequence
from typing import Any

import numpy as np

from .._result import Attempt, Solution, Status
from ..errors import did_you_mean
from ..model import Model
from ..numerics._output import OutputGrid
from ..numerics._threads import blas_limited
from ._analytic import Analytic
from ._base import AbstractSolver
from ._diffrax import Diffrax
from ._picard import Picard
from ._pypde import PyPDE
from ._quadrature import Quadrature
from ._scipy_bvp import ScipyBVP
from ._scipy_ivp import ScipyIVP
from ._spectral import Spectral

__all__ = ["AUTO", "METHODS", "RETRY", "fallback_chain", "make_solver", "select_method", "solve_auto"]

AUTO = "auto"

METHODS: dict[str, type[AbstractSolver]] = {
    "analytic": Analytic,
    "quadrature": Quadrature,
    "spectral": Spectral,
    "picard": Picard,
    "scipy_bvp": ScipyBVP,
    "scipy_ivp": ScipyIVP,
    "diffrax": Diffrax,
    "pypde": PyPDE,
}

#: Statuses after which ``auto`` runs the next method of the chain (all failures; not
#: ``non_unique``, which every coupled method would report alike).
RETRY = frozenset(Status) - {Status.success, Status.non_unique}

#: Per scene, the adequate methods in the order ``auto`` tries them, with the reason for each.
_PRESCRIBED = (
    ("quadrature", "prescribed density profile: one spectral quadrature of the rate"),
    ("scipy_ivp", "prescribed density profile: the rate ODE by solve_ivp (adaptive steps)"),
    ("diffrax", "prescribed density profile: the rate ODE by diffrax (adaptive steps)"),
)
_COUPLED = (
    ("spectral", "coupled density: Chebyshev collocation with Newton (the flagship)"),
    ("scipy_bvp", "coupled density: scipy solve_bvp with mesh refinement (resolves wall layers "
                  "adaptively)"),
    ("picard", "coupled density: the numpy fixed point on Chebyshev nodes"),
    ("diffrax", "coupled density with smoothing: shooting from the wall (diffrax)"),
    ("pypde", "coupled density: py-pde time relaxation of the transient equation"),
)


def fallback_chain(model: Model, transient: bool = False) -> list[tuple[str, str]]:
    """The methods ``auto`` tries for ``model``, in order, each with the reason it is adequate.

    ``transient``: the case has a ``[transient]`` scene, whose steady state ``solve`` reports.
    Raises ``ValueError`` when no registered method solves the model.
    """
    candidates: Sequence[tuple[str, str]] = ()
    if transient:
        candidates = (("pypde", "transient scene: its steady state by py-pde time relaxation"),)
    elif model.uniform_log_p0 is not None:
        candidates = (("analytic", "p0 is uniform: the closed form V = p0^(r^(D-1)) is exact"),)
    elif model.density.prescribed:
        candidates = _PRESCRIBED
    elif model.density.name == "coupled":
        candidates = _COUPLED
    chain, skipped = [], []
    for name, why in candidates:
        cannot = METHODS[name].unsupported(model)
        if cannot is None:
            note = f" ({'; '.join(skipped)})" if skipped and not chain else ""
            chain.append((name, why + note))
        elif not chain:
            skipped.append(f"{name} cannot run it: {cannot}")
    if not chain:
        raise ValueError("; ".join(skipped) if skipped else (
            f"no registered method solves the {model.density.name!r} density yet "
            f"(registered: {', '.join(METHODS)})"))
    return chain


def select_method(model: Model, transient: bool = False) -> tuple[str, str]:
    """The method ``auto`` runs first for ``model``, and why (see :func:`fallback_chain`)."""
    return fallback_chain(model, transient)[0]


def solve_auto(model: Model, grid: OutputGrid, *, rtol: float, atol: float,
               transient: bool = False, skip: int = 0,
               prior: Sequence[Attempt] = (),
               chain: Sequence[tuple[str, str]] | None = None) -> Solution | None:
    """Run :func:`fallback_chain` until a method ends in a status outside ``RETRY``.

    Each method runs with ``rtol`` and ``atol`` and its default options. The solution returned
    is the first that is not retried (success or ``non_unique``); when every method fails, the
    one with the smallest error estimate. Its ``attempts`` lists every method run (``prior``
    first: attempts made elsewhere, e.g. a sweep's batched first method) and its
    ``method_reason`` says why that method and what came before. ``skip``: methods of the chain
    already run (``prior``). None when nothing is left to run. ``chain``: the caller's
    :func:`fallback_chain` of ``model`` (``transient``), when it has it already. A method with
    ``dense_linear_algebra`` runs with one BLAS thread (:func:`blas_limited`); the others
    directly (the limit costs ~20 us a call, a whole quadrature solve ~100 us).
    """
    chain = (fallback_chain(model, transient) if chain is None else chain)[skip:]
    attempts = list(prior)
    results: list[tuple[Solution, str]] = []
    for name, why in chain:
        solver = make_solver(name, {"rtol": rtol, "atol": atol})
        sol = (blas_limited(solver.solve, model, grid) if solver.dense_linear_algebra
               else solver.solve(model, grid))
        attempts.append(Attempt(name, sol.status, sol.stats.wall_time_s, sol.error_estimate))
        results.append((sol, why))
        if sol.status not in RETRY:
            break
    if not results:
        return None
    best, why = results[-1]
    if best.status in RETRY:
        best, why = min(results, key=lambda item: _estimate(item[0]))
        why += "; no adequate method succeeded: this one has the smallest error estimate"
    if len(attempts) > 1:
        why += "; auto ran " + ", then ".join(
            f"{a.method} ({a.status.name}, {a.wall_time_s:.3g} s)" for a in attempts)
    return dataclasses.replace(best, method_reason=why, attempts=tuple(attempts))


def _estimate(sol: Solution) -> float:
    est = sol.error_estimate
    return est if math.isfinite(est) else math.inf


#: Largest integer an option accepts: every count a method takes fits in 64 bits.
MAX_OPTION_INT = 2**63 - 1


def make_solver(name: str, options: dict[str, Any] | None = None) -> AbstractSolver:
    """An instance of the registered method ``name`` configured with ``options``.

    Raises ``ValueError`` for an unknown name (listing the valid ones), ``TypeError`` for an
    unknown option (listing the method's options: its dataclass fields, tolerances aside) or a
    value of the wrong type for the field's annotation (``int``: an integer, not a bool, below
    2^63; ``float``: a finite number; ``str``: a string), and whatever ``ValueError`` the
    method's own range checks raise.
    """
    try:
        cls = METHODS[name]
    except KeyError:
        raise ValueError(
            f"unknown method {name!r}; expected one of: {AUTO}, {', '.join(METHODS)}"
        ) from None
    options = dict(options or {})
    hints = _option_hints(cls)
    for key, value in options.items():
        if key not in hints:
            takes = [f for f in hints if f not in ("rtol", "atol")]
            raise TypeError(f"unknown option {key!r} for method {name!r}{did_you_mean(key, takes)}; "
                            f"it takes: {', '.join(takes) or 'no options'}")
        expected = _type_error(hints[key], value)
        if expected is not None:
            raise TypeError(f"{name}: {key} = {reprlib.repr(value)}: expected {expected}")
    return cls(**options)


@functools.cache
def _option_hints(cls: type) -> dict[str, Any]:
    """The resolved annotation of each dataclass field of ``cls`` (``typing.get_type_hints``
    evaluates the string annotations, ~0.5 ms a call: done once per method)."""
    hints = typing.get_type_hints(cls)
    return {f.name: hints[f.name] for f in dataclasses.fields(cls)}


def _type_error(hint: Any, value: Any) -> str | None:
    """What ``value`` should have been for the annotation ``hint``, or None when it fits."""
    kinds = typing.get_args(hint) if isinstance(hint, types.UnionType) else (hint,)
    if value is None and type(None) in kinds:
        return None
    # numbers.Integral / Real: numpy scalars count too; bool is an int to Python, not here.
    is_int = isinstance(value, numbers.Integral) and not isinstance(value, bool | np.bool_)
    if int in kinds and is_int and abs(value) <= MAX_OPTION_INT:
        return None
    if float in kinds and isinstance(value, numbers.Real) and not isinstance(value, bool | np.bool_) and _finite(value):
        return None
    if str in kinds and isinstance(value, str):
        return None
    names = {int: "an integer below 2^63" if is_int else "an integer",
             float: "a finite number", str: "a string"}
    return " or ".join(names[k] for k in kinds if k in names)


def _finite(value: numbers.Real) -> bool:
    try:
        return math.isfinite(value)
    except OverflowError:  # an integer beyond the float range
        return False
