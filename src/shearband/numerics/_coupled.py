"""The discretised coupled-dilatancy problem, shared by ``spectral``, ``picard`` and ``scipy_bvp``.

The unknown is the packing fraction phi at n nodes t_i of [0, T], r = t^q
(:func:`coupled_power`: the quadrature solver's exponent, doubled without smoothing) and the
quadrature solver's truncation bound ``TRUNCATION``: the Chebyshev extreme points, or their image
under a clustering map (:mod:`._map`, chosen by :func:`layer_map`) with every operator acting on
the interpolant in the Chebyshev variable. The kernel rule is Gauss-Jacobi in u = s^(1/q)
(:func:`coupled_kernel_rule`).
Given phi at the nodes, the rate operator P[phi] is

    kernel average:     <ln p0>_i = sum_j w_j f(s_j r_i) = sum_k Q[i, k] ln p0(phi_k),
                        f = ln p0(phi) interpolated from the nodes (barycentric, t_ij = s_j^(1/q) t_i:
                        the same x for every T),  Q[i, k] = sum_j w_j E[i, j, k]
    ln Pi(r_i) = N_g(r_i) <ln p0>_i
    g(t) = q t^(a-1) Pi(t^q)  (= K dr/dt),   A = 1 / (Integral_0^T g dt + tail),   P_i = A K(r_i)
    V(r_i) = A (Integral_{t_i}^T g dt + tail)

with Clenshaw-Curtis integration and the quadrature solver's asymptotic tail beyond T. The steady
density is phi_ss(P) (``CoupledDensity.phi_ss``, the physics). Every function here takes the array
namespace ``xp`` (numpy or jax.numpy) and the law/density as objects whose fields may be traced JAX
values, so that the JAX continuation, the numpy Newton core (``_newton``, whose lean residual
is checked against :func:`collocation_residual` in its tests) and the Picard iteration evaluate
the same equations.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from .._result import Solution, Stats, Status
from ..model import KERNELS, CoupledDensity, Model
from ._chebyshev import (
    cc_nodes,
    interpolation_matrix,
    tail_integration_matrix,
)
from ._levels import FIRST, SIZES, Level, LevelRun, coefficient_envelope, tail_estimate
from ._map import IDENTITY, NodeMap
from ._output import OutputGrid, finish
from ._radial import TRUNCATION, max_log_p0, radial_power
from ._uniqueness import check_unique

__all__ = [
    "CoupledGrid",
    "NodeRates",
    "continued_level",
    "coupled_grid",
    "coupled_kernel_rule",
    "coupled_power",
    "coupled_unsupported",
    "dense_profiles",
    "finish_coupled",
    "first_guess",
    "inert_smoothing_removed",
    "kernel_size",
    "layer_map",
    "level_map",
    "map_note",
    "mean_log_p0_at_nodes",
    "mean_log_p0_jacobian",
    "node_band_radii",
    "node_interpolant",
    "node_rates",
    "predicted_nodes",
    "resample",
    "smoothing_operator",
    "truncation",
]


#: The most continuation steps in delta_phi tried when a plain Newton solve fails (2, 4, ...).
MAX_CONTINUATION = 32
#: Fronts wider than half this (in xi = 2 t / T in [0, 2]) get no clustering.
MAP_WIDTH = 0.1
#: The node count at which :func:`layer_map` scores its candidate maps.
SCORE_NODES = 129
#: A level's interpolant scores maps only at SCORE_NODES nodes or more, or below this estimate.
MAP_TRUST = 1e-6
#: The narrowest feature width a map is built for (a jump between local roots is narrower).
MIN_WIDTH = 1e-9
#: Samples of the profile on which :func:`layer_map` looks for a front, and the least change of
#: phi across it (a fraction of delta_phi) that makes it one.
FRONT_SAMPLES = 1025
FRONT_CHANGE = 1e-3
#: The front's half-maximum width must span this many samples, refined up to FRONT_ZOOMS times.
FRONT_RESOLVED = 16
FRONT_ZOOMS = 4
#: The node count of the proxy of :func:`predicted_nodes`, and the largest n it predicts (the
#: ladder's ``REMAP_NEED``: a level that needs more asks for a clustering map, as before).
PREDICT_NODES = 129
#: :func:`predicted_nodes` asks the proxy's tail for tol / PREDICT_MARGIN.
PREDICT_MARGIN = 10.0
#: Point sets at least this large (output grids) keep their interpolation matrix in a cache.
OUTPUT_CACHE_POINTS = 16
#: Newton steps of :func:`node_band_radii` before Brent's method takes over.
NEWTON_RADII = 50
#: The V levels of the band radii r_half and r_1e.
BAND_LEVELS = (0.5, math.exp(-1.0))
#: Interpolation points per block of rows when :func:`_kernel_average` forms Q.
KERNEL_BLOCK = 4096
#: The ratio of successive wall-term widths tried for smoothing > 0 (``_smoothed_wall_widths``).
WALL_LADDER = 3.0
#: Smoothing > 0: the wall-layer widths tried, rate_scale / A times WALL_LADDER^k, k below this
#: (a map at the layer width itself rounds off most: D = 3, p0 0.3, rate_scale 1e-3, 257 nodes,
#: A off by 7.6e-10 at 1x, 3.1e-11 at 30x the layer width).
WALL_WIDENINGS = 4
#: Random-sign samples of :func:`smoothing_roundoff`, and their fixed seed (reproducible).
ROUNDOFF_SAMPLES = 2
ROUNDOFF_SEED = 20261215
#: Bisection steps of the front sampler's local root (delta_phi / 2^16 ~ 1.5e-7 for 0.01), before
#: two secant steps inside the last bracket (to round-off where the root is simple).
LOCAL_BISECTIONS = 16


@dataclass(frozen=True, eq=False)
class CoupledGrid:
    """The T-independent operators of one discretisation (n radial nodes, m kernel nodes).

    ``x``: nodes on [-1, 1]; ``xi`` = 1 + x, computed without round-off near the wall (t = T xi / 2);
    ``node_map``: the map of the nodes (:mod:`._map`); ``average``: the (n, n) kernel average Q
    (module docstring; the identity for the flat kernel); ``s``, ``w``: the kernel rule
    (:func:`coupled_kernel_rule`); ``cum``: tail-integration matrix on [-1, 1]; ``d1``, ``d2``:
    first and second derivative on [-1, 1]; ``r_pow``: xi^(q (D - 2)) with its wall value
    replaced by 1 (the wall limit is applied separately, see :func:`node_rates`).
    """

    n: int
    m: int
    dimension: float
    kernel: str
    q: float
    a: float
    x: np.ndarray
    xi: np.ndarray
    node_map: NodeMap
    average: np.ndarray
    s: np.ndarray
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


@functools.lru_cache(maxsize=64)
def coupled_kernel_rule(kernel: str, dimension: float, m: int, q: float) -> tuple[np.ndarray, np.ndarray]:
    """Nodes s_j = u_j^q and weights w_j (sum 1) of Integral_0^1 w(s) f(s) ds, by Gauss-Jacobi in u.

    The kernel points s r_i are at t = u t_i in the collocation coordinate (r = t^q), so phi(s r)
    = phi(t u) is analytic in u wherever phi is analytic in t, whereas in s it has a branch point
    s^(1/q) at s = 0 when phi is not analytic in r itself (D < 2: phi is a function of
    r^(1/2)): a Gauss rule in s then converges only algebraically (measured: errors of 1e-7 under
    coefficient-tail estimates of 1e-12 at D = 1.5). With s = u^q,

        w(s) ds = w(u^q) q u^(q-1) du,   hemisphere: (1 - s^2)^alpha = (1 - u)^alpha phi_q(u)^alpha,
        phi_q(u) = (1 - u^(2q)) / (1 - u) > 0 analytic on [0, 1],  alpha = (D - 3) / 2,

    so Gauss-Jacobi with weight (1 - y)^alpha (1 + y)^(q-1), u = (1 + y) / 2, leaves only the
    analytic factor phi_q^alpha in the weights. The flat kernel: the single node s = 1.
    """
    from scipy.special import roots_jacobi

    if kernel not in KERNELS:
        raise ValueError(f"unknown kernel {kernel!r}; expected one of {KERNELS}")
    if kernel == "flat":
        s, w = np.ones(1), np.ones(1)
    else:
        alpha = 0.5 * (dimension - 3.0) if kernel == "hemisphere" else 0.0
        y, w = roots_jacobi(m, alpha, q - 1.0)
        u = 0.5 * (1.0 + y)
        if alpha != 0.0:
            w = w * (-np.expm1(2.0 * q * np.log(u)) / (1.0 - u)) ** alpha
        s = u**q
        w = w / w.sum()
    for arr in (s, w):
        arr.setflags(write=False)
    return s, w


@functools.lru_cache(maxsize=32)
def coupled_grid(n: int, m: int, dimension: float, kernel: str, q: float,
                 node_map: NodeMap = IDENTITY) -> CoupledGrid:
    """The operators for n radial and m kernel nodes in r = t^q (cached per configuration).

    The nodes are xi_i = g(1 + y_i) (``node_map``, :mod:`._map`; the identity by default), y_i the
    Chebyshev extreme points; every operator acts on the interpolant in y, so with
    xi' = dxi/deta:  Integral f dxi = Integral f xi' dy,  f_xi = f_y / xi',
    f_xixi = f_yy / xi'^2 - xi'' f_y / xi'^3.
    """
    a = q * (dimension - 1.0)
    # 1 + y (y the Chebyshev extreme points) without the cancellation of -cos near the wall.
    eta = 2.0 * np.sin(0.5 * np.pi * np.arange(n) / (n - 1)) ** 2
    xi = node_map.xi(eta)
    s, w = coupled_kernel_rule(kernel, dimension, m, q)
    average = _kernel_average(n, xi, node_map, s, w, q)
    cum, (d1, d2) = tail_integration_matrix(n), _differentiation(n)
    if not node_map.identity:
        dh, d2h = node_map.dh(xi), node_map.dh(xi, 2)
        dxi = 1.0 / dh  # xi'(eta)
        d2xi = -d2h * dxi**3  # xi''(eta)
        cum = cum * dxi[None, :]
        d1, d2 = d1 / dxi[:, None], d2 / dxi[:, None] ** 2 - (d2xi / dxi**3)[:, None] * d1
    # (1 + x)^(q (D-2)) with the wall node set to 1 (0 or infinite there: applied separately).
    r_pow = np.ones(n)
    r_pow[1:] = xi[1:] ** (q * (dimension - 2.0))
    x = xi - 1.0
    for arr in (average, r_pow, xi, x, cum, d1, d2):
        arr.setflags(write=False)
    return CoupledGrid(
        n=n, m=len(s), dimension=dimension, kernel=kernel, q=q, a=float(a), x=x, xi=xi,
        node_map=node_map, average=average, s=s, w=w, cum=cum, d1=d1, d2=d2, r_pow=r_pow,
    )


@functools.lru_cache(maxsize=32)
def _differentiation(n: int) -> tuple[np.ndarray, np.ndarray]:
    """(D1, D2): first and second derivative at the n Chebyshev extreme points x_k = -cos(theta_k),
    theta_k = pi k / (n - 1), of their interpolant, in the form that rounds least (Weideman &
    Reddy, ACM TOMS 26, 2000): x_i - x_j = 2 sin((theta_i + theta_j) / 2) sin((theta_i - theta_j)
    / 2) without cancellation, D1_ij = (c_i / c_j) / (x_i - x_j) (c = (2, 1, ..., 1, 2) (-1)^k),
    D2_ij = 2 D1_ij (D1_ii - 1 / (x_i - x_j)), and every diagonal the negative sum of its row
    (D 1 = 0 exactly). The same operators as ``_chebyshev.differentiation_matrix`` (from the
    coefficients, whose entries round to ~n^2 eps of their size), which cost the smoothed
    solves digits: a manufactured solution of smoothing^2 u'' - u = -f at 385 nodes solved to
    5.8e-12 with those, 4e-14 with these (4.1e-10 and 7.4e-12 on a wall map of width 1.5e-3).
    """
    k = np.arange(n)
    theta = np.pi * k / (n - 1)
    dx = 2.0 * np.sin(0.5 * (theta[:, None] + theta[None, :])) * np.sin(0.5 * (theta[:, None] - theta[None, :]))
    np.fill_diagonal(dx, 1.0)
    c = np.where((k == 0) | (k == n - 1), 2.0, 1.0) * (-1.0) ** k
    d1 = (c[:, None] / c[None, :]) / dx
    np.fill_diagonal(d1, 0.0)
    np.fill_diagonal(d1, -d1.sum(axis=1))
    d2 = 2.0 * d1 * (np.diag(d1)[:, None] - 1.0 / dx)
    np.fill_diagonal(d2, 0.0)
    np.fill_diagonal(d2, -d2.sum(axis=1))
    for arr in (d1, d2):
        arr.setflags(write=False)
    return d1, d2


def _kernel_average(n: int, xi: np.ndarray, node_map: NodeMap, s: np.ndarray, w: np.ndarray,
                    q: float) -> np.ndarray:
    """Q[i, k] = sum_j w_j E[i, j, k]: the kernel average of the interpolant of node values.

    E[i, j, :] interpolates (barycentrically, in the Chebyshev variable y) at the kernel point
    t = s_j^(1/q) t_i. Averaging f = ln p0(phi) rather than ln p0 of the averaged-over phi is
    the same kernel rule applied to the interpolant of f instead of phi: f is as analytic as
    phi (ln p0 is analytic on the density's range), so both converge at the interpolant's
    geometric rate, while Q contracts the (n, m, n) tensor once per grid: the residual and its
    Jacobian cost n^2 instead of n^2 m (D = 1.5 hemisphere, 129 nodes, m = 65). Formed in
    blocks of rows so the (n m, n) matrix never exists whole.
    """
    if len(s) == 1 and s[0] == 1.0:
        return np.eye(n)  # the flat kernel: f at the node itself
    out = np.empty((n, n))
    u = np.asarray(s) ** (1.0 / q)
    rows = max(1, KERNEL_BLOCK // len(s))
    for start in range(0, n, rows):
        block = slice(start, min(n, start + rows))
        # y of the points u_j xi_i (xi = 2 t / T), independent of T.
        ys = np.clip(node_map.eta(u[None, :] * xi[block, None]) - 1.0, -1.0, 1.0)
        E = interpolation_matrix(n, ys).reshape(ys.shape[0], len(s), n)
        out[block] = np.einsum("j,ijk->ik", w, E)
    return out


def truncation(model: Model) -> float:
    """T in t = r^(1/q): ln Pi(T) <= -TRUNCATION for every phi the coupled density can reach.

    Uses the least negative ln p0 over [phi_inf - delta_phi, phi_inf] (``max_log_p0``: a bound,
    since phi stays in that range), exactly as the quadrature solver does.
    """
    _, a = coupled_power(model)
    return (TRUNCATION / -max_log_p0(model)) ** (1.0 / a)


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
    t = 0.5 * T * grid.xi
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


def collocation_residual(phi: Any, mlp: Any, p0: Any, density: CoupledDensity, T: Any,
                         grid: CoupledGrid, smoothed: bool, xp: Any = np) -> Any:
    """The coupled collocation residual R(phi) at the n nodes, given the kernel averages ``mlp``.

    smoothing = 0:  R_i = phi_i - phi_ss(P_i[phi]);
    smoothing > 0:  the rows of :func:`smoothing_operator` (smoothing^2 phi'' - phi + phi_ss(P)
    at interior nodes, weighted by :func:`smoothing_weight`), R_0 = phi'(0), R_{n-1} =
    smoothing phi'(T) + phi(T) - phi_inf. Shared by the Newton solve and the continuation.
    """
    rates = node_rates(phi, grid, p0, density, T, xp, mean_log_p0=mlp, profile=False)
    if not smoothed:
        return phi - rates.phi_target
    # In deviations from phi_inf (L phi_inf = -w phi_inf, w = 0 on the boundary rows), so that
    # the round-off of L's O(n^4) rows scales with phi - phi_inf, not with phi (see _newton).
    weight = smoothing_weight(grid, T)[1:-1]
    zero = xp.zeros(1)
    rhs = xp.concatenate([zero, weight * (rates.phi_target[1:-1] - density.phi_inf), zero])
    return smoothing_operator(grid, density.smoothing, T, xp) @ (phi - density.phi_inf) + rhs


def mean_log_p0_at_nodes(phi: Any, grid: CoupledGrid, p0: Any, xp: Any = np) -> Any:
    """<ln p0>_i = sum_k Q[i, k] ln p0(phi_k): the kernel average at the nodes (module doc).

    The flat kernel's Q is the identity: ln p0 at the nodes itself (no n x n product).
    """
    log_p0 = p0.log_p0(phi, xp)
    return log_p0 if grid.kernel == "flat" else grid.average @ log_p0


def mean_log_p0_jacobian(dlog_p0: Any, grid: CoupledGrid) -> Any:
    """d <ln p0>_i / d phi_k = Q[i, k] ln p0'(phi_k), given ``dlog_p0`` = ln p0'(phi) at the nodes."""
    return grid.average * dlog_p0[None, :]


def smoothing_weight(grid: CoupledGrid, T: Any) -> Any:
    """q^2 t^(2q-1) at the nodes: the factor by which :func:`smoothing_operator` rows are scaled."""
    t = 0.5 * T * grid.xi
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
    t = 0.5 * T * grid.xi
    d1, d2 = scale * grid.d1, scale**2 * grid.d2
    inner = smoothing**2 * (t[1:-1, None] * d2[1:-1] - (q - 1.0) * d1[1:-1])
    inner = inner - xp.eye(grid.n)[1:-1] * smoothing_weight(grid, T)[1:-1, None]
    wall = d1[:1] if q == 1.0 else d2[:1]
    # Far end: only the decaying mode, smoothing phi'(T) + phi(T) = phi_inf. Exact where P is
    # negligible (beyond T it is below 1e-17); phi(T) = phi_inf instead would cost
    # exp(-T / smoothing) (6e-7 for smoothing = 8 grains in the 3-D cases).
    far = smoothing * d1[-1:] / (q * T ** (q - 1.0)) + xp.eye(grid.n)[-1:]
    return xp.concatenate([wall, inner, far], axis=0)


def smoothing_roundoff(grid: CoupledGrid, smoothing: float, T: float,
                       deviation: np.ndarray) -> float:
    """The round-off of phi in the differential smoothed collocation solve (a sample, not a bound).

    Used with the continuation's residual (``_coupled_branch``), which keeps the differentiation
    rows; spectral and picard solve the integrated form (``_newton.integral_newton``).

    The solves work in deviations u = phi - phi_inf at the nodes. Applying the rows of L
    (:func:`smoothing_operator`, entries O(n^4), larger on a clustered map) to u rounds row i by
    about eps (|L| |u|)_i with an unknown sign, and the solution moves by L^-1 of that. The
    estimate is the larger of ``ROUNDOFF_SAMPLES`` such images with fixed pseudo-random signs
    (Skeel's worst case eps || |L^-1| |L| |u| || was 2x-9x above them). Picard's increment does
    not see this rounding, which is nearly the same at every sweep: on a wall map (D = 3,
    smoothing 2, p0 0.3, delta_phi 0.08, rate_scale 0.01) picard ended success with increments
    of 1e-13 and A off by 2.8e-10. Measured against scipy_bvp (D = 3, smoothing 2, p0 0.3,
    delta_phi 0.01, rate_scale 1e-3, 257 nodes on wall maps of 1x and 9x the layer width): phi's
    errors 1.9e-10 and 1.4e-11, the samples 1.0e-10 and 1.4e-11.
    """
    from scipy.linalg.lapack import dgetrs

    abs_L, lu, piv = _roundoff_operator(grid, smoothing, T)
    spread = abs_L @ np.abs(deviation)
    images, _ = dgetrs(lu, piv, spread[:, None] * _roundoff_signs(grid.n))
    return float(np.finfo(float).eps * np.max(np.abs(images)))


@functools.lru_cache(maxsize=16)
def _roundoff_operator(grid: CoupledGrid, smoothing: float, T: float
                       ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """|L| and the LU factors of L for :func:`smoothing_roundoff`, once per (grid, smoothing, T),
    as the Newton operators are (the factorisation was a quarter of a warm 97-node solve)."""
    from scipy.linalg.lapack import dgetrf

    L = smoothing_operator(grid, smoothing, T)
    lu, piv, _ = dgetrf(L)
    abs_L = np.abs(L)
    for array in (abs_L, lu, piv):
        array.setflags(write=False)
    return abs_L, lu, piv


@functools.lru_cache(maxsize=16)
def _roundoff_signs(n: int) -> np.ndarray:
    """The fixed pseudo-random signs of :func:`smoothing_roundoff` at n nodes."""
    signs = np.random.default_rng(ROUNDOFF_SEED).choice([-1.0, 1.0], (n, ROUNDOFF_SAMPLES))
    signs.setflags(write=False)
    return signs


class _Evaluation:
    """The interpolation matrix from a grid's nodes to the last points asked for (t in [0, T]).

    The interpolants of one solution (V, phi, P) share one: the output assembly evaluates all
    three at the same radii, and the matrix costs far more than the products.
    """

    def __init__(self, grid: CoupledGrid, T: float) -> None:
        self.grid, self.T = grid, T
        self.t: np.ndarray | None = None
        self.E = np.empty((0, grid.n))

    def matrix(self, t: np.ndarray) -> np.ndarray:
        if self.t is None or self.t.shape != t.shape or not np.array_equal(self.t, t):
            grid = self.grid
            if len(t) >= OUTPUT_CACHE_POINTS:
                E = _output_matrix(grid.n, grid.node_map, float(self.T), t.tobytes())
            else:
                E = interpolation_matrix(grid.n, _node_y(grid.node_map, self.T, t))
            self.t, self.E = t.copy(), E
        return self.E


def _node_y(node_map: NodeMap, T: float, t: np.ndarray) -> np.ndarray:
    """The Chebyshev variable y in [-1, 1] of the points t in [0, T]."""
    xi = 2.0 * t / T
    y = (xi if node_map.identity else node_map.eta(xi)) - 1.0
    return y.clip(-1.0, 1.0)


@functools.lru_cache(maxsize=16)
def _output_matrix(n: int, node_map: NodeMap, T: float, t_bytes: bytes) -> np.ndarray:
    """The interpolation matrix to an output grid (cached: repeated solves with the same nodes,
    T and output radii, as in a sweep over rate or smoothing, build it once)."""
    E = interpolation_matrix(n, _node_y(node_map, T, np.frombuffer(t_bytes)))
    E.setflags(write=False)
    return E


def node_interpolant(grid: CoupledGrid, values: np.ndarray, T: float,
                     evaluation: _Evaluation | None = None):
    """The interpolant of node values (in the grid's Chebyshev variable y), as a function of t.

    ``evaluation``: an interpolation matrix cache shared with the other interpolants of the
    same grid and T (:class:`_Evaluation`; a new one by default).
    """
    cache = _Evaluation(grid, T) if evaluation is None else evaluation
    values = np.asarray(values, dtype=float)

    def interpolant(t):
        t = np.asarray(t, dtype=float)
        return (cache.matrix(t.ravel()) @ values).reshape(t.shape)

    return interpolant


def layer_map(model: Model, T: float, A: float, phi_of_t, forcing_of_t=None) -> NodeMap | None:
    """A node map clustered at the wall layer and/or the steepest internal front (or None).

    Candidates:

    - wall layer (D != 2): near the wall P ~ A r^(D-2), and phi_ss(P) has its
      pole where P = -rate_scale, at |t| = l = (A / rate_scale)^(1 / (q (2 - D))) on the
      imaginary axis of the collocation variable: the feature (xi = 0, eps = 2 l / T). With
      smoothing > 0 the forcing phi_ss(P) of phi'' = (phi - phi_ss(P)) / smoothing^2 has the
      same pole, and phi inherits it: widths eps WALL_LADDER^k (k < ``WALL_WIDENINGS``) are
      tried, and the ladder of :func:`_smoothed_wall_widths` alone and beside the layer;
    - front: phi_of_t (the level's profile, or for the pointwise route the exact local root at
      A), and ``forcing_of_t`` where given, sampled on [0, 2], or beyond 10 eps of the wall
      layer (the forcing's front, where P falls through rate_scale in the band's tail, beyond
      the forcing's most dilated point too); at the largest |dphi/dxi| the feature
      (xi_f, eps_f), eps_f half the half-width at half maximum of |dphi/dxi| (measured: twice
      or half that needs more nodes for the same error), when eps_f < ``MAP_WIDTH`` / 2,
      the peak is inside the sampled range and phi changes across it by more than
      ``FRONT_CHANGE`` delta_phi;
    - the wall layer and the front beyond it together.

    Each candidate and the plain nodes are scored by the Chebyshev coefficient tail of phi_of_t
    at ``SCORE_NODES`` of their nodes (the error estimate's measure), plus that of
    ``forcing_of_t`` (phi_ss(P) of the profile, smoothing > 0: the smoothed phi hides the
    forcing's layer, measured at D = 3, rate_scale 1e-3: phi's tail 8e-14 at 257 plain nodes,
    the forcing's 4.6e-6); the best wins, None when it is the plain nodes. The score settles
    what the estimates of eps cannot: a wall layer whose flank looks like a front, or a layer
    too wide to need the map.
    """
    from ._levels import coefficient_tail

    density = model.density
    assert isinstance(density, CoupledDensity)
    q, _ = coupled_power(model)
    # The profiles whose fronts get a feature: phi, and the forcing where it is given (its
    # transition where P falls through rate_scale far out is sharper than the smoothed phi's).
    profiles = [lambda xi: phi_of_t(0.5 * T * xi)]
    if forcing_of_t is not None:
        profiles.append(lambda xi: forcing_of_t(0.5 * T * xi))
    candidates, wall = [IDENTITY], None
    if model.dimension != 2.0 and np.isfinite(A) and A > 0.0:
        eps = 2.0 * (A / density.rate_scale) ** (1.0 / (q * (2.0 - model.dimension))) / T
        if eps < 1.0:
            wall = (0.0, max(eps, MIN_WIDTH))
            # Smoothed: wider wall maps too, and the forcing's front searched beyond its most
            # dilated point (the layer's algebraic flank, slope ~ 1/r^2, hides it otherwise).
            smoothed = density.smoothing > 0.0
            widths = wall[1] * WALL_LADDER ** np.arange(WALL_WIDENINGS if smoothed else 1)
            starts = [10.0 * eps] * len(profiles)
            if smoothed and forcing_of_t is not None:
                starts[-1] = max(starts[-1], _most_dilated(profiles[-1]))
            beyond = [] if eps >= 0.1 else [
                f for f in (_front(profile, start, density.delta_phi)
                            for profile, start in zip(profiles, starts, strict=True))
                if f is not None]
            for width in widths[widths < 0.5 * MAP_WIDTH] if smoothed else widths:
                layer = (0.0, float(width))
                candidates.append(NodeMap((layer,)))
                candidates.extend(NodeMap((layer, front)) for front in beyond
                                  if front[0] > 10.0 * width)
    fronts = [f for f in (_front(profile, 0.0, density.delta_phi) for profile in profiles)
              if f is not None]
    candidates.extend(NodeMap((front,)) for front in fronts)
    if density.smoothing > 0.0:
        for eps in _smoothed_wall_widths(density.smoothing, T, q):
            bend = (0.0, eps)
            candidates.append(NodeMap((bend,)))
            candidates.extend(NodeMap((bend, front)) for front in fronts if front[0] > 10.0 * eps)
            if wall is not None and eps > 10.0 * wall[1]:
                candidates.append(NodeMap((wall, bend)))
    if len(candidates) == 1:
        return None
    eta = 2.0 * np.sin(0.5 * np.pi * np.arange(SCORE_NODES) / (SCORE_NODES - 1)) ** 2
    scores = []
    for candidate in candidates:
        t = 0.5 * T * candidate.xi(eta)
        with np.errstate(all="ignore"):
            values = [np.asarray(phi_of_t(t), dtype=float)]
            if forcing_of_t is not None:
                values.append(np.asarray(forcing_of_t(t), dtype=float))
        finite = all(np.all(np.isfinite(v)) for v in values)
        scores.append(sum(coefficient_tail(v) for v in values) if finite else np.inf)
    best = candidates[int(np.argmin(scores))]
    return None if best.identity else best


def _smoothed_wall_widths(smoothing: float, T: float, q: float) -> np.ndarray:
    """The wall-term widths (in xi) :func:`layer_map` tries for smoothing > 0.

    phi'(0) = 0 bends phi over about ``smoothing`` grains at the wall (xi ~ 2 smoothing / T),
    while P, and with it phi_ss(P), falls over the band (xi ~ 2 / 40 of the domain, less when
    the truncation bound is loose: T = 9800 grains for a 100-grain band at p0 = 0.99,
    delta_phi = 0.05). No single width from these fits every cell (measured: the fewest nodes
    between 3 and 100 times the smoothing width), so a ladder from the smoothing width up by
    factors of ``WALL_LADDER`` to ``MAP_WIDTH`` / 2 goes to the score.
    """
    first = max(2.0 * smoothing ** (1.0 / q) / T, MIN_WIDTH)
    count = int(np.floor(np.log(0.5 * MAP_WIDTH / first) / np.log(WALL_LADDER))) + 1
    return first * WALL_LADDER ** np.arange(max(count, 0))


def _most_dilated(profile_of_xi) -> float:
    """The xi in [0, 2] where the sampled profile is lowest (phi_ss(P) <= phi_inf: most dilated)."""
    xi = np.linspace(0.0, 2.0, FRONT_SAMPLES)
    with np.errstate(all="ignore"):
        values = np.asarray(profile_of_xi(xi), dtype=float)
    return float(xi[int(np.nanargmin(values))]) if np.any(np.isfinite(values)) else 0.0


def _front(phi_of_xi, start: float, delta_phi: float) -> tuple[float, float] | None:
    """(xi_f, eps_f) of the steepest front of phi on [start, 2] (see :func:`layer_map`), or None.

    The samples are refined around the peak (``FRONT_SAMPLES`` points on 8 old spacings, up to
    ``FRONT_ZOOMS`` times) until its full width at half maximum spans ``FRONT_RESOLVED`` of them:
    a front near a fold can be far narrower than the first spacing.
    """
    lo_xi, hi_xi, found = start, 2.0, None
    for zoom in range(FRONT_ZOOMS + 1):
        xi = np.linspace(lo_xi, hi_xi, FRONT_SAMPLES)
        with np.errstate(all="ignore"):
            phi = np.asarray(phi_of_xi(xi), dtype=float)
        if not np.all(np.isfinite(phi)):
            return found
        slope = np.abs(np.diff(phi))  # times the uniform spacing, at the midpoints
        mid = 0.5 * (xi[1:] + xi[:-1])
        i = int(np.argmax(slope))
        above = slope > 0.5 * slope[i]
        lo = i - int(np.argmin(above[i::-1])) if not np.all(above[: i + 1]) else 0
        hi = i + int(np.argmin(above[i:])) if not np.all(above[i:]) else len(mid) - 1
        eps = max(0.25 * (mid[hi] - mid[lo]), MIN_WIDTH)
        if zoom == 0:
            # A front: a peak inside the range, narrow, across which phi changes by a visible
            # part of delta_phi (not round-off in a flat profile).
            change = abs(phi[hi] - phi[lo + 1])
            if not (0 < lo and hi < len(mid) - 1 and eps < 0.5 * MAP_WIDTH
                    and change > FRONT_CHANGE * delta_phi):
                return None
        found = (float(mid[i]), float(eps))
        step = xi[1] - xi[0]
        if hi - lo >= FRONT_RESOLVED or eps <= MIN_WIDTH:
            return found
        lo_xi, hi_xi = max(start, mid[i] - 4.0 * step), min(2.0, mid[i] + 4.0 * step)
    return found


def _local_root(model: Model, r: np.ndarray, A: float) -> np.ndarray:
    """A root of G(phi) = phi - phi_ss(A r^(D-2) exp(r^(D-1) ln p0(phi))) = 0 at each r (flat
    kernel), by ``LOCAL_BISECTIONS`` vectorised bisection steps on [phi_inf - delta_phi,
    phi_inf] (where G <= 0 on the left and >= 0 on the right), then two secant steps, each
    between the ends of the current bracket and kept inside it. For locating fronts and
    scoring maps, where the Python overhead of a general bracketed solver per call would
    dominate a solve; the wall node of D != 2 takes its limit, as in :func:`node_rates` (for
    D > 2 G vanishes at the right end, for D < 2 the limit phi_inf - delta_phi is set)."""
    density = model.density
    assert isinstance(density, CoupledDensity)
    D = model.dimension
    r = np.asarray(r, dtype=float)
    with np.errstate(all="ignore"):
        # The powers of r once, not at every step (r^(D-2) is infinite at the wall for D < 2).
        scale, size = A * r ** (D - 2.0), r ** (D - 1.0)

    def G(phi):
        return phi - density.phi_ss(scale * np.exp(size * model.p0.log_p0(phi)))

    # Every bracket has the same width at a given step, so the left end moves by that half
    # width where G(mid) < 0 and the right end is the left end plus the width.
    lo = np.full(r.shape, density.phi_inf - density.delta_phi)
    half = 0.5 * density.delta_phi
    with np.errstate(all="ignore"):
        for _ in range(LOCAL_BISECTIONS):
            np.add(lo, half, out=lo, where=G(lo + half) < 0.0)
            half *= 0.5
        hi = lo + 2.0 * half
        g_lo, g_hi = G(lo), G(hi)

        def secant():  # inside the bracket (its midpoint where the step is not finite)
            x = lo - g_lo * (hi - lo) / (g_hi - g_lo)
            return np.where(np.isfinite(x), np.clip(x, lo, hi), 0.5 * (lo + hi))

        # Each secant step takes the error e to ~|G''/2G'| e_lo e_hi.
        x = secant()
        g = G(x)
        left = g < 0.0
        lo, g_lo = np.where(left, x, lo), np.where(left, g, g_lo)
        hi, g_hi = np.where(left, hi, x), np.where(left, g_hi, g)
        root = secant()
    if D < 2.0:  # P(0) is infinite (G is not finite there): the limit phi_inf - delta_phi
        root[r == 0.0] = density.phi_inf - density.delta_phi
    return root


def level_map(model: Model, T: float, level: Level) -> NodeMap | None:
    """:func:`layer_map` for a solved level: its A, and for its profile the local root at that A
    where the equation is local (flat kernel, smoothing = 0: :func:`_local_root`), else the
    level's interpolant. None for an interpolant too coarse to score maps with (fewer than
    ``SCORE_NODES`` nodes and an error estimate above ``MAP_TRUST``: measured, a 33-node level
    of a smoothed front at p0 = 0.3 shows no front and its score picks a wall map that needs
    257 nodes where the front map needs 97).
    """

    q, _ = coupled_power(model)
    density = model.density
    assert isinstance(density, CoupledDensity)
    forcing_of_t = None
    if model.kernel == "flat" and density.smoothing == 0.0:
        def phi_of_t(t):
            return _local_root(model, np.asarray(t) ** q, level.A)
    else:
        if level.n < SCORE_NODES and tail_estimate(level)[0] > MAP_TRUST:
            return None
        grid = coupled_grid(level.n, kernel_size(model.kernel, level.n), model.dimension,
                            model.kernel, q, level.node_map)
        phi_of_t = node_interpolant(grid, level.phi, T)
        if density.smoothing > 0.0:
            forcing_of_t = _forcing(model, grid, level.A, phi_of_t)
    return layer_map(model, T, level.A, phi_of_t, forcing_of_t)


def _forcing(model: Model, grid: CoupledGrid, A: float, phi_of_t):
    """t -> phi_ss(P(t)) with P = A r^(D-2) exp(r^(D-1) sum_j w_j ln p0(phi(u_j t))), r = t^q,
    u_j = s_j^(1/q) (the grid's kernel rule): the forcing of the smoothed equation from the
    profile ``phi_of_t``, evaluated anywhere (the interpolant of smooth phi is accurate where
    that of phi_ss(P) is not)."""
    density = model.density
    assert isinstance(density, CoupledDensity)
    u = grid.s ** (1.0 / grid.q)

    def forcing(t):
        t = np.asarray(t, dtype=float)
        r = t**grid.q
        mean = model.p0.log_p0(phi_of_t(t[..., None] * u)) @ grid.w
        with np.errstate(divide="ignore", invalid="ignore"):  # D < 2: P(0) = inf
            out = density.phi_ss(A * r ** (model.dimension - 2.0) * np.exp(r ** (model.dimension - 1.0) * mean))
        return np.where(r > 0.0, out, density.phi_inf - density.delta_phi) if model.dimension < 2.0 else out

    return forcing


def map_note(level: Level) -> str:
    """The route's remark on the level's node map ("" for the identity)."""
    if level.node_map.identity:
        return ""
    return f", nodes clustered at {level.node_map.describe()}"


def dense_profiles(model: Model, grid: CoupledGrid, T: float, phi: np.ndarray, A: float,
                   V: np.ndarray, P: np.ndarray):
    """Callables V(r), P(r), phi(r) at any r >= 0 from a node solution (numpy).

    Inside [0, T] V, phi and P (node values ``V``, ``phi``, ``P``) are the barycentric
    interpolants in the grid's Chebyshev variable y (:func:`node_interpolant`) for D >= 2 (P is
    as smooth as phi); for D < 2 P(0) is infinite and P is recomputed from the interpolated phi
    by the kernel rule instead. Beyond T phi = phi_inf, V follows the asymptote
    A g(t) t / (a |ln Pi(t)|) and P = A K (both below ~1e-17). (:class:`_DenseProfiles`.)
    """
    dense = _DenseProfiles(model, grid, T, phi, A, V, P)
    return dense.velocity, dense.rate, dense.phi


class _DenseProfiles:
    """The dense V(r), P(r), phi(r) of :func:`dense_profiles` (r in grain diameters).

    The interpolants share one interpolation matrix and one product with the (n, 3) node
    values, kept for the last radii asked for: the output assembly asks for phi, V and P at the
    same radii, and the band radii's Newton steps for V and P at once (:meth:`both`).
    """

    def __init__(self, model: Model, grid: CoupledGrid, T: float, phi: np.ndarray, A: float,
                 V: np.ndarray, P: np.ndarray) -> None:
        self.model, self.grid, self.T, self.A = model, grid, T, A
        self.phi_inf = model.density.phi_far
        # For D < 2 P(0) is infinite: P is not interpolated (and inf * 0 must not enter a product).
        self.interpolated_rate = model.dimension >= 2.0
        columns = (V, phi, P) if self.interpolated_rate else (V, phi)
        self.nodes = np.stack([np.asarray(c, dtype=float) for c in columns], axis=1)
        self.evaluation = _Evaluation(grid, T)
        self.last: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None

    def _split(self, r: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(r, t = r^(1/q), t <= T, the interpolants' columns at those of the points inside)."""
        last = self.last
        if last is not None and last[0].shape == r.shape and np.array_equal(last[0], r):
            return last
        tr = r ** (1.0 / self.grid.q)
        inside = tr <= self.T
        t_in = tr.ravel() if inside.all() else tr[inside]
        values = (self.evaluation.matrix(t_in) @ self.nodes).T
        self.last = (r.copy(), tr, inside, values)
        return self.last

    def _log_pi(self, r: np.ndarray) -> np.ndarray:
        grid = self.grid
        return r ** (grid.a / grid.q) * (self.model.p0.log_p0(self.phi(r[..., None] * grid.s)) @ grid.w)

    def _rate_kernel(self, r: np.ndarray) -> np.ndarray:
        # P(0) is infinite for D < 2; far out ln Pi = -inf, and there P = 0, not inf * 0.
        with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
            lp = self._log_pi(r)
            return np.where(lp > -np.inf, self.A * r ** (self.model.dimension - 2.0) * np.exp(lp), 0.0)

    def _V_beyond(self, r: np.ndarray, tr: np.ndarray) -> np.ndarray:
        a, q = self.grid.a, self.grid.q
        with np.errstate(over="ignore", divide="ignore"):  # in logarithms: r = 1e200 gives 0
            lp = self._log_pi(r)
            return np.exp(lp + np.log(self.A * q / a) + a * np.log(tr) - np.log(-lp))

    def _piecewise(self, r, column: int, beyond) -> np.ndarray:
        """The interpolant ``column`` inside [0, T], ``beyond(r, t)`` outside."""
        r, tr, inside, values = self._split(np.asarray(r, dtype=float))
        if values.shape[1] == tr.size:
            return values[column].reshape(r.shape)
        out = np.empty(r.shape)
        out[inside] = values[column]
        outside = ~inside
        out[outside] = beyond(r[outside], tr[outside])
        return out

    def velocity(self, r: np.ndarray) -> np.ndarray:
        return self._piecewise(r, 0, self._V_beyond)

    def phi(self, r: np.ndarray) -> np.ndarray:
        return self._piecewise(r, 1, lambda r_out, _: np.full(r_out.shape, self.phi_inf))

    def rate(self, r: np.ndarray) -> np.ndarray:
        if not self.interpolated_rate:
            return self._rate_kernel(np.asarray(r, dtype=float))
        return self._piecewise(r, 2, lambda r_out, _: self._rate_kernel(r_out))

    def both(self, r: np.ndarray) -> np.ndarray:
        """(V(r), P(r)) for radii inside [0, T], D >= 2 (the band radii's Newton steps)."""
        values = self._split(np.asarray(r, dtype=float))[3]
        return values[::2]


def node_band_radii(velocity, rate, r_nodes: np.ndarray, V_nodes: np.ndarray,
                    levels: tuple[float, ...], both=None,
                    P_nodes: np.ndarray | None = None) -> list[float]:
    """The r where the dense V equals each of ``levels`` (grain diameters), all at once.

    Newton's method on V(r) - level = 0 with V' = -P, vectorised over the levels, started from
    the root of the cubic Hermite interpolant of (V, -P) between the bracketing nodes when
    ``P_nodes`` is given (error ~h^4 max|d4V/dr4| / 384, h the node spacing), else from the
    linear one. It stops when a step is below 1e-14 r_max, or when the quadratic convergence of
    the last two steps predicts the next one below that (|dx_k|^3 <= tol |dx_(k-1)|^2 after a
    100x shrink). Brent's method inside the node interval takes over where Newton leaves it or
    does not settle. ``both`` (optional): r -> (V(r), P(r)) in one evaluation, for the steps.
    NaN where V never falls to the level on the nodes (or is not finite).
    """
    out = [math.nan] * len(levels)
    if not np.isfinite(V_nodes).all():
        return out
    todo, lo, hi, x0 = [], [], [], []
    for k, level in enumerate(levels):
        below = V_nodes <= level
        i = int(below.argmax())
        if not below[i]:
            continue
        if i == 0:
            out[k] = 0.0
            continue
        a, b, Va, Vb = r_nodes[i - 1 : i + 1].tolist() + V_nodes[i - 1 : i + 1].tolist()
        todo.append(k)
        lo.append(a)
        hi.append(b)
        s = (Va - level) / (Va - Vb)
        if P_nodes is not None:
            s = _hermite_root(b - a, Va, Vb, -float(P_nodes[i - 1]), -float(P_nodes[i]), level, s)
        x0.append(a + (b - a) * s)
    if not todo:
        return out
    lv = np.array([levels[k] for k in todo])
    x = np.array(x0)
    tol = 1e-14 * max(hi)
    converged, last = False, None
    with np.errstate(all="ignore"):  # a step out of the band shows up as non-finite: Brent
        for _ in range(NEWTON_RADII):
            V, P = both(x) if both is not None else (velocity(x), rate(x))
            dx = (V - lv) / P
            x = x + dx
            if not np.isfinite(x).all():
                break
            size = np.abs(dx)
            if (size <= tol).all() or (last is not None and (size <= 0.01 * last).all()
                                       and (size**3 <= tol * last**2).all()):
                converged = True
                break
            last = size
    for j, k in enumerate(todo):
        if converged and lo[j] <= x[j] <= hi[j]:
            out[k] = float(x[j])
        else:
            from scipy.optimize import brentq

            out[k] = float(brentq(lambda r, v=levels[k]: float(velocity(np.asarray([r]))[0]) - v,
                                  lo[j], hi[j], xtol=1e-14 * hi[j], rtol=1e-15))
    return out


def _hermite_root(h: float, Va: float, Vb: float, Da: float, Db: float, level: float,
                  s: float) -> float:
    """s in [0, 1] where the cubic Hermite interpolant of values (Va, Vb) and slopes (Da, Db)
    on an interval of length h equals ``level`` (four Newton steps from ``s``; ``s`` itself
    when they leave [0, 1] or meet a non-finite value)."""
    start = s
    for _ in range(4):
        s2, s3 = s * s, s * s * s
        H = ((2 * s3 - 3 * s2 + 1) * Va + (s3 - 2 * s2 + s) * h * Da + (3 * s2 - 2 * s3) * Vb
             + (s3 - s2) * h * Db)
        dH = ((6 * s2 - 6 * s) * (Va - Vb) + (3 * s2 - 4 * s + 1) * h * Da
              + (3 * s2 - 2 * s) * h * Db)
        if dH == 0.0 or not math.isfinite(H) or not math.isfinite(dH):
            return start
        s -= (H - level) / dH
        if not 0.0 <= s <= 1.0:
            return start
    return s


def coupled_unsupported(model: Model) -> str | None:
    """Why a coupled-density method cannot run ``model`` (shared by spectral, picard, scipy_bvp)."""
    density = model.density
    if not isinstance(density, CoupledDensity):
        return f"the {density.name!r} density is not the coupled one (use quadrature)"
    if (density.smoothing > 0.0 and density.delta_phi != 0.0 and model.dimension > 2.0
            and radial_power(model.dimension)[0] != 1.0):
        return ("smoothing > 0 needs an integer dimension or D < 2 (where it is solved by its "
                "Green's function, _smoothed_green), not a non-integer D > 2")
    return None


def inert_smoothing_removed(model: Model) -> tuple[Model, str]:
    """``model`` with smoothing 0 when delta_phi = 0, and the route note saying so.

    With delta_phi = 0, phi_ss(P) = phi_inf at every rate, and phi = phi_inf is the one solution of
    smoothing^2 phi'' = phi - phi_inf with phi'(0) = 0 and phi(inf) = phi_inf, whatever the
    smoothing (grains): the smoothed and the unsmoothed models have the same solution, the
    uniform-p0 one. Solving the unsmoothed one skips the smoothing operator, which at D < 2
    (r = t^2) has no honest error estimate (``coupled_unsupported``).
    """
    density = model.density
    if not (isinstance(density, CoupledDensity) and density.smoothing > 0.0
            and density.delta_phi == 0.0):
        return model, ""
    unsmoothed = dataclasses.replace(model, density=dataclasses.replace(density, smoothing=0.0))
    return unsmoothed, "; delta_phi = 0: phi = phi_inf, so the smoothing is inert and dropped"


def resample(phi: np.ndarray, n_new: int, old_map: NodeMap = IDENTITY,
             new_map: NodeMap = IDENTITY) -> np.ndarray:
    """Node values on another level (and node map), by Chebyshev interpolation in y."""
    return _resampling(len(phi), n_new, old_map, new_map) @ np.asarray(phi)


@functools.lru_cache(maxsize=64)
def _resampling(n_old: int, n_new: int, old_map: NodeMap, new_map: NodeMap) -> np.ndarray:
    if old_map == new_map:
        return interpolation_matrix(n_old, cc_nodes(n_new))
    eta = 2.0 * np.sin(0.5 * np.pi * np.arange(n_new) / (n_new - 1)) ** 2
    return interpolation_matrix(n_old, np.clip(old_map.eta(new_map.xi(eta)) - 1.0, -1.0, 1.0))


def first_guess(model: Model, grid: CoupledGrid, T: float) -> np.ndarray:
    """phi_ss of the uniform-p0 (phi = phi_inf) rate: the first Newton iterate."""
    density = model.density
    assert isinstance(density, CoupledDensity)
    rates = node_rates(np.full(grid.n, density.phi_inf), grid, model.p0, density, T, profile=False)
    return np.asarray(rates.phi_target)


def continued_level(model: Model, T: float, n: int, previous: Level | None, node_map: NodeMap,
                    attempt: Any, what: str = "Newton") -> Level:
    """One Newton level of a coupled collocation at n nodes, with continuation in delta_phi.

    ``attempt(grid, phi0, delta_phi)`` (delta_phi None: the model's own) returns a Newton result
    (``phi``, ``converged``, ``iterations``, ``evaluations``, ``residual``, ``A``, ``V``, ``P``,
    ``floor``, ``target``). It starts from ``previous`` resampled on this level's nodes, or from
    :func:`first_guess`; where that fails, from phi_inf over 2, 4, ..., ``MAX_CONTINUATION``
    stages of delta_phi, each stage started from the last (shared by spectral's collocation
    level and the Green's-function level at D < 2).
    """
    density = model.density
    assert isinstance(density, CoupledDensity)
    q, _ = coupled_power(model)
    grid = coupled_grid(n, kernel_size(model.kernel, n), model.dimension, model.kernel, q, node_map)
    guess = (first_guess(model, grid, T) if previous is None
             else resample(previous.phi, n, previous.node_map, node_map))
    iterations = evaluations = 0

    def counted(phi0, delta):
        nonlocal iterations, evaluations
        out = attempt(grid, phi0, delta)
        iterations += out.iterations
        evaluations += out.evaluations
        return out

    out = counted(guess, None)
    note, steps = "", 2
    while not out.converged and steps <= MAX_CONTINUATION:
        phi = np.full(n, density.phi_inf)
        for frac in np.arange(1, steps + 1) / steps:
            out = counted(phi, frac * density.delta_phi)
            phi = out.phi
            if not out.converged:
                break
        if out.converged:
            note = f"Newton needed continuation in delta_phi over {steps} steps"
        steps *= 2
    if not out.converged:
        return Level(n, out.phi, np.nan, np.full(n, np.nan), False, iterations, evaluations,
                     out.residual,
                     note=(f"{what} did not converge at {n} nodes (residual {out.residual:.3g}), "
                           f"not even with continuation in delta_phi over {MAX_CONTINUATION} steps"),
                     node_map=node_map)
    return Level(n, out.phi, out.A, out.V, True, iterations, evaluations, out.residual,
                 floor=out.floor, note=note, P=out.P, node_map=node_map, target=out.target)


def predicted_nodes(model: Model, T: float, tol: float, max_nodes: int) -> int:
    """The n of the first level, predicted from the uniform state (``run_levels``' ``first``).

    The proxy is the state the first guess starts from: p0 uniform at phi_inf, whose closed form
    (MODEL.md) V = exp(N_g ln p0), P = A r^(D-2) V, A = -(D-1) ln p0(phi_inf), and phi_ss(P)
    (phi_ss(0) = phi_inf, phi_ss(inf) = phi_inf - delta_phi at the wall) are taken at
    ``PREDICT_NODES`` plain Chebyshev nodes of t in [0, T], r = t^q, with Chebyshev coefficients
    c_k(V) and c_k(phi_ss) (dimensionless). The prediction is the least n of ``SIZES`` from
    ``FIRST`` on whose tail estimate, built as ``tail_estimate``'s (phi = phi_ss for the proxy,
    so that term twice),

        10 max_{k >= n - max(3, n/8)} (|c_k(V)| + 2 |c_k(phi_ss)|)  <=  tol / PREDICT_MARGIN,

    capped at ``PREDICT_NODES`` and ``max_nodes``. The coupled profile's coefficients fall more
    slowly than the proxy's (the dilated layer feeds back on the rate), hence the margin. Measured
    on the stability grid's 456 collocation cells (coupled, delta_phi > 0, not the pointwise
    route): the prediction was the old ladder's second level (the first after ``FIRST``) on 375,
    between it and the last level before any remap on 42, above that on 18, below the second
    on 21; with margin 1, 37 below. A low prediction costs a level, a high one a larger first
    solve: neither decides acceptance, which stays with the estimate.
    """
    density = model.density
    assert isinstance(density, CoupledDensity)
    cap = min(PREDICT_NODES, max_nodes)
    if cap <= FIRST:
        return cap
    q, a = coupled_power(model)
    D = model.dimension
    t = 0.5 * T * (1.0 + cc_nodes(PREDICT_NODES))
    log_p0 = float(model.p0.log_p0(np.float64(density.phi_inf)))
    V = np.exp(t**a * log_p0)
    with np.errstate(divide="ignore", invalid="ignore"):  # D < 2: P(0) = inf, set below
        target = density.phi_ss(-(D - 1.0) * log_p0 * t ** (q * (D - 2.0)) * V)
    if D < 2.0:
        target[0] = density.phi_inf - density.delta_phi
    env = coefficient_envelope(np.stack([V, target], axis=1), np.array([1.0, 2.0]))
    bound = tol / PREDICT_MARGIN
    return next((n for n in SIZES if FIRST <= n < cap and 10.0 * env[n - max(3, n // 8)] <= bound),
                cap)


def finish_coupled(method: str, model: Model, grid: OutputGrid, T: float, run: LevelRun,
                   route: str, started: float) -> Solution:
    """Wrap a coupled solve in a :class:`Solution` (shared by spectral, picard).

    Both solve the smoothed equations in the integrated form (``_newton.integral_newton``,
    ``_newton.smoothed_deviation``), whose rounding the solver's own floor (Newton's last step,
    Picard's increment) shows: no round-off sample of the differentiation rows
    (:func:`smoothing_roundoff`, which the continuation's differential residual still needs).
    """
    level, tol_text = run.level, ""
    q, _ = coupled_power(model)
    cgrid = coupled_grid(level.n, kernel_size(model.kernel, level.n), model.dimension,
                         model.kernel, q, level.node_map)
    density = model.density
    assert isinstance(density, CoupledDensity)
    status, estimate = run.status, run.estimate
    if status is Status.max_refinements and not tol_text:
        tol_text = f"error estimate {estimate:.3g} at {level.n} nodes. "
    note = f"; {level.note}" if level.note else ""
    message = f"{tol_text}{status.value}{note} (route: {route}, {level.n} nodes)"
    P_nodes = level.P if level.P is not None else np.full(level.n, np.nan)
    dense = _DenseProfiles(model, cgrid, T, level.phi, level.A, level.V, P_nodes)
    velocity, rate, phi_at = dense.velocity, dense.rate, dense.phi
    r_nodes = (0.5 * T * cgrid.xi) ** q
    # Every band radius is bracketed by nodes, inside [0, T], where V and P are the node
    # interpolants (for D < 2 P(0) is infinite: P from the kernel rule, dense_profiles): each
    # Newton step evaluates both with one interpolation matrix.
    interpolated = dense.interpolated_rate
    r_half, r_1e = node_band_radii(velocity, rate, r_nodes, level.V, BAND_LEVELS,
                                   dense.both if interpolated else None,
                                   P_nodes if interpolated else None)
    solution = finish(
        method=method, grid=grid, velocity=velocity, rate=rate, phi=phi_at,
        log_p0=model.p0.log_p0, A=level.A, r_scale=r_nodes[-1] / 40.0 ** (
            1.0 / (model.dimension - 1.0)),
        status=status, message=message, error_estimate=estimate,
        stats=Stats(evaluations=run.evaluations, nodes=level.n, iterations=run.iterations,
                    residual=level.residual),
        started=started,
        r_half=r_half,
        r_1e=r_1e,
    )
    # A non-unique steady state is reported as such, whatever the run found.
    return check_unique(solution, model, r_nodes)
