"""The radial coordinate shared by every method: r = t^q, and the truncation bound.

K dr = q t^(a-1) Pi(t^q) dt with N_g = r^(D-1) = t^a (:func:`radial_power`); every method ends its
domain where ln Pi <= -TRUNCATION, bounded through the least negative ln p0 the density reaches
(:func:`max_log_p0`).
"""

from __future__ import annotations

import functools
import math
from fractions import Fraction

import numpy as np

from ..model import (
    ConstantP0,
    ExponentialDensity,
    FreeVolumeP0,
    GaussianDensity,
    Model,
    UniformDensity,
)

__all__ = [
    "TRUNCATION",
    "band_too_wide",
    "constant_log_p0",
    "log_p0_falls",
    "max_log_p0",
    "max_log_p0_stack",
    "radial_power",
]

#: The domain ends where ln Pi <= -TRUNCATION: V there is about exp(-40) ~ 4e-18 wall speeds.
TRUNCATION = 40.0

#: Without a rational D - 1 = a/q, q is the least integer with a = q (D - 1) >= this.
_MIN_POWER = 5.0

#: The laws and densities whose properties are known by their type, compared exactly
#: (``type(x) is``: an ABC's isinstance runs Python code, ~0.4 us a call, several per solve);
#: a subclass would take the general path, which is always valid.
_MONOTONE_LAWS = (ConstantP0, FreeVolumeP0)
_LAYER_DENSITIES = (ExponentialDensity, GaussianDensity)

#: The largest band the float range holds: ln of the radius (grain diameters) where ln Pi = -40.
_LOG_MAX_RADIUS = float(np.log(1e300))


@functools.lru_cache(maxsize=64)
def radial_power(dimension: float) -> tuple[float, float]:
    """The substitution r = t^q (q an integer) and the exponent a = q (D-1), so that N_g = t^a.

    K dr = q t^(a-1) Pi(t^q) dt, with phi(t^q) analytic in t because q is an integer. For
    D - 1 = a/q with q <= 4 (D = 1.5, 2, 2.5, 3, ...) a is an integer too and the integrand is
    analytic in t. Otherwise no integer q makes both t^q and N_g = t^a analytic at the wall:
    q is the least integer with a >= 5, so that the singular part of the integrand, t^(a-1) and
    Pi = exp(t^a <ln p0>), has about 2a continuous derivatives and Chebyshev coefficients falling
    like n^-(2a-1) (measured: round-off at 65 nodes for D near 3). (q = 1/(D-1), a = 1 would
    instead leave phi(t^q) with a branch point t^q at the wall: 1e-10 at 1025 nodes, issue 14.)
    """
    frac = Fraction(dimension - 1.0).limit_denominator(4)
    if abs(float(frac) - (dimension - 1.0)) < 1e-13:
        return float(frac.denominator), float(frac.numerator)
    q = float(np.ceil(_MIN_POWER / (dimension - 1.0) - 1e-9))  # 1e-9: D = 1.2 gives q = 25
    return q, q * (dimension - 1.0)


def band_too_wide(dimension: float, log_p0: float) -> str | None:
    """Why the band of a scene whose least negative ln p0 is ``log_p0`` cannot be represented,
    or None. Its width scale (TRUNCATION / -ln p0)^(1/(D-1)) (grain diameters, where ln Pi
    reaches -40) grows without bound as D -> 1; beyond 1e300 no float radius reaches the
    band's end (V tends to p0 for every representable r > 0: the band degenerates into a slip
    at the wall). ln p0 = -inf (p0 underflows to 0 next to phi_max) is a band thinner than any
    grain: representable.
    """
    if log_p0 == -math.inf:
        return None
    log_radius = math.log(TRUNCATION / -log_p0) / (dimension - 1.0)
    if log_radius <= _LOG_MAX_RADIUS:
        return None
    return (f"model.dimension = {dimension!r}: the band reaches ln Pi = -{TRUNCATION:g} at "
            f"r = 10^{log_radius / np.log(10.0):.0f} grain diameters (at p0 = "
            f"{np.exp(log_p0):.6g}), beyond the floating-point range (1e300): expected D - 1 >= "
            f"{np.log(TRUNCATION / -log_p0) / _LOG_MAX_RADIUS:.3g} for this p0")


def max_log_p0(model: Model) -> float:
    """The least negative ln p0 over the density's range of phi: ln Pi(r) <= N_g(r) times this."""
    return float(max_log_p0_stack(model, np.array([model.density.phi_range()]))[0])


def max_log_p0_stack(model: Model, phi_ranges: np.ndarray) -> np.ndarray:
    """:func:`max_log_p0` of each scene of a stack (``phi_ranges`` (B, 2)): at the ends of the
    range for the monotone laws (constant, free volume), else on 65 points."""
    if type(model.p0) in _MONOTONE_LAWS:
        return np.maximum.reduce(model.p0.log_p0(phi_ranges[:, :, None]), axis=(1, 2))
    lo, hi = phi_ranges[:, :1, None], phi_ranges[:, 1:, None]
    phi = lo + (hi - lo) * _unit(65)[:, None]
    return np.max(model.p0.log_p0(phi), axis=(1, 2))


def log_p0_falls(model: Model, scenes: int) -> np.ndarray | None:
    """Per scene of a stack of ``scenes`` (B,): True where ln p0(phi(r)) is known to be
    non-increasing in r, False where it is known to be non-decreasing (constant included);
    None when the law or the density does not say (tables).

    The free-volume law's ln p0 = -b phi / (phi_max - phi) falls with phi for b > 0, and the
    exponential and Gaussian profiles phi = phi_inf - delta_phi e(r) (e falling from 1 to 0)
    rise with r for delta_phi > 0: then ln p0(phi(r)) falls with r (a dilated wall layer).
    Every kernel rule has positive weights, so its average <ln p0>(r) inherits the trend.
    """
    if constant_log_p0(model):
        return np.zeros(scenes, dtype=bool)
    if type(model.p0) is not FreeVolumeP0 or type(model.density) not in _LAYER_DENSITIES:
        return None
    b, delta = model.p0.b, model.density.delta_phi
    if not isinstance(b, np.ndarray) and not isinstance(delta, np.ndarray):
        # One scene's numbers (or numbers every scene shares): compared as Python floats.
        b, delta = float(b), float(delta)
        return np.full(scenes, (b > 0.0) == (delta > 0.0) and b != 0.0 and delta != 0.0)
    falls = ((b > 0.0) == (delta > 0.0)) & (b != 0.0) & (delta != 0.0)
    return np.reshape(falls, -1) if np.ndim(falls) else np.full(scenes, bool(falls))


def constant_log_p0(model: Model) -> bool:
    """Whether ln p0 is the same at every r by the types alone (a constant law or a uniform
    density), whatever the numbers of a stack."""
    return type(model.p0) is ConstantP0 or type(model.density) is UniformDensity


@functools.lru_cache(maxsize=8)
def _unit(n: int) -> np.ndarray:
    u = np.linspace(0.0, 1.0, n)
    u.setflags(write=False)
    return u
