"""The Newton core of the ``spectral`` solver: the collocation residual, its analytic Jacobian, LU.

numpy and LAPACK only (no compile, nothing to trace): at the 33-257 nodes of a level the work is
a handful of small dense products and one LU factorisation, and a jitted JAX loop measured 3-4x
slower per iteration than this at 129 nodes besides its seconds of compile per configuration
(docs/benchmarks.md, "Where the coupled solve's time goes"). ``model_params`` (the physical
parameters as a pytree of floats) stays here for the JAX users of the same equations
(continuation, shooting).
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..model import CoupledDensity, Model
from ._coupled import (
    CoupledGrid,
    smoothing_operator,
    smoothing_weight,
)
from ._radial import TRUNCATION

__all__ = ["MAX_NEWTON", "STEP_TOL", "NewtonResult", "collocation_newton", "collocation_system",
           "integral_newton", "model_params", "smoothed_deviation"]

#: Newton stops when the largest update of phi falls below this (phi is O(1)).
STEP_TOL = 1e-13
#: A full Newton step below this that shrinks by less than 10x marks the round-off floor.
STALL_TOL = 1e-9
MAX_NEWTON = 40
#: A step that shrinks by less than this factor against the last one refreshes the Jacobian;
#: otherwise its LU factors are reused (chord steps, which then converge at least this fast).
REFRESH = 0.05
#: Central-difference step of d ln p0 / d phi (phi is O(1); the laws are smooth). Its relative
#: error of ~1e-12 only touches the Jacobian, never the residual that decides the answer.
DIFF_PHI = 1e-6


def model_params(model: Model, T: float, delta_phi: float | None = None) -> dict[str, Any]:
    """The physical parameters of ``model`` as the pytree the JAX users of the equations take."""
    density = model.density
    assert isinstance(density, CoupledDensity)
    fields = {f.name: float(getattr(density, f.name)) for f in dataclasses.fields(density)}
    if delta_phi is not None:
        fields["delta_phi"] = float(delta_phi)
    law = {f.name: float(getattr(model.p0, f.name))
           for f in dataclasses.fields(model.p0) if f.init}
    return {"p0": law, "density": fields, "T": float(T)}


@dataclass(frozen=True, eq=False)
class _Operators:
    """The T-dependent, phi-independent pieces of one level's residual and Jacobian."""

    L: np.ndarray | None
    """:func:`smoothing_operator` (None without smoothing)."""
    row_weight: np.ndarray
    """d R_i / d phi_ss(P_i): q^2 t^(2q-1) inside and 0 on the boundary rows (smoothed), or -1."""
    t_a: np.ndarray
    """t^a = N_g at the nodes: d ln Pi_i / d mlp_i."""
    dI: np.ndarray
    """d I / d Pi_i, I = Integral_0^T g dt + tail, g = q t^(a-1) Pi (Clenshaw-Curtis, tail)."""
    tail: np.ndarray
    """V_i / (A Pi): Integral_{t_i}^T g dt + tail as a matrix acting on Pi."""
    K_scale: np.ndarray
    """K_i / Pi_i = r_i^(D-2) (the wall node's limit is applied separately)."""
    QT: np.ndarray | None
    """diag(t^a) Q, the kernel average's part of d ln Pi / d ln p0 (None for the flat kernel)."""


