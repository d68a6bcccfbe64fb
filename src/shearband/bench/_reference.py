"""Reference solutions the benchmarks measure errors against.

In order of preference:

1. the closed form V = p0^(r^(D-1)), A = -(D-1) ln p0, where p0 is uniform;
2. for a prescribed density, an independent quadrature: scipy's vectorised tanh-sinh rule
   (:func:`scipy.integrate.tanhsinh`) in the variable u = N_g = r^(D-1), in which
   ``A^-1 = Integral_0^inf K dr = Integral_0^inf Pi(r(u)) du / (D-1)`` has no wall singularity for
   any D, on the segments between the 100 error points (so V at each point is a sum of positive
   pieces), with a graded composite kernel rule (:func:`graded_kernel_rule`, which resolves the
   density's layer at s ~ length / r however wide the band). It shares only the model's formulas with
   the solvers: not their variable, rule, truncation or refinement;
3. for a coupled density with the flat kernel and no smoothing (a unique local root), the
   pointwise reference (:func:`pointwise_reference`): phi(r) the bracketed root of
   phi = phi_ss(A K(r, phi)) at each node of an adaptive composite Gauss-Legendre rule in
   u = r^(D-1), and A by Brent's method on A Integral K dr = 1. It shares no route with the
   methods (no Chebyshev nodes, map, truncation or Newton of theirs), only the model's formulas;
4. for a smoothed flat-kernel coupled density at D in {2, 3}, the Green's-function integral
   equation on graded Gauss-Legendre panels (:func:`green_reference`, :mod:`._green`: no
   differentiation matrix, its own panel-halving estimate at most ``GREEN_TOLERANCE``),
   independent of every solver; at D < 2, ``solve_bvp`` in t (:func:`smoothed_reference`);
5. otherwise (the other coupled densities, or where 3. and 4. do not reach their accuracy)
   another registered method run at rtol = 1e-15 (or the tightest it reaches), never the
   method being measured.

Every reference is reported on ``N_POINTS`` fixed radii from the wall to where V_ref = 1e-10.
"""

from __future__ import annotations

import functools
import itertools
import math
from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from .._result import Solution, Status
from ..model import CoupledDensity, Model
from ..numerics._output import band_radius
from ..solvers import METHODS, OutputGrid, make_solver

__all__ = ["N_POINTS", "POINT_ACCURACY", "REFERENCE_ORDER", "Reference", "closed_form",
           "green_reference", "method_reference", "pointwise_applies", "pointwise_reference",
           "prescribed_reference", "reference_for", "smoothed_reference"]

N_POINTS = 100
#: The band ends, for the error points, where V_ref falls to this.
V_END = 1e-10
#: Registered methods tried as references where there is no closed form, most trusted first.
#: Only methods that reach 1e-12 are candidates: a reference must be at least two orders
#: tighter than the tightest benchmarked point it checks (pypde, second order, cannot be one).
#: scipy_bvp comes last: on the 3-D cells where spectral and picard stop at estimates ~2e-11
#: (257 nodes) it reaches 1e-13 in 1-2 s, which left those cells with no reference before.
REFERENCE_ORDER = ("quadrature", "spectral", "picard", "diffrax", "scipy_bvp")
#: Tolerances tried for a method reference, tightest first.
REFERENCE_TOLERANCES = (1e-14, 1e-13, 1e-12)
#: Per-method overrides: scipy_bvp at 1e-14 exhausted 60,790 mesh nodes in 26 s (4th order).
METHOD_TOLERANCES = {"scipy_bvp": (1e-13, 1e-12)}
#: ... its mesh cap as a reference (the unsmoothed references it gives need a few thousand nodes).
METHOD_OPTIONS = {"scipy_bvp": {"max_mesh": 20_000}}
#: Smoothed models: scipy_bvp at 1e-12 only. On the smoothed 3-D cells at p0 = 0.3 it failed at
#: 1e-13 and 1e-12 after 28-37 s each with 20,000 nodes (load ~11); one attempt is kept. Since
#: spectral solves the smoothed equations in deviations from phi_inf, spectral and picard reach
#: 1e-12 on most smoothed cells, and scipy_bvp at 1e-12 gives the reference on all but 3 of the
#: other 20 of the 128 smoothed flat cells (s4-sm's run of the map's pipeline on them).
SMOOTHED_TOLERANCES = {"scipy_bvp": (1e-12,)}
#: The graded kernel rule: Gauss-Legendre panels [s/4, s] from S_MIN up to 1/2, PANEL_NODES each,
#: and a panel [1/2, 1] of END_NODES in which 1 - s = v^k absorbs the hemisphere's (1 - s)^((D-3)/2).
#: (Not Gauss-Jacobi: scipy's roots_jacobi is off by ~1e-13 in the moments for D = 1.5, and by
#: 1e-13 to 5e-13 beyond ~150 nodes for D = 2.)
S_MIN, PANEL_NODES, END_NODES = 1e-14, 16, 48
#: The largest self-estimate (A relative, V absolute) at which the Green's-function reference
#: of a smoothed cell is used; above it the method references are tried.
GREEN_TOLERANCE = 1e-13


