"""Spectral quadrature for prescribed density profiles: one scene, or a stack solved at once.

The single solve is the batched solve with B = 1: one refinement loop (:func:`_refine`) works on
arrays of shape (B, n) whatever B is, and one interpolation (:func:`_velocity`) and one Newton
iteration for the band radii (:func:`_radii`) serve both.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Sequence
from dataclasses import dataclass
from fractions import Fraction
from typing import Any, ClassVar

import numpy as np

from .._result import Solution, Stats, Status
from ..model import Model
from ._base import AbstractSolver
from ._batch import STATUSES, SolutionBatch, status_code
from ._chebyshev import barycentric_weights, cc_nodes, tail_integration_matrix
from ._common import OutputGrid, finish
from ._stack import ModelStack, stack_models, take

__all__ = ["Quadrature"]

#: The domain ends where ln Pi <= -TRUNCATION: V there is about exp(-40) ~ 4e-18 wall speeds.
TRUNCATION = 40.0
_FIRST_NODES = 33
#: Levels up to this many nodes are evaluated and compared together, in one vectorised pass.
_FIRST_PASS = 129
_SUCCESS, _MAXREF, _NONFINITE = (
    status_code(Status.success), status_code(Status.max_refinements), status_code(Status.nonfinite)
)
_LEVELS = (0.5, float(np.exp(-1.0)))
#: A zero distance x - x_k in a barycentric sum is replaced by this: w_k / _HIT outweighs the
#: other terms by 1e280, so the sum returns the node value to round-off (with no 0/0).
_HIT = 1e-280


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

    @classmethod
    def unsupported(cls, model: Model) -> str | None:
        if not model.density.prescribed:
            return f"the {model.density.name!r} density is not a prescribed profile"
        return None

    def _passes(self, kernel: str) -> tuple[tuple[int, ...], ...]:
        """The levels n (33, 65, 129, ... up to ``max_nodes``, or ((n + 1)/2, n) for fixed
        ``nodes``) grouped as :func:`_refine` evaluates them. The first pass holds the levels up
        to ``_FIRST_PASS`` nodes that share the first level's kernel rule (the flat kernel, or
        a fixed ``kernel_nodes``), whose values nest and so cost no more than the finest of
        them; at least two levels, for an estimate. Then one level per pass."""
        return _passes(self.nodes, self.max_nodes, kernel, self.kernel_nodes)

    def _kernel_size(self, kernel: str, n: int) -> int:
        return _kernel_size(kernel, n, self.kernel_nodes)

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


def _kernel_size(kernel: str, n: int, kernel_nodes: int | None) -> int:
    """The kernel rule's size at n radial nodes: 1 for the flat kernel, else ``kernel_nodes``
    or max(8, (n + 1)/2)."""
    if kernel == "flat":
        return 1
    return kernel_nodes if kernel_nodes is not None else max(8, (n + 1) // 2)


@functools.lru_cache(maxsize=16)
def _passes(nodes: int | None, max_nodes: int, kernel: str, kernel_nodes: int | None
            ) -> tuple[tuple[int, ...], ...]:
    if nodes is not None:
        levels = [(nodes + 1) // 2, nodes]
    else:
        levels, n = [], min(_FIRST_NODES, max_nodes)
        while n <= max_nodes:
            levels.append(n)
            n = 2 * n - 1
    rule = _kernel_size(kernel, levels[0], kernel_nodes)
    shared = [n for n in levels if n <= _FIRST_PASS and _kernel_size(kernel, n, kernel_nodes) == rule]
    first = min(len(levels), max(2, len(shared)))
    return (tuple(levels[:first]), *((n,) for n in levels[first:]))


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

    Every scene has its own T. The levels up to ``_FIRST_PASS`` nodes are evaluated and compared
    in one vectorised pass (:func:`_evaluate`, :func:`rate_integral`, :func:`_compare`); each
    finer level is a pass of its own, compared with the last level before it. A scene stops at the first level whose
    change from the previous one is <= atol + rtol (or whose values are not finite) and drops
    out of the stack, so the rest go on alone.
    """
    B = len(phi_ranges)
    T = truncation_radius(model, q, a, solver._kernel_size(model.kernel, _FIRST_NODES), phi_ranges)
    tol = solver.atol + solver.rtol
    out = _Refined(T=T, A=np.full(B, np.nan), err=np.full(B, np.inf),
                   code=np.full(B, _MAXREF), nodes=np.zeros(B, dtype=np.int64),
                   evaluations=np.zeros(B, dtype=np.int64),
                   iterations=np.zeros(B, dtype=np.int64), groups={})
    passes = solver._passes(model.kernel)
    rows = np.arange(B)
    half_T = 0.5 * T[:, None]
    prev: _Level | None = None
    for p, sizes in enumerate(passes):
        lay = _layout(sizes if prev is None else (prev.n, *sizes))
        kernels = tuple(solver._kernel_size(model.kernel, n) for n in lay.sizes)
        log_pi, count = _evaluate(model, q, half_T, lay, kernels, prev)
        out.evaluations[rows] += count
        out.iterations[rows] += len(sizes)
        A, V = rate_integral(log_pi, half_T, q, a, lay)
        if prev is not None:
            A[:, 0], V[:, :prev.n] = prev.A, prev.V
        err, finite = _compare(A, V, lay)
        candidate = finite[:, 1:] & (err <= tol)
        if candidate.any():
            # Only a level about to be accepted needs the check that it resolves the profile
            # (applied and counted per scene, so a scene's numbers do not depend on its batch).
            miss, probes = _unresolved(model, q, log_pi, half_T, lay, kernels)
            out.evaluations[rows[candidate.any(axis=1)]] += probes
            err = np.where(candidate, np.maximum(err, miss), err)
        converged = finite[:, 1:] & (err <= tol)
        stop = np.concatenate([~finite[:, :1] if prev is None else np.zeros((len(rows), 1), bool),
                               converged | ~finite[:, 1:]], axis=1)
        if p == len(passes) - 1:
            stop[:, -1] = True
        level = np.argmax(stop, axis=1)
        stopped = stop[np.arange(len(rows)), level]
        for j in sorted(set(level[stopped].tolist())):
            pick = stopped & (level == j)
            done, n, cols = rows[pick], lay.sizes[j], lay.block(j)
            ok = finite[pick, j]
            out.A[done], out.nodes[done] = A[pick, j], n
            out.err[done] = np.where(ok, err[pick, j - 1], np.inf) if j else np.inf
            code = np.where(ok, _MAXREF, _NONFINITE)  # level 0 stops only when not finite or last
            out.code[done] = np.where(converged[pick, j - 1], _SUCCESS, code) if j else code
            out.groups[n] = (done, V[pick, cols], log_pi[pick, cols])
        if stopped.all():
            break
        keep = ~stopped
        rows, half_T, model = rows[keep], half_T[keep], take(model, keep)
        last = lay.block(len(lay.sizes) - 1)
        prev = _Level(n=lay.sizes[-1], n_kernel=kernels[-1], A=A[keep, -1], V=V[keep, last],
                      log_pi=log_pi[keep, last])
    return out


