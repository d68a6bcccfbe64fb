"""The discretised coupled-dilatancy problem, shared by ``spectral``, ``picard`` and ``scipy_bvp``.

The unknown is the packing fraction phi at n Chebyshev extreme points t_i of [0, T], r = t^q
(:func:`coupled_power`: the quadrature solver's exponent, doubled without smoothing) and the
quadrature solver's truncation bound ``TRUNCATION``.
Given phi at the nodes, the rate operator P[phi] is

    ln p0 at s_j r_i:   phi(s_j r_i) = sum_k E[i, j, k] phi_k    (barycentric interpolation, t_ij =
                                                                 s_j^(1/q) t_i: same x for every T)
    ln Pi(r_i) = N_g(r_i) sum_j w_j ln p0(phi(s_j r_i))
    g(t) = q t^(a-1) Pi(t^q)  (= K dr/dt),   A = 1 / (Integral_0^T g dt + tail),   P_i = A K(r_i)
    V(r_i) = A (Integral_{t_i}^T g dt + tail)

with Clenshaw-Curtis integration and the quadrature solver's asymptotic tail beyond T. The steady
density is phi_ss(P) (``CoupledDensity.phi_ss``, the physics). Every function here takes the array
namespace ``xp`` (numpy or jax.numpy) and the law/density as objects whose fields may be traced JAX
values, so that the JAX Newton solver and the numpy Picard iteration evaluate the same equations.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Any

import numpy as np

from .._result import Solution, Stats, Status
from ..model import CoupledDensity, Model, kernel_nodes
from ._chebyshev import (
    barycentric_weights,
    cc_nodes,
    differentiation_matrix,
    interpolation_matrix,
    tail_integration_matrix,
)
from ._levels import LevelRun
from ._output import OutputGrid, finish
from ._radial import TRUNCATION, radial_power

__all__ = [
    "CoupledGrid",
    "NodeRates",
    "coupled_grid",
    "coupled_power",
    "coupled_unsupported",
    "dense_profiles",
    "finish_coupled",
    "first_guess",
    "kernel_size",
    "node_band_radii",
    "node_rates",
    "resample",
    "smoothing_operator",
    "truncation",
]


@dataclass(frozen=True, eq=False)
class CoupledGrid:
    """The T-independent operators of one discretisation (n radial nodes, m kernel nodes).

    ``x``: nodes on [-1, 1] (t = T (1 + x) / 2); ``interp``: (n, m, n) interpolation to the kernel
    points; ``w``: kernel weights; ``cum``: tail-integration matrix on [-1, 1]; ``d1``, ``d2``:
    first and second derivative on [-1, 1]; ``r_pow``: (1 + x)^(q (D - 2)) with its wall value
    replaced by 1 (the wall limit is applied separately, see :func:`node_rates`).
    """

    n: int
    m: int
    dimension: float
    kernel: str
    q: float
    a: float
    x: np.ndarray
    interp: np.ndarray
    w: np.ndarray
    cum: np.ndarray
    d1: np.ndarray
    d2: np.ndarray
    r_pow: np.ndarray


def kernel_size(kernel: str, n: int) -> int:
    """The kernel rule's size at n radial nodes: the quadrature solver's choice (1 for flat)."""
    return 1 if kernel == "flat" else max(8, (n + 1) // 2)


def coupled_power(model: Model) -> tuple[float, float]:
    """(q, a) of the collocation coordinate r = t^q, N_g = t^a.

    :func:`radial_power`'s exponent, doubled when smoothing = 0. Doubling clusters nodes at the
    wall, where the coupling has its nearest complex singularity (phi_ss(P) has a pole at
    P = -rate_scale, ln p0 one at phi = phi_max, both at r ~ -rate_scale / P'(0), a few grains
    behind the wall), and halves the node count of the unsmoothed cases. With smoothing > 0 the
    far field (phi - phi_inf ~ exp(-r/smoothing), V Gaussian-like) dominates instead, doubling
    under-resolves it and the t^(2q-1)-weighted second-derivative rows lose digits, so q stays.
    """
    q, a = radial_power(model.dimension)
    density = model.density
    if isinstance(density, CoupledDensity) and density.smoothing > 0.0:
        return q, float(a)
    return 2.0 * q, 2.0 * a


@functools.lru_cache(maxsize=32)
def coupled_grid(n: int, m: int, dimension: float, kernel: str, q: float) -> CoupledGrid:
    """The operators for n radial and m kernel nodes in r = t^q (cached per configuration)."""
    a = q * (dimension - 1.0)
    x = cc_nodes(n)
    s, w = kernel_nodes(kernel, dimension, m)
    # x of the point s_j^(1/q) t_i, independent of T; clipped against round-off outside [-1, 1].
    xs = np.clip(s[None, :] ** (1.0 / q) * (1.0 + x[:, None]) - 1.0, -1.0, 1.0)
    interp = interpolation_matrix(n, xs).reshape(n, len(s), n)
    # (1 + x)^(q (D-2)) with the wall node set to 1 (0 or infinite there: applied separately).
    r_pow = np.ones(n)
    r_pow[1:] = (1.0 + x[1:]) ** (q * (dimension - 2.0))
    for arr in (interp, r_pow):
        arr.setflags(write=False)
    return CoupledGrid(
        n=n, m=len(s), dimension=dimension, kernel=kernel, q=q, a=float(a), x=x, interp=interp,
        w=w, cum=tail_integration_matrix(n), d1=differentiation_matrix(n, 1),
        d2=differentiation_matrix(n, 2), r_pow=r_pow,
    )


def truncation(model: Model) -> float:
    """T in t = r^(1/q): ln Pi(T) <= -TRUNCATION for every phi the coupled density can reach.

    Uses the least negative ln p0 over [phi_inf - delta_phi, phi_inf] (a bound: ln p0 is monotone
    for every law here and phi stays in that range), exactly as the quadrature solver does.
    """
    lo, hi = model.density.phi_range()
    phi = np.linspace(lo, hi, 65)
    worst = float(np.max(model.p0.log_p0(phi)))
    _, a = coupled_power(model)
    return (TRUNCATION / -worst) ** (1.0 / a)


@dataclass(frozen=True)
class NodeRates:
    """The rate operator's outputs at the nodes (arrays of the namespace that computed them)."""

    A: Any
    P: Any
    V: Any
    phi_target: Any
    """phi_ss(P) at the nodes, with the wall limit of D != 2 applied."""


