"""Spectral quadrature for prescribed density profiles: one scene, or a stack solved at once.

The single solve is the batched solve with B = 1: one refinement loop (:func:`_refine`) works on
arrays of shape (B, n) whatever B is, and one interpolation (:func:`_velocity`) and one Newton
iteration for the band radii (:func:`_radii`) serve both.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from .._result import Solution, Stats, Status
from ..model import Model
from ..numerics._batch import STATUSES, SolutionBatch, status_code
from ..numerics._chebyshev import barycentric_weights, cc_nodes, tail_integration_matrix
from ..numerics._output import OutputGrid, finish
from ..numerics._radial import TRUNCATION, max_log_p0_stack, radial_power
from ..numerics._stack import ModelStack, stack_models, take
from ._base import AbstractSolver

__all__ = ["Quadrature"]

_FIRST_NODES = 33
_SUCCESS, _MAXREF, _NONFINITE = (
    status_code(Status.success), status_code(Status.max_refinements), status_code(Status.nonfinite)
)
_LEVELS = (0.5, float(np.exp(-1.0)))
#: Stands in for a zero distance x - x_k in :func:`_radii`'s barycentric sums (see there).
_NODE_HIT = 1e-280


@dataclass(frozen=True, kw_only=True)
class Quadrature(AbstractSolver):
    """Clenshaw-Curtis quadrature of the rate integral for a prescribed phi(r).

    Solves, for phi(r) given,

        K(r) = r^(D-2) Pi(r),  ln Pi(r) = r^(D-1) sum_j w_j ln p0(phi(s_j r)),
        A = 1 / Integral_0^inf K dr,   V(r) = A Integral_r^inf K dr',   P = A K.

    Discretisation: r = t^q (see :func:`radial_power`) makes the integrand q t^(a-1) Pi(t^q)
    analytic at the wall; t runs over [0, T], where ln Pi <= -40 beyond T (see
    :func:`truncation_radius`; the solver decides, there is no user truncation radius). The
    integrand is interpolated at n Chebyshev extreme points and integrated cumulatively
    (Clenshaw-Curtis) for V at every node; the tail beyond T is added from the asymptote
    Integral_T^inf ~ g(T) T / (a |ln Pi(T)|). The kernel average uses a Gauss(-Jacobi) rule of
    (n + 1)/2 points. n doubles (33, 65, 129, ...) until the change of A (relative) and of V at
    the shared nodes, and the interpolation error of ln Pi at the density's feature radii
    (weighted by Pi there, see :func:`_unresolved`), fall below ``atol + rtol``; that, a bound
    on the coarser level's error, is the reported error estimate. Convergence is geometric in n for analytic profiles.
    V between nodes is the barycentric interpolant in t; r_half and r_1e are its roots, by Newton.

    :meth:`solve_batch` solves a stack of models (same D, kernel, law and density types) with
    the same loop on (B, n) arrays: each scene has its own T and stops at its own level.

    Options: ``nodes`` fixes n (2^m + 1; the estimate then compares with (n + 1)/2 nodes),
    ``max_nodes`` caps the adaptive n, ``kernel_nodes`` fixes the kernel rule's size.
    """

    name: ClassVar[str] = "quadrature"
    order: ClassVar[str] = "spectral"

    nodes: int | None = None
    max_nodes: int = 1025
    kernel_nodes: int | None = None

    def __post_init__(self) -> None:
        for key in ("nodes", "max_nodes"):
            n = getattr(self, key)
            if n is not None and (n < 3 or (n - 1) & (n - 2)):
                raise ValueError(f"quadrature: {key} = {n}: expected 2^m + 1 (17, 33, 65, ...)")
        if self.kernel_nodes is not None and self.kernel_nodes < 1:
            raise ValueError(f"quadrature: kernel_nodes = {self.kernel_nodes}: expected >= 1")

    def working_memory(self) -> int:
        """About 48 n^2 bytes for the n x n tail-integration matrix and its temporaries, plus
        32 n n_s for ln Pi on n nodes x n_s kernel nodes (a non-flat kernel), n the finest level."""
        n = self.nodes if self.nodes is not None else self.max_nodes
        n_s = self.kernel_nodes if self.kernel_nodes is not None else (n + 1) // 2
        return 48 * n * n + 32 * n * n_s

    @classmethod
    def unsupported(cls, model: Model) -> str | None:
        if not model.density.prescribed:
            return f"the {model.density.name!r} density is not a prescribed profile"
        return None

    def _levels(self) -> list[int]:
        if self.nodes is not None:
            return [(self.nodes + 1) // 2, self.nodes]
        levels, n = [], min(_FIRST_NODES, self.max_nodes)
        while n <= self.max_nodes:
            levels.append(n)
            n = 2 * n - 1
        return levels

    def _kernel_size(self, kernel: str, n: int) -> int:
        if kernel == "flat":
            return 1
        return self.kernel_nodes if self.kernel_nodes is not None else max(8, (n + 1) // 2)

    def _message(self, code: int, err: float, n: int) -> str:
        status = STATUSES[code]
        if code == _MAXREF:
            tol = self.atol + self.rtol
            return (f"error estimate {err:.3g} > atol + rtol = {tol:.3g} at {n} nodes. "
                    f"{status.value}")
        return status.value

    def _messages(self, code: np.ndarray, err: np.ndarray, nodes: np.ndarray) -> tuple[str, ...]:
        messages = [Status.success.value] * len(code)
        for i in np.nonzero(code != _SUCCESS)[0]:
            messages[i] = self._message(int(code[i]), float(err[i]), int(nodes[i]))
        return tuple(messages)

    def solve(self, model: Model, grid: OutputGrid) -> Solution:
        start = time.perf_counter()
        self.check(model)
        q, a = radial_power(model.dimension)
        ref = _refine(self, model, np.array([model.density.phi_range()]), q, a)
        (n, (_, V, log_pi)), = ref.groups.items()
        n_s = self._kernel_size(model.kernel, n)
        T, A = ref.T, ref.A
        if np.isfinite(A[0]):
            r_half, r_1e = _radii(q, a, T, A, V, log_pi)[0]
        else:
            r_half = r_1e = np.nan

        def velocity(r: np.ndarray) -> np.ndarray:
            r = np.asarray(r, dtype=float)
            return _velocity(model, q, a, T, A, V, n_s, r.reshape(-1))[0].reshape(r.shape)

        def rate(r: np.ndarray) -> np.ndarray:
            r = np.asarray(r, dtype=float)
            with np.errstate(divide="ignore"):  # P(0) is infinite for D < 2
                return A[0] * r ** (model.dimension - 2.0) * np.exp(model.log_pi(r, n_s))

        code, err = int(ref.code[0]), float(ref.err[0])
        return finish(
            method=self.name,
            grid=grid,
            velocity=velocity,
            rate=rate,
            phi=model.density.phi,
            log_p0=model.p0.log_p0,
            A=A[0],
            r_scale=T[0] ** q / TRUNCATION ** (1.0 / (model.dimension - 1.0)),
            status=STATUSES[code],
            message=self._message(code, err, n),
            error_estimate=err,
            stats=Stats(evaluations=int(ref.evaluations[0]), nodes=n,
                        iterations=int(ref.iterations[0])),
            started=start,
            r_half=float(r_half),
            r_1e=float(r_1e),
        )

    def solve_batch(self, models: Sequence[Model], r: np.ndarray) -> SolutionBatch:
        """Solve a stack of models at once (see the class docstring); V and phi at radii ``r``.

        Models that cannot be stacked (different D, kernel, law types or tables) fall back to
        one :meth:`solve` per model. Each scene's numbers match its single solve.
        """
        stacked = stack_models(models)
        if stacked is None:
            for m in models:
                self.check(m)
            return super().solve_batch(models, r)
        self.check(stacked)  # a stack shares its density type
        if isinstance(models, ModelStack):
            ranges = models.phi_ranges
        else:
            ranges = np.array([m.density.phi_range() for m in models])
        r = np.asarray(r, dtype=float)
        q, a = radial_power(stacked.dimension)
        ref = _refine(self, stacked, ranges, q, a)
        B = len(models)
        V_out = np.empty((B, r.size))
        radii = np.full((B, 2), np.nan)
        for n, (rows, V, log_pi) in ref.groups.items():
            sub = take(stacked, rows) if len(rows) < B else stacked
            n_s = self._kernel_size(stacked.kernel, n)
            T, A = ref.T[rows], ref.A[rows]
            V_out[rows] = _velocity(sub, q, a, T, A, V, n_s, r)
            ok = np.isfinite(A)
            if np.all(ok):
                radii[rows] = _radii(q, a, T, A, V, log_pi)
            elif np.any(ok):
                radii[rows[ok]] = _radii(q, a, T[ok], A[ok], V[ok], log_pi[ok])
        code = ref.code.copy()
        finite = np.all(np.isfinite(V_out), axis=1) & np.isfinite(ref.A)
        code[(code == _SUCCESS) & ~finite] = _NONFINITE
        phi = np.broadcast_to(stacked.density.phi(r[None, :, None])[..., 0], (B, r.size))
        return SolutionBatch(
            method=self.name,
            r=r,
            V=V_out,
            phi=np.array(phi, dtype=float),
            A=ref.A,
            r_half=radii[:, 0],
            r_1e=radii[:, 1],
            error_estimate=ref.err,
            status=code.astype(np.int8),
            message=self._messages(code, ref.err, ref.nodes),
            evaluations=ref.evaluations,
            nodes=ref.nodes,
        )


@dataclass
class _Refined:
    """Per-scene results of :func:`_refine` (arrays of shape (B,)).

    ``groups`` maps each final node count n to (rows, V and ln Pi at the n nodes of those rows).
    """

    T: np.ndarray
    A: np.ndarray
    err: np.ndarray
    code: np.ndarray
    nodes: np.ndarray
    evaluations: np.ndarray
    iterations: np.ndarray
    groups: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]]


def _refine(solver: Quadrature, model: Model, phi_ranges: np.ndarray, q: float, a: int) -> _Refined:
    """The level loop, for B scenes at once (``model`` a stack, ``phi_ranges`` shape (B, 2)).

    Every scene has its own T. At each level the scenes still running are evaluated together;
    a scene stops at the first level whose change from the previous one is <= atol + rtol (or
    whose values are not finite) and drops out of the stack, so the rest go on alone.
    """
    B = len(phi_ranges)
    T = truncation_radius(model, q, a, solver._kernel_size(model.kernel, _FIRST_NODES), phi_ranges)
    tol = solver.atol + solver.rtol
    out = _Refined(T=T, A=np.full(B, np.nan), err=np.full(B, np.inf),
                   code=np.full(B, _MAXREF), nodes=np.zeros(B, dtype=np.int64),
                   evaluations=np.zeros(B, dtype=np.int64),
                   iterations=np.zeros(B, dtype=np.int64), groups={})
    levels = solver._levels()
    rows = np.arange(B)
    half_T = 0.5 * T[:, None]
    prev: tuple[np.ndarray, np.ndarray, int, np.ndarray] | None = None
    for level, n in enumerate(levels):
        n_s = solver._kernel_size(model.kernel, n)
        t = half_T * (1.0 + cc_nodes(n))
        if prev is not None and prev[2] == n_s:
            # Nested nodes, same kernel rule: only the new (odd) nodes need the model.
            log_pi = np.empty(t.shape)
            log_pi[:, ::2] = prev[3]
            log_pi[:, 1::2] = model.log_pi(t[:, 1::2] ** q, n_s)
            out.evaluations[rows] += (n // 2) * n_s
        else:
            log_pi = model.log_pi(t**q, n_s)
            out.evaluations[rows] += n * n_s
        out.iterations[rows] += 1
        A, V = rate_integral(log_pi, t, half_T, q, a)
        finite = np.isfinite(V).all(axis=1)  # V[:, 0] = A cum[0]: finite V means finite A
        if prev is not None:
            with np.errstate(invalid="ignore"):
                err = np.maximum(np.abs(A - prev[0]) / np.abs(A),
                                 np.max(np.abs(V[:, ::2] - prev[1]), axis=1))
            err = np.maximum(err, V[:, -1])
            candidate = finite & (err <= tol)
            if candidate.any():
                # Only a level about to be accepted needs the check that it resolves the profile
                # (applied and counted per scene, so a scene's numbers do not depend on its batch).
                miss, probes = _unresolved(model, q, log_pi, half_T, n_s)
                out.evaluations[rows[candidate]] += probes
                err = np.where(candidate, np.maximum(err, miss), err)
            converged = finite & (err <= tol)
        else:
            err = np.full(len(rows), np.inf)
            converged = np.zeros(len(rows), dtype=bool)
        stop = converged | ~finite
        if level == len(levels) - 1:
            stop[:] = True
        if stop.any():
            done = rows[stop]
            out.A[done], out.nodes[done] = A[stop], n
            out.err[done] = np.where(finite[stop], err[stop], np.inf)
            out.code[done] = np.where(converged[stop], _SUCCESS,
                                      np.where(finite[stop], _MAXREF, _NONFINITE))
            out.groups[n] = (done, V[stop], log_pi[stop])
            if stop.all():
                break
            keep = ~stop
            rows, half_T, model = rows[keep], half_T[keep], take(model, keep)
            A, V, log_pi = A[keep], V[keep], log_pi[keep]
        prev = (A, V, n_s, log_pi)
    return out


def _unresolved(model: Model, q: float, log_pi: np.ndarray, half_T: np.ndarray, n_kernel: int
                ) -> tuple[np.ndarray, int]:
    """How badly the nodes miss the density's features: max over its ``feature_radii`` r_p of
    |ln Pi interpolated from the nodes - ln Pi(r_p)| Pi(r_p), per scene; and the evaluations.

    Two levels can agree while both step over a dilated layer far thinner than the band (D = 1.5
    with p0 -> 1: the first node beyond the wall sits thousands of grains out). The relative
    error of K near r_p is the error of ln Pi there, and the weight Pi(r_p) (about V(r_p))
    bounds its share of V, so this is added to the error estimate.
    """
    r_p = model.density.feature_radii()
    b, m = log_pi.shape[0], r_p.shape[1]
    if m == 0:
        return np.zeros(b), 0
    r_p = np.broadcast_to(r_p, (b, m))
    x = (r_p ** (1.0 / q) if q != 1.0 else r_p) / half_T - 1.0
    exact = model.log_pi(r_p, n_kernel)
    with np.errstate(over="ignore"):
        miss = np.abs(_interpolate(log_pi, np.minimum(x, 1.0)) - exact) * np.exp(np.minimum(exact, 0.0))
    return np.max(np.where(x < 1.0, miss, 0.0), axis=1), m * n_kernel


def integrand(log_pi: Any, t: Any, q: float, a: int, xp: Any = np) -> Any:
    """g(t) = q t^(a-1) Pi(t^q) from ln Pi at t: the rate integrand in t (K dr = g dt, K in
    1/grain diameter)."""
    return q * t ** (a - 1) * xp.exp(log_pi) if a != 1 else q * xp.exp(log_pi)


def rate_integral(log_pi: Any, t: Any, half_T: Any, q: float, a: int, xp: Any = np
                  ) -> tuple[Any, Any]:
    """A and V at the nodes from ln Pi at the nodes t (b, n) of [0, T] (``half_T`` = T/2, (b, 1)).

        g = q t^(a-1) Pi(t^q),   V_k = A (Integral_{t_k}^T g dt + Integral_T^inf g dt),
        A = 1 / (Integral_0^T g dt + Integral_T^inf g dt)

    by the Clenshaw-Curtis tail-integration matrix and the tail asymptote
    g(T) T / (a |ln Pi(T)|). Written once for numpy and ``xp = jax.numpy`` (the fit's Jacobian).
    """
    g = integrand(log_pi, t, q, a, xp)
    n = t.shape[1]
    # vecdot (one dot product per row and node, never split across threads), not matmul: a
    # scene's numbers then depend neither on the other scenes of its batch nor on the BLAS
    # thread count (a threaded gemv splits its sums; Dask workers run BLAS single-threaded).
    cum = half_T * xp.vecdot(tail_integration_matrix(n), g[:, None, :])
    # ln Pi(T) <= -TRUNCATION < 0 by the choice of T, so the asymptote is always defined
    # (and 0 where Pi(T) underflows).
    cum = cum + (g[:, -1:] * (2.0 * half_T) / (a * -log_pi[:, -1:]))
    A = 1.0 / cum[:, 0]
    return A, A[:, None] * cum


def _barycentric_terms(n: int, x: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """w_k / (x - x_k) for x (b, m), exact node hits masked: (terms, node index, hit), hit
    None when no x is a node.

    A hit (x equal to a node, e.g. r = 0) is found by a binary search of x among the nodes,
    O(b m log n), rather than by comparing every x - x_k with zero.
    """
    nodes = cc_nodes(n)
    k = np.minimum(np.searchsorted(nodes, x), n - 1)
    hit = nodes[k] == x
    d = x[:, :, None] - nodes
    if not hit.any():
        return barycentric_weights(n) / d, k, None
    d[hit, k[hit]] = 1.0
    return barycentric_weights(n) / d, k, hit


#: Rows per block of :func:`_interpolate`: b m n temporaries stay near 0.5 MB, in cache, instead
#: of one large fresh array per call (whose page faults alone cost as much as the arithmetic).
_BLOCK_ELEMENTS = 1 << 16


def _interpolate(V: np.ndarray, x: np.ndarray) -> np.ndarray:
    """The barycentric interpolant of node values V (b, n) at x (b, m) in [-1, 1], or at x of
    shape (1, m) shared by every row (one set of barycentric terms for all)."""
    b, n = V.shape
    shared = x.shape[0] == 1
    rows = max(1, _BLOCK_ELEMENTS // (x.shape[1] * n))
    if not shared and b > rows:
        return np.concatenate([_interpolate(V[i:i + rows], x[i:i + rows])
                               for i in range(0, b, rows)])
    c, k, hit = _barycentric_terms(n, x)
    p = np.vecdot(c, V[:, None, :]) / np.sum(c, axis=2)  # vecdot: see rate_integral
    if hit is not None:
        if shared:
            cols = np.nonzero(hit[0])[0]
            p[:, cols] = V[:, k[0, cols]]
        else:
            p[hit] = V[np.nonzero(hit)[0], k[hit]]
    return p


def _interpolation_matrix(n: int, x: np.ndarray) -> np.ndarray:
    """W (m, n) with p(x_j) = sum_k W_jk V_k, the barycentric interpolant at x (m,) in [-1, 1]."""
    c, k, hit = _barycentric_terms(n, x[None, :])
    W = c[0] / np.sum(c[0], axis=1, keepdims=True)
    if hit is not None:
        rows = np.nonzero(hit[0])[0]
        W[rows] = 0.0
        W[rows, k[0, rows]] = 1.0
    return W


def _velocity(model: Model, q: float, a: int, T: np.ndarray, A: np.ndarray, V: np.ndarray,
              n_kernel: int, r: np.ndarray) -> np.ndarray:
    """V at radii r (m,) of b solved scenes (node values V (b, n), domain ends T, constants A).

    Inside [0, T] the interpolant: scenes with the same T (T is quantised, see
    :func:`truncation_radius`) share their barycentric terms. Beyond T (V < 1e-17) the
    asymptote
    V = A Integral_t^inf g ~ A g(t) t / (a |ln Pi(t)|).
    """
    tr = r ** (1.0 / q) if q != 1.0 else r
    out = np.empty((len(T), len(r)))
    if len(T) == 1:
        values, which = T, np.zeros(1, dtype=np.intp)
    else:
        values, which = np.unique(T, return_inverse=True)
    for j, T_j in enumerate(values):
        rows = np.nonzero(which == j)[0] if len(values) > 1 else slice(None)
        out[rows] = _interpolate(V[rows], np.minimum(2.0 * tr / T_j - 1.0, 1.0)[None, :])
    outside = tr[None, :] > T[:, None]
    if outside.any():
        lp = model.log_pi(np.where(outside, r, 0.0), n_kernel)
        with np.errstate(divide="ignore", invalid="ignore"):
            tail = A[:, None] * q * tr**a * np.exp(lp) / (a * -lp)
        out = np.where(outside, tail, out)
    return out


def _radii(q: float, a: int, T: np.ndarray, A: np.ndarray, V: np.ndarray, log_pi: np.ndarray
           ) -> np.ndarray:
    """(b, 2): the radii where V = 1/2 and V = 1/e, the roots of the interpolant of V in t.

    Each root is bracketed by the node values and started by linear interpolation on the
    bracket; Newton steps, kept inside the bracket, take the slope from the interpolant of
    -dV/dt = A g (g known at the nodes from ln Pi: no new model evaluations). Both interpolants
    come from one set of barycentric terms.
    """
    b, n = V.shape
    nodes = cc_nodes(n)
    t_nodes = 0.5 * T[:, None] * (1.0 + nodes)
    values = np.ones((b, 1, 3, n))  # V, -dV/dt and 1 (for the barycentric denominator)
    values[:, 0, 0] = V
    values[:, 0, 1] = A[:, None] * integrand(log_pi, t_nodes, q, a)
    levels = np.asarray(_LEVELS)
    k = np.minimum(np.maximum(np.argmax(V[:, :, None] <= levels, axis=1), 1), n - 1)  # (b, 2)
    i = np.arange(b)[:, None]
    lo, hi, v_lo, v_hi = t_nodes[i, k - 1], t_nodes[i, k], V[i, k - 1], V[i, k]
    tr = lo + (v_lo - levels) * (hi - lo) / (v_lo - v_hi)
    running = np.ones(tr.shape, dtype=bool)
    weights, scale = barycentric_weights(n), 2.0 / T[:, None]
    for _ in range(8):
        d = (scale * tr - 1.0)[:, :, None] - nodes
        # An iterate on a node (within round-off of a root there): that node's term outweighs
        # the others by ~1e280 and the sums return its values to round-off, with no 0/0.
        c = weights / np.where(d == 0.0, _NODE_HIT, d)
        p = np.vecdot(c[:, :, None, :], values)  # (b, 2, 3); vecdot: see rate_integral
        step = (p[:, :, 0] / p[:, :, 2] - levels) / (p[:, :, 1] / p[:, :, 2])
        new = tr + step
        # A step out of the bracket goes halfway to the end it crossed instead.
        new = np.where(new < lo, 0.5 * (tr + lo), np.where(new > hi, 0.5 * (tr + hi), new))
        tr = np.where(running, new, tr)
        # Quadratic convergence: after a step of 1e-9 t the error is ~ (1e-9 t)^2 / width,
        # far below round-off. Each root stops on its own, so a scene's radii do not depend
        # on the other scenes of its batch.
        running &= np.abs(step) > 1e-9 * tr
        if not running.any():
            break
    return tr**q


def truncation_radius(model: Model, q: float, a: int, n_kernel: int,
                      phi_ranges: np.ndarray | None = None, scan: int = 64) -> Any:
    """The end T of the t-domain of each scene: ln Pi(t^q) <= -TRUNCATION for every t >= T.

    ``phi_ranges`` (B, 2) holds each scene's smallest and largest packing fraction (an array
    of B radii is returned); None means the one scene ``model`` (a float is returned). The least
    negative ln p0 the density can reach, m_max, bounds ln Pi(t^q) <= t^a m_max, so
    T_b = (TRUNCATION / -m_max)^(1/a) is safe. Where the loosest packing sits near the wall only,
    T_b is much longer than the band; ln Pi is then scanned on ``scan`` points of [0, T_b] and T
    set one scan step past the last point with ln Pi > -(TRUNCATION + 4) (4 is a margin for the
    scan's coarse kernel rule), then rounded up to a power of 2^(1/8).
    """
    if phi_ranges is None:
        return float(truncation_radius(model, q, a, n_kernel,
                                       np.array([model.density.phi_range()]), scan)[0])
    T_b = (TRUNCATION / -max_log_p0_stack(model, phi_ranges)) ** (1.0 / a)
    t = T_b[:, None] * (np.arange(1, scan + 1) / scan)
    above = model.log_pi(t**q if q != 1.0 else t, n_kernel) > -(TRUNCATION + 4.0)
    last = scan - 1 - np.argmax(above[:, ::-1], axis=1)
    index = np.where(np.any(above, axis=1), np.minimum(last + 1, scan - 1), 0)
    # Rounded up to a power of 2^(1/8) (a longer domain still truncates safely, and costs at
    # most 9 % in resolution): scenes of a batch then share node sets and interpolation
    # matrices for their output grid.
    return np.exp2(np.ceil(8.0 * np.log2(t[np.arange(len(t)), index])) / 8.0)


@dataclass(frozen=True)
class Discretization:
    """The nodes a converged quadrature solve ended on: r = t^q, t in [0, T], n nodes, and
    a kernel rule of ``n_kernel`` points."""

    q: float
    a: int
    T: float
    n: int
    n_kernel: int

    def interpolation_matrix(self, r: np.ndarray) -> np.ndarray:
        """W (m, n) with V(r_i) = sum_k W_ik V_k (the solver's barycentric interpolant); rows
        beyond T, where V < 1e-17, are zero."""
        tr = np.asarray(r, dtype=float) ** (1.0 / self.q)
        x = 2.0 * tr / self.T - 1.0
        W = _interpolation_matrix(self.n, np.minimum(x, 1.0))
        W[x > 1.0] = 0.0
        return W


def discretization(solver: Quadrature, model: Model) -> Discretization:
    """Solve ``model`` once (numpy) and return the nodes its solve ended on."""
    q, a = radial_power(model.dimension)
    ref = _refine(solver, model, np.array([model.density.phi_range()]), q, a)
    n = int(ref.nodes[0])
    return Discretization(q=q, a=a, T=float(ref.T[0]), n=n,
                          n_kernel=solver._kernel_size(model.kernel, n))


def velocity_at(model: Model, disc: Discretization, W: Any, xp: Any = np) -> Any:
    """V at the points of the interpolation matrix ``W``, on fixed nodes ``disc``.

    The same rate integral as the solver (:func:`rate_integral`), with T and n held fixed, so
    that with ``xp = jax.numpy`` and JAX-traced law or density parameters in ``model``,
    ``jax.jacfwd`` gives dV(r_i)/d(parameters).
    """
    t = (0.5 * disc.T) * (1.0 + cc_nodes(disc.n))[None, :]
    log_pi = model.log_pi(t**disc.q, disc.n_kernel, xp)
    _, V = rate_integral(log_pi, t, (0.5 * disc.T) * xp.ones((1, 1)), disc.q, disc.a, xp)
    return W @ V[0]
