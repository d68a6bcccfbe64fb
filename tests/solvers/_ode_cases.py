"""Cases shared by the ODE-solver tests: uniform closed forms and quadrature references."""

from __future__ import annotations

import functools
import os

import numpy as np

from shearband import load_case, parse_case, solve

CASES = os.path.join(os.path.dirname(__file__), os.pardir, os.pardir, "cases")


def uniform_case(dimension: float, p0: float):
    """A constant-p0 case in D dimensions: V = p0^(r^(D-1)), A = -(D-1) ln p0."""
    data = {"model": {"dimension": dimension, "kernel": "flat"},
            "p0": {"law": "constant", "value": p0}, "output": {"r_max": 30.0, "n_points": 121}}
    return parse_case(data, source=f"uniform D={dimension}", base_dir=None)


def closed_form_errors(sol, dimension: float, p0: float) -> tuple[float, float]:
    """max |V - p0^(r^(D-1))| on the output grid and |A / A_exact - 1|."""
    V = p0 ** (sol.r ** (dimension - 1.0))
    A = -(dimension - 1.0) * np.log(p0)
    return float(np.max(np.abs(sol.V - V))), abs(sol.A / A - 1.0)


@functools.cache
def quadrature_reference(name: str):
    """``quadrature`` (spectral) at rtol 1e-13 on a committed case: the reference profile."""
    case = load_case(os.path.join(CASES, name))
    return case, solve(case, "quadrature", 1e-12, atol=1e-13)


def coupled_case(dimension: float = 3.0, delta_phi: float = 0.02, smoothing: float = 2.0,
                 kernel: str = "flat", p0_ref: float | None = None, rate_scale: float = 0.05):
    """A coupled-density case with the free-volume law, phi_ref = phi_inf = 0.6.

    p0_ref defaults to 0.99 in 3-D (a wide band) and 0.7 in 2-D.
    """
    if p0_ref is None:
        p0_ref = 0.99 if dimension >= 2.5 else 0.7
    data = {"model": {"dimension": dimension, "kernel": kernel},
            "p0": {"law": "free_volume", "p0_ref": p0_ref, "phi_ref": 0.6, "phi_max": 0.64},
            "density": {"profile": "coupled", "phi_inf": 0.6, "delta_phi": delta_phi,
                        "rate_scale": rate_scale, "smoothing": smoothing},
            "output": {"r_max": 30.0, "n_points": 121}}
    return parse_case(data, source=f"coupled D={dimension}", base_dir=None)
