"""The smoothed coupled density at non-integer D < 2 by its Green's function (no derivative matrices).

At D < 2 the collocation coordinate is r = t^q with q > 1 (D = 1.5: r = t^2), in which the
smoothing operator smoothing^2 d^2/dr^2 - 1 becomes a singular-coefficient second-order operator
whose Chebyshev differentiation matrices are ill-conditioned (condition 6e11-5e15 at 129-513
nodes) and whose truncation error is 1e3-1e4 times the coefficient tail the error estimate
reads (docs/methods.md). Here that operator is inverted exactly instead. With l = smoothing
(grain diameters), u = phi - phi_inf and f = phi_ss(P) - phi_inf (dimensionless), the problem

    l^2 u'' = u - f,   u'(0) = 0,   u(inf) = 0

is the second-kind fixed point

    u(r) = Integral_0^inf G(r, s) f(s) ds,   G(r, s) = (exp(-|r - s| / l) + exp(-(r + s) / l)) / (2 l),

(G in 1/grains; Integral_0^inf G(r, s) ds = 1, G > 0, so the map has sup-norm 1 and adds no
round-off amplification). f is the interpolant of its node values in the grid's Chebyshev
variable (analytic in t = r^(1/q), as the unsmoothed D < 2 route has it), and the integral is
split at every node: with r_k the nodes,

    I-(r_(k+1)) = exp(-(r_(k+1) - r_k) / l) I-(r_k) + Integral_(r_k)^(r_(k+1)) exp(-(r_(k+1) - s) / l) f ds
    I+(r_k)     = exp(-(r_(k+1) - r_k) / l) I+(r_(k+1)) + Integral_(r_k)^(r_(k+1)) exp(-(s - r_k) / l) f ds
    u(r_k)      = (I-(r_k) + I+(r_k) + exp(-r_k / l) I+(0)) / (2 l),

the factorisation (l d/dr - 1)(l d/dr + 1) as two first-order Volterra recursions: only
products with factors <= 1 and sums of integrals with positive kernels, so the kink of G at
s = r is exact (it falls on the panel ends) and nothing cancels. Each piece is a Gauss-Legendre
rule in t (``GAUSS_POINTS`` a panel) on panels of the kernel's exponent x = |s - r_end| / l
(``PANEL_EDGES``, up to x = 47: exp(-47) = 4e-21), in t because f is analytic in t, not in r,
at the wall; x is formed from t differences by expm1/log1p, without the cancellation of
r_end - s at r ~ 1e8 grains. The (n, n) matrix depends only on the grid, the smoothing and T
(:func:`green_operator`, cached). f beyond T is zero: P(T) < 1e-17 there.

Newton on R(phi) = (phi - phi_inf) - G (phi_ss(P[phi]) - phi_inf) = 0 with the Jacobian
I - G d phi_ss(P) / d phi (the chain rule of ``_newton.collocation_system``, A eliminated),
LU by LAPACK with chord steps as there. The error estimate is ``_levels``' coefficient tails
of V, phi and the forcing phi_ss(P) (phi = G f inherits the forcing's interpolation error times
at most the sup-norm 1 of G), plus the round-off floor of this solve (:func:`_roundoff`, in the
level's ``floor``) instead of the smoothing operator's.
"""

from __future__ import annotations

import functools
import itertools
import math
from dataclasses import dataclass

import numpy as np

from ..model import CoupledDensity, Model
from ._chebyshev import gauss_legendre, interpolation_matrix
from ._coupled import CoupledGrid, continued_level
from ._levels import Level
from ._map import NodeMap
from ._newton import DIFF_PHI, MAX_NEWTON, REFRESH, STALL_TOL, STEP_TOL, _operators
from ._radial import radial_power

__all__ = ["GreenResult", "green_level", "green_newton", "green_operator", "green_route"]

#: Panel edges in the kernel's exponent x = |s - r_end| / l, from the panel's node outwards.
PANEL_EDGES = (0.0, 1.0, 3.0, 7.0, 15.0, 31.0, 47.0)
#: Gauss-Legendre points per panel: exp(-x) on the widest panel (16 units) to ~1e-18 of its
#: largest value there.
GAUSS_POINTS = 20
#: Newton steps over which max |R| must halve (far from the root), else it gives up.
STALL_STEPS = 8
#: Halvings of a fresh Newton step that raises the residual (far from the root).
BACKTRACKS = 6
#: Random-sign samples of :func:`_roundoff` and their seed (reproducible).
ROUNDOFF_SAMPLES = 2
ROUNDOFF_SEED = 20261215