def graded_kernel_rule(kernel: str, dimension: float, s_min: float = S_MIN) -> tuple[np.ndarray, np.ndarray]:
    """Nodes and weights (sum 1) of Integral_0^1 w(s) f(s) ds for a kernel w, graded toward s = 0.

    At large r the density's layer at the wall occupies s < length / r, which a single Gauss
    rule on [0, 1] (nodes no closer to 0 than ~1/n^2) does not see once r >> n^2 length; the
    geometric panels resolve it down to ``s_min`` (features of length s_min r and longer).
    """
    from scipy.special import roots_jacobi, roots_legendre

    if kernel == "flat":
        return np.ones(1), np.ones(1)
    alpha = 0.5 * (dimension - 3.0) if kernel == "hemisphere" else 0.0
    x, w = roots_legendre(PANEL_NODES)
    edges = [0.0, *np.geomspace(s_min, 0.5, int(np.ceil(np.log(0.5 / s_min) / np.log(4.0))) + 1)]
    s_parts, w_parts = [], []
    for a, b in itertools.pairwise(edges):
        s_p = a + (b - a) * 0.5 * (1.0 + x)
        s_parts.append(s_p)
        w_parts.append(0.5 * (b - a) * w * (1.0 - s_p**2) ** alpha)
    # [1/2, 1]: 1 - s = v^k with an integer k that makes m = k (alpha + 1) an integer turns
    # (1 - s)^alpha ds into k v^(m-1) dv: the end singularity of the hemisphere weight (D < 3)
    # becomes a polynomial factor, and Gauss-Legendre in v is exact for it.
    k = next((k for k in range(1, 9) if abs(k * (alpha + 1.0) - round(k * (alpha + 1.0))) < 1e-12), None)
    if k is None:  # an irrational-looking D: Gauss-Jacobi, good to ~1e-13
        y, wy = roots_jacobi(END_NODES, alpha, 0.0)
        s_end = 0.5 + 0.25 * (1.0 + y)
        w_end = 0.25 * wy * 0.25**alpha * (1.0 + s_end) ** alpha
    else:
        m = round(k * (alpha + 1.0))
        v_end = 0.5 ** (1.0 / k)
        y, wy = roots_legendre(END_NODES)
        v = 0.5 * v_end * (1.0 + y)
        s_end = 1.0 - v**k
        w_end = 0.5 * v_end * wy * k * v ** (m - 1) * (1.0 + s_end) ** alpha
    s_parts.append(s_end)
    w_parts.append(w_end)
    s_all, w_all = np.concatenate(s_parts), np.concatenate(w_parts)
    return s_all, w_all / w_all.sum()