@functools.lru_cache(maxsize=64)
def _operators(grid: CoupledGrid, T: float, smoothing: float) -> _Operators:
    """The pieces of :func:`node_rates` and :func:`collocation_residual` that do not depend on phi
    (cached per level configuration and T, so that a Newton step is a dozen vector operations)."""
    t = 0.5 * T * grid.xi
    g0 = grid.q * t ** (grid.a - 1.0)  # as in node_rates (a >= 1)
    tail = 0.5 * T * grid.cum * g0
    tail[:, -1] += g0[-1] * T / (grid.a * TRUNCATION)
    dI = tail[0].copy()
    if smoothing > 0.0:
        L = smoothing_operator(grid, smoothing, T)
        row_weight = np.zeros(grid.n)
        row_weight[1:-1] = smoothing_weight(grid, T)[1:-1]
    else:
        L, row_weight = None, -np.ones(grid.n)
    t_a = t**grid.a
    QT = None if grid.kernel == "flat" else t_a[:, None] * grid.average
    out = _Operators(L=L, row_weight=row_weight, t_a=t_a, dI=dI, tail=tail,
                     K_scale=(0.5 * T) ** (grid.q * (grid.dimension - 2.0)) * grid.r_pow, QT=QT)
    for arr in (row_weight, t_a, dI, tail, out.K_scale, L, QT):
        if arr is not None:
            arr.setflags(write=False)
    return out


@dataclass(frozen=True)
class NewtonResult:
    """One collocation Newton solve: the node values and how it went."""

    phi: np.ndarray
    converged: bool
    iterations: int
    jacobians: int
    """LU factorisations (the rest of the iterations were chord steps)."""
    evaluations: int
    """ln p0 evaluations (the residuals' and the Jacobians' central differences)."""
    residual: float
    floor: float
    """The round-off level of phi: the last step, or the unweighted equation's residual."""
    A: float
    V: np.ndarray
    P: np.ndarray
    target: np.ndarray
    """phi_ss(P) at the nodes (the wall limit applied): the forcing of the smoothed equation."""


def _density(model: Model, delta_phi: float | None) -> CoupledDensity:
    density = model.density
    assert isinstance(density, CoupledDensity)
    if delta_phi is None:
        return density
    return dataclasses.replace(density, delta_phi=float(delta_phi))


def collocation_system(model: Model, grid: CoupledGrid, T: float,
                       delta_phi: float | None = None):
    """(residual, jacobian) of the collocation equations at the n nodes of ``grid``.

    ``residual(phi) -> (state, R)``; ``jacobian(state) -> dR/dphi`` (n x n) at the same phi.
    Residual (``_coupled.collocation_residual`` term for term, from operators cached per level;
    A eliminated as A = 1 / Integral K):
      smoothing = 0:  R_i = phi_i - phi_ss(P_i[phi])
      smoothing > 0:  R_i = q^2 t_i^(2q-1) (smoothing^2 phi''(r_i) - phi_i + phi_ss(P_i[phi]))
                      at interior nodes, R_0 = d^q phi / dt^q (0) (phi'(0) = 0),
                      R_{n-1} = smoothing phi'(T) + phi(T) - phi_inf (decaying mode only).
    Jacobian, analytic along the chain rule (phi dimensionless, P in 1/tau0):
      mlp_i = sum_k Q[i, k] ln p0(phi_k)  (``CoupledGrid.average``; Q = I for the flat kernel),
      M = d mlp / d phi = Q diag(ln p0'(phi))  (n^2)
      ln Pi_i = t_i^a mlp_i,  P_i = A K_i,  A = 1 / I,  I = sum_i dI_i Pi_i
      dP / dphi = diag(P t^a) M - P (A (dI Pi t^a) M)^T   (a rank-one correction through A)
      dR / dphi = L + diag(row weight phi_ss'(P)) dP / dphi   (L the smoothing operator, or I)
    assembled as diag(b) (diag(t^a) Q - 1 c^T) diag(ln p0'), b = row weight phi_ss'(P) P,
    c = Q^T (A dI Pi t^a), with diag(t^a) Q cached per level (three passes over an n x n array
    and one product), with the wall row's target held (D != 2: P(0) = 0 or infinite); ln p0' by central
    differences (``DIFF_PHI``). ``delta_phi`` replaces the density's (continuation).
    """
    density = _density(model, delta_phi)
    p0, n, smoothed = model.p0, grid.n, density.smoothing > 0.0
    ops = _operators(grid, float(T), float(density.smoothing) if smoothed else 0.0)
    D = grid.dimension
    # The wall row's target for D != 2 (P(0) = 0 or infinite), as in node_rates.
    wall_phi = density.phi_inf if D > 2.0 else density.phi_inf - density.delta_phi
    flat, diagonal = grid.kernel == "flat", np.diag_indices(n)

    def residual(phi):
        # Flat kernel: the one kernel point is the node itself (s = 1), Q = I.
        lp = p0.log_p0(phi)
        mlp = lp if flat else grid.average @ lp
        Pi = np.exp(ops.t_a * mlp)
        A = 1.0 / (ops.dI @ Pi)
        P = A * ops.K_scale * Pi
        if D != 2.0:
            P[0] = 0.0  # finite in the Jacobian's state; its row is held there
        target = density.phi_ss(P)
        if D != 2.0:
            target[0] = wall_phi
        # L phi + w phi_ss as L (phi - phi_inf) + w (phi_ss - phi_inf) (L phi_inf = -w phi_inf
        # with w = 0 on the boundary rows): the round-off of L's O(n^4) rows acts on the
        # deviation from phi_inf only, not on phi (measured: 100x smaller errors at delta_phi 0.01).
        R = (ops.L @ (phi - density.phi_inf) + ops.row_weight * (target - density.phi_inf)
             if smoothed else phi - target)
        return (phi, Pi, A, P, target), R

    def jacobian(state):
        u, Pi, A, P, _ = state
        dlp = (p0.log_p0(u + DIFF_PHI) - p0.log_p0(u - DIFF_PHI)) * (0.5 / DIFF_PHI)
        dss = -density.delta_phi * density.rate_scale / (P + density.rate_scale) ** 2
        rows = ops.row_weight * dss * P
        if D != 2.0:
            rows[0] = 0.0  # the wall target is held
        weight = A * ops.dI * Pi * ops.t_a
        if flat:  # M = diag(ln p0'(phi)): O(n^2) only for the rank-one term and L
            J = np.multiply.outer(rows, -weight * dlp)
            J[diagonal] += rows * ops.t_a * dlp
        else:
            J = ops.QT * dlp
            J -= (weight @ grid.average) * dlp
            J *= rows[:, None]
        if ops.L is None:
            J[diagonal] += 1.0
        else:
            J += ops.L
        return J

    return residual, jacobian


