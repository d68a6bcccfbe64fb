"""Fixed-point (Picard) iteration on the density profile: the simple coupled baseline."""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from .._result import Solution, Status
from ..model import CoupledDensity, Model
from ..numerics._coupled import (
    CoupledGrid,
    coupled_grid,
    coupled_power,
    coupled_unsupported,
    finish_coupled,
    first_guess,
    inert_smoothing_removed,
    kernel_size,
    level_map,
    map_note,
    node_rates,
    resample,
    truncation,
)
from ..numerics._levels import Level, check_nodes, run_levels
from ..numerics._map import NodeMap
from ..numerics._newton import smoothed_deviation
from ..numerics._output import OutputGrid
from ..numerics._smoothed_green import green_operator, green_route
from ._base import AbstractSolver

__all__ = ["Picard"]

#: The increment must have grown this much above its smallest value to call the iteration diverged,
GROWTH = 10.0
#: ... and be above this round-off level (the smoothed solve's own noise is ~1e-12 to 1e-10).
NOISE = 1e-8
#: Sweeps without a new smallest increment (below NOISE) that mark the round-off floor.
STALL = 5


@dataclass(frozen=True, kw_only=True)
class Picard(AbstractSolver):
    """Fixed-point iteration phi -> G(phi) for the steady coupled density.

    Solves the equations of ``spectral`` (MODEL.md, ``coupled``) on the same Chebyshev nodes in
    r = t^q on [0, T] (``_coupled``: rate operator P[phi] by the quadrature machinery, kernel
    averages as the (n, n) matrix Q on ln p0(phi), A = 1 / Integral K). One sweep:

        P = P[phi_k] at the nodes,
        G(phi_k) = phi_ss(P)                                       (smoothing = 0)
        G(phi_k) solves smoothing^2 phi'' - phi = -phi_ss(P),
                 phi'(0) = 0, smoothing phi'(T) + phi(T) = phi_inf (smoothing > 0: one LU solve
                 of the integrated form, unknowns phi'' and phi(0), ``_newton.integral_newton``;
                 at D < 2 phi_inf + G (phi_ss(P) - phi_inf), G its Green's function, _smoothed_green)
        phi_{k+1} = phi_k + damping (G(phi_k) - phi_k)             (or Anderson mixing)

    Converges linearly, at the rate of the map's contraction (the coupling strength: delta_phi,
    rate_scale, and d ln p0 / d phi); it diverges where the contraction exceeds 1 and no damping
    is given. Detected: the increment max|G(phi) - phi| growing ``GROWTH`` times above its smallest
    value (and above the round-off level ``NOISE``), or non-finite values (phi beyond phi_max),
    returns ``Status.diverged``; increments below ``NOISE`` that set no new minimum for ``STALL``
    sweeps are the round-off floor (converged; the floor enters the error estimate); no
    convergence in ``max_iterations`` returns ``Status.max_iterations``. Each level iterates
    until the estimated iteration error d rho / (1 - rho) (d the increment, rho the ratio of
    successive increments) is below 1e-3 (atol + rtol). Discretisation error and node counts as
    in ``spectral`` (coefficient tail of V and phi; n grows until it is at most atol + rtol);
    order: spectral in n, linear in the iteration count.

    Options: ``damping`` in (0, 1] (1: plain iteration), ``anderson`` (depth of Anderson mixing,
    0: off), ``max_iterations`` per level, ``nodes``, ``max_nodes`` as in ``spectral``.
    """

    name: ClassVar[str] = "picard"
    order: ClassVar[str] = "spectral"

    damping: float = 1.0
    anderson: int = 0
    max_iterations: int = 2000
    nodes: int | None = None
    max_nodes: int = 257

    def __post_init__(self) -> None:
        check_nodes(self.name, self.nodes, self.max_nodes)
        if not 0.0 < self.damping <= 1.0:
            raise ValueError(f"picard: damping = {self.damping!r}: expected a number in (0, 1]")
        if self.anderson < 0 or self.max_iterations < 1:
            raise ValueError("picard: anderson >= 0 and max_iterations >= 1 expected")

    @classmethod
    def unsupported(cls, model: Model) -> str | None:
        return coupled_unsupported(model)

    def solve(self, model: Model, grid: OutputGrid) -> Solution:
        start = time.perf_counter()
        self.check(model)
        model, inert = inert_smoothing_removed(model)
        T = truncation(model)
        tol = self.atol + self.rtol
        run = run_levels(lambda n, prev, node_map: self._level(model, T, n, prev, tol, node_map),
                         tol, self.nodes, self.max_nodes,
                         remap=lambda level: level_map(model, T, level))
        mixing = f"Anderson({self.anderson})" if self.anderson else f"damping {self.damping:g}"
        return finish_coupled(self.name, model, grid, T, run,
                              f"Picard, {mixing}{map_note(run.level)}{inert}", start)

    def _level(self, model: Model, T: float, n: int, previous: Level | None,
               tol: float, node_map: NodeMap) -> Level:
        density = model.density
        assert isinstance(density, CoupledDensity)
        m = kernel_size(model.kernel, n)
        grid = coupled_grid(n, m, model.dimension, model.kernel, coupled_power(model)[0], node_map)
        sweep = _sweep(model, grid, T)
        phi = (first_guess(model, grid, T) if previous is None
               else resample(previous.phi, n, previous.node_map, node_map))
        history: list[tuple[np.ndarray, np.ndarray]] = []
        smallest, last, err, since_min = np.inf, np.inf, np.inf, 0
        for k in range(1, self.max_iterations + 1):
            with np.errstate(all="ignore"):  # a diverging iterate may leave the law's domain
                g = sweep(phi)
            f = g - phi
            d = float(np.max(np.abs(f)))
            if not np.isfinite(d) or (k > 3 and d > GROWTH * smallest and d > NOISE):
                why = ("a non-finite value appeared (phi left the p0 law's domain)"
                       if not np.isfinite(d) else
                       f"the increment grew from {smallest:.3g} to {d:.3g}")
                return self._failed(n, phi, k, n * m * k, d, Status.diverged,
                                    f"Picard diverged at iteration {k} on {n} nodes: {why}",
                                    node_map)
            if d < smallest:
                smallest, since_min = d, 0
            else:
                since_min += 1
            rho = d / last if np.isfinite(last) and last > 0.0 else 1.0
            last = d
            err = d * rho / (1.0 - rho) if rho < 1.0 else np.inf
            if d == 0.0 or err <= 1e-3 * tol:
                break
            if d < NOISE and since_min >= STALL:
                # No new smallest increment for STALL sweeps below NOISE: the round-off floor.
                # Converged to it; the error estimate carries it (floor = d).
                err = d
                break
            phi = self._mix(phi, g, f, history)
        else:
            return self._failed(n, phi, self.max_iterations, n * m * self.max_iterations, d,
                                Status.max_iterations,
                                f"Picard did not converge in {self.max_iterations} iterations on "
                                f"{n} nodes (last increment {d:.3g})", node_map)
        phi = g
        rates = node_rates(phi, grid, model.p0, density, T)
        return Level(n, phi, float(rates.A), np.asarray(rates.V), True, k, n * m * k, d,
                     floor=max(err, d) if np.isfinite(err) else d, P=np.asarray(rates.P),
                     node_map=node_map, target=np.asarray(rates.phi_target))

    def _mix(self, phi: np.ndarray, g: np.ndarray, f: np.ndarray,
             history: list[tuple[np.ndarray, np.ndarray]]) -> np.ndarray:
        """The next iterate: damped, or Anderson-mixed over the last ``anderson`` iterates."""
        beta = self.damping
        if not self.anderson:
            return phi + beta * f
        history.append((phi.copy(), f.copy()))
        del history[: -(self.anderson + 1)]
        if len(history) < 2:
            return phi + beta * f
        X = np.stack([h[0] for h in history], axis=1)
        F = np.stack([h[1] for h in history], axis=1)
        dX, dF = np.diff(X, axis=1), np.diff(F, axis=1)
        gamma = np.linalg.lstsq(dF, f, rcond=None)[0]
        return phi + beta * f - (dX + beta * dF) @ gamma

    @staticmethod
    def _failed(n: int, phi: np.ndarray, k: int, evaluations: int, d: float, status: Status,
                note: str, node_map: NodeMap) -> Level:
        nan = np.full(n, np.nan)
        return Level(n, phi, np.nan, nan, False, k, evaluations, d, note=note, status=status,
                     node_map=node_map)