def green_route(model: Model) -> bool:
    """Whether the coupled ``model`` is solved by this module: smoothing > 0 with delta_phi != 0 at
    a non-integer D < 2 (r = t^q, q > 1). delta_phi = 0 makes the smoothing inert
    (``_coupled.inert_smoothing_removed``)."""
    density = model.density
    return (isinstance(density, CoupledDensity) and density.smoothing > 0.0
            and density.delta_phi != 0.0 and model.dimension < 2.0
            and radial_power(model.dimension)[0] != 1.0)


def _gap_left(t_end: np.ndarray, q: float, dx: np.ndarray) -> np.ndarray:
    """t_end - t where t^q = t_end^q - dx (dx <= t_end^q): the distance in t inside the node."""
    with np.errstate(divide="ignore"):  # dx = t_end^q: the wall, t = 0
        return -t_end * np.expm1(np.log1p(-dx / t_end**q) / q)


def _gap_right(t_end: np.ndarray, q: float, dx: np.ndarray) -> np.ndarray:
    """t - t_end where t^q = t_end^q + dx (t_end = 0: dx^(1/q))."""
    with np.errstate(divide="ignore", invalid="ignore"):
        out = t_end * np.expm1(np.log1p(dx / t_end**q) / q)
    return np.where(t_end > 0.0, out, dx ** (1.0 / q))


def _exponent_left(t_end: np.ndarray, q: float, gap: np.ndarray) -> np.ndarray:
    """t_end^q - (t_end - gap)^q without cancellation (gap = t_end: t_end^q)."""
    with np.errstate(divide="ignore"):
        return -(t_end**q) * np.expm1(q * np.log1p(-gap / t_end))


def _exponent_right(t_end: np.ndarray, q: float, gap: np.ndarray) -> np.ndarray:
    """(t_end + gap)^q - t_end^q without cancellation (t_end = 0: gap^q)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        out = t_end**q * np.expm1(q * np.log1p(gap / t_end))
    return np.where(t_end > 0.0, out, gap**q)


def _panels(t_end: np.ndarray, width: np.ndarray, q: float, l: float, toward_left: bool
            ) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """The rule for Integral exp(-|s - r_end| / l) f(s) ds over each node interval, f's factor
    excluded, one (interval indices k, t (k, m), weights (k, m)) per panel: Gauss-Legendre in
    the t gap from the interval's end t_end (into the interval: leftwards from its right end or
    rightwards from its left end), on the panels of ``PANEL_EDGES`` in x = |s - r_end| / l,
    clipped at the interval's width."""
    y, w = gauss_legendre(GAUSS_POINTS)
    gap_of = _gap_left if toward_left else _gap_right
    exponent_of = _exponent_left if toward_left else _exponent_right
    span = exponent_of(t_end, q, width) / l  # x at the interval's far end
    out = []
    for lo, hi in itertools.pairwise(PANEL_EDGES):
        k = np.nonzero(span > lo)[0]
        if not k.size:
            break
        te = t_end[k]
        g_lo = gap_of(te, q, l * lo)
        g_hi = np.where(span[k] > hi, gap_of(te, q, l * np.minimum(hi, span[k])), width[k])
        gap = g_lo[:, None] + (g_hi - g_lo)[:, None] * (0.5 * (1.0 + y))[None, :]
        x = exponent_of(te[:, None], q, gap) / l
        t = te[:, None] - gap if toward_left else te[:, None] + gap
        # ds = q t^(q-1) dt; dt = d gap (either direction).
        out.append((k, t, (0.5 * (g_hi - g_lo))[:, None] * w[None, :] * q * t ** (q - 1.0)
                    * np.exp(-x)))
    return out