@dataclass(frozen=True)
class Reference:
    """A reference profile: A, and V at the error points r (grain diameters)."""

    r: np.ndarray
    V: np.ndarray
    A: float
    label: str
    """How it was computed (written to the CSV)."""
    method: str | None = None
    """The registered method used, or None (closed form or tanh-sinh)."""
    tolerance: float = 0.0
    """The rtol it was run at (0 for the closed form)."""

    def errors(self, A: float, V: np.ndarray) -> tuple[float, float]:
        """(|A/A_ref - 1|, max |V - V_ref|); inf where the solution is not finite."""
        err_A = abs(A / self.A - 1.0) if math.isfinite(A) else math.inf
        V = np.asarray(V, dtype=float)
        err_V = float(np.max(np.abs(V - self.V))) if np.all(np.isfinite(V)) else math.inf
        return err_A, err_V


def closed_form(model: Model) -> Reference:
    """The paper's exact solution for a uniform p0."""
    log_p0 = model.uniform_log_p0
    if log_p0 is None:
        raise ValueError("no closed form: p0 is not uniform")
    dm1 = model.dimension - 1.0
    r_end = (math.log(V_END) / log_p0) ** (1.0 / dm1)
    r = np.linspace(0.0, r_end, N_POINTS)
    return Reference(r=r, V=np.exp(r**dm1 * log_p0), A=-dm1 * log_p0, label="closed form")


def prescribed_reference(model: Model) -> Reference:
    """tanh-sinh quadrature in u = r^(D-1) (see the module docstring)."""
    from scipy.integrate import tanhsinh

    if not model.density.prescribed:
        raise ValueError(f"the {model.density.name!r} density is not prescribed")
    dm1 = model.dimension - 1.0
    lo, hi = model.density.phi_range()
    m = model.p0.log_p0(np.linspace(lo, hi, 257))
    m_max, m_min = float(np.max(m)), float(np.min(m))
    # Pi(r(u)) <= exp(u m_max): beyond u_max it is below 1e-300 and contributes nothing.
    u_max = 700.0 / -m_max
    # Density features down to 1e-3 grain diameters are resolved at the largest radius reached.
    r_top = u_max ** (1.0 / dm1)
    s_k, w_k = graded_kernel_rule(model.kernel, model.dimension, max(S_MIN, min(1e-3 / r_top, 1e-3)))

    def f(u: np.ndarray) -> np.ndarray:
        r = u ** (1.0 / dm1)
        mean = model.p0.log_p0(model.density.phi(r[..., None] * s_k)) @ w_k
        return np.exp(u * mean)

    def integrate(a: np.ndarray, b: np.ndarray, atol: float = 0.0) -> tuple[np.ndarray, int]:
        res = tanhsinh(f, a, b, rtol=1e-15, atol=atol, maxlevel=12)
        return res.integral, int(np.count_nonzero(res.status != 0))

    total, bad = integrate(np.zeros(1), np.full(1, u_max))
    # The end of the band: the first of a geometric ladder of u where V <= V_END. The tails are
    # only compared with V_END: an absolute tolerance of 1e-3 V_END total is ample (at rtol
    # 1e-15 alone the tiny far tails ran tanh-sinh to its last level: 27 of 34 s at D = 1.5).
    u_c = (-math.log(V_END) / -m_min) * np.geomspace(0.05, 40.0, 64)
    u_c = u_c[u_c < u_max]
    tails, _ = integrate(u_c, np.full_like(u_c, u_max), 1e-3 * V_END * float(total[0]))
    below = np.nonzero(tails / total[0] <= V_END)[0]
    u_end = float(u_c[below[0]] if below.size else u_c[-1])
    r = np.linspace(0.0, u_end ** (1.0 / dm1), N_POINTS)
    u = r**dm1
    # V is checked in absolute terms: each of the N_POINTS pieces to 1e-17 of the total keeps
    # V's error below 1e-15.
    pieces, bad_pieces = integrate(u, np.append(u[1:], u_max), 1e-17 * float(total[0]))
    V_unnorm = np.cumsum(pieces[::-1])[::-1]
    total_all = V_unnorm[0]
    note = "" if bad + bad_pieces == 0 else f"; {bad + bad_pieces} segments short of rtol 1e-15"
    label = (f"tanh-sinh (scipy) in u = r^(D-1), rtol 1e-15, {s_k.size}-point graded kernel rule{note}")
    return Reference(r=r, V=V_unnorm / total_all, A=dm1 / total_all, label=label)


