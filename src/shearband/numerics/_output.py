"""Pieces every solver shares: the output grid, band widths and the assembly of a Solution."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .._interrupt import check as check_interrupt
from .._result import Solution, Stats, Status

__all__ = ["OutputGrid", "assemble", "band_radius", "finish"]

#: With no r_max given, the output grid ends where V falls to this value (wall speeds).
AUTO_V_END = 1e-8


@dataclass(frozen=True)
class OutputGrid:
    """Where a solution is reported: explicit points, or ``n_points`` from 0 to ``r_max``.

    ``r_max=None`` means: up to where V falls to 1e-8 (decided from the solution).
    """

    r: tuple[float, ...] | None = None
    r_max: float | None = None
    n_points: int = 201

    def points(self, velocity: Callable[[np.ndarray], np.ndarray], r_scale: float) -> np.ndarray:
        """The output radii in grain diameters, given the dense profile and its width scale."""
        if self.r is not None:
            return np.asarray(self.r, dtype=float)
        r_max = self.r_max
        if r_max is None:
            r_max = band_radius(velocity, AUTO_V_END, r_scale)
            if not np.isfinite(r_max):
                r_max = 10.0 * r_scale
        return np.linspace(0.0, r_max, self.n_points)


def band_radius(
    velocity: Callable[[np.ndarray], np.ndarray], level: float, r_scale: float
) -> float:
    """The radius r > 0 where the decreasing profile V(r) equals ``level`` (grain diameters).

    Brackets the root by doubling from ``r_scale`` and refines it with Brent's method. Returns NaN
    when V never falls to ``level`` within 2^40 r_scale or the profile is not finite.
    """
    from scipy.optimize import brentq

    def f(r: float) -> float:
        return float(velocity(np.asarray(r))) - level

    hi = max(r_scale, 1e-300)
    for _ in range(40):
        fhi = f(hi)
        if not np.isfinite(fhi):
            return float("nan")
        if fhi <= 0.0:
            break
        hi *= 2.0
    else:
        return float("nan")
    if f(0.0) <= 0.0:
        return 0.0
    try:
        return float(brentq(f, 0.0, hi, xtol=1e-14 * hi, rtol=1e-15, maxiter=200))
    except ValueError:  # Brent met a non-finite V inside the bracket
        return float("nan")


def finish(
    *,
    method: str,
    grid: OutputGrid,
    velocity: Callable[[np.ndarray], np.ndarray],
    rate: Callable[[np.ndarray], np.ndarray],
    phi: Callable[[np.ndarray], np.ndarray],
    log_p0: Callable[[np.ndarray], np.ndarray],
    A: float,
    r_scale: float,
    status: Status,
    message: str,
    error_estimate: float,
    stats: Stats,
    started: float,
    r_half: float | None = None,
    r_1e: float | None = None,
) -> Solution:
    """Evaluate a dense solution on the output grid and wrap it in a :class:`Solution`.

    ``rate`` is P(r), ``phi`` the packing fraction and ``log_p0`` ln p0 at the output points;
    ``r_scale`` is the band's width scale used to bracket the band radii; ``started`` the
    ``time.perf_counter()`` reading when the solve began (the wall time runs to the end of this).
    """
    check_interrupt()
    if r_half is None:
        r_half = band_radius(velocity, 0.5, r_scale)
    if r_1e is None:
        r_1e = band_radius(velocity, float(np.exp(-1.0)), r_scale)
    r = grid.points(velocity, r_scale)
    # Far radii (r = 1e200) overflow intermediate powers such as r^2 to inf, whose limits
    # (phi = phi_inf, V = P = 0) are the right values.
    with np.errstate(over="ignore"):
        phi_r = phi(r)
        V = velocity(r)
        P = rate(r)
    return assemble(method=method, r=r, V=V, P=P, phi=phi_r, p0=np.exp(log_p0(phi_r)), A=A,
                    r_half=r_half, r_1e=r_1e, status=status, message=message,
                    error_estimate=error_estimate, stats=stats, started=started,
                    velocity=velocity, rate=rate)


def assemble(
    *,
    method: str,
    r: np.ndarray,
    V: np.ndarray,
    P: np.ndarray,
    phi: np.ndarray,
    p0: np.ndarray,
    A: float,
    r_half: float,
    r_1e: float,
    status: Status,
    message: str,
    error_estimate: float,
    stats: Stats,
    started: float,
    velocity: Callable[[np.ndarray], np.ndarray],
    rate: Callable[[np.ndarray], np.ndarray],
    owned: bool = False,
) -> Solution:
    """The :class:`Solution` of profiles already evaluated at the output points ``r`` (the part
    of :func:`finish` after the evaluations, for a solver that evaluates them together): a
    success with a non-finite V, A or r_half becomes ``nonfinite``; the wall time runs from
    ``started`` to now. ``owned``: r, V, P, phi and p0 are this solve's own fresh arrays,
    which the Solution then keeps (made read-only) instead of copying."""
    if status is Status.success and not (np.isfinite(V).all() and math.isfinite(A)
                                         and math.isfinite(r_half)):
        status, message = Status.nonfinite, Status.nonfinite.value
    if owned:
        for fresh in (r, V, P, phi, p0):
            if fresh.base is None:
                fresh.setflags(write=False)
    # Built directly: dataclasses.replace costs more than the rest of a fast solve's assembly.
    stats = Stats(evaluations=stats.evaluations, nodes=stats.nodes, iterations=stats.iterations,
                  residual=stats.residual, wall_time_s=time.perf_counter() - started)
    return Solution(
        r=r,
        V=V,
        P=P,
        phi=phi,
        p0=p0,
        A=float(A),
        r_half=r_half,
        r_1e=r_1e,
        method=method,
        status=status,
        message=message,
        error_estimate=float(error_estimate),
        stats=stats,
        _velocity=velocity,
        _rate=rate,
    )
