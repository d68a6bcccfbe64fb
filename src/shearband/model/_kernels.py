"""Kernels w(s): where, as a fraction s of the cluster size r, the grains of a failure surface sit.

    ln Pi(r) = N_g(r) * Integral_0^1 w(s) ln p0(phi(s r)) ds

- ``flat``:       w = delta(s - 1), the crack is the plane y = r (a local rate).
- ``hemisphere``: w = (1 - s^2)^((D-3)/2) / B_D, a half-sphere of radius r around the cluster.
- ``uniform``:    w = 1.

Each kernel is discretised by a Gauss rule whose weight function absorbs its endpoint behaviour:
the hemisphere's (1 - s)^((D-3)/2) factor (singular at s = 1 for D < 3) is the Jacobi weight of a
Gauss-Jacobi rule, and the smooth rest (1 + s)^((D-3)/2) multiplies the weights. The weights are
normalised to sum to one, which is B_D computed by the same rule: a uniform p0 then gives
Pi = p0^N_g to round-off for every kernel.
"""

from __future__ import annotations

import functools

import numpy as np

__all__ = ["KERNELS", "kernel_nodes"]

KERNELS = ("flat", "hemisphere", "uniform")


@functools.lru_cache(maxsize=256)
def kernel_nodes(kernel: str, dimension: float, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Nodes s_j in [0, 1] and weights w_j (sum 1) of an n-point rule for ``kernel`` in D dims.

    The flat kernel is exact with its single node s = 1 whatever ``n``.
    """
    from scipy.special import roots_jacobi, roots_legendre

    if kernel == "flat":
        s, w = np.ones(1), np.ones(1)
    elif kernel == "uniform":
        x, w = roots_legendre(n)
        s = 0.5 * (1.0 + x)
    elif kernel == "hemisphere":
        alpha = 0.5 * (dimension - 3.0)
        if alpha == 0.0:
            x, w = roots_legendre(n)
        else:
            # Jacobi weight (1 - x)^alpha on [-1, 1]; with s = (1 + x)/2, 1 - s = (1 - x)/2.
            x, w = roots_jacobi(n, alpha, 0.0)
        s = 0.5 * (1.0 + x)
        w = w * (1.0 + s) ** alpha
    else:
        raise ValueError(f"unknown kernel {kernel!r}; expected one of {KERNELS}")
    w = w / w.sum()
    s.setflags(write=False)
    w.setflags(write=False)
    return s, w
