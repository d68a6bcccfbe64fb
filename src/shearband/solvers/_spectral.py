"""Chebyshev collocation with Newton (JAX) for the coupled density; the flagship coupled method."""

from __future__ import annotations

import dataclasses
import functools
import math
import time
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from .._result import Solution
from ..model import ConstantP0, CoupledDensity, FreeVolumeP0, Model
from ..model._coupled import local_phi, local_slope
from ..numerics._coupled import (
    CoupledGrid,
    continued_level,
    coupled_grid,
    coupled_power,
    coupled_unsupported,
    finish_coupled,
    first_guess,
    inert_smoothing_removed,
    level_map,
    map_note,
    node_rates,
    predicted_nodes,
    resample,
    smoothing_roundoff,
    truncation,
)
from ..numerics._levels import Level, check_nodes, run_levels
from ..numerics._map import IDENTITY, NodeMap
from ..numerics._newton import collocation_newton, integral_newton
from ..numerics._output import OutputGrid
from ..numerics._radial import TRUNCATION
from ..numerics._smoothed_green import green_level, green_route
from ._base import AbstractSolver

__all__ = ["Spectral"]

#: Laws whose ln p0 is analytic in phi and written for any array namespace (the continuation's
#: JAX Jacobian needs the latter). The table law's PCHIP interpolant is only C1 at its knots.
JAX_LAWS = (ConstantP0, FreeVolumeP0)
#: Pointwise Newton: steps before the bracketed route takes over, and the step that ends it.
POINT_MAX_NEWTON = 30
POINT_STEP_TOL = 1e-15
#: A step below this that shrinks by less than 10x marks the round-off floor (converged).
STALL_TOL = 1e-9
#: Central-difference step of the pointwise Jacobian in phi (an O(1) fraction).
DIFF_PHI = 1e-6
#: How a non-unique local root is reported (both pointwise routes).
BISTABLE = "the local equation phi = phi_ss(P(phi))"