#: The pointwise reference (:func:`pointwise_reference`): Gauss-Legendre nodes per panel in u.
POINT_NODES = 16
#: A panel is halved while its sum and the sum of its two halves differ by more than this
#: fraction of the whole integral ...
POINT_PANEL_TOL = 1e-17
#: ... up to this many panels (a jump between the branches of a non-unique root never settles).
POINT_MAX_PANELS = 8000
#: The reference is used where A (relative) and V change by at most this when every panel is halved.
POINT_ACCURACY = 1e-13
#: The rule ends at u = POINT_TAIL / -ln p0_max: beyond it Pi < e^-46 whatever phi, and the rest of
#: the integral is below 1e-19 of it.
POINT_TAIL = 46.0


def pointwise_applies(model: Model) -> bool:
    """Whether :func:`pointwise_reference` can solve ``model``: a coupled density with the flat
    kernel and no smoothing (phi then solves a scalar equation at each r)."""
    density = model.density
    return (isinstance(density, CoupledDensity) and model.kernel == "flat"
            and density.smoothing == 0.0)


def _local_root(model: Model, u: np.ndarray, A: float) -> np.ndarray:
    """phi solving phi = phi_ss(P), P = A u^((D-2)/(D-1)) exp(u ln p0(phi)), at each u > 0.

    (That is P = A r^(D-2) Pi with u = r^(D-1) = N_g, Pi = p0^u: the flat kernel.) Bisection on
    the bracket [min, max] of phi_inf and phi_inf - delta_phi, where h(phi) = phi - phi_ss(P(phi))
    is <= 0 at the lower end and >= 0 at the upper one, to adjacent floating-point numbers: with a
    unique root, its correctly rounded value to an ulp or two, whatever the slope.
    """
    density = model.density
    assert isinstance(density, CoupledDensity)
    D = model.dimension
    lo, hi = density.phi_range()
    pre = A * u ** ((D - 2.0) / (D - 1.0))
    a, b = np.full(u.shape, lo), np.full(u.shape, hi)
    width = 2.0 * np.spacing(max(abs(lo), abs(hi)))
    for _ in range(80):
        m = 0.5 * (a + b)
        below = m < density.phi_ss(pre * np.exp(u * model.p0.log_p0(m)))
        a, b = np.where(below, m, a), np.where(below, b, m)
        if float(np.max(b - a, initial=0.0)) <= width:
            break
    return 0.5 * (a + b)