@dataclass(frozen=True)
class _Level:
    """The last level of a pass, for the scenes that go on: the next pass compares with it."""

    n: int
    n_kernel: int
    A: np.ndarray
    V: np.ndarray
    log_pi: np.ndarray


@dataclass(frozen=True)
class _Layout:
    """Nested levels n_0 < n_1 < ... side by side: level j in columns ``block(j)`` of (B, N) arrays.

    ``x`` and ``w`` hold each level's Chebyshev nodes and barycentric weights in that layout;
    ``fine`` and ``coarse`` pair level j's even nodes with level j - 1's nodes (j >= 1), the
    pairs of level j starting at ``pairs[j - 1]``; ``owner`` is the level of each column and
    ``tails`` the levels' tail-integration matrices.
    """

    sizes: tuple[int, ...]
    starts: np.ndarray
    ends: np.ndarray
    x: np.ndarray
    w: np.ndarray
    fine: np.ndarray
    coarse: np.ndarray
    pairs: np.ndarray
    owner: np.ndarray
    tails: tuple[np.ndarray, ...]

    def block(self, j: int) -> slice:
        return slice(int(self.starts[j]), int(self.starts[j]) + self.sizes[j])


@functools.lru_cache(maxsize=32)
def _layout(sizes: tuple[int, ...]) -> _Layout:
    starts = np.concatenate([[0], np.cumsum(sizes[:-1])]).astype(np.intp)
    none = [np.zeros(0, dtype=np.intp)]  # a single level (max_nodes = 33) has no pairs
    fine = np.concatenate([starts[j] + np.arange(0, sizes[j], 2) for j in range(1, len(sizes))] or none)
    coarse = np.concatenate([starts[j - 1] + np.arange(sizes[j - 1])
                             for j in range(1, len(sizes))] or none)
    pairs = np.concatenate([[0], np.cumsum(sizes[:-2])]).astype(np.intp)
    return _Layout(sizes=sizes, starts=starts, ends=starts + np.array(sizes) - 1,
                   x=np.concatenate([cc_nodes(n) for n in sizes]),
                   w=np.concatenate([barycentric_weights(n) for n in sizes]),
                   fine=fine, coarse=coarse, pairs=pairs,
                   owner=np.repeat(np.arange(len(sizes)), sizes),
                   tails=tuple(tail_integration_matrix(n) for n in sizes))


