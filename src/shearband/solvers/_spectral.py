"""Chebyshev collocation with Newton (JAX) for the coupled density; the flagship coupled method."""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from .._result import Solution
from ..model import ConstantP0, CoupledDensity, FreeVolumeP0, Model
from ..model._coupled import local_phi, local_slope
from ._base import AbstractSolver
from ._common import OutputGrid
from ._coupled import (
    coupled_grid,
    coupled_power,
    coupled_unsupported,
    finish_coupled,
    first_guess,
    kernel_size,
    node_rates,
    resample,
    truncation,
)
from ._levels import Level, check_nodes, needs_confirmation, run_levels

__all__ = ["Spectral"]

#: The most continuation steps in delta_phi tried when a plain Newton solve fails (2, 4, ...).
MAX_CONTINUATION = 32
#: Laws whose ln p0 is written for any array namespace (the table law is numpy-only).
JAX_LAWS = (ConstantP0, FreeVolumeP0)


@dataclass(frozen=True, kw_only=True)
class Spectral(AbstractSolver):
    """Chebyshev collocation of the steady coupled density, solved by Newton's method.

    Solves (MODEL.md, ``coupled``), lengths in grain diameters, rates in 1/tau0:

        P(r) = A r^(D-2) exp(r^(D-1) Integral_0^1 w(s) ln p0(phi(s r)) ds),  A = 1 / Integral K
        smoothing^2 phi'' = phi - phi_ss(P),  phi'(0) = 0,  phi(inf) = phi_inf
        (smoothing = 0: phi = phi_ss(P)),     V(r) = Integral_r^inf P dr'.

    Coordinate: r = t^q on the truncated interval t in [0, T] (``_coupled.coupled_power``: the
    quadrature solver's exponent, doubled when smoothing = 0 to cluster nodes at the wall, where
    the coupling's nearest complex singularity sits), T chosen so that ln Pi(T) <= -40 for every
    phi in [phi_inf - delta_phi, phi_inf]: a rigorous bound (V(T) < 1e-17), with the tail beyond
    T added from its asymptote. Chosen over an algebraic map of [0, inf) because the profiles
    decay like exp(-c r^(D-1)), faster than any map's algebraic tail, so a truncated interval
    wastes no nodes far out and needs no map length scale; r = t^q keeps the integrand analytic
    at the wall for fractional D; and the Clenshaw-Curtis weights come with the nodes.

    Unknowns: phi at n extreme points (A eliminated as A = 1 / Integral K). Kernel averages by
    barycentric interpolation from the nodes to s_j r_i and a Gauss(-Jacobi) kernel rule of
    max(8, (n+1)/2) points; smoothing > 0 by Chebyshev differentiation matrices with the rows
    phi'(0) = 0 and smoothing phi'(T) + phi(T) = phi_inf (the decaying mode: P(T) ~ 0).
    Newton with the exact Jacobian from JAX autodiff (float64),
    compiled once per (n, kernel nodes, D, kernel, q, law) with the physical parameters as
    arguments (``_newton.newton_solver``); when a plain Newton solve fails, continuation in
    delta_phi (2, 4, ..., 32 steps). Error estimate: the Chebyshev coefficient tail of V and phi
    (``_levels``); n grows (33, 49, 65, 97, ...; the coefficients' decay rate predicts the next
    n) until the estimate is at most atol + rtol. Order: spectral (geometric in n for analytic
    profiles).

    Options: ``nodes`` fixes n (one of 17, 25, 33, 49, 65, 97, 129, 193, 257, 385, 513),
    ``max_nodes`` caps the adaptive n.
    """

    name: ClassVar[str] = "spectral"
    order: ClassVar[str] = "spectral"

    nodes: int | None = None
    max_nodes: int = 257

    def __post_init__(self) -> None:
        check_nodes(self.name, self.nodes, self.max_nodes)

    @classmethod
    def unsupported(cls, model: Model) -> str | None:
        reason = coupled_unsupported(model)
        if reason is not None:
            return reason
        if not _pointwise(model) and not isinstance(model.p0, JAX_LAWS):
            return (f"the {model.p0.name!r} p0 law is numpy-only; spectral Newton needs a JAX law "
                    "(it runs the table law only for the flat kernel with smoothing = 0)")
        return None

    def solve(self, model: Model, grid: OutputGrid) -> Solution:
        start = time.perf_counter()
        self.check(model)
        T = truncation(model)
        if _pointwise(model):
            route, solve_level = "pointwise: local phi per node, Brent on A", _pointwise_level
        else:
            smoothed = model.density.smoothing > 0.0  # type: ignore[attr-defined]
            route = "collocation Newton" + (" with smoothing" if smoothed else "")
            solve_level = _newton_level
        run = run_levels(lambda n, prev: solve_level(model, T, n, prev), self.atol + self.rtol,
                         self.nodes, self.max_nodes,
                         confirm=needs_confirmation(model.dimension, model.kernel))
        return finish_coupled(self.name, model, grid, T, run, route, start)


def _pointwise(model: Model) -> bool:
    density = model.density
    return (model.kernel == "flat" and isinstance(density, CoupledDensity)
            and density.smoothing == 0.0)