@functools.lru_cache(maxsize=16)
def green_operator(grid: CoupledGrid, smoothing: float, T: float) -> np.ndarray:
    """G (n, n) with u_i = sum_j G_ij f_j: the Green's integral of the module docstring at the
    nodes r_i = t_i^q, t_i = T xi_i / 2, of the interpolant of f's node values (dimensionless;
    rows sum to 1 away from T). Cached per (grid, smoothing, T)."""
    n, q, l = grid.n, grid.q, float(smoothing)
    t = 0.5 * T * np.asarray(grid.xi)
    left, right = t[:-1], t[1:]
    width = right - left
    step = np.exp(-_exponent_right(left, q, width) / l)  # exp(-(r_(k+1) - r_k) / l)
    pieces = []
    for toward_left, t_end in ((True, right), (False, left)):
        M = np.zeros((n - 1, n))
        for k, tp, wp in _panels(t_end, width, q, l, toward_left):
            xi = 2.0 * tp.ravel() / T
            y = np.clip((xi if grid.node_map.identity else grid.node_map.eta(xi)) - 1.0, -1.0, 1.0)
            E = interpolation_matrix(n, y).reshape(*tp.shape, n)
            M[k] += np.einsum("km,kmj->kj", wp, E)  # k: distinct intervals within a panel
        pieces.append(M)
    M_minus, M_plus = pieces
    I_minus, I_plus = np.zeros((n, n)), np.zeros((n, n))
    for i in range(n - 1):
        I_minus[i + 1] = step[i] * I_minus[i] + M_minus[i]
    for i in range(n - 2, -1, -1):
        I_plus[i] = step[i] * I_plus[i + 1] + M_plus[i]
    r = t**q
    G = (I_minus + I_plus + np.exp(-r / l)[:, None] * I_plus[0][None, :]) / (2.0 * l)
    G.setflags(write=False)
    return G


@dataclass(frozen=True)
class GreenResult:
    """One Green's-function Newton solve: node values, A, V, P, the forcing, how it went."""

    phi: np.ndarray
    converged: bool
    iterations: int
    evaluations: int
    """ln p0 evaluations (the residuals' and the Jacobians' central differences)."""
    residual: float
    floor: float
    """The round-off level of phi: the last step or :func:`_roundoff`, the larger."""
    A: float
    V: np.ndarray
    P: np.ndarray
    target: np.ndarray
    """phi_ss(P) at the nodes (the wall limit phi_inf - delta_phi applied): the forcing."""


