"""Spectral quadrature for prescribed density profiles: one scene, or a stack solved at once.

The single solve is the batched solve with B = 1: one level loop (:func:`_refine`) works on
arrays of shape (B, n) whatever B is, and one interpolation (:func:`_velocity`) and one Newton
iteration for the band radii (:func:`_radii`) serve both.
"""

from __future__ import annotations

import functools
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from .._interrupt import check as check_interrupt
from .._result import Solution, Stats, Status
from ..model import Model
from ..numerics._batch import STATUSES, SolutionBatch, status_code
from ..numerics._chebyshev import (
    barycentric_weights,
    cc_nodes,
    coefficient_matrix,
    end_slope,
    envelope_plateau,
    gauss_legendre,
    tail_integration_matrix,
)
from ..numerics._output import OutputGrid, assemble
from ..numerics._radial import (
    TRUNCATION,
    band_too_wide,
    constant_log_p0,
    log_p0_falls,
    max_log_p0,
    max_log_p0_stack,
    radial_power,
)
from ..numerics._stack import ModelStack, stack_models, take
from ._base import AbstractSolver

__all__ = ["Quadrature"]

_FIRST_NODES = 65
_SUCCESS, _MAXREF, _NONFINITE = (
    status_code(Status.success), status_code(Status.max_refinements), status_code(Status.nonfinite)
)
_LEVELS = (0.5, float(np.exp(-1.0)))
_LEVELS_ARRAY = np.array(_LEVELS)
_LEVEL_COLUMN = _LEVELS_ARRAY[None, :, None]
#: Stands in for a zero distance to a Gauss point in :func:`_interpolated_piece`'s sums.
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
    (n + 1)/2 points. One level of n = 65 nodes is evaluated; the Chebyshev coefficients of its
    integrand decide whether it has converged (Chebfun's ``standardChop``: a plateau below
    atol + rtol, or a geometric fall by 1e-5 or more over the upper half of the series, whose
    extrapolated tail is then the estimate, see :func:`_estimate`), and n doubles (129, 257,
    ...) only when they say not.
    A level is accepted when, besides, the interpolation error of ln Pi at the density's feature
    radii (weighted by Pi there, see :func:`_unresolved`) is below atol + rtol; the estimate is
    the larger of the two. Convergence is geometric in n for analytic profiles.

    V between nodes is the barycentric interpolant in t, and where that falls below 1e-3 the
    tail integral from r, summed from positive Gauss-Legendre pieces of the model's g (relative
    accuracy in the tail, see :func:`_tail_velocity`); r_half and r_1e are roots of the
    interpolant, by Newton.

    :meth:`solve_batch` solves a stack of models (same D, kernel, law and density types) with
    the same loop on (B, n) arrays: each scene has its own T and stops at its own level.

    Options: ``nodes`` fixes n (2^m + 1), ``max_nodes`` caps the adaptive n, ``kernel_nodes``
    fixes the kernel rule's size.
    """

    name: ClassVar[str] = "quadrature"
    order: ClassVar[str] = "spectral"
    # Row-by-row dot products of at most max_nodes terms (np.vecdot), which BLAS never threads.
    dense_linear_algebra: ClassVar[bool] = False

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
        with np.errstate(over="ignore", divide="ignore"):  # ln p0 -> -inf next to phi_max
            worst = max_log_p0(model)
        return band_too_wide(model.dimension, worst)

    def _levels(self) -> tuple[int, ...]:
        return _level_sizes(self.nodes, self.max_nodes)

    def _kernel_size(self, kernel: str, n: int) -> int:
        if kernel == "flat":
            return 1
        return self.kernel_nodes if self.kernel_nodes is not None else max(8, (n + 1) // 2)

    def _message(self, code: int, err: float, happy: bool, n: int) -> str:
        status = STATUSES[code]
        if code == _MAXREF:
            tol = self.atol + self.rtol
            if err > tol:
                return (f"error estimate {err:.3g} > atol + rtol = {tol:.3g} at {n} nodes. "
                        f"{status.value}")
            return (f"error estimate {err:.3g} at {n} nodes, but the integrand's Chebyshev "
                    f"coefficients reach no plateau below atol + rtol = {tol:.3g}. {status.value}")
        return status.value

    def _messages(self, ref: _Refined, code: np.ndarray) -> tuple[str, ...]:
        messages = [Status.success.value] * len(code)
        for i in np.nonzero(code != _SUCCESS)[0]:
            messages[i] = self._message(int(code[i]), float(ref.err[i]), bool(ref.happy[i]),
                                        int(ref.nodes[i]))
        return tuple(messages)

    def solve(self, model: Model, grid: OutputGrid) -> Solution:
        start = time.perf_counter()
        density = model.density
        if not density.prescribed:
            self.check(model)
        q, a = radial_power(model.dimension)  # the band's width is checked by _scan
        ref = _refine(self, model, np.array([density.phi_range()]), q, a)
        (n, (_, V, g)), = ref.groups.items()
        n_s = self._kernel_size(model.kernel, n)
        T, A = ref.T, ref.A
        A0 = float(A[0])
        if math.isfinite(A0):
            radii = _radii(T, A, V, g)[0]  # in t; r = t^q (t^1 = t exactly: no power)
            r_half, r_1e = (radii ** q if q != 1.0 else radii).tolist()
        else:
            r_half = r_1e = math.nan
        D = model.dimension

        def velocity(r: np.ndarray) -> np.ndarray:
            r = np.asarray(r, dtype=float)
            return _velocity(model, q, a, T, A, V, n_s, r.reshape(-1))[0].reshape(r.shape)

        def rate(r: np.ndarray) -> np.ndarray:
            r = np.asarray(r, dtype=float)
            with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
                return _rate(A0, D, model.log_pi(r, n_s), r)

        code, err = int(ref.code[0]), float(ref.err[0])
        check_interrupt()
        if grid.r is not None:  # fresh and owned: the Solution keeps it (read-only) uncopied
            r = np.array(grid.r, dtype=float)
        else:
            r = grid.points(velocity, float(T[0] ** q) / TRUNCATION ** (1.0 / (D - 1.0)))
        # Far radii (r = 1e200) overflow intermediate powers such as r^2 to inf, whose limits
        # (phi = phi_inf, V = P = 0) are the right values (see finish).
        with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
            phi = density.phi(r)
            log_p0 = model.p0.log_p0(phi)
            V_r = _velocity(model, q, a, T, A, V, n_s, r.reshape(-1)).reshape(r.shape)
            # The flat kernel's <ln p0>(r) is ln p0(phi(r)) itself: P from the same numbers.
            P = (_rate(A0, D, model.n_grains(r) * log_p0, r) if model.kernel == "flat"
                 else rate(r))
        return assemble(
            method=self.name,
            r=r,
            V=V_r,
            P=P,
            phi=phi,
            p0=np.exp(log_p0),
            A=A0,
            r_half=r_half,
            r_1e=r_1e,
            status=STATUSES[code],
            message=self._message(code, err, bool(ref.happy[0]), n),
            error_estimate=err,
            stats=Stats(evaluations=int(ref.evaluations[0]), nodes=n,
                        iterations=int(ref.iterations[0])),
            started=start,
            velocity=velocity,
            rate=rate,
            owned=True,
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
        if isinstance(models, ModelStack):
            ranges = models.phi_ranges
        else:
            ranges = np.array([m.density.phi_range() for m in models])
        if not stacked.density.prescribed:
            self.check(stacked)  # a stack shares its density type
        q, a = radial_power(stacked.dimension)
        r = np.asarray(r, dtype=float)
        ref = _refine(self, stacked, ranges, q, a)
        B = len(models)
        V_out = np.empty((B, r.size))
        radii = np.full((B, 2), np.nan)
        for n, (rows, V, g) in ref.groups.items():
            sub = take(stacked, rows) if len(rows) < B else stacked
            n_s = self._kernel_size(stacked.kernel, n)
            T, A = ref.T[rows], ref.A[rows]
            V_out[rows] = _velocity(sub, q, a, T, A, V, n_s, r)
            ok = np.isfinite(A)
            if np.all(ok):
                radii[rows] = _radii_blocks(T, A, V, g) ** q
            elif np.any(ok):
                radii[rows[ok]] = _radii_blocks(T[ok], A[ok], V[ok], g[ok]) ** q
        code = ref.code.copy()
        finite = np.all(np.isfinite(V_out), axis=1) & np.isfinite(ref.A)
        code[(code == _SUCCESS) & ~finite] = _NONFINITE
        with np.errstate(over="ignore"):  # r = 1e200: phi = phi_inf (see finish)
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
            message=self._messages(ref, code),
            evaluations=ref.evaluations,
            nodes=ref.nodes,
        )


@functools.lru_cache(maxsize=64)
def _level_sizes(nodes: int | None, max_nodes: int) -> tuple[int, ...]:
    """The node counts the level loop may try: ``nodes`` alone, or 65, 129, ... up to
    ``max_nodes``."""
    if nodes is not None:
        return (nodes,)
    levels, n = [], min(_FIRST_NODES, max_nodes)
    while n <= max_nodes:
        levels.append(n)
        n = 2 * n - 1
    return tuple(levels)


@functools.lru_cache(maxsize=64)
def _level_operators(n: int) -> np.ndarray:
    """(2n, n): the tail-integration matrix over the coefficient matrix, so that one product
    with the integrand gives both the cumulative integrals and the Chebyshev coefficients
    (each row a dot product of its own: the same numbers as two products)."""
    return _frozen(np.concatenate([tail_integration_matrix(n), coefficient_matrix(n)]))


@functools.lru_cache(maxsize=64)
def _shifted_nodes(n: int) -> np.ndarray:
    """1 + x_k at the n Chebyshev extreme points: t_k = (T/2) (1 + x_k)."""
    return _frozen(1.0 + cc_nodes(n))


def _frozen(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


@dataclass
class _Refined:
    """Per-scene results of :func:`_refine` (arrays of shape (B,)).

    ``groups`` maps each final node count n to (rows, V and the integrand g at the n nodes of
    those rows).
    ``happy``: the coefficient tail of the last level reached a plateau (see :func:`_estimate`).
    """

    T: np.ndarray
    A: np.ndarray
    err: np.ndarray
    code: np.ndarray
    happy: np.ndarray
    nodes: np.ndarray
    evaluations: np.ndarray
    iterations: np.ndarray
    groups: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]]


def _refine(solver: Quadrature, model: Model, phi_ranges: np.ndarray, q: float, a: float
            ) -> _Refined:
    """The level loop, for B scenes at once (``model`` a stack, ``phi_ranges`` shape (B, 2)).

    Every scene has its own T. Each level is one Clenshaw-Curtis evaluation; its error estimate
    comes from the Chebyshev coefficients of its own integrand (:func:`_estimate`), so a scene
    stops at the first level whose coefficients have converged below atol + rtol and whose
    nodes resolve the density's features (or whose values are not finite), and drops out of the
    stack; only the others go on to twice the nodes. Everything is computed per scene (row),
    so a scene's numbers do not depend on its batch.
    """
    B = len(phi_ranges)
    n_scan = solver._kernel_size(model.kernel, _FIRST_NODES)
    T, r_p, exact, scanned = _scan(model, q, a, n_scan, phi_ranges)
    tol = solver.atol + solver.rtol
    levels = solver._levels()
    # D < 2 with a nonlocal kernel: the kernel rule converges algebraically where the layer is
    # thin against r, which the coefficients in t do not see (measured: error 2.3e-10 under an
    # estimate of 1e-13, D = 1.5, uniform kernel, p0 = 0.99). A level passing the coefficient
    # test is then accepted only when it also agrees with the level below to atol + rtol (A
    # relatively, V at the shared nodes); with ``nodes`` fixed, the level below is (n + 1)/2.
    confirm = model.dimension < 2.0 and model.kernel != "flat"
    if confirm and solver.nodes is not None and solver.nodes > 3:
        levels = ((solver.nodes + 1) // 2, solver.nodes)
    below: tuple[np.ndarray, np.ndarray] | None = None
    rows = np.arange(B)
    half_T = 0.5 * T[:, None]
    evaluations = scanned * n_scan  # the same for every scene still running
    probes = np.zeros(B, dtype=np.int64)  # the feature checks, per scene
    parts = []
    prev: tuple[int, np.ndarray] | None = None
    for level, n in enumerate(levels):
        n_s = solver._kernel_size(model.kernel, n)
        t = half_T * _shifted_nodes(n)
        if prev is not None and prev[0] == n_s:
            # Nested nodes, same kernel rule: only the new (odd) nodes need the model.
            log_pi = np.empty(t.shape)
            log_pi[:, ::2] = prev[1]
            log_pi[:, 1::2] = _log_pi(model, t[:, 1::2], q, a, n_s)
            evaluations += (n // 2) * n_s
        else:
            log_pi = _log_pi(model, t, q, a, n_s)
            evaluations += n * n_s
        g = integrand(log_pi, t, q, a)
        both = np.vecdot(_level_operators(n), g[:, None, :])  # vecdot: see rate_integral
        A, V = _integrate(both[:, :n], g, log_pi, half_T, a)
        # V[:, 0] = A cum[0]: finite V means finite A.
        finite = np.logical_and.reduce(np.isfinite(V), axis=1)
        all_finite = finite.all()
        if all_finite:
            err, happy = _estimate(both[:, n:], A, half_T, V, tol)
        else:
            with np.errstate(invalid="ignore", over="ignore"):
                err, happy = _estimate(both[:, n:], A, half_T, V, tol)
            err = np.where(finite, err, np.inf)
        candidate = happy & (err <= tol)  # err is inf where V is not finite
        if candidate.any():
            # Only a level about to be accepted needs the check that it resolves the profile.
            # The scan's ln Pi at the feature radii serves when its kernel rule is this level's.
            full = len(rows) == B
            known = (exact if full else exact[rows]) if n_s == n_scan else None
            miss, count = _unresolved(model, q, log_pi, half_T, n_s,
                                      r_p if r_p.shape[0] == 1 or full else r_p[rows], known)
            if count:
                probes[rows[candidate]] += count
            err = np.where(candidate, np.maximum(err, miss), err)
        if confirm:
            if below is None:
                err = np.maximum(err, np.inf)
            else:
                with np.errstate(invalid="ignore"):
                    change = np.maximum(np.abs(A - below[0]) / np.abs(A),
                                        np.max(np.abs(V[:, ::2] - below[1]), axis=1))
                err = np.where(finite, np.maximum(err, change), np.inf)
            below = (A, V)
        converged = candidate & (err <= tol)
        if level == len(levels) - 1:
            stop = np.ones(len(rows), dtype=bool)
        else:
            stop = converged if all_finite else converged | ~finite
        if stop.all():
            parts.append((rows, n, evaluations, level + 1, A, err, happy, finite, converged,
                          V, g))
            break
        if stop.any():
            parts.append((rows[stop], n, evaluations, level + 1, A[stop], err[stop], happy[stop],
                          finite[stop], converged[stop], V[stop], g[stop]))
            keep = ~stop
            rows, half_T, model = rows[keep], half_T[keep], take(model, keep)
            log_pi = log_pi[keep]
            if below is not None:
                below = (below[0][keep], below[1][keep])
        prev = (n_s, log_pi)
    if len(parts) == 1:  # every scene stopped at the same level
        _, n, evals, iters, A, err, happy, finite, converged, V, g = parts[0]
        code = np.where(converged, _SUCCESS, _MAXREF if finite.all()
                        else np.where(finite, _MAXREF, _NONFINITE))
        return _Refined(T=T, A=A, err=err, code=code, happy=happy, nodes=np.full(B, n),
                        evaluations=probes + evals, iterations=np.full(B, iters),
                        groups={n: (rows, V, g)})
    out = _Refined(T=T, A=np.empty(B), err=np.empty(B), code=np.empty(B, dtype=np.int64),
                   happy=np.empty(B, dtype=bool), nodes=np.empty(B, dtype=np.int64),
                   evaluations=probes, iterations=np.empty(B, dtype=np.int64), groups={})
    for done, n, evals, iters, A, err, happy, finite, converged, V, g in parts:
        out.A[done], out.err[done], out.happy[done], out.nodes[done] = A, err, happy, n
        out.evaluations[done] += evals
        out.iterations[done] = iters
        out.code[done] = np.where(converged, _SUCCESS, np.where(finite, _MAXREF, _NONFINITE))
        out.groups[n] = (done, V, g)
    return out


#: Points of the truncation scan (see :func:`truncation_radius`).
_SCAN = 64


def _estimate(coeffs: np.ndarray, A: np.ndarray, half_T: np.ndarray, V: np.ndarray, tol: float
              ) -> tuple[np.ndarray, np.ndarray]:
    """(error estimate, converged) of one level from the Chebyshev coefficients ``coeffs``
    (b, n) of its integrand g.

    h_k = A (T/2) c_k(g) are the coefficients of -dV/dx on [-1, 1] (x the Chebyshev variable),
    so dropping the h_k from some k on changes V (wall speeds) and A (relative) by about their
    size. ``converged`` is Chebfun's test (:func:`envelope_plateau`: the coefficients reach a
    plateau, or decay, below ``tol``); the estimate is then the tail's size, max |h_k| over the
    last n/8 (at least 3) coefficients. Otherwise the tail is still decaying and the estimate is
    that size times 2 / (1 - rho), rho the decay factor per degree of the envelope over the upper
    half (the geometric series of what n misses); ``converged`` is then also true where the
    envelope falls by ``_STEEP_FALL`` = 1e-5 or more over that half (rho <= 0.70 at n = 65).
    That fall is geometric convergence, as a plateau is, seen before the series reaches tol at
    the index standardChop tests up to (j2 = 1.25 j + 5 <= n): the 3-D exponential scene at rtol
    1e-12 fell 1e-8 over the upper half at 65 nodes with an estimate of 1.2e-13 and an error of
    4e-16 against mpmath, and was refused for 129 nodes. Added: V at T (the truncation's own bound)
    and the round-off of the n-term sums, eps sqrt(n) (measured: 3e-15 in A at 257 nodes on the
    2-D hemisphere scene, whose coefficients sit at 5e-16).
    """
    n = coeffs.shape[1]
    # The envelope of |c_k(g)|; the scale A T/2 > 0 commutes with it (and with the plateau
    # test), so only the estimate is scaled.
    env = np.maximum.accumulate(np.abs(coeffs)[:, ::-1], axis=1)[:, ::-1]
    happy = envelope_plateau(env, tol)
    est = env[:, n - max(3, n // 8)] * (A * half_T[:, 0])
    if not happy.all():
        half = n // 2
        fall = env[:, -1] / np.maximum(env[:, half], 1e-300)
        rho = fall ** (1.0 / (n - 1 - half))
        est = np.where(happy, est, est * 2.0 / (1.0 - np.minimum(rho, 0.99)))
        # Still falling, geometrically and fast, over the upper half: the extrapolated tail is
        # trusted (the caller still requires est <= tol and the feature-radius check).
        happy = happy | (fall <= _STEEP_FALL)
    return np.maximum(np.maximum(est, V[:, -1]), _EPS * math.sqrt(n)), happy


_EPS = float(np.finfo(float).eps)
#: A coefficient envelope that falls by this factor over the upper half of the series (at
#: least ~0.70 per degree at n = 65) converges geometrically: its tail beyond n, extrapolated
#: at that rate, bounds what n misses, as standardChop's plateau does (see :func:`_estimate`).
_STEEP_FALL = 1e-5


def _scan(model: Model, q: float, a: float, n_kernel: int, phi_ranges: np.ndarray
          ) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    """(T (B,), the density's feature radii r_p (1 or B, m), ln Pi at r_p (B, m), the radii
    evaluated per scene): one model evaluation for both.

    T is :func:`truncation_radius`'s; ln Pi at r_p serves :func:`_unresolved`. Raises
    ``ValueError`` when a scene's band is beyond the float range (:func:`band_too_wide`, the
    quadrature's ``unsupported``).
    """
    log_p0 = max_log_p0_stack(model, phi_ranges)
    wide = band_too_wide(model.dimension, float(np.maximum.reduce(log_p0)))
    if wide is not None:
        raise ValueError(f"quadrature: {wide}")
    # -c / x rather than c / -x: the same number (division is sign-symmetric), one call fewer.
    bound = (-TRUNCATION / log_p0) ** (1.0 / a)
    r_p = model.density.feature_radii()
    B, m = len(bound), r_p.shape[1]
    if constant_log_p0(model):
        # ln p0 is the same everywhere: the bound is where ln Pi reaches -TRUNCATION.
        T, k = bound, 0
        log_pi = model.log_pi(r_p if r_p.shape[0] == B else np.broadcast_to(r_p, (B, m)),
                              n_kernel) if m else np.zeros((B, 0))
    else:
        # Decided by the types, not the numbers, so that a stack takes its scenes' branch.
        falls = log_p0_falls(model, B)
        if falls is not None:
            # ln Pi falls with t: from t0, where the far ln p0 gives ln Pi = -TRUNCATION,
            # T1 = t0 ((TRUNCATION + 4) / -ln Pi(t0))^(1/a) has ln Pi(t) <= -(TRUNCATION + 4)
            # for every t >= T1 (ln Pi(t) <= t^a <ln p0>(t0^q)): one evaluation, no scan.
            far = model.p0.log_p0(model.density.phi_inf)  # a number, or (B, 1, 1) in a stack
            # On a (1, 1) or (B, 1) array, as in every stack (a power of a numpy scalar may
            # round differently from the same power in an array's vectorised loop).
            t = (-TRUNCATION / np.reshape(far, (-1, 1))) ** (1.0 / a)
        else:
            t = bound[:, None] * _scan_points()
        k = t.shape[1]
        r = np.empty((B, k + m))  # the scan's radii, then the feature radii: one evaluation
        r[:, :k] = t**q if q != 1.0 else t
        r[:, k:] = r_p
        log_pi = model.log_pi(r, n_kernel)
        if falls is not None:
            # Where ln p0(phi(r)) rises instead, T_b is reached at infinity: T = T_b.
            T = np.where(falls, np.minimum(
                t[:, 0] * (-(TRUNCATION + 4.0) / log_pi[:, 0]) ** (1.0 / a), bound), bound)
        else:
            # ln Pi scanned on 64 points of [0, T_b]: T one scan step past the last point with
            # ln Pi > -(TRUNCATION + 4) (4 is a margin for the scan's coarse kernel rule).
            above = log_pi[:, k - 1::-1] > -(TRUNCATION + 4.0)  # reversed: from the far end
            index = np.minimum(k - np.argmax(above, axis=1), k - 1)
            index[~above.any(axis=1)] = 0
            T = t[np.arange(B), index]
        log_pi = log_pi[:, k:]
    # Rounded up to a power of 2^(1/8) (a longer domain still truncates safely, and costs at
    # most 9 % in resolution): scenes of a batch then share node sets and interpolation
    # matrices for their output grid.
    return np.exp2(np.ceil(8.0 * np.log2(T)) / 8.0), r_p, log_pi, k + m


@functools.cache
def _scan_points() -> np.ndarray:
    u = np.arange(1, _SCAN + 1) / _SCAN
    u.setflags(write=False)
    return u


def _unresolved(model: Model, q: float, log_pi: np.ndarray, half_T: np.ndarray, n_kernel: int,
                r_p: np.ndarray, exact: np.ndarray | None) -> tuple[np.ndarray, int]:
    """How badly the nodes miss the density's features: max over its feature radii ``r_p`` of
    |ln Pi interpolated from the nodes - ln Pi(r_p)| Pi(r_p), per scene; and the evaluations.

    ``exact`` holds ln Pi(r_p) when known (from :func:`_scan`), else it is evaluated with the
    level's kernel rule of ``n_kernel`` points. Two levels can agree, and the coefficients
    decay, while the nodes step over a dilated layer far thinner than the band (D = 1.5 with
    p0 -> 1: the first node beyond the wall sits thousands of grains out). The relative error
    of K near r_p is the error of ln Pi there, and the weight Pi(r_p) (about V(r_p)) bounds its
    share of V, so this is added to the error estimate.
    """
    b, m = log_pi.shape[0], r_p.shape[1]
    if m == 0:
        return np.zeros(b), 0
    if r_p.shape[0] != b:
        r_p = np.broadcast_to(r_p, (b, m))
    count = 0
    if exact is None:
        exact, count = model.log_pi(r_p, n_kernel), m * n_kernel
    x = (r_p ** (1.0 / q) if q != 1.0 else r_p) / half_T - 1.0
    # ln Pi <= 0 (every law has ln p0 < 0): the weight Pi(r_p) is at most 1.
    miss = np.abs(_interpolate(log_pi, np.minimum(x, 1.0)) - exact) * np.exp(exact)
    return np.maximum.reduce(np.where(x < 1.0, miss, 0.0), axis=1), count


def _log_pi(model: Model, t: Any, q: float, a: float, n_kernel: int, xp: Any = np) -> Any:
    """ln Pi(t^q) = t^a <ln p0>(t^q) at the nodes t: N_g = t^a directly, not (t^q)^(D-1),
    which loses its digits where t^q is subnormal (D = 1.01: q = 500, t < 0.24)."""
    if q == 1.0:
        return model.log_pi(t, n_kernel, xp)
    return (t**a if a != 1.0 else t) * model.mean_log_p0(t**q, n_kernel, xp)


def integrand(log_pi: Any, t: Any, q: float, a: float, xp: Any = np) -> Any:
    """g(t) = q t^(a-1) Pi(t^q) from ln Pi at t: the rate integrand in t (K dr = g dt, K in
    1/grain diameter)."""
    if a == 1:
        return q * xp.exp(log_pi) if q != 1.0 else xp.exp(log_pi)
    # t^1 (D = 3) and a factor q = 1 are skipped: the same numbers, two array operations fewer.
    w = t ** (a - 1) if a != 2 else t
    return (q * w if q != 1.0 else w) * xp.exp(log_pi)


def rate_integral(log_pi: Any, t: Any, half_T: Any, q: float, a: float, xp: Any = np
                  ) -> tuple[Any, Any]:
    """A and V at the nodes from ln Pi at the nodes t (b, n) of [0, T] (``half_T`` = T/2, (b, 1)).

        g = q t^(a-1) Pi(t^q),   V_k = A (Integral_{t_k}^T g dt + Integral_T^inf g dt),
        A = 1 / (Integral_0^T g dt + Integral_T^inf g dt)

    by the Clenshaw-Curtis tail-integration matrix and the tail asymptote
    Integral_T^inf g dt = g(T) / |d ln Pi/dt (T)|, exact where ln Pi is linear in t^a beyond T
    (ln Pi = m t^a + c: uniform p0, and a nonlocal kernel's far field, whose wall layer adds the
    constant c), with the slope from the interpolant of ln Pi. (The former g(T) T / (a |ln Pi(T)|)
    assumed c = 0: on the 2-D hemisphere scene it was 1 % off, an error of 1e-11 relative to
    V = 1e-11.) Written once for numpy and ``xp = jax.numpy`` (the fit's Jacobian).
    """
    g = integrand(log_pi, t, q, a, xp)
    # vecdot (one dot product per row and node, never split across threads), not matmul: a
    # scene's numbers then depend neither on the other scenes of its batch nor on the BLAS
    # thread count (a threaded gemv splits its sums; Dask workers run BLAS single-threaded).
    return _integrate(xp.vecdot(tail_integration_matrix(g.shape[1]), g[:, None, :]), g, log_pi,
                      half_T, a, xp)


def _integrate(tail: Any, g: Any, log_pi: Any, half_T: Any, a: float, xp: Any = np
               ) -> tuple[Any, Any]:
    """:func:`rate_integral` from the integrand g at the nodes and ``tail``, the
    tail-integration matrix times g."""
    # ln Pi(T) <= -TRUNCATION < 0 by the choice of T and ln Pi falls there; the slope
    # d ln Pi/dt (T) = m / (T/2), m its value in x, is held to at least half the c = 0 one,
    # a (ln Pi(T)) / T, so that the asymptote g(T) / |slope| = g(T) (T/2) / |m| is always
    # defined (and 0 where Pi(T) underflows).
    m = xp.minimum(xp.vecdot(end_slope(g.shape[1]), log_pi)[:, None], (0.25 * a) * log_pi[:, -1:])
    cum = half_T * tail + g[:, -1:] * half_T / -m
    A = 1.0 / cum[:, 0]
    return A, A[:, None] * cum


def _barycentric_terms(n: int, x: np.ndarray
                       ) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    """w_k / (x - x_k) for x (b, m), exact node hits masked: (terms, node index, hit), index
    and hit None when no x is a node (e.g. r = 0 is one): found from the differences x - x_k
    themselves, which the terms need anyway (one comparison, no search)."""
    d = x[:, :, None] - cc_nodes(n)
    zero = d == 0.0
    if not zero.any():
        return barycentric_weights(n) / d, None, None
    d[zero] = 1.0  # the nodes are distinct: at most one zero per point
    return barycentric_weights(n) / d, zero.argmax(axis=2), zero.any(axis=2)


#: Rows per block of :func:`_interpolate`: b m n temporaries stay near 0.5 MB, in cache, instead
#: of one large fresh array per call (whose page faults alone cost as much as the arithmetic).
_BLOCK_ELEMENTS = 1 << 16


def _interpolate(V: np.ndarray, x: np.ndarray, shared: bool = False) -> np.ndarray:
    """The barycentric interpolant of node values V (b, n) at x (b, m) in [-1, 1], or, with
    ``shared``, at x (1, m) shared by every row: then by the cached interpolation matrix of
    those points (one per node count and point set; T is quantised and a sweep's output radii
    are fixed, so its batches reuse a few)."""
    b, n = V.shape
    if shared:
        return np.vecdot(_shared_weights(n, np.ascontiguousarray(x[0]).tobytes()), V[:, None, :])
    rows = max(1, _BLOCK_ELEMENTS // (x.shape[1] * n))
    if b > rows:
        return np.concatenate([_interpolate(V[i:i + rows], x[i:i + rows])
                               for i in range(0, b, rows)])
    c, k, hit = _barycentric_terms(n, x)
    p = np.vecdot(c, V[:, None, :]) / np.add.reduce(c, axis=2)  # vecdot: see rate_integral
    if hit is not None:
        p[hit] = V[np.nonzero(hit)[0], k[hit]]
    return p


@functools.lru_cache(maxsize=256)
def _shared_weights(n: int, points: bytes) -> np.ndarray:
    W = _interpolation_matrix(n, np.frombuffer(points))
    W.setflags(write=False)
    return W


def _interpolation_matrix(n: int, x: np.ndarray) -> np.ndarray:
    """W (m, n) with p(x_j) = sum_k W_jk V_k, the barycentric interpolant at x (m,) in [-1, 1]."""
    c, k, hit = _barycentric_terms(n, x[None, :])
    W = c[0] / np.sum(c[0], axis=1, keepdims=True)
    if hit is not None:
        rows = np.nonzero(hit[0])[0]
        W[rows] = 0.0
        W[rows, k[0, rows]] = 1.0
    return W


#: Below this V (wall speeds) the interpolant of V, accurate to ~1e-16 absolute, is not
#: accurate relative to V; there V is the tail integral (:func:`_tail_velocity`).
_TAIL_V = 1e-3
#: Gauss-Legendre points per panel of :func:`_tail_velocity`.
_PANEL_POINTS = 8
#: Beyond a scene's last tail point, :func:`_tail_velocity` sums panels this many at a time
#: under one rule of twice :data:`_PANEL_POINTS` points.
_GROUP = 4


@functools.cache
def _rules() -> tuple[np.ndarray, np.ndarray]:
    """(nodes, weights), each (3, 8): the 8-point Gauss-Legendre rule, then the first and
    the second half of the 16-point rule (a rule of twice the points in two rows of 8)."""
    x8, w8 = gauss_legendre(_PANEL_POINTS)
    x16, w16 = gauss_legendre(2 * _PANEL_POINTS)
    h = _PANEL_POINTS
    return (_frozen(np.stack([x8, x16[:h], x16[h:]])), _frozen(np.stack([w8, w16[:h], w16[h:]])))


def _velocity(model: Model, q: float, a: float, T: np.ndarray, A: np.ndarray, V: np.ndarray,
              n_kernel: int, r: np.ndarray) -> np.ndarray:
    """V at radii r (m,) of b solved scenes (node values V (b, n), domain ends T, constants A).

    Inside [0, T] the interpolant of V: scenes with the same T (T is quantised, see
    :func:`truncation_radius`) share their barycentric terms. Where that is below 1e-3, the
    tail integral to relative accuracy instead (:func:`_tail_velocity`). Beyond T (V < 1e-17)
    the asymptote V = A Integral_t^inf g ~ A g(t) t / (a |ln Pi(t)|), in logarithms (so that
    r = 1e200 gives 0, not inf * 0).
    """
    tr = r ** (1.0 / q) if q != 1.0 else r  # q >= 1: no overflow
    if len(T) == 1:
        values = which = T
    else:
        values, which = np.unique(T, return_inverse=True)
    x = np.minimum(2.0 * tr[None, :] / values[:, None] - 1.0, 1.0)
    if len(values) == 1:  # every scene has the same T (one scene, for one)
        out = _interpolate(V, x, shared=True)
    else:
        out = np.empty((len(T), len(r)))
        for j in range(len(values)):
            rows = np.nonzero(which == j)[0]
            out[rows] = _interpolate(V[rows], x[j:j + 1], shared=True)
    # Beyond T the interpolant gives V(T) (x clipped to 1), about e^-40 < 1e-3: where no V is
    # below 1e-3, neither the tail integral nor the asymptote is needed.
    low = out < _TAIL_V
    if not low.any():
        return out
    outside = tr[None, :] > T[:, None]
    tail = ~outside & low
    if tail.any():
        i, k = np.nonzero(tail)
        out[i, k] = _tail_velocity(model, q, a, n_kernel, T, A, V, i,
                                   x[which[i] if len(T) > 1 else 0, k])
    if outside.any():
        with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
            lp = model.log_pi(np.where(outside, r, 0.0), n_kernel)
            log_tail = lp + np.log(A[:, None] * q / a) + a * np.log(tr) - np.log(-lp)
        out = np.where(outside, np.exp(np.minimum(log_tail, 0.0)), out)
    return out


def _tail_velocity(model: Model, q: float, a: float, n_kernel: int, T: np.ndarray,
                   A: np.ndarray, V: np.ndarray, rows: np.ndarray, x: np.ndarray) -> np.ndarray:
    """V at the points x (P,) in [-1, 1] of the scenes ``rows`` (P,), relative to V itself.

        V(x) = A (Integral_x^{e_j} g + sum_{i >= j} Integral_{e_i}^{e_{i+1}} g + tail beyond T)

    over panels whose edges e_i are the nodes of the 65-node level (every node when n < 65;
    nested in every finer level), e_j the first edge >= x. Each panel is an 8-point
    Gauss-Legendre sum of positive terms g = q t^(a-1) Pi(t^q), evaluated from the model (ln Pi
    exact to round-off of |ln Pi| <= ~40, i.e. g relative to itself however small g is), so no
    panel is a difference of O(1) numbers, unlike V from the Clenshaw-Curtis weights or from
    the interpolant of V. Across a panel ln Pi changes by O(1) (it falls by 40 over the 64
    panels of [0, T]), where the rule is exact to ~1e-16; panels of a finer level's own nodes
    would cost 2-4x the evaluations for nothing (the regression of the 2-D hemisphere scene,
    whose kernel rule has 129 points at 257 nodes). The piece from x to e_j is the same rule on
    [x, e_j]: with the flat kernel from the model, with a kernel rule of n_s > 1 points (a
    model evaluation n_s times dearer) from ln Pi interpolated (degree 7) from the 8 model
    values of the panel holding x. Only the panels from each scene's first such panel to T are
    evaluated (the same set whatever the batch); the tail beyond T is
    V(T) = A g(T) T / (a |ln Pi(T)|) from the nodes.

    Beyond a scene's last point (from e_J, J its largest j) only the panels' sum enters V, so
    there they are taken :data:`_GROUP` at a time under one 16-point rule (half the
    evaluations). The 16-point rule integrates exp(c x) on [-1, 1] to 2e-15 relative
    (the round-off of its float64 nodes and weights) for every c <= 10, a change of ln Pi by 20
    across the group; measured with mpmath. The largest change over four consecutive panels
    found on 336 scenes (D 1.01-4, the three kernels, p0_ref 0.3-0.999, wall layers of 0.5-30
    grains, dilated and compacted): 11.4 (D = 1.2, uniform kernel, p0_ref = 0.3); on the 10^5
    points of cases/sweeps/prescribed_3d_1e5.toml one panel changes ln Pi by at most 1.8.
    """
    n = V.shape[1]
    edges = cc_nodes(n)[::max(1, (n - 1) // (_FIRST_NODES - 1))]
    m = len(edges) - 1  # panels
    j = np.maximum(edges.searchsorted(x), 1)  # x in the panel j - 1 = [e_{j-1}, e_j]
    interpolated = n_kernel > 1
    first = np.full(len(T), m)
    np.minimum.at(first, rows, j - 1 if interpolated else j)
    last = np.zeros(len(T), dtype=np.intp)  # J: fine panels [first, J), groups from J on
    np.maximum.at(last, rows, j)
    scenes = np.nonzero(first < m)[0]
    counts = last[scenes] - first[scenes]
    offsets = counts.cumsum() - counts
    p_rows = scenes.repeat(counts)
    p_cols = np.arange(counts.sum()) - (offsets - first[scenes]).repeat(counts)
    groups = (m - last[scenes] + (_GROUP - 1)) // _GROUP
    g_rows = scenes.repeat(groups)
    g_cols = _GROUP * (np.arange(groups.sum()) - (groups.cumsum() - groups).repeat(groups))
    g_cols += last[scenes].repeat(groups)
    g_lo, g_hi = edges[g_cols], edges[np.minimum(g_cols + _GROUP, m)]
    # One Gauss-Legendre evaluation for everything: the panels, each group as two rows (the
    # two halves of its 16-point rule, :func:`_rules`), and with the flat kernel the pieces
    # from each x; the panels come first (the interpolated pieces index them).
    g = len(g_rows)
    ends = [edges[p_cols], g_lo, g_lo], [edges[p_cols + 1], g_hi, g_hi]
    parts = [p_rows, g_rows, g_rows]
    if not interpolated:
        parts.append(rows)
        ends[0].append(x)
        ends[1].append(edges[j])
    rule = np.zeros(sum(map(len, parts)), dtype=np.intp)
    rule[len(p_rows):len(p_rows) + g], rule[len(p_rows) + g:len(p_rows) + 2 * g] = 1, 2
    log_pi, pieces = _gauss_blocks(model, q, a, n_kernel, T, np.concatenate(parts),
                                   np.concatenate(ends[0]), np.concatenate(ends[1]),
                                   keep_log_pi=interpolated, rule=rule)
    lo, hi = edges[j - 1], edges[j]
    if interpolated:
        own = np.zeros(len(T), dtype=np.intp)
        own[scenes] = offsets
        tail = _interpolated_piece(log_pi[own[rows] + (j - 1) - first[rows]], q, a, T[rows],
                                   lo, hi, x)
    else:
        tail = pieces[len(p_rows) + 2 * g:]
    panels = np.zeros((len(T), m + 1))
    panels[p_rows, p_cols] = pieces[:len(p_rows)]
    # At each group's first panel: the sums from every j <= J agree.
    panels[g_rows, g_cols] = pieces[len(p_rows):len(p_rows) + g] + pieces[len(p_rows) + g:
                                                                          len(p_rows) + 2 * g]
    # Sums from the far end inward (each scene's own panels only: its numbers do not depend on
    # its batch); column m holds the tail beyond T.
    panels[:, -1] = V[:, -1] / A
    suffix = panels[:, ::-1].cumsum(axis=1)[:, ::-1]
    return A[rows] * (tail + suffix[rows, j])


def _interpolated_piece(f: np.ndarray, q: float, a: float, T: np.ndarray, lo: np.ndarray,
                        hi: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Integral_x^hi g dt (P,) by the panels' Gauss-Legendre rule on [x, hi], with ln Pi at its
    points interpolated from ``f`` (P, 8), ln Pi at the rule's points on [lo, hi] (the panel
    holding x): the barycentric form of the degree-7 interpolant."""
    xg, wg = gauss_legendre(_PANEL_POINTS)
    half = 0.5 * (hi - x)
    points = (0.5 * (hi + x))[:, None] + half[:, None] * xg
    d = ((points - (0.5 * (hi + lo))[:, None]) / (0.5 * (hi - lo))[:, None])[:, :, None] - xg
    c = _lagrange_weights(_PANEL_POINTS) / np.where(d == 0.0, _NODE_HIT, d)
    half_T = 0.5 * T
    g = integrand(np.vecdot(c, f[:, None, :]) / c.sum(axis=2), half_T[:, None] * (1.0 + points),
                  q, a)
    return half_T * half * np.vecdot(g, wg)


@functools.lru_cache(maxsize=4)
def _lagrange_weights(m: int) -> np.ndarray:
    """Barycentric weights 1 / prod_{j != i} (x_i - x_j) of the m Gauss-Legendre points."""
    x = gauss_legendre(m)[0]
    diff = x[:, None] - x[None, :]
    np.fill_diagonal(diff, 1.0)
    return _frozen(1.0 / diff.prod(axis=1))


#: Panels per block of :func:`_gauss_blocks`: 8 points each, so a block's temporaries (16k
#: values, 128 kB) stay in the L2 cache. A batch of 1024 scenes has ~36,000 panels: in one
#: piece its (P, 8) temporaries (2.3 MB each) fell out of the cache and the panels cost 17.5 us
#: per scene instead of 10.3 (measured, 3-D exponential scene, 31 output radii).
_GAUSS_BLOCK = 2048


def _gauss_blocks(model: Model, q: float, a: float, n_kernel: int, T: np.ndarray,
                  rows: np.ndarray, lo: np.ndarray, hi: np.ndarray, keep_log_pi: bool = True,
                  rule: np.ndarray | None = None) -> tuple[np.ndarray | None, np.ndarray]:
    """:func:`_gauss` on the panels in blocks of :data:`_GAUSS_BLOCK` (the same numbers: every
    panel is computed on its own, elementwise and by its own dot product). ln Pi at the rule's
    points is gathered only when ``keep_log_pi`` (else None)."""
    if len(rows) <= _GAUSS_BLOCK:
        log_pi, pieces = _gauss(model, q, a, n_kernel, T, rows, lo, hi, rule)
        return (log_pi if keep_log_pi else None), pieces
    parts = [_gauss(model, q, a, n_kernel, T, rows[i:i + _GAUSS_BLOCK], lo[i:i + _GAUSS_BLOCK],
                    hi[i:i + _GAUSS_BLOCK], None if rule is None else rule[i:i + _GAUSS_BLOCK])
             for i in range(0, len(rows), _GAUSS_BLOCK)]
    log_pi = np.concatenate([p[0] for p in parts]) if keep_log_pi else None
    return log_pi, np.concatenate([p[1] for p in parts])


def _gauss(model: Model, q: float, a: float, n_kernel: int, T: np.ndarray, rows: np.ndarray,
           lo: np.ndarray, hi: np.ndarray, rule: np.ndarray | None = None
           ) -> tuple[np.ndarray, np.ndarray]:
    """(ln Pi at the rule's points (P, 8), Integral g dt (P,)), t = T (1 + x) / 2, from x = lo
    to hi (P,) for the scenes ``rows`` of the stack ``model``, by Gauss-Legendre on the model's
    own g (see :func:`_tail_velocity`): the 8-point rule, or per row the rule ``rule`` (P,)
    of :func:`_rules` (0: 8 points; 1 and 2: the two halves of the 16-point rule, whose two
    rows sum to it). Row 0 of :func:`_rules` is the 8-point rule itself: the same numbers."""
    if rule is None:
        xg, wg = gauss_legendre(_PANEL_POINTS)
    else:
        nodes, weights = _rules()
        xg, wg = nodes.take(rule, axis=0), weights.take(rule, axis=0)
    half = 0.5 * (hi - lo)
    half_T = 0.5 * T[rows]
    t = half_T[:, None] * (1.0 + ((0.5 * (hi + lo))[:, None] + half[:, None] * xg))
    sub = take(model, rows) if len(T) > 1 else model
    log_pi = _log_pi(sub, t, q, a, n_kernel)
    return log_pi, half_T * half * np.vecdot(integrand(log_pi, t, q, a), wg)


def _radii(T: np.ndarray, A: np.ndarray, V: np.ndarray, g: np.ndarray) -> np.ndarray:
    """(b, 2): the radii where V = 1/2 and V = 1/e, the roots of the interpolant of V in t
    (node values V and integrand g (b, n) on [0, T], constants A), in t (r = t^q).

    Each root is bracketed by the node values and started by linear interpolation on the
    bracket; Newton steps, clamped to the bracket, take the slope from the interpolant of
    -dV/dx = A (T/2) g (no new model evaluations). In the barycentric form both interpolants
    share the denominator sum_k w_k / (x - x_k), which cancels from the Newton step
    (p(V) - level) / p(-dV/dx): one sum of each per step. Iterates are in x, kept one ulp
    inside the bracket, so that x - x_k is never 0 (a root on a node is then found within an
    ulp of it). Three steps are taken by every root (from the linear start they leave ~1e-16
    of the bracket); only a root whose third step still moved it by more than 1e-9 goes on,
    alone, so a scene's radii do not depend on the other scenes of its batch. The brackets'
    ends and widths are built once per n (:func:`_brackets`).
    """
    b, n = V.shape
    nodes, lo_n, hi_n, width_n = _brackets(n)
    # (b, 2, 1) iterates against (b, 2, n) values of V - level and (b, 1, n) of -dV/dx: the
    # Newton step is the ratio of two row-by-row dot products with the same terms. The
    # brackets k (b, 2, 1) and their ends come in that shape, from V - level itself.
    shifted = V[:, None, :] - _LEVEL_COLUMN
    k = np.maximum((shifted <= 0.0).argmax(axis=2, keepdims=True), 1) - 1
    start, flat = k + _row_starts(b, n), shifted.reshape(-1)  # the brackets' low ends, flat
    f_lo, f_hi, lo, hi = flat[start], flat[start + 1], lo_n[k], hi_n[k]
    x = np.minimum(np.maximum(lo + f_lo * width_n[k] / (f_lo - f_hi), lo), hi)
    slope = (g * (0.5 * A * T)[:, None])[:, None, :]
    weights = barycentric_weights(n)
    running = None
    for it in range(12):
        c = weights / (x - nodes)
        new = np.minimum(np.maximum(x + (np.vecdot(c, shifted) / np.vecdot(c, slope))[:, :, None],
                                    lo), hi)
        if it < 2:
            x = new
            continue
        # Quadratic convergence: after a step of 1e-9 the error is ~ 1e-18 / width, far below
        # round-off (|x| <= 1: a step of 1e-9 is at most 1e-9 (1 + |x|), the former test).
        moved = np.abs(new - x) > 1e-9
        if running is None:
            x, running = new, moved
        else:
            x = np.where(running, new, x)
            running &= moved
        if not running.any():
            break
    return 0.5 * T[:, None] * (1.0 + x[:, :, 0])


@functools.lru_cache(maxsize=64)
def _brackets(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(nodes, the brackets' ends one ulp inside [x_k, x_k+1], their widths) of :func:`_radii`
    (n - 1 brackets): built once per n instead of per solve."""
    nodes = cc_nodes(n)
    lo, hi = np.nextafter(nodes[:-1], nodes[1:]), np.nextafter(nodes[1:], nodes[:-1])
    return nodes, _frozen(lo), _frozen(hi), _frozen(hi - lo)


@functools.lru_cache(maxsize=64)
def _row_starts(b: int, n: int) -> np.ndarray:
    """(b, 2, 1): the flat index of each row's first element in a C-ordered (b, 2, n) array."""
    return _frozen(n * np.arange(2 * b).reshape(b, 2, 1))


def _rate(A: float, D: float, log_pi: np.ndarray, r: np.ndarray) -> np.ndarray:
    """P(r) = A r^(D-2) Pi(r) (1/tau0 per grain diameter) from ln Pi at r, in logarithms: P(0)
    is infinite for D < 2, and far out r^(D-2) * 0 is 0, not NaN (under the caller's errstate)."""
    if D != 2.0:
        log_r = np.log(r)
        log_pi = log_pi + (log_r if D == 3.0 else (D - 2.0) * log_r)
    return A * np.exp(log_pi)


#: Scenes per block of :func:`_radii_blocks`: its (b, 2, 2, n) node values and (b, 2, n)
#: Newton terms stay in the L2 cache (measured on 1024 scenes at 65 nodes: 1.67 us per scene in
#: one block, 1.18 in blocks of 256).
_RADII_BLOCK = 256


def _radii_blocks(T: np.ndarray, A: np.ndarray, V: np.ndarray, g: np.ndarray) -> np.ndarray:
    """:func:`_radii` of a stack in blocks of :data:`_RADII_BLOCK` scenes: the same numbers,
    since each root's Newton iteration is its own (a root that stops keeps its value while others
    go on)."""
    if len(T) <= _RADII_BLOCK:
        return _radii(T, A, V, g)
    return np.concatenate([_radii(T[i:i + _RADII_BLOCK], A[i:i + _RADII_BLOCK],
                                  V[i:i + _RADII_BLOCK], g[i:i + _RADII_BLOCK])
                           for i in range(0, len(T), _RADII_BLOCK)])


def truncation_radius(model: Model, q: float, a: float, n_kernel: int,
                      phi_ranges: np.ndarray | None = None) -> Any:
    """The end T of the t-domain of each scene: ln Pi(t^q) <= -TRUNCATION for every t >= T.

    ``phi_ranges`` (B, 2) holds each scene's smallest and largest packing fraction (an array
    of B radii is returned); None means the one scene ``model`` (a float is returned). The least
    negative ln p0 the density can reach, m_max, bounds ln Pi(t^q) <= t^a m_max, so
    T_b = (TRUNCATION / -m_max)^(1/a) is safe. Where ln p0(phi(r)) is known to rise with r
    (or to be constant, :func:`~shearband.numerics._radial.log_p0_falls`), m_max is the far
    value and T = T_b. Where it is known to fall (a dilated wall layer), T_b is much longer than
    the band; then, in closed form, T = t0 ((TRUNCATION + 4) / -ln Pi(t0))^(1/a), t0 where the
    far ln p0 gives -TRUNCATION: ln Pi <= -(TRUNCATION + 4) beyond it. Otherwise (tables) ln Pi
    is scanned on 64 points of [0, T_b] and T set one scan step past the last point with
    ln Pi > -(TRUNCATION + 4). T is then rounded up to a power of 2^(1/8).
    """
    if phi_ranges is None:
        return float(truncation_radius(model, q, a, n_kernel,
                                       np.array([model.density.phi_range()]))[0])
    return _scan(model, q, a, n_kernel, phi_ranges)[0]


@dataclass(frozen=True)
class Discretization:
    """The nodes a converged quadrature solve ended on: r = t^q, t in [0, T], n nodes, and
    a kernel rule of ``n_kernel`` points."""

    q: float
    a: float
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
    log_pi = _log_pi(model, t, disc.q, disc.a, disc.n_kernel, xp)
    _, V = rate_integral(log_pi, t, (0.5 * disc.T) * xp.ones((1, 1)), disc.q, disc.a, xp)
    return W @ V[0]