def _sweep(model: Model, grid: CoupledGrid, T: float):
    """The map phi -> G(phi) at the nodes (see :class:`Picard`)."""
    density = model.density
    assert isinstance(density, CoupledDensity)
    if density.smoothing == 0.0:
        return lambda phi: np.asarray(
            node_rates(phi, grid, model.p0, density, T, profile=False).phi_target)
    if green_route(model):  # D < 2: u = G (phi_ss(P) - phi_inf), the Green's function
        G = green_operator(grid, density.smoothing, T)
        return lambda phi: density.phi_inf + G @ (np.asarray(
            node_rates(phi, grid, model.p0, density, T, profile=False).phi_target) - density.phi_inf)

    def sweep(phi: np.ndarray) -> np.ndarray:
        # In the integrated form and for phi - phi_inf (``_newton.smoothed_deviation``): the
        # differentiation rows of the smoothing operator round like O(n^4 / eps^2) x |phi -
        # phi_inf| on a wall map of width eps (D = 3, p0 0.3, delta_phi 0.01, rate_scale 1e-3,
        # smoothing 2, 257 nodes: phi off by 1.9e-11 that way, to 1e-15 integrated).
        target = np.asarray(node_rates(phi, grid, model.p0, density, T, profile=False).phi_target)
        return density.phi_inf + smoothed_deviation(grid, T, density.smoothing, target - density.phi_inf)

    return sweep
