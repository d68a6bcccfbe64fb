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
_FIRST_NODES = 17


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
    analytic at the wall; t runs over [0, T], where T is chosen so that ln Pi(T) <= -40 using the
    least negative ln p0 the density can reach (a bound, so no user truncation radius). The
    integrand is interpolated at n Chebyshev extreme points and integrated cumulatively
    (Clenshaw-Curtis) for V at every node; the tail beyond T is added from the asymptote
    Integral_T^inf ~ g(T) T / (a |ln Pi(T)|). The kernel average uses a Gauss(-Jacobi) rule of
    (n + 1)/2 points. n doubles (17, 33, 65, ...) until the change of A (relative) and of V at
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
        levels, n = [], _FIRST_NODES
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
        T = (TRUNCATION / -_max_log_p0(model)) ** (1.0 / a)
        tol = self.atol + self.rtol

        previous = None
        evaluations, level_count = 0, 0
        status, err = Status.max_refinements, np.inf
        for n in self._levels():
            n_s = self._kernel_size(model, n)
            t = 0.5 * T * (1.0 + cc_nodes(n))
            g = q * t ** (a - 1) * np.exp(model.log_pi(t**q, n_s))
            evaluations += n * n_s
            level_count += 1
            g_T = g[-1]
            tail = g_T * T / (a * TRUNCATION) if g_T > 0.0 else 0.0
            cum = 0.5 * T * (tail_integration_matrix(n) @ g) + tail
            A = 1.0 / cum[0]
            V = A * cum
            if not (np.isfinite(A) and np.all(np.isfinite(V))):
                status, err = Status.nonfinite, np.inf
                break
            if previous is not None:
                A_old, V_old = previous
                err = max(abs(A - A_old) / abs(A), float(np.max(np.abs(V[::2] - V_old))), V[-1])
                if err <= tol:
                    status = Status.success
                    break
            previous = (A, V)

        if status is Status.success:
            message = status.value
        elif status is Status.max_refinements:
            message = (
                f"error estimate {err:.3g} > atol + rtol = {tol:.3g} at {n} nodes. {status.value}"
            )
        else:
            message = status.value

        bary_w = barycentric_weights(n)
        dm1 = model.dimension - 1.0

        def velocity(r: np.ndarray) -> np.ndarray:
            from scipy.interpolate import BarycentricInterpolator

            r = np.asarray(r, dtype=float)
            tr = r ** (1.0 / q)
            inside = tr <= T
            out = np.empty_like(tr)
            out[inside] = BarycentricInterpolator(t, V, wi=bary_w)(tr[inside])
            if not np.all(inside):
                # Beyond T (V < 1e-17): the asymptote A g(t) t / (a |ln Pi(t)|).
                ro = r[~inside]
                lp = model.log_pi(ro, n_s)
                out[~inside] = A * q * tr[~inside] ** a * np.exp(lp) / (a * -lp)
            return out

        def rate(r: np.ndarray) -> np.ndarray:
            with np.errstate(divide="ignore"):  # P(0) is infinite for D < 2
                return A * r ** (dm1 - 1.0) * np.exp(model.log_pi(r, n_s))

        scale = T**q / TRUNCATION ** (1.0 / dm1)  # (-1/ln p0)^(1/(D-1)) at the bound
        return finish(
            method=self.name,
            grid=grid,
            velocity=velocity,
            rate=rate,
            phi=model.density.phi,
            log_p0=model.p0.log_p0,
            A=A,
            r_scale=scale,
            status=status,
            message=message,
            error_estimate=err,
            stats=Stats(evaluations=evaluations, nodes=n, iterations=level_count),
            started=start,
        )


def _max_log_p0(model: Model) -> float:
    """The least negative ln p0 over the density's range of phi (a bound used for T)."""
    lo, hi = model.density.phi_range()
    phi = np.linspace(lo, hi, 65)
    return float(np.max(model.p0.log_p0(phi)))
