"""The generalized rate model: N_g, Pi, K and, for prescribed densities, P = A K.

Units: r in grain diameters d_g, rates in 1/tau0 per grain diameter, V in wall speeds V0.

    N_g(r)   = r^(D-1)
    ln Pi(r) = N_g(r) * sum_j w_j ln p0(phi(s_j r))      (the kernel rule of ``_kernels``)
    K(r)     = N_g(r) Pi(r) / r = r^(D-2) Pi(r)
    A        = 1 / Integral_0^inf K dr,   P = A K,   V(r) = A Integral_r^inf K dr'
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from ._density import AbstractDensity
from ._kernels import kernel_nodes
from ._p0 import AbstractP0Law

__all__ = ["Model"]


@dataclass(frozen=True)
class Model:
    """The physics of one scene: dimension D, kernel, p0 law and density model."""

    dimension: float
    kernel: str
    p0: AbstractP0Law
    density: AbstractDensity

    @property
    def uniform_log_p0(self) -> float | None:
        """ln p0 when p0 is the same everywhere (the paper's case), else None."""
        if self.p0.is_constant:
            return float(self.p0.log_p0(np.float64(self.density.phi_far)))
        if self.density.is_uniform:
            return float(self.p0.log_p0(np.float64(self.density.phi_far)))
        return None

    @property
    def far_log_p0(self) -> float:
        """ln p0 far from the wall, where phi = phi_far."""
        return float(self.p0.log_p0(np.float64(self.density.phi_far)))

    def n_grains(self, r: Any, xp: Any = np) -> Any:
        """N_g(r) = r^(D-1), the number of grains on the failure surface of a cluster of size r."""
        return r ** (self.dimension - 1.0)

    def mean_log_p0(self, r: Any, n_kernel: int, xp: Any = np) -> Any:
        """<ln p0>(r) = sum_j w_j ln p0(phi(s_j r)) for a prescribed density; shape of ``r``.

        The flat kernel's rule is the single node s = 1 with weight 1, so there <ln p0>(r) is
        ln p0(phi(r)) itself (the same numbers, without the product with w).
        """
        r = xp.asarray(r)
        if self.kernel == "flat":  # keeps the kernel axis, which stacked parameters broadcast over
            return self.p0.log_p0(self.density.phi(r[..., None], xp), xp)[..., 0]
        s, w = kernel_nodes(self.kernel, self.dimension, n_kernel)
        phi = self.density.phi(r[..., None] * s, xp)
        return self.p0.log_p0(phi, xp) @ w

    def log_pi(self, r: Any, n_kernel: int, xp: Any = np) -> Any:
        """ln Pi(r) = N_g(r) <ln p0>(r), the log failure probability of a cluster of size r."""
        return self.n_grains(r, xp) * self.mean_log_p0(r, n_kernel, xp)