def collocation_newton(model: Model, grid: CoupledGrid, T: float, phi0: np.ndarray,
                       delta_phi: float | None = None) -> NewtonResult:
    """Solve the collocation equations R(phi) = 0 (:func:`collocation_system`) by Newton's method.

    LU by LAPACK; the factors are reused while steps shrink by at least ``REFRESH`` (chord
    steps), refreshed otherwise. Stops at a step of at most ``STEP_TOL``, or at the round-off
    floor (a full step below ``STALL_TOL`` that shrinks by less than 10x); not converged after
    ``MAX_NEWTON`` steps or at a non-finite value. Starts from ``phi0``.
    """
    from scipy.linalg.lapack import dgetrf, dgetrs

    residual, jacobian = collocation_system(model, grid, T, delta_phi)
    density = _density(model, delta_phi)
    smoothed = density.smoothing > 0.0
    n = grid.n
    ops = _operators(grid, float(T), float(density.smoothing) if smoothed else 0.0)
    phi = np.array(phi0, dtype=float)
    k = jacobians = 0
    step = last = np.inf
    lu = None
    fresh = converged = False
    with np.errstate(all="ignore"):  # a wild iterate shows up as a non-finite step below
        state, R = residual(phi)
        while k < MAX_NEWTON:
            if lu is None:
                # J^T is J's C-ordered memory read in Fortran order: factored in place (no
                # copy), and trans=1 below solves with J itself.
                lu = dgetrf(jacobian(state).T, overwrite_a=True)
                jacobians += 1
                fresh = True
            delta = dgetrs(lu[0], lu[1], R, trans=1)[0]
            step, last = float(np.abs(delta).max()), step
            if not math.isfinite(step):
                break
            phi = phi - delta
            k += 1
            state, R = residual(phi)
            if step <= STEP_TOL or (fresh and step < STALL_TOL and step > 0.1 * last):
                converged = True
                break
            fresh = False
            if step > REFRESH * last:
                lu = None
        res = float(np.abs(R).max())
        _, Pi, A, P, target = state
        if grid.dimension < 2.0:
            P = P.copy()
            P[0] = np.inf  # as node_rates reports it (the state holds 0 there)
        V = A * (ops.tail @ Pi)
        # The round-off floor of phi: the last step J^-1 R, R with its round-off, which is how
        # far that round-off moves phi.
        floor = step if math.isfinite(step) else math.inf
    converged = converged and math.isfinite(res)
    return NewtonResult(phi=phi, converged=bool(converged), iterations=k, jacobians=jacobians,
                        evaluations=(k + 1 + 2 * jacobians) * n, residual=res, floor=floor,
                        A=float(A), V=V, P=P, target=target)


