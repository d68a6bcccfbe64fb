"""The wall-force PDF rho(F) (Debregeas & Josserand, eq. 4) and its departure from exponential.

A fracture at distance r from the wall moves a cluster whose failure surface holds N_g(r) = r^(D-1)
grains; the peak it produces has height F = N_g(r) (forces in units of the force released by one
slipping grain). P(r) dr is the probability that a fracture happens in [r, r + dr] (Integral P dr
= 1), so the force PDF is the change of variables

    rho(F) = P(r) / (dF/dr) = P(r) / ((D - 1) r^(D-2)),   r = F^(1/(D-1)),

and the survival function of F is Prob(F' > F) = Integral_r^inf P = V(r). For a uniform p0,
P = A r^(D-2) p0^(r^(D-1)) with A = -(D-1) ln p0, so rho(F) = exp(-F/F0)/F0 with F0 = -1/ln p0 in
every dimension (the paper's result). Dilatancy makes rho depart from that exponential.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from .._result import Solution
from ..numerics._output import band_radius

__all__ = ["ForcePDF", "force_pdf", "force_radius", "rho_of_force"]

#: The distribution is integrated up to the force whose survival probability V is this small.
TAIL_LEVEL = 1e-17
#: "The bulk" of the distribution, where the pointwise departure is measured: F up to the force
#: whose survival probability is BULK_LEVEL (its 99.9 % quantile).
BULK_LEVEL = 1e-3


def force_radius(sol: Solution, level: float) -> float:
    """The radius (grain diameters) beyond which fractures have total probability ``level``."""
    scale = sol.r_1e if np.isfinite(sol.r_1e) and sol.r_1e > 0 else 1.0
    r = band_radius(sol.velocity, level, scale)
    if not np.isfinite(r):
        raise ValueError(f"the profile of {sol.method} never falls to V = {level:g}")
    return r


def rho_of_force(sol: Solution, dimension: float) -> Callable[[Any], np.ndarray]:
    """rho(F) = P(r) / ((D-1) r^(D-2)) at r = F^(1/(D-1)), from the dense rate ``sol.rate``.

    Defined for F > 0 (for D != 2 the expression is 0/0 or inf/inf at F = 0). Units: F in
    one-grain forces, rho in 1/(one-grain force).
    """
    dm1 = dimension - 1.0
    if dm1 <= 0.0:
        raise ValueError(f"dimension = {dimension!r}: expected D > 1")

    def rho(F: Any) -> np.ndarray:
        F = np.asarray(F, dtype=float)
        r = F ** (1.0 / dm1)
        return sol.rate(r) / (dm1 * r ** (dm1 - 1.0))

    return rho


@dataclass(frozen=True)
class ForcePDF:
    """rho(F) of one solved profile, its mean and its departure from the same-mean exponential.

    With rho_exp(F) = exp(-F/F0)/F0 (the exponential of the same mean F0):

    - ``max_rel_departure`` = max |rho/rho_exp - 1| over the bulk 0 < F <= F_bulk, F_bulk the
      99.9 % quantile of rho (where V = 1e-3), sampled at 4001 points;
    - ``l1_distance`` = Integral_0^inf |rho - rho_exp| dF (twice the total-variation distance:
      0 for identical laws, 2 for disjoint ones);
    - ``kl_divergence`` = Integral rho ln(rho/rho_exp) dF in nats. The exponential is the
      maximum-entropy law on F >= 0 with mean F0, so this is also ln(e F0) - h(rho), h the
      differential entropy: >= 0, and 0 only for the exponential.

    Integrals over F are adaptive Gauss-Kronrod (``scipy.integrate.quad``) on [0, F_end], F_end the
    force of survival probability 1e-17; ``norm`` = Integral rho dF (1 up to the quadrature and
    solver errors) is kept as a check. L1 and KL are integrated to an absolute 1e-15.
    """

    rho: Callable[[Any], np.ndarray]
    dimension: float
    F0: float
    norm: float
    F_bulk: float
    F_end: float
    max_rel_departure: float
    l1_distance: float
    kl_divergence: float

    def rho_exp(self, F: Any) -> np.ndarray:
        """The exponential law of the same mean, exp(-F/F0)/F0."""
        return np.exp(-np.asarray(F, dtype=float) / self.F0) / self.F0

    def summary(self) -> dict[str, float]:
        return {
            "F0": self.F0,
            "norm": self.norm,
            "F_bulk": self.F_bulk,
            "max_rel_departure": self.max_rel_departure,
            "l1_distance": self.l1_distance,
            "kl_divergence": self.kl_divergence,
        }


def _quad(f: Callable[[float], float], a: float, b: float, points: list[float],
          epsabs: float = 0.0) -> float:
    from scipy.integrate import quad

    value, _ = quad(f, a, b, epsabs=epsabs, epsrel=1e-13, limit=400,
                    points=[p for p in points if a < p < b] or None)
    return float(value)


def force_pdf(sol: Solution, dimension: float) -> ForcePDF:
    """rho(F), F0 and the departure measures of :class:`ForcePDF` for the solved profile ``sol``."""
    rho = rho_of_force(sol, dimension)
    dm1 = dimension - 1.0
    F_end = force_radius(sol, TAIL_LEVEL) ** dm1
    F_bulk = force_radius(sol, BULK_LEVEL) ** dm1
    # Break points spread the adaptive rule over the decades where rho lives.
    pts = [F_bulk * 1e-3, F_bulk * 1e-1, F_bulk]

    def scalar(F: float) -> float:
        return float(rho(np.asarray(F)))

    norm = _quad(scalar, 0.0, F_end, pts)
    F0 = _quad(lambda F: F * scalar(F), 0.0, F_end, pts) / norm

    def rho_e(F: float) -> float:
        return float(np.exp(-F / F0) / F0)

    # The distances vanish for an exponential rho: an absolute floor (they are O(1) numbers).
    l1 = _quad(lambda F: abs(scalar(F) - rho_e(F)), 0.0, F_end, pts, epsabs=1e-15)

    def kl_integrand(F: float) -> float:
        value = scalar(F)
        # ln(rho/rho_exp) written as a difference of logs: no overflow of 1/rho_exp far out.
        return value * (np.log(value) - (-F / F0 - np.log(F0))) if value > 0.0 else 0.0

    kl = _quad(kl_integrand, 0.0, F_end, pts, epsabs=1e-15)
    F_grid = np.linspace(0.0, F_bulk, 4001)[1:]
    max_rel = float(np.max(np.abs(rho(F_grid) / (np.exp(-F_grid / F0) / F0) - 1.0)))
    return ForcePDF(rho=rho, dimension=dimension, F0=F0, norm=norm, F_bulk=F_bulk, F_end=F_end,
                    max_rel_departure=max_rel, l1_distance=l1, kl_divergence=kl)
