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
3. for a smoothed flat-kernel coupled density at D in {2, 3}, the Green's-function integral
   equation on graded Gauss-Legendre panels (:mod:`._green`: no differentiation matrix, its
   own panel-halving estimate at most ``GREEN_TOLERANCE``), independent of every solver;
4. otherwise (coupled densities) another registered method run at rtol = 1e-15 (or the
   tightest it reaches), never the method being measured.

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
from ..model import Model
from ..numerics._output import band_radius
from ..solvers import METHODS, OutputGrid, make_solver

__all__ = ["N_POINTS", "REFERENCE_ORDER", "Reference", "closed_form", "method_reference",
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


def smoothed_reference(model: Model) -> Reference | None:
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


def reference_for(model: Model, method: str | None = None, skip: Iterable[str] = ()) -> Reference | None:
    """The best reference for ``model`` that is independent of ``method`` (None if there is
    none); ``skip``: methods not tried as the reference (see :func:`method_reference`)."""
    if model.uniform_log_p0 is not None:
        return closed_form(model)
    if model.density.prescribed:
        return prescribed_reference(model)
    green = smoothed_reference(model)
    if green is not None:
        return green
    return method_reference(model, exclude=() if method is None else (method,), skip=skip)