def node_rates(phi: Any, grid: CoupledGrid, p0: Any, density: CoupledDensity, T: Any,
               xp: Any = np, mean_log_p0: Any = None, profile: bool = True) -> NodeRates:
    """P[phi], A, V and phi_ss(P) at the nodes for the node values ``phi``.

    ``mean_log_p0`` (optional) replaces the kernel average sum_j w_j ln p0(phi(s_j r_i)), so a
    caller can differentiate through it separately (the spectral Jacobian does). With
    ``profile=False`` only the total integral is formed (V is None): the O(n^2) cumulative
    integral is not needed inside a Newton residual.
    """
    if mean_log_p0 is None:
        mean_log_p0 = mean_log_p0_at_nodes(phi, grid, p0, xp)
    t = 0.5 * T * (1.0 + grid.x)
    log_pi = t**grid.a * mean_log_p0
    g = grid.q * t ** (grid.a - 1.0) * xp.exp(log_pi)
    # The tail beyond T from the asymptote of the integrand (as in the quadrature solver).
    tail = g[-1] * T / (grid.a * TRUNCATION)
    cum = 0.5 * T * (grid.cum @ g) + tail if profile else 0.5 * T * (grid.cum[0] @ g) + tail
    A = 1.0 / (cum[0] if profile else cum)
    # r^(D-2) = (T/2)^(q (D-2)) (1 + x)^(q (D-2)); the wall node is fixed below.
    K = (0.5 * T) ** (grid.q * (grid.dimension - 2.0)) * grid.r_pow * xp.exp(log_pi)
    P = A * K
    target = density.phi_ss(P, xp)
    if grid.dimension != 2.0:
        # P(0) = 0 for D > 2 (phi = phi_inf) and infinite for D < 2 (phi = phi_inf - delta_phi).
        wall = density.phi_inf if grid.dimension > 2.0 else density.phi_inf - density.delta_phi
        at_wall = grid.x == -1.0
        target = xp.where(at_wall, wall, target)
        P = xp.where(at_wall, 0.0 if grid.dimension > 2.0 else np.inf, P)
    return NodeRates(A=A, P=P, V=A * cum if profile else None, phi_target=target)


