"""The explicit registry of solvers, and the ``auto`` choice.

``auto`` models no more than the scene needs: the closed form where p0 is uniform, otherwise the
cheapest method adequate for the density model.
"""

from __future__ import annotations

from typing import Any

from ..model import Model
from ._analytic import Analytic
from ._base import AbstractSolver
from ._diffrax import Diffrax
from ._picard import Picard
from ._pypde import PyPDE
from ._quadrature import Quadrature
from ._scipy_bvp import ScipyBVP
from ._scipy_ivp import ScipyIVP
from ._spectral import Spectral

__all__ = ["AUTO", "METHODS", "make_solver", "select_method"]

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


def select_method(model: Model, transient: bool = False) -> tuple[str, str]:
    """The method ``auto`` runs for ``model``, and why.

    ``transient``: the case has a ``[transient]`` scene, whose steady state ``solve`` reports.
    """
    if transient:
        return "pypde", "transient scene: its steady state by py-pde time relaxation"
    if model.uniform_log_p0 is not None:
        return "analytic", "p0 is uniform: the closed form V = p0^(r^(D-1)) is exact"
    if model.density.prescribed:
        return "quadrature", "prescribed density profile: one spectral quadrature of the rate"
    if model.density.name == "coupled":
        if Spectral.unsupported(model) is None:
            return "spectral", "coupled density: Chebyshev collocation with Newton (the flagship)"
        if Picard.unsupported(model) is None:
            return "picard", (f"coupled density; spectral cannot run it "
                              f"({Spectral.unsupported(model)}), so the numpy fixed point")
    raise ValueError(
        f"no registered method solves the {model.density.name!r} density yet "
        f"(registered: {', '.join(METHODS)})"
    )


def make_solver(name: str, options: dict[str, Any] | None = None) -> AbstractSolver:
    """An instance of the registered method ``name`` configured with ``options``.

    Raises ``ValueError`` for an unknown name (listing the valid ones) and ``TypeError`` for an
    unknown option.
    """
    try:
        cls = METHODS[name]
    except KeyError:
        raise ValueError(
            f"unknown method {name!r}; expected one of: {AUTO}, {', '.join(METHODS)}"
        ) from None
    return cls(**(options or {}))
