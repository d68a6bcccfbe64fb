"""A node-clustering map of [0, 2] for the coupled collocation: layers and fronts at few nodes.

The coupled solvers collocate in xi = 1 + x = 2 t / T in [0, 2] (the wall at xi = 0). A single
Chebyshev interpolant in xi converges at the rate set by the nearest complex singularity of the
solution: a wall layer (phi_ss(P) has a pole where P = -rate_scale, at a distance eps ~ the layer
width from the wall) or an internal front (where the local loop gain d phi_ss / d phi nears 1, the
local equation has complex branch points at a distance eps from the real axis) gives a rate of
about 1 + eps per node: hundreds of nodes. The map xi = g(eta) of the Chebyshev variable
eta = 1 + y in [0, 2] is the inverse of

    h_raw(xi) = xi + sum_k beta_k asinh((xi - xi_k) / eps_k),
    eta = h(xi) = 2 (h_raw(xi) - h_raw(0)) / (h_raw(2) - h_raw(0)),

(Tee & Trefethen's sinh map, summed over the features and with the identity added so that the
rest of the profile keeps its resolution). A feature at xi_k +- i eps_k is sent to an imaginary
distance of about beta_k (pi / 2) / (h_raw(2) - h_raw(0)) / 2 in y, independent of eps_k up to
the logarithm in beta_k = 2 / (asinh((2 - xi_k) / eps_k) + asinh(xi_k / eps_k)) (each feature
gets as much of the y range as the identity): the interpolant in y converges geometrically at a
rate that no longer depends on the layer width. h is analytic and increasing, g(0) = 0, g(2) = 2.
Positions are kept as xi, never as x = xi - 1, so that the nodes inside a wall layer of width
1e-8 keep their relative precision.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["IDENTITY", "NodeMap"]

#: Bisection steps of the inverse map: until the bracket is a quarter of the narrowest feature
#: (h' varies on that scale, so Newton converges quadratically from there), at most BISECTIONS
#: (to 2 / 2^48 ~ 7e-15); then Newton steps (h' is known), which also restore the relative
#: precision of nodes within 1e-9 of the wall.
BISECTIONS = 48
NEWTON_STEPS = 4


@dataclass(frozen=True)
class NodeMap:
    """The map xi = g(eta) of the module docstring; ``features`` holds (xi_k, eps_k) pairs.

    No features: the identity. Hashable, so that grids built on it can be cached.
    """

    features: tuple[tuple[float, float], ...] = ()

    def __post_init__(self) -> None:
        for xi_k, eps_k in self.features:
            if not (0.0 <= xi_k <= 2.0 and eps_k > 0.0):
                raise ValueError(f"NodeMap: feature ({xi_k!r}, {eps_k!r}): expected 0 <= xi_k <= 2 "
                                 "and eps_k > 0")

    @property
    def identity(self) -> bool:
        return not self.features

    def _beta(self) -> list[float]:
        return [2.0 / (np.arcsinh((2.0 - xk) / ek) + np.arcsinh(xk / ek)) for xk, ek in self.features]

    def _raw(self, xi: np.ndarray) -> np.ndarray:
        out = np.array(xi, dtype=float)
        for (xk, ek), b in zip(self.features, self._beta(), strict=True):
            # asinh((xi - xk)/ek) - asinh(-xk/ek), without cancellation for xk = 0.
            out = out + b * (np.arcsinh((xi - xk) / ek) + np.arcsinh(xk / ek))
        return out

    def _scale(self) -> float:
        return 2.0 / float(self._raw(np.array(2.0)))

    def eta(self, xi: np.ndarray) -> np.ndarray:
        """eta = h(xi) in [0, 2]."""
        xi = np.asarray(xi, dtype=float)
        return xi.copy() if self.identity else self._scale() * self._raw(xi)

    def dh(self, xi: np.ndarray, order: int = 1) -> np.ndarray:
        """h'(xi) (order 1) or h''(xi) (order 2)."""
        xi = np.asarray(xi, dtype=float)
        out = np.full(xi.shape, 1.0 if order == 1 else 0.0)
        for (xk, ek), b in zip(self.features, self._beta(), strict=True):
            z = xi - xk
            root = np.sqrt(z * z + ek * ek)
            out = out + (b / root if order == 1 else -b * z / root**3)
        return out if self.identity else self._scale() * out

    def xi(self, eta: np.ndarray) -> np.ndarray:
        """xi = g(eta), the inverse of h: bisection (h is increasing on [0, 2]) to a quarter of
        the narrowest feature width, then Newton steps kept inside the last bracket."""
        eta = np.asarray(eta, dtype=float)
        if self.identity:
            return eta.copy()
        lo, hi = np.zeros(eta.shape), np.full(eta.shape, 2.0)
        narrowest = min(ek for _, ek in self.features)
        for _ in range(min(BISECTIONS, int(np.ceil(np.log2(8.0 / narrowest))))):
            mid = 0.5 * (lo + hi)
            below = self.eta(mid) < eta
            lo, hi = np.where(below, mid, lo), np.where(below, hi, mid)
        out = 0.5 * (lo + hi)
        for _ in range(NEWTON_STEPS):
            out = np.clip(out - (self.eta(out) - eta) / self.dh(out), lo, hi)
        out[eta <= 0.0] = 0.0
        out[eta >= 2.0] = 2.0
        return out

    def close_to(self, other: NodeMap) -> bool:
        """Same features, each within a quarter of its width in position and 25% in width."""
        if len(self.features) != len(other.features):
            return False
        return all(abs(xa - xb) <= 0.25 * min(ea, eb) and abs(ea / eb - 1.0) <= 0.25
                   for (xa, ea), (xb, eb) in zip(self.features, other.features, strict=True))

    def describe(self) -> str:
        """The features in words, for a solver's message."""
        return ", ".join(f"xi = {xk:.3g} (width {ek:.2g})" for xk, ek in self.features)


IDENTITY = NodeMap()