def _newton_level(model: Model, T: float, n: int, previous: Level | None) -> Level:
    """One collocation Newton solve at n nodes (continuation in delta_phi if plain Newton fails)."""
    from ._newton import model_params, newton_solver

    density = model.density
    assert isinstance(density, CoupledDensity)
    q, _ = coupled_power(model)
    m = kernel_size(model.kernel, n)
    grid = coupled_grid(n, m, model.dimension, model.kernel, q)
    newton = newton_solver(n, m, model.dimension, model.kernel, q, type(model.p0),
                           density.smoothing > 0.0)
    guess = first_guess(model, grid, T) if previous is None else resample(previous.phi, n)
    iterations = evaluations = 0
    params = {None: model_params(model, T, None)}

    def attempt(phi0, delta):
        nonlocal iterations, evaluations
        if delta not in params:
            params[delta] = model_params(model, T, delta)
        out = newton(phi0, params[delta])
        k = int(out["iterations"])
        iterations += k
        evaluations += (k + 1) * n * m
        return out, bool(out["converged"])

    out, ok = attempt(guess, None)
    note, steps = "", 2
    while not ok and steps <= MAX_CONTINUATION:
        # Continuation in delta_phi from the uniform state, each stage started from the last.
        phi = np.full(n, density.phi_inf)
        for frac in np.arange(1, steps + 1) / steps:
            out, ok = attempt(phi, frac * density.delta_phi)
            phi = out["phi"]
            if not ok:
                break
        if ok:
            note = f"Newton needed continuation in delta_phi over {steps} steps"
        steps *= 2
    res = float(out["residual"])
    phi = np.asarray(out["phi"])
    if not ok:
        return Level(n, phi, np.nan, np.full(n, np.nan), False, iterations, evaluations, res,
                     note=(f"Newton did not converge at {n} nodes (residual {res:.3g}), not even "
                           f"with continuation in delta_phi over {MAX_CONTINUATION} steps"))
    return Level(n, phi, float(out["A"]), np.asarray(out["V"]), True, iterations, evaluations,
                 res, floor=float(out["floor"]), note=note, P=np.asarray(out["P"]))


def pointwise_A_bracket(model: Model) -> tuple[float, float]:
    """A lies between its uniform values at phi_inf - delta_phi and at phi_inf (widened 1%)."""
    density = model.density
    assert isinstance(density, CoupledDensity)
    dm1 = model.dimension - 1.0
    lo = -dm1 * float(model.p0.log_p0(np.float64(density.phi_inf - density.delta_phi)))
    hi = -dm1 * float(model.p0.log_p0(np.float64(density.phi_inf)))
    return 0.99 * min(lo, hi), 1.01 * max(lo, hi)


def _pointwise_level(model: Model, T: float, n: int, previous: Level | None) -> Level:
    """Flat kernel, smoothing 0: phi from the local equation at each node, A by Brent."""
    from scipy.optimize import brentq

    density = model.density
    assert isinstance(density, CoupledDensity)
    grid = coupled_grid(n, 1, model.dimension, model.kernel, coupled_power(model)[0])
    r = (0.5 * T * (1.0 + grid.x)) ** grid.q
    calls = 0

    def mismatch(A: float) -> float:
        nonlocal calls
        calls += 1
        phi = local_phi(model, r, A)
        return A / float(node_rates(phi, grid, model.p0, density, T, profile=False).A) - 1.0

    nan = np.full(n, np.nan)
    A_lo = A_hi = np.nan
    if previous is not None and np.isfinite(previous.A):
        # The coarser level's A is close: a tight bracket saves most of Brent's iterations.
        A_lo, A_hi = previous.A * (1.0 - 1e-5), previous.A * (1.0 + 1e-5)
        f_lo, f_hi = mismatch(A_lo), mismatch(A_hi)
    if not (np.isfinite(A_lo) and f_lo * f_hi < 0.0):
        A_lo, A_hi = pointwise_A_bracket(model)
        f_lo, f_hi = mismatch(A_lo), mismatch(A_hi)
    if not (np.isfinite(f_lo) and np.isfinite(f_hi)) or f_lo * f_hi > 0.0:
        return Level(n, nan, np.nan, nan, False, calls, calls * n, note=(
            f"A Integral K(A) - 1 does not change sign on the bracket [{A_lo:.6g}, {A_hi:.6g}] "
            f"at {n} nodes (values {f_lo:.3g}, {f_hi:.3g})"))
    A = brentq(mismatch, A_lo, A_hi, xtol=1e-16 * A_hi, rtol=8.9e-16, maxiter=200)
    phi = local_phi(model, r, A)
    rates = node_rates(phi, grid, model.p0, density, T)
    slope = float(np.max(local_slope(model, r, A, phi)))
    if not slope < 1.0:
        return Level(n, phi, np.nan, nan, False, calls, calls * n, note=(
            f"the local equation phi = phi_ss(P(phi)) has slope {slope:.3g} >= 1 somewhere: "
            "its root may not be unique (bistable dilatancy)"))
    return Level(n, phi, A, np.asarray(rates.V), True, calls, calls * n,
                 residual=abs(A / float(rates.A) - 1.0), P=np.asarray(rates.P))