def mean_log_p0_at_nodes(phi: Any, grid: CoupledGrid, p0: Any, xp: Any = np) -> Any:
    """sum_j w_j ln p0(phi(s_j r_i)) at the nodes, phi interpolated from the node values."""
    return p0.log_p0(interpolated(phi, grid, xp), xp) @ grid.w


def interpolated(phi: Any, grid: CoupledGrid, xp: Any = np) -> Any:
    """phi at the kernel points s_j r_i, shape (n, m)."""
    # A (n m, n) matrix product (BLAS) rather than an einsum, which numpy does not dispatch to BLAS.
    return (grid.interp.reshape(grid.n * grid.m, grid.n) @ phi).reshape(grid.n, grid.m)


def smoothing_weight(grid: CoupledGrid, T: Any) -> Any:
    """q^2 t^(2q-1) at the nodes: the factor by which :func:`smoothing_operator` rows are scaled."""
    t = 0.5 * T * (1.0 + grid.x)
    return grid.q**2 * t ** (2.0 * grid.q - 1.0)


def smoothing_operator(grid: CoupledGrid, smoothing: Any, T: Any, xp: Any = np) -> Any:
    """The matrix L of smoothing^2 phi''(r) - phi in the coordinate r = t^q (q = 1 or 2).

    With d/dr = (q t^(q-1))^-1 d/dt, phi_rr = (phi_tt - (q-1) phi_t / t) / (q^2 t^(2q-2)); rows
    are multiplied by q^2 t^(2q-1) (:func:`smoothing_weight`), so that no entry is singular at
    t = 0 (dividing by the small t of the first nodes instead costs digits):

        (L phi)_i = smoothing^2 (t phi_tt - (q-1) phi_t)_i - q^2 t_i^(2q-1) phi_i.

    The equation's regular solutions near t = 0 are 1 and t^q = r, so phi'(0) = 0 is the vanishing
    of the t^q coefficient: row 0 is d^q phi / dt^q at t = 0 (q = 1: phi'(0), q = 2: phi_tt(0)).
    Row n-1 is smoothing phi'(T) + phi(T), the decaying-mode condition. The caller sets the
    right-hand sides of rows 0 and n-1 to 0 and phi_inf.
    """
    q = grid.q
    if q not in (1.0, 2.0):
        raise ValueError(f"smoothing needs the collocation exponent q = 1 or 2, not {q:g}")
    scale = 2.0 / T
    t = 0.5 * T * (1.0 + grid.x)
    d1, d2 = scale * grid.d1, scale**2 * grid.d2
    inner = smoothing**2 * (t[1:-1, None] * d2[1:-1] - (q - 1.0) * d1[1:-1])
    inner = inner - xp.eye(grid.n)[1:-1] * smoothing_weight(grid, T)[1:-1, None]
    wall = d1[:1] if q == 1.0 else d2[:1]
    # Far end: only the decaying mode, smoothing phi'(T) + phi(T) = phi_inf. Exact where P is
    # negligible (beyond T it is below 1e-17); phi(T) = phi_inf instead would cost
    # exp(-T / smoothing) (6e-7 for smoothing = 8 grains in the 3-D cases).
    far = smoothing * d1[-1:] / (q * T ** (q - 1.0)) + xp.eye(grid.n)[-1:]
    return xp.concatenate([wall, inner, far], axis=0)


