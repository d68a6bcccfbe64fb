"""The radial coordinate shared by every method: r = t^q, and the truncation bound.

K dr = q t^(a-1) Pi(t^q) dt with N_g = r^(D-1) = t^a (:func:`radial_power`); every method ends its
domain where ln Pi <= -TRUNCATION, bounded through the least negative ln p0 the density reaches
(:func:`max_log_p0`).
"""

from __future__ import annotations

import functools
from fractions import Fraction

import numpy as np

from ..model import Model

__all__ = ["TRUNCATION", "max_log_p0", "max_log_p0_stack", "radial_power"]

#: The domain ends where ln Pi <= -TRUNCATION: V there is about exp(-40) ~ 4e-18 wall speeds.
TRUNCATION = 40.0


@functools.lru_cache(maxsize=64)
def radial_power(dimension: float) -> tuple[float, int]:
    """The substitution r = t^q and the exponent a = q (D-1), so that N_g = t^a.

    K dr = q t^(a-1) Pi(t^q) dt. For D - 1 = a/q with q <= 4 (D = 1.5, 2, 2.5, 3, ...) q is an
    integer and the integrand is analytic in t; otherwise q = 1/(D-1), a = 1, which removes the
    r^(D-2) singularity at the wall and keeps the uniform-p0 integrand an exact exponential.
    """
    frac = Fraction(dimension - 1.0).limit_denominator(4)
    if abs(float(frac) - (dimension - 1.0)) < 1e-13:
        return float(frac.denominator), frac.numerator
    return 1.0 / (dimension - 1.0), 1


def max_log_p0(model: Model) -> float:
    """The least negative ln p0 over the density's range of phi: ln Pi(r) <= N_g(r) times this."""
    return float(max_log_p0_stack(model, np.array([model.density.phi_range()]))[0])


def max_log_p0_stack(model: Model, phi_ranges: np.ndarray) -> np.ndarray:
    """:func:`max_log_p0` of each scene of a stack (``phi_ranges`` (B, 2)), on 65 points."""
    lo, hi = phi_ranges[:, :1, None], phi_ranges[:, 1:, None]
    phi = lo + (hi - lo) * _unit(65)[:, None]
    return np.max(model.p0.log_p0(phi), axis=(1, 2))


@functools.lru_cache(maxsize=8)
def _unit(n: int) -> np.ndarray:
    u = np.linspace(0.0, 1.0, n)
    u.setflags(write=False)
    return u
