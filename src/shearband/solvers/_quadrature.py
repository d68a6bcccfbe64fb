"""Spectral quadrature for prescribed density profiles."""

from __future__ import annotations

import time
from dataclasses import dataclass
from fractions import Fraction
from typing import ClassVar

import numpy as np

from .._result import Solution, Stats, Status
from ..model import Model
from ._base import AbstractSolver
from ._chebyshev import barycentric_weights, cc_nodes, tail_integration_matrix
from ._common import OutputGrid, finish

__all__ = ["Quadrature"]

#: The domain ends where ln Pi <= -TRUNCATION: V there is about exp(-40) ~ 4e-18 wall speeds.
TRUNCATION = 40.0
_FIRST_NODES = 33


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
    the shared nodes falls below ``atol + rtol``; that change, a bound on the coarser level's
    error, is the reported error estimate. Convergence is geometric in n for analytic profiles.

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

    def _levels(self) -> list[int]:
        if self.nodes is not None:
            return [(self.nodes + 1) // 2, self.nodes]
        levels, n = [], min(_FIRST_NODES, self.max_nodes)
        while n <= self.max_nodes:
            levels.append(n)
            n = 2 * n - 1
        return levels

    def _kernel_size(self, model: Model, n: int) -> int:
        if model.kernel == "flat":
            return 1
        return self.kernel_nodes if self.kernel_nodes is not None else max(8, (n + 1) // 2)

    def solve(self, model: Model, grid: OutputGrid) -> Solution:
        start = time.perf_counter()
        reason = self.unsupported(model)
        if reason is not None:
            raise ValueError(f"quadrature: {reason}")
        q, a = radial_power(model.dimension)
        T = truncation_radius(model, q, a, self._kernel_size(model, 33))
        tol = self.atol + self.rtol

        previous = None
        evaluations, level_count = 0, 0
        status, err = Status.max_refinements, np.inf
        log_pi = np.empty(0)
        for n in self._levels():
            n_s = self._kernel_size(model, n)
            t = 0.5 * T * (1.0 + cc_nodes(n))
            if previous is not None and previous[2] == n_s:
                # Nested nodes, same kernel rule: only the new (odd) nodes need the model.
                log_pi = np.empty(n)
                log_pi[::2] = previous[3]
                log_pi[1::2] = model.log_pi(t[1::2] ** q, n_s)
                evaluations += (n // 2) * n_s
            else:
                log_pi = model.log_pi(t**q, n_s)
                evaluations += n * n_s
            level_count += 1
            g = q * t ** (a - 1) * np.exp(log_pi)
            cum = 0.5 * T * (tail_integration_matrix(n) @ g) + _tail(g[-1], log_pi[-1], T, a)
            A = 1.0 / cum[0]
            V = A * cum
            if not (np.isfinite(A) and np.all(np.isfinite(V))):
                status, err = Status.nonfinite, np.inf
                break
            if previous is not None:
                A_old, V_old = previous[:2]
                err = max(abs(A - A_old) / abs(A), float(np.max(np.abs(V[::2] - V_old))), V[-1])
                if err <= tol:
                    status = Status.success
                    break
            previous = (A, V, n_s, log_pi)

        if status is Status.max_refinements:
            message = (
                f"error estimate {err:.3g} > atol + rtol = {tol:.3g} at {n} nodes. {status.value}"
            )
        else:
            message = status.value
        profile = _Profile(model, q, a, T, t, V, A, n_s)
        radii = profile.radii((0.5, np.exp(-1.0))) if np.isfinite(A) else (np.nan, np.nan)
        return finish(
            method=self.name,
            grid=grid,
            velocity=profile.velocity,
            rate=profile.rate,
            phi=model.density.phi,
            log_p0=model.p0.log_p0,
            A=A,
            r_scale=T**q / TRUNCATION ** (1.0 / (model.dimension - 1.0)),
            status=status,
            message=message,
            error_estimate=err,
            stats=Stats(evaluations=evaluations, nodes=n, iterations=level_count),
            started=start,
            r_half=radii[0],
            r_1e=radii[1],
        )


def _tail(g_T: float, log_pi_T: float, T: float, a: int) -> float:
    """Integral_T^inf of g(t) = q t^(a-1) Pi(t^q) from its asymptote g(T) T / (a |ln Pi(T)|)."""
    return g_T * T / (a * -log_pi_T) if g_T > 0.0 else 0.0


class _Profile:
    """The dense solution: V(t) by barycentric interpolation of the node values (t = r^(1/q)),
    the asymptote beyond T, P(r) = A r^(D-2) Pi(r) from the model itself.
    """

    def __init__(self, model: Model, q: float, a: int, T: float, t: np.ndarray, V: np.ndarray,
                 A: float, n_kernel: int):
        from scipy.interpolate import BarycentricInterpolator

        self.model, self.q, self.a, self.T, self.A, self.n_kernel = model, q, a, T, A, n_kernel
        self.t, self.V = t, V
        self._interp = BarycentricInterpolator(t, V, wi=barycentric_weights(len(t)))

    def velocity(self, r: np.ndarray) -> np.ndarray:
        r = np.asarray(r, dtype=float)
        tr = r ** (1.0 / self.q)
        inside = tr <= self.T
        if np.all(inside):
            return self._interp(tr)
        out = np.empty_like(tr)
        out[inside] = self._interp(tr[inside])
        # Beyond T (V < 1e-17): V = A Integral_t^inf g ~ A g(t) t / (a |ln Pi(t)|).
        lp = self.model.log_pi(r[~inside], self.n_kernel)
        out[~inside] = self.A * self.q * tr[~inside] ** self.a * np.exp(lp) / (self.a * -lp)
        return out

    def rate(self, r: np.ndarray) -> np.ndarray:
        r = np.asarray(r, dtype=float)
        with np.errstate(divide="ignore"):  # P(0) is infinite for D < 2
            return self.A * r ** (self.model.dimension - 2.0) * np.exp(
                self.model.log_pi(r, self.n_kernel)
            )

    def radii(self, levels: tuple[float, ...]) -> tuple[float, ...]:
        """Radii where V = level: bracketed by the node values, started by linear
        interpolation on the bracket, then Newton on V(t) - level with dV/dt = -A g(t).
        """
        levels_a = np.asarray(levels)
        k = np.clip(np.searchsorted(-self.V, -levels_a), 1, len(self.t) - 1)
        lo, hi, v_lo, v_hi = self.t[k - 1], self.t[k], self.V[k - 1], self.V[k]
        tr = lo + (v_lo - levels_a) * (hi - lo) / (v_lo - v_hi)
        for _ in range(8):
            step = (self._interp(tr) - levels_a) / (self.A * self._g(tr))
            tr = np.clip(tr + step, lo, hi)
            if np.all(np.abs(step) <= 4e-16 * tr):
                break
        return tuple(float(x) for x in tr**self.q)

    def _g(self, t: np.ndarray) -> np.ndarray:
        """The integrand g(t) = q t^(a-1) Pi(t^q) = -dV/dt / A."""
        return self.q * t ** (self.a - 1) * np.exp(self.model.log_pi(t**self.q, self.n_kernel))


def max_log_p0(model: Model) -> float:
    """The least negative ln p0 over the density's range of phi: ln Pi(r) <= N_g(r) times this."""
    lo, hi = model.density.phi_range()
    phi = np.linspace(lo, hi, 65)
    return float(np.max(model.p0.log_p0(phi)))


def truncation_radius(model: Model, q: float, a: int, n_kernel: int, scan: int = 64) -> float:
    """The end T of the t-domain: ln Pi(t^q) <= -TRUNCATION for every t >= T.

    The least negative ln p0 the density can reach, m_max, bounds ln Pi(t^q) <= t^a m_max, so
    T_b = (TRUNCATION / -m_max)^(1/a) is safe. Where the loosest packing sits near the wall only,
    T_b is much longer than the band; ln Pi is then scanned on ``scan`` points of [0, T_b] and T
    set one scan step past the last point with ln Pi > -(TRUNCATION + 4) (4 is a margin for the
    scan's coarse kernel rule).
    """
    T_b = (TRUNCATION / -max_log_p0(model)) ** (1.0 / a)
    t = T_b * np.arange(1, scan + 1) / scan
    above = np.nonzero(model.log_pi(t**q, n_kernel) > -(TRUNCATION + 4.0))[0]
    return float(t[min(above[-1] + 1, scan - 1)]) if above.size else float(t[0])
