"""Shared helpers of the coupled-density solver tests: the case files, closed forms and errors."""

from __future__ import annotations

import functools
import os

import numpy as np

from shearband import load_case
from shearband.solvers import METHODS, OutputGrid

CASES_DIR = os.path.join(os.path.dirname(__file__), os.pardir, os.pardir, "cases")
COUPLED = ("dilatancy_coupled_3d", "dilatancy_coupled_smoothed_3d", "dilatancy_coupled_2d")
#: Where profiles are compared (grain diameters): the band and its tail.
R_CHECK = np.linspace(0.0, 40.0, 401)
GRID = OutputGrid(r_max=30.0, n_points=31)


def case(name: str, **values):
    """The case file ``name`` with dotted keys replaced (``density__delta_phi=0`` style)."""
    c = load_case(os.path.join(CASES_DIR, f"{name}.toml"))
    return c.with_values({k.replace("__", "."): v for k, v in values.items()}) if values else c


def uniform_errors(sol, model, rtol: float) -> tuple[float, float]:
    """Errors of A and V against the closed form V = p0^(r^(D-1)), normalised by the tolerance."""
    D = model.dimension
    log_p0 = model.uniform_log_p0
    V_true = np.exp(R_CHECK ** (D - 1.0) * log_p0)
    A_true = -(D - 1.0) * log_p0
    e_V = np.max(np.abs(sol.velocity(R_CHECK) - V_true)) / rtol
    e_A = abs(sol.A - A_true) / (rtol * A_true)
    return float(e_A), float(e_V)


def check_uniform_closed_form(method: str, name: str, rtol: float) -> None:
    """``method`` at delta_phi = 0 (p0 uniform) reproduces the closed form within ``rtol``.

    Called on the solver directly: ``auto`` would pick ``analytic``.
    """
    from shearband import Status

    c = case(name, density__delta_phi=0.0)
    sol = METHODS[method](rtol=rtol).solve(c.model, GRID)
    assert sol.status is Status.success, sol.message
    e_A, e_V = uniform_errors(sol, c.model, rtol)
    assert e_A <= 1.0 and e_V <= 1.0


def check_agreement(c, first: tuple[str, dict], second: tuple[str, dict]) -> None:
    """Two methods (name, options) both succeed on case ``c`` and agree within the sum of their
    error estimates."""
    from shearband import Status

    a = METHODS[first[0]](**first[1]).solve(c.model, GRID)
    b = METHODS[second[0]](**second[1]).solve(c.model, GRID)
    assert a.status is Status.success, a.message
    assert b.status is Status.success, b.message
    assert difference(a, b) <= a.error_estimate + b.error_estimate


def difference(a, b) -> float:
    """max(|A_a - A_b| / A_b, max |V_a - V_b|): the quantity every error estimate bounds."""
    return max(abs(a.A - b.A) / abs(b.A),
               float(np.max(np.abs(a.velocity(R_CHECK) - b.velocity(R_CHECK)))))


@functools.cache
def reference(name: str):
    """spectral at 257 nodes (far above what rtol = 1e-10 needs), computed once per session."""
    c = case(name)
    return METHODS["spectral"](nodes=257).solve(c.model, GRID)