def green_newton(model: Model, grid: CoupledGrid, T: float, phi0: np.ndarray,
                 delta_phi: float | None = None, roundoff: bool = True) -> GreenResult:
    """Newton's method on R(phi) = (phi - phi_inf) - G (phi_ss(P[phi]) - phi_inf) (module doc).

    The rate operator (A = 1 / Integral K, P = A K, V) is ``_newton``'s, term for term; the
    Jacobian I - G diag(phi_ss'(P) P) d ln P / d phi, with d ln P / d phi = diag(t^a) Q
    diag(ln p0') - 1 (A dI Pi t^a)^T Q diag(ln p0') (Q = I for the flat kernel). Stops as
    ``collocation_newton`` does; ``floor`` is the larger of the last step and :func:`_roundoff`
    (the last step alone with ``roundoff`` False: an intermediate continuation stage). Gives up
    (not converged) when, far from the root, max |R| has not halved over ``STALL_STEPS`` steps.
    """
    from scipy.linalg.lapack import dgetrf, dgetrs

    density = model.density
    assert isinstance(density, CoupledDensity)
    dphi = density.delta_phi if delta_phi is None else float(delta_phi)
    p0, n, phi_inf, rs = model.p0, grid.n, density.phi_inf, density.rate_scale
    ops = _operators(grid, float(T), 0.0)
    G = green_operator(grid, float(density.smoothing), float(T))
    flat = grid.kernel == "flat"

    calls = 0

    def residual(phi):
        nonlocal calls
        calls += 1
        lp = p0.log_p0(phi)
        Pi = np.exp(ops.t_a * (lp if flat else grid.average @ lp))
        A = 1.0 / (ops.dI @ Pi)
        P = A * ops.K_scale * Pi
        P[0] = 0.0  # infinite at the wall for D < 2: the forcing's limit is set below
        f = -dphi * P / (P + rs)
        f[0] = -dphi
        return (Pi, A, P, f), (phi - phi_inf) - G @ f

    def jacobian(phi, state):
        Pi, A, P, _ = state
        dlp = (p0.log_p0(phi + DIFF_PHI) - p0.log_p0(phi - DIFF_PHI)) * (0.5 / DIFF_PHI)
        b = -dphi * rs * P / (P + rs) ** 2  # d f / d ln P (0 at the held wall node)
        c = A * ops.dI * Pi * ops.t_a
        Gb = G @ b
        if flat:
            J = -(G * (b * ops.t_a * dlp)[None, :]) + np.multiply.outer(Gb, c * dlp)
        else:
            J = -(G @ (b[:, None] * ops.QT)) * dlp[None, :] + np.multiply.outer(Gb, (c @ grid.average) * dlp)
        J[np.diag_indices(n)] += 1.0
        return J

    phi = np.array(phi0, dtype=float)
    k = jacobians = 0
    step = last = math.inf
    lu = None
    fresh = converged = False
    lo, hi = sorted((phi_inf, phi_inf - dphi))
    with np.errstate(all="ignore"):  # a wild iterate shows up as a non-finite step below
        state, R = residual(phi)
        norm = float(np.abs(R).max())
        norms = [norm]
        while k < MAX_NEWTON:
            if lu is None:
                lu = dgetrf(jacobian(phi, state))
                jacobians += 1
                fresh = True
            delta = dgetrs(lu[0], lu[1], R)[0]
            if not np.all(np.isfinite(delta)):
                step = math.inf
                break
            # Every solution lies in [phi_inf - delta_phi, phi_inf] (G > 0, Integral G <= 1,
            # f between -delta_phi and 0): iterates are kept there. Far from the root (a step
            # above STALL_TOL) a step that raises max |R| is not taken: after a chord step the
            # Jacobian is refreshed, after a fresh one the step is halved (up to BACKTRACKS times).
            lam = 1.0
            for _ in range(BACKTRACKS + 1):
                trial = np.clip(phi - lam * delta, lo, hi)
                trial_state, trial_R = residual(trial)
                trial_norm = float(np.abs(trial_R).max())
                if trial_norm < norm or lam * np.abs(delta).max() <= STALL_TOL or not fresh:
                    break
                lam *= 0.5
            if not fresh and not trial_norm < norm and np.abs(delta).max() > STALL_TOL:
                lu = None
                continue
            step, last = float(np.abs(trial - phi).max()), step
            phi, state, R, norm = trial, trial_state, trial_R, trial_norm
            k += 1
            norms.append(norm)
            if step <= STEP_TOL or (fresh and step < STALL_TOL and step > 0.1 * last):
                converged = True
                break
            if k > STALL_STEPS and step > STALL_TOL and norm > 0.5 * norms[-1 - STALL_STEPS]:
                break  # stalled far from the root: the caller continues in delta_phi
            fresh = False
            if step > REFRESH * last or lam < 1.0:
                lu = None
        res = float(np.abs(R).max())
        Pi, A, P, f = state
        P = P.copy()
        P[0] = np.inf  # as node_rates reports it
        V = A * (ops.tail @ Pi)
    converged = converged and math.isfinite(res) and lu is not None
    floor = math.inf if not converged else (
        max(step, _roundoff(G, lu, f, phi - phi_inf)) if roundoff else step)
    return GreenResult(phi=phi, converged=bool(converged), iterations=k,
                       evaluations=(calls + 2 * jacobians) * n, residual=res, floor=floor,
                       A=float(A), V=V, P=P, target=phi_inf + f)


def _roundoff(G: np.ndarray, lu, f: np.ndarray, u: np.ndarray) -> float:
    """The round-off of phi in the solve (a sample, as ``_coupled.smoothing_roundoff``): the
    residual u - G f rounds by about eps (|u| + |G| |f|) per row with unknown signs, and the
    solution moves by J^-1 of that (``ROUNDOFF_SAMPLES`` fixed random-sign images, J's LU)."""
    from scipy.linalg.lapack import dgetrs

    spread = np.abs(u) + np.abs(G) @ np.abs(f)
    signs = np.random.default_rng(ROUNDOFF_SEED).choice([-1.0, 1.0], (len(u), ROUNDOFF_SAMPLES))
    images = dgetrs(lu[0], lu[1], spread[:, None] * signs)[0]
    return float(np.finfo(float).eps * np.max(np.abs(images)))


def green_level(model: Model, T: float, n: int, previous: Level | None, node_map: NodeMap) -> Level:
    """One Green's-function Newton solve at n nodes (continuation in delta_phi where plain Newton
    fails, as spectral's collocation level: ``continued_level``)."""
    density = model.density
    assert isinstance(density, CoupledDensity)

    def attempt(grid, phi0, delta):
        return green_newton(model, grid, T, phi0, delta,
                            roundoff=delta is None or delta == density.delta_phi)

    return continued_level(model, T, n, previous, node_map, attempt,
                           what="Newton on the Green's-function equations")
