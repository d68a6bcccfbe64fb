"""The local steady state of the coupled density (flat kernel, no smoothing).

With the flat kernel the rate is local and with smoothing = 0 the density is phi = phi_ss(P)
pointwise, so for a given A the packing fraction at each r solves one scalar equation

    phi = phi_ss(P),   P = A r^(D-2) exp(r^(D-1) ln p0(phi))                      (r in d_g)

h(phi) = phi - phi_ss(P(phi)) is negative at phi_inf - delta_phi and positive at phi_inf (phi_ss
lies between the two), so the root is bracketed; it is unique when phi_ss(P(phi)) has slope < 1
(no bistable branch), which :func:`local_slope` lets a caller check.
"""

from __future__ import annotations

import numpy as np

from ._density import CoupledDensity
from ._model import Model

__all__ = ["local_phi", "local_slope"]


def _rate(model: Model, r: np.ndarray, A: float, phi: np.ndarray) -> np.ndarray:
    D = model.dimension
    return A * r ** (D - 2.0) * np.exp(r ** (D - 1.0) * model.p0.log_p0(phi))


def local_phi(model: Model, r: np.ndarray, A: float) -> np.ndarray:
    """phi(r) solving phi = phi_ss(A r^(D-2) exp(r^(D-1) ln p0(phi))) at each r (numpy).

    Chandrupatla's bracketed root finder (SciPy ``elementwise.find_root``) on the bracket
    [phi_inf - delta_phi, phi_inf]; at r = 0 the wall limit (phi_inf for D > 2, where P(0) = 0,
    phi_inf - delta_phi for D < 2, where P(0) is infinite).
    """
    from scipy.optimize import elementwise

    density = model.density
    if not isinstance(density, CoupledDensity):
        raise TypeError(f"local_phi needs the coupled density, not {density.name!r}")
    r = np.asarray(r, dtype=float)
    hi, lo = density.phi_inf, density.phi_inf - density.delta_phi
    out = np.full(r.shape, hi)
    if density.delta_phi == 0.0:
        return out
    inside = r > 0.0 if model.dimension != 2.0 else np.ones(r.shape, dtype=bool)
    if model.dimension < 2.0:
        out[~inside] = lo

    def h(phi: np.ndarray, rr: np.ndarray) -> np.ndarray:
        return phi - density.phi_ss(_rate(model, rr, A, phi))

    ri = r[inside]
    res = elementwise.find_root(h, (np.full(ri.shape, lo), np.full(ri.shape, hi)), args=(ri,),
                                tolerances={"xatol": 1e-16, "xrtol": 4e-16})
    x = np.where(res.success, res.x, np.nan)
    out[inside] = x
    return out


def local_slope(model: Model, r: np.ndarray, A: float, phi: np.ndarray) -> np.ndarray:
    """d phi_ss(P(phi)) / d phi at the given (r, phi): below 1 everywhere means a unique root.

    d/dphi phi_ss(P) = phi_ss'(P) P r^(D-1) d ln p0/dphi, by central differences in phi (the laws
    are smooth; this is a diagnostic, not part of the solution).
    """
    density = model.density
    assert isinstance(density, CoupledDensity)
    r, phi = np.asarray(r, dtype=float), np.asarray(phi, dtype=float)
    h = 1e-7 * max(density.delta_phi, 1e-12)
    out = np.zeros(r.shape)
    # At the wall phi is fixed by the limit P(0) = 0 or infinite (D != 2): slope 0 there.
    inside = r > 0.0 if model.dimension != 2.0 else np.ones(r.shape, dtype=bool)
    ri, pi = r[inside], phi[inside]
    up = density.phi_ss(_rate(model, ri, A, pi + h))
    down = density.phi_ss(_rate(model, ri, A, pi - h))
    out[inside] = (up - down) / (2.0 * h)
    return out