def dense_profiles(model: Model, grid: CoupledGrid, T: float, phi: np.ndarray, A: float,
                   V: np.ndarray, P: np.ndarray):
    """Callables V(r), P(r), phi(r) at any r >= 0 from a node solution (numpy).

    Inside [0, T] V, phi and P (node values ``V``, ``phi``, ``P``) are the barycentric
    interpolants in t for D >= 2 (P is as smooth in t as phi); for D < 2 P(0) is infinite and P
    is recomputed from the interpolated phi by the kernel rule instead. Beyond T phi = phi_inf,
    V follows the asymptote A g(t) t / (a |ln Pi(t)|) and P = A K (both below ~1e-17).
    """
    from scipy.interpolate import BarycentricInterpolator

    t_nodes = 0.5 * T * (1.0 + grid.x)
    bw = barycentric_weights(grid.n)
    V_interp = BarycentricInterpolator(t_nodes, V, wi=bw)
    phi_interp = BarycentricInterpolator(t_nodes, phi, wi=bw)
    s, w = kernel_nodes(model.kernel, model.dimension, grid.m)
    phi_inf = model.density.phi_far
    q, a = grid.q, grid.a

    def phi_at(r: np.ndarray) -> np.ndarray:
        tr = np.asarray(r, dtype=float) ** (1.0 / q)
        return np.where(tr <= T, phi_interp(np.minimum(tr, T)), phi_inf)

    def log_pi(r: np.ndarray) -> np.ndarray:
        return r ** (a / q) * (model.p0.log_p0(phi_at(r[..., None] * s)) @ w)

    def piecewise(r, interp, beyond):
        """interp(t) inside [0, T], beyond(r, t) outside."""
        r = np.asarray(r, dtype=float)
        tr = r ** (1.0 / q)
        inside = tr <= T
        out = np.empty_like(tr)
        out[inside] = interp(tr[inside])
        if not np.all(inside):
            out[~inside] = beyond(r[~inside], tr[~inside])
        return out

    def V_beyond(r, tr):
        with np.errstate(over="ignore", divide="ignore"):  # in logarithms: r = 1e200 gives 0
            lp = log_pi(r)
            return np.exp(lp + np.log(A * q / a) + a * np.log(tr) - np.log(-lp))

    def velocity(r: np.ndarray) -> np.ndarray:
        return piecewise(r, V_interp, V_beyond)

    def rate_kernel(r: np.ndarray) -> np.ndarray:
        r = np.asarray(r, dtype=float)
        # P(0) is infinite for D < 2; far out ln Pi = -inf, and there P = 0, not inf * 0.
        with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
            lp = log_pi(r)
            return np.where(lp > -np.inf, A * r ** (model.dimension - 2.0) * np.exp(lp), 0.0)

    if model.dimension < 2.0:
        return velocity, rate_kernel, phi_at
    P_interp = BarycentricInterpolator(t_nodes, P, wi=bw)

    def rate(r: np.ndarray) -> np.ndarray:
        return piecewise(r, P_interp, lambda r_out, _: rate_kernel(r_out))

    return velocity, rate, phi_at