def runs(kernels: tuple[int, ...], start: int = 0) -> list[tuple[int, int]]:
    """(first, last) level of each run of consecutive levels (from ``start``) that share a kernel
    rule: nested levels whose ln Pi values are every 2nd, 4th, ... of the run's last level's."""
    out, j = [], start
    while j < len(kernels):
        top = j
        while top + 1 < len(kernels) and kernels[top + 1] == kernels[j]:
            top += 1
        out.append((j, top))
        j = top + 1
    return out


def _evaluate(model: Model, q: float, half_T: np.ndarray, lay: _Layout, kernels: tuple[int, ...],
              prev: _Level | None) -> tuple[np.ndarray, int]:
    """ln Pi at the nodes of every level of a pass, (B, N) in ``lay``'s layout, and the number of
    evaluations per scene.

    Nested levels with the same kernel rule share their values: a run of such levels is
    evaluated once, at its finest level's nodes (only the new, odd nodes when it continues the
    previous pass's level ``prev``, which sits in block 0), and the coarser ones are every
    2nd, 4th, ... of those.
    """
    log_pi = np.empty((len(half_T), lay.x.size))
    count = 0
    if prev is not None:
        log_pi[:, lay.block(0)] = prev.log_pi
    for j, top in runs(kernels, 0 if prev is None else 1):
        n, n_s = lay.sizes[top], kernels[j]
        t = half_T * (1.0 + cc_nodes(n))
        if j == 1 and prev is not None and prev.n_kernel == n_s:
            values = np.empty(t.shape)
            stride = (n - 1) // (prev.n - 1)
            values[:, ::stride] = prev.log_pi
            new = np.ones(n, dtype=bool)
            new[::stride] = False
            values[:, new] = model.log_pi(t[:, new] ** q, n_s)
            count += (n - prev.n) * n_s
        else:
            values = model.log_pi(t**q, n_s)
            count += n * n_s
        for level in range(j, top + 1):
            log_pi[:, lay.block(level)] = values[:, ::(n - 1) // (lay.sizes[level] - 1)]
    return log_pi, count


def rate_integral(log_pi: Any, half_T: Any, q: float, a: int, lay: _Layout, xp: Any = np
                  ) -> tuple[Any, Any]:
    """A (b, levels) and V (b, N) of every level of a pass, from ln Pi at its nodes (b, N) on
    [0, T] (``half_T`` = T/2, shape (b, 1)):

        g = q t^(a-1) Pi(t^q),   V_k = A (Integral_{t_k}^T g dt + Integral_T^inf g dt),
        A = 1 / (Integral_0^T g dt + Integral_T^inf g dt)

    by each level's Clenshaw-Curtis tail-integration matrix and the tail asymptote
    g(T) T / (a |ln Pi(T)|). Written once for numpy and ``xp = jax.numpy`` (the fit's Jacobian).
    """
    t = half_T * (1.0 + lay.x)
    g = q * t ** (a - 1) * xp.exp(log_pi) if a != 1 else q * xp.exp(log_pi)
    # vecdot (one dot product per row and node, never split across threads), not matmul: a
    # scene's numbers then depend neither on the other scenes of its batch nor on the BLAS
    # thread count (a threaded gemv splits its sums; Dask workers run BLAS single-threaded).
    cum = xp.concatenate([xp.vecdot(S, g[:, None, lay.block(j)]) for j, S in enumerate(lay.tails)],
                         axis=1) * half_T
    # ln Pi(T) <= -TRUNCATION < 0 by the choice of T, so the tail asymptote is always defined
    # (and 0 where Pi(T) underflows).
    cum = cum + (g[:, lay.ends] * (2.0 * half_T) / (a * -log_pi[:, lay.ends]))[:, lay.owner]
    A = 1.0 / cum[:, lay.starts]
    return A, cum * A[:, lay.owner]


def _compare(A: np.ndarray, V: np.ndarray, lay: _Layout) -> tuple[np.ndarray, np.ndarray]:
    """Per level j >= 1 of a pass, the change from level j - 1: max(|dA| / |A|, max |dV| at the
    shared nodes, V(T)), shape (B, levels - 1); and whether each level's V is finite (B, levels).
    """
    finite = np.logical_and.reduceat(np.isfinite(V), lay.starts, axis=1)
    if len(lay.sizes) == 1:
        return np.zeros((len(V), 0)), finite
    with np.errstate(invalid="ignore"):
        dA = np.abs(A[:, 1:] - A[:, :-1]) / np.abs(A[:, 1:])
        dV = np.maximum.reduceat(np.abs(V[:, lay.fine] - V[:, lay.coarse]), lay.pairs, axis=1)
    return np.maximum(np.maximum(dA, dV), V[:, lay.ends[1:]]), finite


def _unresolved(model: Model, q: float, log_pi: np.ndarray, half_T: np.ndarray, lay: _Layout,
                kernels: tuple[int, ...]) -> tuple[np.ndarray, int]:
    """How badly each level j >= 1 of a pass misses the density's features: max over its
    ``feature_radii`` r_p of |ln Pi interpolated from the level's nodes - ln Pi(r_p)| Pi(r_p),
    shape (B, levels - 1); and the evaluations per scene.

    Two levels can agree while both step over a dilated layer far thinner than the band (D = 1.5
    with p0 -> 1: the first node beyond the wall sits thousands of grains out). The relative
    error of K near r_p is the error of ln Pi there, and the weight Pi(r_p) (about V(r_p))
    bounds its share of V, so this is added to the error estimate.
    """
    r_p = model.density.feature_radii()
    b, m, k = log_pi.shape[0], r_p.shape[1], len(lay.sizes) - 1
    if m == 0:
        return np.zeros((b, k)), 0
    x = (r_p ** (1.0 / q) if q != 1.0 else r_p) / half_T - 1.0  # (b, m)
    kinds = sorted(set(kernels[1:]))
    exact = [model.log_pi(r_p, n_s) for n_s in kinds]
    ref = exact[0][:, :, None] if len(kinds) == 1 else np.stack(
        [exact[kinds.index(n_s)] for n_s in kernels[1:]], axis=2)  # (b or 1, m, k)
    cols = slice(int(lay.starts[1]), None)
    heads = lay.starts[1:] - lay.starts[1]
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        c = lay.w[cols] / (np.minimum(x, 1.0)[:, :, None] - lay.x[cols])
        p = np.add.reduceat(c * log_pi[:, None, cols], heads, axis=2) / np.add.reduceat(c, heads, axis=2)
        miss = np.where((x < 1.0)[:, :, None], np.abs(p - ref) * np.exp(np.minimum(ref, 0.0)), 0.0)
    # A feature exactly on a node (and every one beyond T, clipped onto the last node) gives
    # 0/0: the interpolant there is the node value, whose miss is zero, so fmax skips the NaN.
    return np.fmax.reduce(miss, axis=1, initial=0.0), m * len(kinds)


def _barycentric_terms(n: int, x: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
    """w_k / (x - x_k) for x (b, m), and where x is a node exactly (a mask (b, m, n), None when
    no x is; those terms are w_k, to be replaced by the node value)."""
    d = x[:, :, None] - cc_nodes(n)
    hit = d == 0.0
    if not hit.any():
        return barycentric_weights(n) / d, None
    d[hit] = 1.0
    return barycentric_weights(n) / d, hit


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
    c, hit = _barycentric_terms(n, x)
    p = np.vecdot(c, V[:, None, :]) / np.sum(c, axis=2)  # vecdot: see rate_integral
    if hit is not None:
        i, j, k = np.nonzero(np.broadcast_to(hit, (b, *hit.shape[1:])))
        p[i, j] = V[i, k]
    return p


def _interpolation_matrix(n: int, x: np.ndarray) -> np.ndarray:
    """W (m, n) with p(x_j) = sum_k W_jk V_k, the barycentric interpolant at x (m,) in [-1, 1]."""
    c, hit = _barycentric_terms(n, x[None, :])
    W = c[0] / np.sum(c[0], axis=1, keepdims=True)
    if hit is not None:
        rows, cols = np.nonzero(hit[0])
        W[rows] = 0.0
        W[rows, cols] = 1.0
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
    come from one set of barycentric terms; a step onto a node uses the node values.
    """
    b, n = V.shape
    nodes = cc_nodes(n)
    t_nodes = 0.5 * T[:, None] * (1.0 + nodes)
    values = np.ones((b, 1, 3, n))  # V, -dV/dt and 1 (for the barycentric denominator)
    values[:, 0, 0] = V
    values[:, 0, 1] = A[:, None] * (q * t_nodes ** (a - 1) * np.exp(log_pi) if a != 1 else q * np.exp(log_pi))
    levels = np.asarray(_LEVELS)
    k = np.minimum(np.maximum(np.argmax(V[:, :, None] <= levels, axis=1), 1), n - 1)  # (b, 2)
    i = np.arange(b)[:, None]
    lo, hi, v_lo, v_hi = t_nodes[i, k - 1], t_nodes[i, k], V[i, k - 1], V[i, k]
    tr = lo + (v_lo - levels) * (hi - lo) / (v_lo - v_hi)
    running = np.ones(tr.shape, dtype=bool)
    weights, scale = barycentric_weights(n), 2.0 / T[:, None]
    for _ in range(8):
        d = (scale * tr - 1.0)[:, :, None] - nodes
        c = weights / np.where(d == 0.0, _HIT, d)  # on a node its term dominates: p = node value
        p = np.vecdot(c[:, :, None, :], values)  # (b, 2, 3); vecdot: see rate_integral
        step = (p[:, :, 0] / p[:, :, 2] - levels) / (p[:, :, 1] / p[:, :, 2])
        tr = np.where(running, np.minimum(np.maximum(tr + step, lo), hi), tr)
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
    T_b = (TRUNCATION / -_max_log_p0(model, phi_ranges)) ** (1.0 / a)
    steps = _scan_steps(scan)
    t = T_b[:, None] * steps
    above = model.log_pi(t**q if q != 1.0 else t, n_kernel) > -(TRUNCATION + 4.0)
    # One step past the last point above the bound (the first point when none is).
    index = np.minimum(np.max(np.where(above, _scan_index(scan), -1), axis=1) + 1, scan - 1)
    # Rounded up to a power of 2^(1/8) (a longer domain still truncates safely, and costs at
    # most 9 % in resolution): scenes of a batch then share node sets and interpolation
    # matrices for their output grid.
    return np.exp2(np.ceil(8.0 * np.log2(T_b * steps[index])) / 8.0)


def max_log_p0(model: Model) -> float:
    """The least negative ln p0 over the density's range of phi: ln Pi(r) <= N_g(r) times this."""
    return float(_max_log_p0(model, np.array([model.density.phi_range()]))[0])


def _max_log_p0(model: Model, phi_ranges: np.ndarray) -> np.ndarray:
    """:func:`max_log_p0` of each scene of a stack (``phi_ranges`` (B, 2)), on 65 points."""
    lo, hi = phi_ranges[:, :1, None], phi_ranges[:, 1:, None]
    phi = lo + (hi - lo) * _unit(65)[:, None]
    return np.max(model.p0.log_p0(phi), axis=(1, 2))


@functools.lru_cache(maxsize=8)
def _scan_steps(scan: int) -> np.ndarray:
    """(1, 2, ..., scan) / scan: the fractions of T_b that :func:`truncation_radius` scans."""
    u = np.arange(1, scan + 1) / scan
    u.setflags(write=False)
    return u


@functools.lru_cache(maxsize=8)
def _scan_index(scan: int) -> np.ndarray:
    u = np.arange(scan)
    u.setflags(write=False)
    return u


@functools.lru_cache(maxsize=8)
def _unit(n: int) -> np.ndarray:
    u = np.linspace(0.0, 1.0, n)
    u.setflags(write=False)
    return u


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
    _, V = rate_integral(log_pi, (0.5 * disc.T) * xp.ones((1, 1)), disc.q, disc.a, _layout((disc.n,)), xp)
    return W @ V[0]