@functools.lru_cache(maxsize=32)
def _integration(grid: CoupledGrid, T: float) -> tuple[np.ndarray, np.ndarray]:
    """(F, B): F psi = Integral_0^t psi dt' and B psi = Integral_0^t Integral_0^t' psi at the
    nodes, of the interpolant of psi in the grid's Chebyshev variable (r = t, q = 1)."""
    F = 0.5 * T * (grid.cum[:1] - grid.cum)
    B = F @ F
    for arr in (F, B):
        arr.setflags(write=False)
    return F, B


def integral_newton(model: Model, grid: CoupledGrid, T: float, phi0: np.ndarray,
                    delta_phi: float | None = None) -> NewtonResult:
    """The smoothed collocation equations in integrated form, solved by Newton's method (q = 1).

    The unknowns are psi = u'' (u = phi - phi_inf, r = t in grain diameters) at the n nodes and
    c = u(0); u = c + B psi (B the double cumulative integral of psi's interpolant, from the
    wall: u'(0) = 0 holds exactly). The n + 1 equations

        smoothing^2 psi_i - u_i + (phi_ss(P_i[phi]) - phi_inf) = 0   at every node,
        smoothing u'(T) + u(T) = 0                                   (the decaying mode),

    with the rate operator of :func:`collocation_system` (smoothing 0: R = phi - phi_ss(P), so
    d phi_ss(P) / d phi = I - its Jacobian J0). Jacobian: d/dpsi = smoothing^2 I - J0 B,
    d/dc = -J0 1; the far row F[-1] smoothing + B[-1], 1. Integration matrices have entries of
    the size of the quadrature weights, where the differentiation rows of
    :func:`~._coupled.smoothing_operator` have O(n^4 / eps^2) (eps the map's wall width): the
    residual rounds like a sum of its terms, not like their cancellation (measured: D = 3,
    p0 0.3, rate_scale 1e-3, smoothing 2, 257 nodes on a wall map of the layer width, A off by
    1.9e-9 in the differential form, see docs/methods.md). LU by LAPACK, refreshed at every
    step that shrinks by less than ``REFRESH``; stops as :func:`collocation_newton` does.
    """
    from scipy.linalg.lapack import dgetrf, dgetrs

    density = _density(model, delta_phi)
    if grid.q != 1.0:
        raise ValueError(f"the integrated smoothed equations need q = 1, not {grid.q:g}")
    local = dataclasses.replace(model, density=dataclasses.replace(density, smoothing=0.0))
    residual0, jacobian0 = collocation_system(local, grid, T)
    F, B = _integration(grid, float(T))
    n, s2 = grid.n, density.smoothing**2
    far = np.append(density.smoothing * F[-1] + B[-1], 1.0)
    # (psi, c) of the start from the equation itself, psi = (u0 - phi_ss(P[phi0]) + phi_inf) /
    # smoothing^2: at a root of the differential form (spectral's start) this is its u'' at the
    # nodes, and u = c + B psi follows u0 (u0'' by differentiation instead left the p0 law's
    # domain on a 33-node wall map: D = 3, p0 0.99, delta_phi 0.05, smoothing 0.5).
    u0 = np.asarray(phi0, dtype=float) - density.phi_inf
    state, _ = residual0(density.phi_inf + u0)
    x = np.append((u0 - (state[4] - density.phi_inf)) / s2, u0[0])

    def evaluate(x):
        u = x[n] + B @ x[:n]
        state, _ = residual0(density.phi_inf + u)
        R = np.append(s2 * x[:n] - u + (state[4] - density.phi_inf), far @ x)
        return u, state, R

    k = jacobians = 0
    step = last = np.inf
    lu = None
    fresh = converged = False
    with np.errstate(all="ignore"):  # a wild iterate shows up as a non-finite step below
        u, state, R = evaluate(x)
        while k < MAX_NEWTON:
            if lu is None:
                J0 = jacobian0(state)
                J = np.empty((n + 1, n + 1))
                J[:n, :n] = -(J0 @ B)
                J[:n, :n][np.diag_indices(n)] += s2
                J[:n, n] = -J0.sum(axis=1)
                J[n] = far
                lu = dgetrf(J, overwrite_a=True)
                jacobians += 1
                fresh = True
            delta = dgetrs(lu[0], lu[1], R)[0]
            du = delta[n] + B @ delta[:n]
            step, last = float(np.abs(du).max()), step
            if not math.isfinite(step):
                break
            x = x - delta
            k += 1
            u, state, R = evaluate(x)
            if step <= STEP_TOL or (fresh and step < STALL_TOL and step > 0.1 * last):
                converged = True
                break
            fresh = False
            if step > REFRESH * last:
                lu = None
        res = float(np.abs(R).max())
        _, Pi, A, P, target = state
        ops = _operators(grid, float(T), 0.0)
        V = A * (ops.tail @ Pi)
        floor = step if math.isfinite(step) else math.inf
    converged = converged and math.isfinite(res)
    return NewtonResult(phi=density.phi_inf + u, converged=bool(converged), iterations=k,
                        jacobians=jacobians, evaluations=(k + 1 + 2 * jacobians) * n,
                        residual=res, floor=floor, A=float(A), V=V, P=P, target=target)