def _panel_rule(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Legendre nodes and weights on the panels [a, b], ``POINT_NODES`` each, shape
    (panels, nodes)."""
    from scipy.special import roots_legendre

    x, w = roots_legendre(POINT_NODES)
    half = 0.5 * (b - a)[:, None]
    return a[:, None] + half * (1.0 + x), half * w


def _panel_sums(model: Model, a: np.ndarray, b: np.ndarray, A: float) -> np.ndarray:
    """Integral of Pi(u) = exp(u ln p0(phi(u))) over each panel [a, b] (K dr = Pi du / (D-1))."""
    u, w = _panel_rule(a, b)
    return np.sum(w * np.exp(u * model.p0.log_p0(_local_root(model, u, A))), axis=1)


def _solve_A(model: Model, edges: np.ndarray, guess: float | None = None) -> float | None:
    """A with A Integral_0^inf K dr = 1 on the panel rule (Brent), or None without a sign change.

    The bracket: A lies between its uniform values -(D-1) ln p0 at the ends of the phi bracket
    (K lies between theirs), widened 1 %; or guess (1 +- 1e-6) when it brackets the root.
    """
    from scipy.optimize import brentq

    dm1 = model.dimension - 1.0
    u, w = _panel_rule(edges[:-1], edges[1:])
    ends = [-dm1 * float(model.p0.log_p0(np.float64(p))) for p in model.density.phi_range()]

    def mismatch(A: float) -> float:
        return A * float(np.sum(w * np.exp(u * model.p0.log_p0(_local_root(model, u, A))))) / dm1 - 1.0

    brackets = [(0.99 * min(ends), 1.01 * max(ends))]
    if guess is not None:
        brackets.insert(0, (guess * (1.0 - 1e-6), guess * (1.0 + 1e-6)))
    for a, b in brackets:
        f_a, f_b = mismatch(a), mismatch(b)
        if np.isfinite(f_a) and np.isfinite(f_b) and f_a * f_b <= 0.0:
            return float(brentq(mismatch, a, b, xtol=1e-18 * b, rtol=8.9e-16, maxiter=200))
    return None


def _adapt(model: Model, edges: np.ndarray, A: float) -> np.ndarray | None:
    """The panels, halved where a panel's sum and its halves' differ by more than
    ``POINT_PANEL_TOL`` of the total (None beyond ``POINT_MAX_PANELS``). Only new panels are
    checked again: A is fixed, so an accepted panel stays accepted."""
    a, b = edges[:-1], edges[1:]
    total = float(np.sum(_panel_sums(model, a, b, A)))
    accepted_a, accepted_b = [], []
    while a.size:
        mid = 0.5 * (a + b)
        whole = _panel_sums(model, a, b, A)
        halves = _panel_sums(model, a, mid, A) + _panel_sums(model, mid, b, A)
        # A panel too narrow to halve is accepted as it is.
        bad = (np.abs(whole - halves) > POINT_PANEL_TOL * total) & (mid > a) & (mid < b)
        accepted_a.append(a[~bad])
        accepted_b.append(b[~bad])
        a, b = np.concatenate([a[bad], mid[bad]]), np.concatenate([mid[bad], b[bad]])
        if sum(x.size for x in accepted_a) + a.size > POINT_MAX_PANELS:
            return None
    return np.union1d(np.concatenate(accepted_a), np.concatenate(accepted_b))


def _profile(model: Model, edges: np.ndarray, u_points: np.ndarray,
             guess: float) -> tuple[float, np.ndarray] | None:
    """(A, V at u_points) on the panel rule; u_points must be edges of it."""
    A = _solve_A(model, edges, guess)
    if A is None:
        return None
    pieces = _panel_sums(model, edges[:-1], edges[1:], A)
    above = np.append(np.cumsum(pieces[::-1])[::-1], 0.0)  # Integral from each edge to the end
    return A, A * above[np.searchsorted(edges, u_points)] / (model.dimension - 1.0)


def pointwise_reference(model: Model, r: np.ndarray | None = None) -> Reference | None:
    """The pointwise reference of a flat-kernel, unsmoothed coupled model (None where it does
    not reach ``POINT_ACCURACY``, or where the local equation has several roots at its nodes),
    V at the radii ``r`` (grain diameters, ascending; default ``N_POINTS`` from the wall to
    where V = ``V_END``).

    In u = r^(D-1) = N_g (grains; K dr = Pi du / (D-1), no wall singularity for any D > 1):

        phi(u) = phi_ss(A u^((D-2)/(D-1)) Pi(u)),  Pi(u) = exp(u ln p0(phi(u)))  (bisection)
        A Integral_0^U Pi du / (D-1) = 1   (Brent on A),   V(r) = A Integral_u(r)^U Pi du / (D-1)

    U = ``POINT_TAIL`` / -ln p0_max. The rule: composite Gauss-Legendre, ``POINT_NODES`` per panel,
    panels graded geometrically toward u = 0 (the wall layer of width ~ rate_scale / A at D > 2,
    phi there a function of u^(1/(D-1)) A / rate_scale, down to 1e-24 band widths) and uniform
    beyond, halved adaptively at the solution's A (:func:`_adapt`: a sharp front of phi, near a
    fold of the local equation, gets panels as narrow as it needs). The estimate: A and V
    recomputed with every panel halved; the finer result is returned, its tolerance that change.
    """
    from ..model._coupled import local_root_count

    if not pointwise_applies(model):
        raise ValueError("the pointwise reference needs a coupled density, the flat kernel and smoothing 0")
    dm1 = model.dimension - 1.0
    lo, hi = model.density.phi_range()
    log_p0_max = float(np.max(model.p0.log_p0(np.linspace(lo, hi, 257))))
    u_band = 1.0 / -log_p0_max
    edges = np.concatenate([[0.0], np.geomspace(1e-24 * u_band, u_band, 41),
                            np.linspace(u_band, POINT_TAIL * u_band, 91)[1:]])
    A = _solve_A(model, edges)
    for _ in range(2):  # adapt at a rough A, then once more at the A of the adapted rule
        adapted = None if A is None else _adapt(model, edges, A)
        if adapted is None:
            return None
        edges = adapted
        A = _solve_A(model, edges, A)
    if A is None:
        return None
    u_nodes = _panel_rule(edges[:-1], edges[1:])[0].ravel()
    if np.any(local_root_count(model, u_nodes[u_nodes > 0.0] ** (1.0 / dm1), A, 0.0) > 1):
        return None
    if r is None:
        # The error points: from the wall to where V = V_END (log V interpolated between edges).
        profile = _profile(model, edges, edges, A)
        if profile is None:
            return None
        V_edges = profile[1]
        k = int(np.argmax(V_edges <= V_END))
        t = math.log(V_END / V_edges[k - 1]) / math.log(V_edges[k] / V_edges[k - 1])
        r = np.linspace(0.0, (edges[k - 1] + t * (edges[k] - edges[k - 1])) ** (1.0 / dm1), N_POINTS)
    r = np.asarray(r, dtype=float)
    u_points = np.minimum(r**dm1, edges[-1])
    edges = np.union1d(edges, u_points)
    coarse = _profile(model, edges, u_points, A)
    fine = _profile(model, np.union1d(edges, 0.5 * (edges[1:] + edges[:-1])), u_points, A)
    if coarse is None or fine is None:
        return None
    est = max(abs(fine[0] / coarse[0] - 1.0), float(np.max(np.abs(fine[1] - coarse[1]))))
    if not est <= POINT_ACCURACY:
        return None
    return Reference(r=r, V=fine[1], A=fine[0], tolerance=max(est, np.finfo(float).eps),
                     label=(f"pointwise root + adaptive Gauss-Legendre in u = r^(D-1) "
                            f"({edges.size - 1} panels; change {est:.1e} when halved)"))


def green_reference(model: Model) -> Reference | None:
    """The Green's-function reference of a smoothed flat-kernel coupled cell (:mod:`._green`),
    or None where it does not apply, breaks down or estimates itself above ``GREEN_TOLERANCE``."""
    from . import _green

    if not _green.supports(model):
        return None
    try:
        solution, estimate = _green.smoothed_reference_solution(model)
    except (RuntimeError, FloatingPointError):
        return None
    if not estimate <= GREEN_TOLERANCE:
        return None
    r = np.linspace(0.0, band_radius(solution.velocity, V_END, 1.0), N_POINTS)
    return Reference(r=r, V=solution.velocity(r), A=solution.A,
                     label=(f"Green's-function integral equation, {solution.panels.r.size} "
                            f"Gauss-Legendre panel nodes, self-estimate {estimate:.1e}"))


def method_reference(model: Model, exclude: Iterable[str] = (), skip: Iterable[str] = ()) -> Reference | None:
    """Another registered method at the tightest tolerance it reaches, or None when none can.

    A candidate is retried at the next looser tolerance only after it ran out of resolution or
    iterations (``max_refinements``, ``max_iterations``): a breakdown (non-finite values, a
    divergence, an exception) is not a matter of tolerance, and the stability map's smoothed
    3-D cells spent up to 70 s per attempt on a shooting that ended ``nonfinite`` at every one.
    ``skip``: methods not tried either (the stability map's, whose default run broke down).
    """
    excluded = set(exclude) | set(skip)
    names = [n for n in REFERENCE_ORDER if n in METHODS]
    for name in names:
        if name in excluded or METHODS[name].unsupported(model) is not None:
            continue
        tolerances = METHOD_TOLERANCES.get(name, REFERENCE_TOLERANCES)
        if getattr(model.density, "smoothing", 0.0) > 0.0:
            tolerances = SMOOTHED_TOLERANCES.get(name, tolerances)
        for rtol in tolerances:
            sol = _attempt(model, name, rtol)
            if sol is None:  # a reference candidate that breaks is simply not used
                break
            if not sol.success:
                if sol.status in (Status.max_refinements, Status.max_iterations):
                    continue
                break
            r_end = band_radius(sol.velocity, V_END, sol.r_1e if math.isfinite(sol.r_1e) else 1.0)
            if not math.isfinite(r_end):
                break
            r = np.linspace(0.0, r_end, N_POINTS)
            short = "" if rtol <= REFERENCE_TOLERANCES[0] else " (less than two orders tighter than the sweep's 1e-13)"
            return Reference(r=r, V=sol.velocity(r), A=sol.A, method=name, tolerance=rtol,
                             label=f"{name} at rtol={rtol:.0e}{short}")
    return None


@functools.lru_cache(maxsize=32)
def _attempt(model: Model, name: str, rtol: float) -> Solution | None:
    """One candidate solve (None if it raised), kept: a cell's shared reference and the
    reference of the method it came from try the same candidates on the same model."""
    try:
        options = {"rtol": rtol, "atol": 1e-3 * rtol, **METHOD_OPTIONS.get(name, {})}
        return make_solver(name, options).solve(model, OutputGrid(r=(0.0,)))
    except Exception:
        return None


#: The smoothed D < 2 reference: solve_bvp's tolerance, its mesh cap, and its end of the band
#: (ln Pi <= -SMOOTHED_TRUNCATION: the solvers' bound is 40, so the end is not shared).
#: Tolerances tried, tightest first (1e-11 where 1e-12 runs out of mesh, as the smoothed 2-D and
#: 3-D cells' scipy_bvp references do).
SMOOTHED_BVP_TOLS, SMOOTHED_BVP_NODES, SMOOTHED_TRUNCATION = (1e-12, 1e-11), 40_000, 45.0
#: The fractions of delta_phi of its continuation stages (where the direct solve fails).
SMOOTHED_CONTINUATION = (0.25, 0.5, 0.75)


def smoothed_reference(model: Model, tolerances: Iterable[float] = SMOOTHED_BVP_TOLS) -> Reference | None:
    """The smoothed coupled density at D < 2 (flat kernel) by ``scipy.integrate.solve_bvp`` in
    t = r^(1/q) (r = t^q, N_g = t^a, ``radial_power``: D = 1.5 is r = t^2, N_g = t), with
    u = phi - phi_inf, chi = du/dr and A a parameter:

        dV/dt   = -A q t^(a-1) Pi,   Pi = exp(t^a ln p0(phi_inf + u))
        du/dt   = q t^(q-1) chi
        dchi/dt = q t^(q-1) (u - f) / smoothing^2,   f = -delta_phi A Pi / (A Pi + rate_scale t^(q-a))
        V(0) = 1,  chi(0) = 0,  V(T) = 0,  smoothing chi(T) + u(T) = 0   (the decaying mode)

    (P = A t^(a-q) Pi is infinite at the wall for D < 2, f is not). T: ln Pi(T) <= -45 for every
    phi in the density's range. An independent discretisation of the spectral Green's-function
    route's equations (4th-order collocation on its own adaptive mesh, no Chebyshev operator,
    no kernel of G), at the first of ``tolerances`` solve_bvp reaches (None: none). Bench only (the stability map's
    reference for these cells, and the tests'), checked against the closed form at delta_phi = 0.
    """
    from scipy.integrate import solve_bvp

    from ..model import CoupledDensity
    from ..numerics._radial import max_log_p0, radial_power

    density = model.density
    if not (isinstance(density, CoupledDensity) and density.smoothing > 0.0
            and model.kernel == "flat" and model.dimension < 2.0):
        raise ValueError("smoothed_reference: a smoothed coupled density at D < 2 with the flat "
                         "kernel expected")
    q, a = radial_power(model.dimension)
    l2, dphi, rs = density.smoothing**2, density.delta_phi, density.rate_scale
    phi_inf, law = density.phi_inf, model.p0
    T = (SMOOTHED_TRUNCATION / -max_log_p0(model)) ** (1.0 / a)

    def attempt(tol, t, y, p, delta):
        def rhs(t, y, p):
            _, u, chi = y
            A = p[0]
            Pi = np.exp(t**a * law.log_p0(phi_inf + u))
            f = -delta * A * Pi / (A * Pi + rs * t ** (q - a))
            w = q * t ** (q - 1.0)
            return np.vstack([-A * q * t ** (a - 1.0) * Pi, w * chi, w * (u - f) / l2])

        def bc(y0, yT, p):
            return np.array([y0[0] - 1.0, y0[2], yT[0], density.smoothing * yT[2] + yT[1]])

        with np.errstate(all="ignore"):
            return solve_bvp(rhs, bc, t, y, p=p, tol=tol, max_nodes=SMOOTHED_BVP_NODES)

    def start(t):
        # The uniform state at phi_inf: V closed form, u from the unsmoothed forcing.
        log_p0 = float(law.log_p0(np.float64(phi_inf)))
        A0 = -(model.dimension - 1.0) * log_p0
        Pi0 = np.exp(t**a * log_p0)
        u0 = -dphi * A0 * Pi0 / (A0 * Pi0 + rs * t ** (q - a))
        return t, np.vstack([Pi0, u0, np.zeros_like(t)]), [A0]

    def solve(tol, mesh):
        t, y0, p0 = start(mesh)
        sol = attempt(tol, t, y0, p0, dphi)
        if sol.status != 2:
            return sol
        # A singular collocation Jacobian from the uniform start (the strongest fronts):
        # continuation in delta_phi at a loose tolerance, each stage from the last.
        x, y, p = t, y0, p0
        for frac in SMOOTHED_CONTINUATION:
            stage = attempt(1e-6, x, y, p, frac * dphi)
            if stage.status != 0:
                return stage
            x, y, p = stage.x, stage.y, stage.p
        return attempt(tol, x, y, p, dphi)

    # Start meshes, tried in turn: uniform (a mesh graded to the wall as t = T s^2 ran out of
    # 150,000 nodes at tol 1e-12 refining next to the wall, p0 0.3, where the uniform one needs
    # 8,000), and uniform plus geometric from t = 0.01 (the uniform one of 2,001 points misses
    # the wall layer at p0 = 0.99, T ~ 1e4: a singular Jacobian at every stage).
    meshes = (np.linspace(0.0, T, 2001),
              np.unique(np.concatenate([[0.0], np.geomspace(1e-2, T, 1500), np.linspace(0.0, T, 1000)])))
    found = next(((tol, sol) for tol in tolerances for mesh in meshes
                  if (sol := solve(tol, mesh)).status == 0), None)
    if found is None:
        return None
    tol, sol = found
    A = float(sol.p[0])
    V_of_t = sol.sol
    # The end of the error points: V = V_END, on the solution's own mesh.
    V_mesh = sol.y[0]
    below = np.nonzero(V_mesh <= V_END)[0]
    t_end = float(sol.x[below[0]]) if below.size else float(sol.x[-1])
    r = np.linspace(0.0, t_end**q, N_POINTS)
    V = V_of_t(r ** (1.0 / q))[0]
    return Reference(r=r, V=V, A=A, label=(f"solve_bvp in t = r^(1/{q:g}) at tol {tol:.0e} "
                                             f"({sol.x.size} mesh nodes)"), tolerance=tol)


def reference_for(model: Model, method: str | None = None, skip: Iterable[str] = ()) -> Reference | None:
    """The best reference for ``model`` that is independent of ``method`` (None if there is
    none); ``skip``: methods not tried as the reference (see :func:`method_reference`)."""
    if model.uniform_log_p0 is not None:
        return closed_form(model)
    if model.density.prescribed:
        return prescribed_reference(model)
    if pointwise_applies(model):
        ref = pointwise_reference(model)
        if ref is not None:
            return ref
    if (getattr(model.density, "smoothing", 0.0) > 0.0 and model.dimension < 2.0
            and model.kernel == "flat"):
        return smoothed_reference(model)
    green = green_reference(model)
    if green is not None:
        return green
    return method_reference(model, exclude=() if method is None else (method,), skip=skip)