#: The integrated polish of a smoothed level (``integral_newton``) is skipped only on a level of
#: plain nodes (no map, so no 1/xi'^2 amplification of the differentiation rows) whose
#: differential root has a sampled round-off below Newton's own floor by ROUNDOFF_MARGIN (the
#: sample is not a bound: Skeel's worst case was 2x-9x above it, ``smoothing_roundoff``) and a
#: floor below NEGLIGIBLE_FLOOR x the tolerance (the estimate adds 10 x floor). On the coupled
#: speed scenes (cases/dilatancy_coupled_smoothed_2d.toml, _3d.toml: plain 129 and 97 nodes) the
#: samples are 1.3e-15 and 2.6e-15 under floors of 4.3e-14 and 6.5e-14, and the polish cost 0.42
#: ms of a 1.3 ms solve. Skipped on every level instead, 7 of the 128 smoothed flat cells of the
#: stability grid changed ladders; with the map condition 6 do (the next map is scored from the
#: plain level's phi, and the two forms differ by their discretisation error there): three end at
#: 257 nodes instead of 97, three at fewer; all 128 keep their class (127 correct, 1 reported
#: failure; `benchmarks/smoothed_cells.py`).
ROUNDOFF_MARGIN, NEGLIGIBLE_FLOOR = 10.0, 1e-2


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

    Unknowns: phi at n nodes (A eliminated as A = 1 / Integral K): the Chebyshev extreme points,
    or where a level asks for it a clustering map of them at the wall layer and the steepest
    front (``_map``, ``_coupled.layer_map``: geometric convergence whatever the layer width).
    Kernel averages <ln p0>_i = sum_k Q[i, k] ln p0(phi_k): barycentric interpolation of
    ln p0(phi) from the nodes to s_j r_i and a Gauss-Jacobi kernel rule of max(8, (n+1)/2)
    points in u = s^(1/q), contracted once per grid into the (n, n) matrix Q
    (``_coupled.coupled_kernel_rule``: phi(s r) = phi(u t) is analytic in u, also at D < 2);
    smoothing > 0 by Chebyshev
    differentiation matrices with the rows phi'(0) = 0 and smoothing phi'(T) + phi(T) = phi_inf
    (the decaying mode: P(T) ~ 0); at D < 2 (q > 1) instead by the Green's function of
    smoothing^2 d^2/dr^2 - 1, phi - phi_inf = G (phi_ss(P) - phi_inf), no derivative matrices
    (``_smoothed_green``). Newton in numpy with the Jacobian assembled analytically
    (chain rule through the kernel averages and A) and LAPACK LU, its factors reused as chord
    steps while they converge fast (``_newton.collocation_newton``: no compile); when a plain
    Newton solve fails, continuation in delta_phi (2, 4, ..., 32 steps). Error estimate: the
    Chebyshev coefficient tail of V and phi (``_levels``); n grows (33, 49, 65, 97, ...; the
    coefficients' decay rate predicts the next n) until the estimate is at most atol + rtol,
    from a first n predicted by the coefficient tail of the uniform state at phi_inf
    (``_coupled.predicted_nodes``, at most 129; 33 again if that solve fails).
    Order: spectral (geometric in n for analytic profiles).

    Flat kernel with smoothing = 0 (the rate is local): the pointwise route, in numpy on the same
    nodes and equations. Newton on all node values at once, whose Jacobian is diagonal plus rank
    one (``_pointwise_newton``: O(n) per step); where it does not converge or reaches
    an unstable local root, the bracketed route (``_pointwise_bracketed``: a bracketed root of
    the local equation at each node inside Brent's method on A), as robust as before.

    Options: ``nodes`` fixes n (one of 17, 25, 33, 49, 65, 97, 129, 193, 257, 385, 513) on the
    plain Chebyshev points, ``max_nodes`` caps the adaptive n.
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
            return (f"the {model.p0.name!r} p0 law is only C1 at its knots (PCHIP): the collocation "
                    "route's geometric convergence and coefficient-tail estimate need an analytic "
                    "law (spectral runs the table law only for the flat kernel with smoothing = 0)")
        return None

    def solve(self, model: Model, grid: OutputGrid) -> Solution:
        start = time.perf_counter()
        self.check(model)
        model, inert = inert_smoothing_removed(model)
        T = truncation(model)
        tol = self.atol + self.rtol
        if _pointwise(model):
            route, solve_level = "pointwise Newton on all nodes", _pointwise_level
            first = None
        else:
            smoothed = model.density.smoothing > 0.0  # type: ignore[attr-defined]
            route = "collocation Newton" + (" with smoothing" if smoothed else "")
            solve_level = functools.partial(_newton_level, tol=tol)
            if green_route(model):  # D < 2 smoothed: the Green's function, not L (_smoothed_green)
                route, solve_level = "Green's-function Newton with smoothing", green_level
            first = None if self.nodes is not None else predicted_nodes(model, T, tol,
                                                                        self.max_nodes)
        run = run_levels(lambda n, prev, node_map: solve_level(model, T, n, prev, node_map),
                         tol, self.nodes, self.max_nodes,
                         remap=lambda level: level_map(model, T, level), first=first)
        return finish_coupled(self.name, model, grid, T, run, route + map_note(run.level) + inert,
                              start)


def _pointwise(model: Model) -> bool:
    density = model.density
    return (model.kernel == "flat" and isinstance(density, CoupledDensity)
            and density.smoothing == 0.0)


def _newton_level(model: Model, T: float, n: int, previous: Level | None,
                  node_map: NodeMap, tol: float | None = None) -> Level:
    """One collocation Newton solve at n nodes (continuation in delta_phi if plain Newton fails,
    ``continued_level``).

    ``tol`` (atol + rtol of the solve, or None): with smoothing, the integrated polish is skipped
    where it cannot change the level's estimate (``ROUNDOFF_MARGIN``)."""
    density = model.density
    assert isinstance(density, CoupledDensity)
    smoothed = density.smoothing > 0.0

    def attempt(grid, phi0, delta):
        runs = [collocation_newton(model, grid, T, phi0, delta)]
        roundoff = 0.0
        if smoothed and runs[0].converged:
            # The differential form (robust from afar) finds the root to its round-off; the
            # integrated form (``integral_newton``, well conditioned) takes it from there to its
            # own in a few steps, where that round-off (sampled) can exceed Newton's own floor.
            # Where the integrated step fails (an under-resolved map at 33 nodes, whose
            # integration weights are inexact), the differential root stands, its floor the
            # sampled round-off of its differentiation rows.
            roundoff = smoothing_roundoff(grid, density.smoothing, T, runs[0].phi - density.phi_inf)
            if (tol is None or node_map != IDENTITY or ROUNDOFF_MARGIN * roundoff > runs[0].floor
                    or runs[0].floor > NEGLIGIBLE_FLOOR * tol):
                runs.append(integral_newton(model, grid, T, runs[0].phi, delta))
        out = runs[-1]
        if not out.converged and len(runs) == 2:
            out = dataclasses.replace(runs[0], floor=max(runs[0].floor, roundoff))
        return dataclasses.replace(out, iterations=sum(run.iterations for run in runs),
                                   evaluations=sum(run.evaluations for run in runs))

    return continued_level(model, T, n, previous, node_map, attempt)


def pointwise_A_bracket(model: Model) -> tuple[float, float]:
    """A lies between its uniform values at phi_inf - delta_phi and at phi_inf (widened 1%)."""
    density = model.density
    assert isinstance(density, CoupledDensity)
    dm1 = model.dimension - 1.0
    lo = -dm1 * float(model.p0.log_p0(np.float64(density.phi_inf - density.delta_phi)))
    hi = -dm1 * float(model.p0.log_p0(np.float64(density.phi_inf)))
    return 0.99 * min(lo, hi), 1.01 * max(lo, hi)


def _pointwise_level(model: Model, T: float, n: int, previous: Level | None,
                     node_map: NodeMap) -> Level:
    """Flat kernel, smoothing 0: Newton on the node values; the bracketed route if it fails."""
    grid = coupled_grid(n, 1, model.dimension, model.kernel, coupled_power(model)[0], node_map)
    fast, steps, why = _pointwise_newton(model, grid, T, previous)
    if fast is not None:
        return fast
    level = _pointwise_bracketed(model, grid, T, previous)
    level.iterations += steps
    level.evaluations += 3 * steps * n  # ln p0 at the nodes and at phi +- DIFF_PHI per step
    if level.ok:
        level.note = f"{why}; the bracketed route (a root per node, Brent on A) solved it"
    return level


def _local_derivatives(model: Model, size: np.ndarray, phi: np.ndarray,
                       P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(S, l) at the nodes: S = d phi_ss / d ln P at P, l = r^(D-1) d ln p0 / d phi at phi
    (``size`` = r^(D-1)).

    S = -delta_phi rate_scale P / (P + rate_scale)^2 (phi_ss is the logistic of ln P, as in the
    collocation Jacobian, ``_newton``); d ln p0 / d phi by central differences (step DIFF_PHI:
    the laws are smooth, and the relative error of ~1e-10 only slows Newton's last step, not
    its answer).
    """
    density = model.density
    assert isinstance(density, CoupledDensity)
    S = -density.delta_phi * density.rate_scale * P / (P + density.rate_scale) ** 2
    dlp = (model.p0.log_p0(phi + DIFF_PHI) - model.p0.log_p0(phi - DIFF_PHI)) / (2.0 * DIFF_PHI)
    return S, size * dlp


def _pointwise_newton(model: Model, grid: CoupledGrid, T: float,
                      previous: Level | None) -> tuple[Level | None, int, str]:
    """Newton's method on all node values at once (flat kernel, smoothing 0).

    Residual R_i(phi) = phi_i - phi_ss(P_i), P_i = K_i(phi_i) / I(phi), I = Integral K dr (the
    quadrature weights W_j in r, tail included). K_i depends on phi_i alone, so the Jacobian is
    diagonal plus rank one,

        J = diag(1 - S_i l_i) + S v^T,   v_j = W_j P_j l_j   (= -d ln A / d phi_j),

    (S, l: :func:`_local_derivatives`), and the Newton step costs O(n) by Sherman-Morrison.
    Iterates are kept in the bracket [phi_inf - delta_phi, phi_inf] where every root lies.
    Started from the previous level (resampled) or the first guess; stops at a step of at most
    POINT_STEP_TOL or at the round-off floor (a step below STALL_TOL shrinking less than 10x).
    Returns (level, steps, why): level None (why says why), for the bracketed route to take
    over, when Newton did not converge in POINT_MAX_NEWTON steps, met a non-finite value, or
    reached a root where the local map has slope max S_i l_i >= 1 (an unstable branch of a
    bistable local equation: the bracketed route then decides, as it did before this route).
    The last step is the level's noise floor.
    """
    density = model.density
    assert isinstance(density, CoupledDensity)
    n, D = grid.n, model.dimension
    t = 0.5 * T * grid.xi
    r = t**grid.q
    lo, hi = density.phi_range()
    # The free nodes: all for D = 2, else all but the wall (x = -1, the first node), where phi
    # is fixed by the limit P(0) = 0 or infinite (node_rates' phi_target holds it there).
    free = slice(0 if D == 2.0 else 1, None)
    r, t = r[free], t[free]
    # Quadrature weights in r: Integral_0^T g dt + tail = W . K with g = K dr/dt.
    W = 0.5 * T * grid.cum[0, free] * grid.q * t ** (grid.q - 1.0)
    W[-1] += T * grid.q * t[-1] ** (grid.q - 1.0) / (grid.a * TRUNCATION)
    phi = (first_guess(model, grid, T) if previous is None
           else resample(previous.phi, n, previous.node_map, grid.node_map))
    phi[free] = np.clip(phi[free], lo, hi)
    size = r ** (D - 1.0)
    step = last = math.inf
    with np.errstate(all="ignore"):  # a wild iterate shows up as a non-finite step below
        for k in range(1, POINT_MAX_NEWTON + 1):
            rates = node_rates(phi, grid, model.p0, density, T, profile=False)
            P = rates.P[free]
            S, ell = _local_derivatives(model, size, phi[free], P)
            v = W * P * ell
            R = (phi - rates.phi_target)[free]
            d = 1.0 - S * ell
            DR, DS = R / d, S / d
            delta = DR - DS * (v @ DR) / (1.0 + v @ DS)
            new = phi.copy()
            new[free] = np.clip(phi[free] - delta, lo, hi)
            step, last = float(np.abs(new - phi).max()), step
            if not math.isfinite(step):
                return None, k, f"pointwise Newton met a non-finite value at step {k} on {n} nodes"
            phi = new
            if step <= POINT_STEP_TOL or (step < STALL_TOL and step > 0.1 * last):
                break
        else:
            return None, k, (f"pointwise Newton did not converge in {POINT_MAX_NEWTON} steps on "
                             f"{n} nodes (last step {step:.3g})")
    slope = float(np.max(S * ell))
    if not slope < 1.0:
        return None, k, f"pointwise Newton reached a root where {BISTABLE} has slope {slope:.3g} >= 1"
    rates = node_rates(phi, grid, model.p0, density, T)
    residual = float(np.max(np.abs(phi - rates.phi_target)))
    # ln p0 at 3n points per step (the nodes and the central differences) and n for the last rates.
    return Level(n, phi, float(rates.A), np.asarray(rates.V), True, k, (3 * k + 1) * n, residual,
                 floor=step, P=np.asarray(rates.P), node_map=grid.node_map), k, ""


def _pointwise_bracketed(model: Model, grid: CoupledGrid, T: float, previous: Level | None) -> Level:
    """Flat kernel, smoothing 0: phi from the bracketed local root at each node, A by Brent."""
    from scipy.optimize import brentq

    density = model.density
    assert isinstance(density, CoupledDensity)
    n = grid.n
    r = (0.5 * T * grid.xi) ** grid.q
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
            f"at {n} nodes (values {f_lo:.3g}, {f_hi:.3g})"), node_map=grid.node_map)
    A = brentq(mismatch, A_lo, A_hi, xtol=1e-16 * A_hi, rtol=8.9e-16, maxiter=200)
    phi = local_phi(model, r, A)
    rates = node_rates(phi, grid, model.p0, density, T)
    slope = float(np.max(local_slope(model, r, A, phi)))
    if not slope < 1.0:
        return Level(n, phi, np.nan, nan, False, calls, calls * n, note=(
            f"{BISTABLE} has slope {slope:.3g} >= 1 somewhere: its root may not be unique "
            "(bistable dilatancy)"), node_map=grid.node_map)
    return Level(n, phi, A, np.asarray(rates.V), True, calls, calls * n,
                 residual=abs(A / float(rates.A) - 1.0), P=np.asarray(rates.P),
                 node_map=grid.node_map)