@functools.lru_cache(maxsize=16)
def _integrated_operator(grid: CoupledGrid, T: float, smoothing: float
                         ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """B and the LU factors of the linear part of :func:`integral_newton`'s equations,
    [[smoothing^2 I - B, -1], [smoothing F[-1] + B[-1], 1]] (cached per grid, T, smoothing)."""
    from scipy.linalg.lapack import dgetrf

    F, B = _integration(grid, T)
    n = grid.n
    M = np.empty((n + 1, n + 1))
    M[:n, :n] = -B
    M[:n, :n][np.diag_indices(n)] += smoothing**2
    M[:n, n] = -1.0
    M[n] = np.append(smoothing * F[-1] + B[-1], 1.0)
    lu, piv, _ = dgetrf(M, overwrite_a=True)
    for arr in (lu, piv):
        arr.setflags(write=False)
    return B, lu, piv


def smoothed_deviation(grid: CoupledGrid, T: float, smoothing: float, forcing: np.ndarray) -> np.ndarray:
    """u at the nodes with u - smoothing^2 u'' = ``forcing``, u'(0) = 0, smoothing u'(T) + u(T) =
    0, in the integrated form of :func:`integral_newton` (u = c + B psi, psi = u''): Picard's
    sweep with the forcing phi_ss(P) - phi_inf (u = phi - phi_inf, r = t in grain diameters)."""
    from scipy.linalg.lapack import dgetrs

    B, lu, piv = _integrated_operator(grid, float(T), float(smoothing))
    x = dgetrs(lu, piv, np.append(-np.asarray(forcing, dtype=float), 0.0))[0]
    return x[-1] + B @ x[:-1]
