"""Clenshaw-Curtis (Chebyshev extreme-point) operators on [-1, 1], built once per size.

Nodes x_k = -cos(pi k / (n - 1)), k = 0..n-1, ascending. Sizes n = 2^m + 1 nest: the nodes of size
n are every other node of size 2n - 1, which the refinement error estimates rely on.
"""

from __future__ import annotations

import functools
import math

import numpy as np
from numpy.polynomial import chebyshev as C

__all__ = [
    "barycentric_weights",
    "cc_nodes",
    "coefficient_matrix",
    "differentiation_matrix",
    "end_slope",
    "envelope_plateau",
    "gauss_legendre",
    "interpolation_matrix",
    "tail_integration_matrix",
]


def _frozen(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


@functools.lru_cache(maxsize=64)
def cc_nodes(n: int) -> np.ndarray:
    """The n Chebyshev extreme points on [-1, 1], ascending."""
    return _frozen(-np.cos(np.pi * np.arange(n) / (n - 1)))


@functools.lru_cache(maxsize=64)
def barycentric_weights(n: int) -> np.ndarray:
    """Barycentric weights of the extreme points: (-1)^k, halved at both ends."""
    w = (-1.0) ** np.arange(n)
    w[[0, -1]] *= 0.5
    return _frozen(w)


def _dct_matrix(n: int) -> np.ndarray:
    """The DCT-I from values at the n extreme points to the interpolant's Chebyshev coefficients.

    Node i is x_i = cos(pi (N - i) / N), N = n - 1; a_k = (2/N) sum_i'' f_i cos(pi k (N - i) / N),
    with the end terms (i and k in {0, N}) halved. Integer argument reduction keeps cos exact.
    """
    N = n - 1
    k, i = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    to_coef = (2.0 / N) * np.cos(np.pi * ((k * (N - i)) % (2 * N)) / N)
    to_coef[:, [0, -1]] *= 0.5
    to_coef[[0, -1], :] *= 0.5
    return to_coef


@functools.lru_cache(maxsize=64)
def coefficient_matrix(n: int) -> np.ndarray:
    """C with (C f)_k = a_k, the Chebyshev coefficients of the interpolant of f at the n extreme
    points (p = sum_k a_k T_k). Written out (no LAPACK/BLAS), so it is bit-identical in every
    process, like :func:`tail_integration_matrix`."""
    return _frozen(_dct_matrix(n))


@functools.lru_cache(maxsize=64)
def end_slope(n: int) -> np.ndarray:
    """d with sum_j d_j f_j = p'(1), p the interpolant of f at the n extreme points:
    p'(1) = sum_k a_k T_k'(1) = sum_k k^2 a_k. Written out like :func:`coefficient_matrix`
    (no LAPACK/BLAS), so it is bit-identical in every process."""
    return _frozen(np.einsum("k,kj->j", np.arange(n, dtype=float) ** 2, _dct_matrix(n)))


@functools.lru_cache(maxsize=16)
def gauss_legendre(m: int) -> tuple[np.ndarray, np.ndarray]:
    """The m-point Gauss-Legendre rule on [-1, 1]: (nodes, weights), exact to degree 2m - 1."""
    x, w = np.polynomial.legendre.leggauss(m)
    return _frozen(x), _frozen(w)


def envelope_plateau(env: np.ndarray, tol: float) -> np.ndarray:
    """Whether each row of Chebyshev coefficients has converged to ``tol``: (b,) bools, from
    their monotone envelope ``env`` (b, n), env_j = max_{k >= j} |c_k| (not normalised: the test
    is invariant under a positive scale per row; the caller needs the envelope itself too).

    The plateau and decay tests of Chebfun's ``standardChop`` (Aurentz & Trefethen, "Chopping a
    Chebyshev series", ACM TOMS 43, 2017), vectorised over rows: with e_j = env_j / env_1
    (j = 1..n), the series has converged when some j has j2 = round(1.25 j + 5) <= n and

        e_j2 / e_j > r_j = 3 (1 - log e_j / log tol),

    i.e. the envelope falls by less than r_j from j to j2 (a plateau, of noise at most a few
    digits above tol), or e_j < tol (then r_j < 0: decayed). (standardChop's cutoff, where to
    chop the series, is not needed here.) Fewer than 17 coefficients never converge; a zero
    series (envelope floored at 1e-300) always does.
    """
    b, n = env.shape
    if n < 17:
        return np.zeros(b, dtype=bool)
    i1, i2 = _plateau_pairs(n)
    env = np.maximum(env / np.maximum(env[:, :1], 1e-300), 1e-300)
    e1 = env.take(i1, axis=1)  # take: the same values as env[:, i1], a third of its cost
    return np.logical_or.reduce(env.take(i2, axis=1) > e1 * (3.0 - (3.0 / math.log(tol))
                                                               * np.log(e1)), axis=1)


@functools.lru_cache(maxsize=16)
def _plateau_pairs(n: int) -> tuple[np.ndarray, np.ndarray]:
    """0-based indices of standardChop's pairs (j, j2 = round(1.25 j + 5)), j = 2.., j2 <= n."""
    j = np.arange(2, n + 1)
    j2 = np.round(1.25 * j + 5.0).astype(np.intp)
    return _frozen(j[j2 <= n] - 1), _frozen(j2[j2 <= n] - 1)


@functools.lru_cache(maxsize=64)
def tail_integration_matrix(n: int) -> np.ndarray:
    """S with (S f)_k = Integral_{x_k}^{1} p(x) dx, p the interpolant of f at the nodes.

    Row 0 holds the Clenshaw-Curtis weights of Integral_{-1}^{1}. Built from the Chebyshev
    coefficients of the interpolant (the DCT-I, written out) and their antiderivative
    (``chebint``). No LAPACK/BLAS call: their threaded kernels round differently with the thread
    count, and this matrix must come out bit-identical in every process (a sweep's in-process
    and Dask-worker results are compared bit for bit).
    """
    x = cc_nodes(n)
    anti = C.chebint(_dct_matrix(n), lbnd=-1.0, axis=0)
    at_nodes = np.einsum("ik,kj->ij", C.chebvander(x, n), anti)
    at_one = np.einsum("ik,kj->ij", C.chebvander(np.ones(1), n), anti)
    return _frozen(at_one - at_nodes)


@functools.lru_cache(maxsize=64)
def differentiation_matrix(n: int, order: int = 1) -> np.ndarray:
    """D with (D f)_k = p^(order)(x_k), p the interpolant of f at the n extreme points.

    Built like :func:`tail_integration_matrix`, from the interpolant's Chebyshev coefficients and
    their derivative (``chebder``), so the two operators agree on what "the interpolant" is.
    """
    x = cc_nodes(n)
    to_coef = np.linalg.inv(C.chebvander(x, n - 1))
    return _frozen(C.chebvander(x, n - 1 - order) @ C.chebder(to_coef, m=order, axis=0))


def interpolation_matrix(n: int, points: np.ndarray) -> np.ndarray:
    """E with (E f)_i = p(points_i), p the interpolant of f at the n extreme points.

    Barycentric interpolation of the second kind, E_ij = (w_j / (y_i - x_j)) / sum_k w_k /
    (y_i - x_k), formed directly (SciPy's ``BarycentricInterpolator`` applied to the identity
    computes the same sums through an n x n product per point): exact at points that coincide
    with nodes (their rows are unit rows) and stable for every n.
    """
    y = np.asarray(points, dtype=float).ravel()
    # In place: one (points, n) array, not one per step (each is a fresh allocation, whose page
    # faults cost more than the arithmetic for a few hundred points).
    E = np.subtract.outer(y, cc_nodes(n))
    hit = E == 0.0
    rows = np.nonzero(hit.any(axis=1))[0]
    if len(rows):
        E[hit] = 1.0
    np.divide(barycentric_weights(n), E, out=E)
    E /= E.sum(axis=1, keepdims=True)
    if len(rows):
        E[rows] = hit[rows]
    return E