def node_band_radii(velocity, rate, r_nodes: np.ndarray, V_nodes: np.ndarray,
                    levels: tuple[float, ...]) -> list[float]:
    """The r where the dense V equals each of ``levels`` (grain diameters), all at once.

    SciPy's vectorised Newton (V' = -P, from the linear interpolation between the bracketing
    nodes: a few steps), falling back to Brent's method inside the node interval should Newton
    leave it. NaN where V never falls to the level on the nodes (or is not finite).
    """
    from scipy.optimize import brentq, newton

    out = [float("nan")] * len(levels)
    if not np.all(np.isfinite(V_nodes)):
        return out
    todo, lo, hi, x0 = [], [], [], []
    for k, level in enumerate(levels):
        below = np.nonzero(V_nodes <= level)[0]
        if len(below) == 0:
            continue
        i = int(below[0])
        if i == 0:
            out[k] = 0.0
            continue
        a, b, Va, Vb = r_nodes[i - 1], r_nodes[i], V_nodes[i - 1], V_nodes[i]
        todo.append(k)
        lo.append(a)
        hi.append(b)
        x0.append(a + (b - a) * (Va - level) / (Va - Vb))
    if not todo:
        return out
    lv = np.array([levels[k] for k in todo])
    lo_a, hi_a = np.array(lo), np.array(hi)
    root = newton(lambda r: velocity(r) - lv, np.array(x0), fprime=lambda r: -rate(r),
                  tol=1e-14 * float(np.max(hi_a)), maxiter=50, full_output=True)
    x, converged = root.root, root.converged
    for j, k in enumerate(todo):
        if converged[j] and lo_a[j] <= x[j] <= hi_a[j]:
            out[k] = float(x[j])
        else:
            out[k] = float(brentq(lambda r, v=levels[k]: float(velocity(np.asarray([r]))[0]) - v,
                                  lo_a[j], hi_a[j], xtol=1e-14 * hi_a[j], rtol=1e-15))
    return out


def coupled_unsupported(model: Model) -> str | None:
    """Why a coupled-density method cannot run ``model`` (shared by spectral, picard, scipy_bvp)."""
    density = model.density
    if not isinstance(density, CoupledDensity):
        return f"the {density.name!r} density is not the coupled one (use quadrature)"
    if density.smoothing > 0.0 and radial_power(model.dimension)[0] != 1.0:
        return ("smoothing > 0 needs an integer dimension (D - 1 integer), where r is the "
                "collocation coordinate itself")
    return None


def resample(phi: np.ndarray, n_new: int) -> np.ndarray:
    """Node values on another level, by Chebyshev interpolation."""
    return _resampling(len(phi), n_new) @ np.asarray(phi)


@functools.lru_cache(maxsize=64)
def _resampling(n_old: int, n_new: int) -> np.ndarray:
    return interpolation_matrix(n_old, cc_nodes(n_new))


def first_guess(model: Model, grid: CoupledGrid, T: float) -> np.ndarray:
    """phi_ss of the uniform-p0 (phi = phi_inf) rate: the first Newton iterate."""
    density = model.density
    assert isinstance(density, CoupledDensity)
    rates = node_rates(np.full(grid.n, density.phi_inf), grid, model.p0, density, T)
    return np.asarray(rates.phi_target)


def finish_coupled(method: str, model: Model, grid: OutputGrid, T: float, run: LevelRun,
                   route: str, started: float) -> Solution:
    """Wrap a coupled solve in a :class:`Solution` (shared by spectral, picard)."""
    level, tol_text = run.level, ""
    q, _ = coupled_power(model)
    cgrid = coupled_grid(level.n, kernel_size(model.kernel, level.n), model.dimension,
                         model.kernel, q)
    if run.status is Status.max_refinements:
        tol_text = f"error estimate {run.estimate:.3g} at {level.n} nodes. "
    note = f"; {level.note}" if level.note else ""
    message = f"{tol_text}{run.status.value}{note} (route: {route}, {level.n} nodes)"
    P_nodes = level.P if level.P is not None else np.full(level.n, np.nan)
    velocity, rate, phi_at = dense_profiles(model, cgrid, T, level.phi, level.A, level.V, P_nodes)
    r_nodes = (0.5 * T * (1.0 + cgrid.x)) ** q
    r_half, r_1e = node_band_radii(velocity, rate, r_nodes, level.V, (0.5, float(np.exp(-1.0))))
    return finish(
        method=method, grid=grid, velocity=velocity, rate=rate, phi=phi_at,
        log_p0=model.p0.log_p0, A=level.A, r_scale=r_nodes[-1] / 40.0 ** (
            1.0 / (model.dimension - 1.0)),
        status=run.status, message=message, error_estimate=run.estimate,
        stats=Stats(evaluations=run.evaluations, nodes=level.n, iterations=run.iterations,
                    residual=level.residual),
        started=started,
        r_half=r_half,
        r_1e=r_1e,
    )
