"""The explicit registry of solvers, and the ``auto`` choice.

``auto`` models no more than the scene needs: the closed form where p0 is uniform, otherwise the
cheapest method adequate for the density model.
"""

from __future__ import annotations

import dataclasses
import math
import numbers
import reprlib
import types
import typing
from typing import Any

import numpy as np

from ..errors import did_you_mean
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
    fields = {f.name: f for f in dataclasses.fields(cls)}
    hints = typing.get_type_hints(cls)
    for key, value in options.items():
        if key not in fields:
            takes = [f for f in fields if f not in ("rtol", "atol")]
            raise TypeError(f"unknown option {key!r} for method {name!r}{did_you_mean(key, takes)}; "
                            f"it takes: {', '.join(takes) or 'no options'}")
        expected = _type_error(hints[key], value)
        if expected is not None:
            raise TypeError(f"{name}: {key} = {reprlib.repr(value)}: expected {expected}")
    return cls(**options)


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
