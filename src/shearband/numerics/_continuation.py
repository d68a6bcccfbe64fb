"""Pseudo-arclength continuation of F(x, lambda) = 0: predictor, corrector, step size, folds.

A branch is a curve y(s) = (x(s), lambda(s)) of solutions of n equations F(x, lambda) = 0 in n + 1
unknowns, parametrised by the arclength s of the weighted norm

    ||y||_w^2 = wx |x|^2 + wl lambda^2        (wx = 1 / (n x_scale^2), wl = 1 / lambda_scale^2)

so that both parts are O(1) over a branch. One step from a point y_k with unit tangent t_k:

    predictor  y_p = y_k + ds t_k
    corrector  Newton on  F(x, lambda) = 0,  <t_k, y - y_p>_w = 0     (the bordered Jacobian
               [[F_x, F_lambda], [wx t_x^T, wl t_lambda]])
    tangent    [[F_x, F_lambda], [wx t_k,x^T, wl t_k,lambda]] t = (0, 1), normalised, t.t_k > 0

The step ds adapts to the predictor's miss d = ||y - y_p||_w: ds <- ds clip(sqrt(miss / d), 1/2, 2),
capped at ``max_step``, and is halved when the corrector fails, moves farther than ds / 2 or turns
the tangent by more than ~25 degrees. A fold (a turning point in lambda) is where the tangent's
lambda component t_lambda changes sign; it is located by Newton's method on the extended system

    F(x, lambda) = 0,   F_x(x, lambda) v = 0,   <c, v> = 1          (2 n + 1 unknowns x, lambda, v)

whose Jacobian needs the second derivative F_xx v, taken exactly by forward-mode autodiff.

Stability: the linearised evolution M dy/dt = F_x y (``mass`` M, so that the transient equation is
M dx/dt = F(x)); the leading eigenvalue is the largest real part of the finite generalised
eigenvalues of (F_x, M). Everything here is dimensionless; the units are those of the problem.
"""

from __future__ import annotations

import enum
import functools
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .._interrupt import check as check_interrupt
from .._jax import jax_modules

__all__ = [
    "BranchEnd",
    "BranchPoint",
    "ContinuationSettings",
    "Discretisation",
    "Fold",
    "follow",
    "leading_eigenvalue",
]

#: The corrector stops when its largest step (x, and lambda relative to max(1, |lambda|)) is below
#: this, or when a step below STALL_TOL shrinks by less than 10x (the round-off floor).
STEP_TOL = 1e-13
STALL_TOL = 1e-9
MAX_CORRECTOR = 12
#: A step is rejected when the new tangent makes an angle with the old one whose cosine is below this.
MIN_COSINE = 0.9


class BranchEnd(enum.Enum):
    """How a branch ended. The value is the message a user reads."""

    completed = "The branch reached the target value."
    max_steps = "The step limit was reached before the target value. Try a larger max_steps or step."
    step_too_small = ("The corrector failed even at the smallest step: the branch cannot be followed "
                      "further (a singular Jacobian, a branch point, or a solution that ceases to exist).")
    left_interval = ("The branch turned back and left the interval between the start and target values "
                     "(it does not reach the target from this start).")
    max_refinements = ("The error estimate exceeded the tolerance at the largest allowed node count. "
                       "Try a larger max_nodes or a looser rtol.")
    start_failed = "The starting point could not be solved."

    @property
    def success(self) -> bool:
        return self is BranchEnd.completed


@dataclass(frozen=True)
class ContinuationSettings:
    """Step control (all steps in the weighted arclength, where a branch spans O(1)).

    ``step``: the first step; ``max_step``, ``min_step``: its bounds; ``miss``: the predictor miss
    the step is adapted to; ``max_steps``: accepted and rejected steps together; ``tol``: the
    error estimate each point must meet (atol + rtol of the case).
    """

    step: float = 0.05
    max_step: float = 0.1
    min_step: float = 1e-7
    miss: float = 1e-3
    max_steps: int = 200
    tol: float = 1e-10
    stability: bool = False


@dataclass(frozen=True)
class Compiled:
    """The jitted pieces of one discretisation (see :func:`compiled`)."""

    advance: Callable
    jacobian: Callable
    fold: Callable


@dataclass(frozen=True, eq=False)
class Discretisation:
    """One problem F(x, lambda) = 0 at a fixed size n, and how to refine it.

    ``residual(x, lam, params)`` and ``jacobian(x, lam, params) -> (F_x, F_lambda)``: JAX-traceable
    functions, ``params`` a pytree of the problem's other (fixed) parameters, so that one compiled
    set of functions serves every problem of the same shape (cached by ``key``);
    ``x_scale``: the size of the variation of x along a branch; ``mass``: the matrix M of the
    transient equation M dx/dt = F (None: no stability); ``estimate(x, lam, floor)``: the
    discretisation error of a solution (0 for an exact problem); ``refine(x, lam)``: the next finer
    discretisation for a solution (x, lam) that misses the tolerance, or None; ``transfer(x,
    finer)``: x moved onto ``finer``; ``key``: a hashable identity of ``residual`` and ``jacobian``
    (the compile cache's key); ``label``: the problem's own description of this discretisation
    (e.g. its node map), for the caller.
    """

    n: int
    residual: Callable
    jacobian: Callable
    key: Any
    params: Any = None
    x_scale: float = 1.0
    mass: np.ndarray | None = None
    estimate: Callable[[np.ndarray, float, float], float] = lambda x, lam, floor: 0.0
    refine: Callable[[np.ndarray, float], Discretisation | None] = lambda x, lam: None
    transfer: Callable[[np.ndarray, Discretisation], np.ndarray] = lambda x, finer: x
    label: Any = None


@dataclass(frozen=True, eq=False)
class BranchPoint:
    """One solution on a branch: x, lambda, the unit tangent (weighted norm) and how it was found."""

    x: np.ndarray
    lam: float
    tangent: np.ndarray
    disc: Discretisation
    kind: str = "regular"
    """``regular``, ``fold`` (a located turning point) or ``end`` (the target value)."""
    estimate: float = 0.0
    floor: float = 0.0
    eigenvalue: float = float("nan")
    """Leading eigenvalue of the linearised transient equation (NaN: not computed)."""


@dataclass(frozen=True)
class Fold:
    """A turning point: lambda*, the point itself and how it was located."""

    point: BranchPoint
    located: bool
    """True when Newton's method on the extended system converged (else: secant estimate)."""
    iterations: int


@dataclass
class Trace:
    """What :func:`follow` found: the points, the folds, the end and the step statistics."""

    points: list[BranchPoint] = field(default_factory=list)
    folds: list[Fold] = field(default_factory=list)
    end: BranchEnd = BranchEnd.completed
    message: str = ""
    accepted: int = 0
    rejected: int = 0
    corrector_iterations: int = 0


@functools.lru_cache(maxsize=32)
def _compiled(key: Any, residual: Callable, jacobian: Callable) -> Compiled:
    """Every function takes the problem's ``params`` as its last argument."""
    jax, jnp = jax_modules()

    def bordered(x, lam, b, p):
        Jx, Jl = jacobian(x, lam, p)
        return jnp.concatenate([jnp.concatenate([Jx, Jl[:, None]], axis=1), b[None, :]], axis=0)

    def advance(y_pred, b, wx, wl, p):
        """Newton on F = 0, b.(y - y_pred) = 0 from y_pred, then the tangent with the same border
        row b (unit in the weighted norm): (y, tangent, iterations, converged, last step)."""

        def step(y):
            x, lam = y[:-1], y[-1]
            rhs = jnp.concatenate([residual(x, lam, p), (b @ (y - y_pred))[None]])
            delta = jnp.linalg.solve(bordered(x, lam, b, p), -rhs)
            size = jnp.maximum(jnp.max(jnp.abs(delta[:-1])),
                               jnp.abs(delta[-1]) / jnp.maximum(1.0, jnp.abs(y[-1])))
            return y + delta, size

        def cond(state):
            _, k, last, prev = state
            stalled = (last < STALL_TOL) & (last > 0.1 * prev)
            return (k < MAX_CORRECTOR) & (last > STEP_TOL) & ~stalled & jnp.isfinite(last)

        def body(state):
            y, k, last, _ = state
            y, new = step(y)
            return y, k + 1, new, last

        one = jnp.asarray(1.0)
        y, k, last, prev = jax.lax.while_loop(cond, body, (y_pred, 0, one, one))
        ok = ((last <= STEP_TOL) | ((last < STALL_TOL) & (last > 0.1 * prev))) & jnp.all(jnp.isfinite(y))
        z = jnp.linalg.solve(bordered(y[:-1], y[-1], b, p), jnp.zeros(y.shape[0]).at[-1].set(1.0))
        return y, z / jnp.sqrt(wx * z[:-1] @ z[:-1] + wl * z[-1] ** 2), k, ok, last

    def jac(y, p):
        return jacobian(y[:-1], y[-1], p)

    def extended(z, c, p):
        n = c.shape[0]
        x, lam, v = z[:n], z[n], z[n + 1:]
        Jv = jax.jvp(lambda u: residual(u, lam, p), (x,), (v,))[1]
        return jnp.concatenate([residual(x, lam, p), Jv, (c @ v - 1.0)[None]])

    ext_jac = jax.jacfwd(extended)

    def fold(z0, c, p):
        """Newton on the extended system from z0 = (x, lam, v): (z, iterations, converged)."""

        def cond(state):
            _, k, last, prev = state
            stalled = (last < STALL_TOL) & (last > 0.1 * prev)
            return (k < 2 * MAX_CORRECTOR) & (last > STEP_TOL) & ~stalled & jnp.isfinite(last)

        def body(state):
            z, k, last, _ = state
            delta = jnp.linalg.solve(ext_jac(z, c, p), -extended(z, c, p))
            n = c.shape[0]
            size = jnp.maximum(jnp.max(jnp.abs(delta[:n])),
                               jnp.abs(delta[n]) / jnp.maximum(1.0, jnp.abs(z[n])))
            return z + delta, k + 1, size, last

        one = jnp.asarray(1.0)
        z, k, last, prev = jax.lax.while_loop(cond, body, (z0, 0, one, one))
        ok = ((last <= STEP_TOL) | ((last < STALL_TOL) & (last > 0.1 * prev))) & jnp.all(jnp.isfinite(z))
        return z, k, ok

    return Compiled(advance=jax.jit(advance), jacobian=jax.jit(jac), fold=jax.jit(fold))


def compiled(disc: Discretisation) -> Compiled:
    """The jitted corrector-and-tangent, Jacobian and fold Newton of ``disc`` (cached by its key)."""
    return _compiled(disc.key, disc.residual, disc.jacobian)


def leading_eigenvalue(J: np.ndarray, mass: np.ndarray) -> float:
    """max Re mu over the finite generalised eigenvalues of J v = mu M v (the growth rate)."""
    from scipy.linalg import eigvals

    with np.errstate(all="ignore"):  # a singular M gives infinite eigenvalues, dropped here
        mu = eigvals(J, mass)
    mu = mu[np.isfinite(mu)]
    return float(np.max(mu.real)) if mu.size else float("nan")


class _Weights:
    def __init__(self, disc: Discretisation, lam_scale: float):
        self.wx = 1.0 / (disc.n * disc.x_scale**2)
        self.wl = 1.0 / lam_scale**2

    def dot(self, a: np.ndarray, b: np.ndarray) -> float:
        return float(self.wx * a[:-1] @ b[:-1] + self.wl * a[-1] * b[-1])

    def border(self, t: np.ndarray) -> np.ndarray:
        """The arclength row: b.y = <t, y>_w."""
        return np.concatenate([self.wx * t[:-1], self.wl * t[-1:]])


def _run(fns: Compiled, disc: Discretisation, weights: _Weights, y_pred: np.ndarray, b: np.ndarray,
         t_prev: np.ndarray, trace: Trace) -> tuple[np.ndarray, np.ndarray, bool, float]:
    """One corrector solve and tangent, the tangent oriented along ``t_prev``."""
    y, t, k, ok, last = fns.advance(y_pred, b, weights.wx, weights.wl, disc.params)
    trace.corrector_iterations += int(k)
    y, t = np.asarray(y), np.asarray(t)
    ok = bool(ok) and bool(np.all(np.isfinite(t)))
    if ok and weights.dot(t, t_prev) < 0.0:
        t = -t
    return y, t, ok, float(last)


def _fix_lambda(n: int) -> np.ndarray:
    """The border row e_lambda: the corrector keeps lambda at its predicted value."""
    b = np.zeros(n + 1)
    b[-1] = 1.0
    return b


def follow(disc: Discretisation, x0: np.ndarray, lam0: float, to: float,
           settings: ContinuationSettings) -> Trace:
    """Follow the branch through (x0, lam0), a solution of ``disc``, towards lambda = ``to``.

    Ends when lambda reaches ``to`` (a last point exactly there), when the branch leaves the
    interval between lam0 and ``to``, at ``settings.max_steps`` steps, when the step falls below
    ``settings.min_step``, or when a point's error estimate exceeds ``settings.tol`` on the finest
    discretisation. Returns the points found (folds located and inserted in order) either way.
    """
    trace = Trace()
    lo, hi = min(lam0, to), max(lam0, to)
    direction = 1.0 if to > lam0 else -1.0
    weights = _Weights(disc, hi - lo)
    fns = compiled(disc)
    # The start, polished at fixed lambda, and its tangent oriented towards the target.
    toward = np.zeros(len(x0) + 1)
    toward[-1] = direction
    y, t, ok, last = _run(fns, disc, weights, np.concatenate([np.asarray(x0, dtype=float), [lam0]]),
                          _fix_lambda(len(x0)), toward, trace)
    if not ok:
        trace.end, trace.message = BranchEnd.start_failed, f"Newton at the start lambda = {lam0:.12g} failed"
        return trace
    y, t, disc, fns, weights, est = _resolved(disc, y, t, last, settings, fns, weights, trace)
    if est is None:
        return trace
    trace.points.append(_point(disc, y, t, "regular", est, last, settings))
    ds = settings.step
    while trace.accepted + trace.rejected < settings.max_steps:
        check_interrupt()
        y_pred = y + ds * t
        y_new, t_new, ok, last = _run(fns, disc, weights, y_pred, weights.border(t), t, trace)
        miss = np.sqrt(max(weights.dot(y_new - y_pred, y_new - y_pred), 0.0)) if ok else np.inf
        if not ok or miss > 0.5 * ds or weights.dot(t_new, t) < MIN_COSINE:
            trace.rejected += 1
            ds *= 0.5
            if ds < settings.min_step:
                trace.end = BranchEnd.step_too_small
                trace.message = (f"at lambda = {y[-1]:.12g}: the corrector "
                                 + ("did not converge" if not ok else
                                    f"moved {miss:.3g} for a step of {2 * ds:.3g}"))
                return trace
            continue
        lam_new = y_new[-1]
        if (lam_new - to) * direction >= 0.0 and t[-1] * direction > 0.0:
            return _land(disc, fns, weights, y, t, to, settings, trace)
        if not lo <= lam_new <= hi:
            trace.end = BranchEnd.left_interval
            trace.message = f"after a fold the branch left [{lo:.12g}, {hi:.12g}] at lambda = {lam_new:.12g}"
            return trace
        if np.sign(t_new[-1]) != np.sign(t[-1]):
            trace.folds.append(_locate_fold(disc, fns, weights, y, t, y_new, t_new, settings))
            trace.points.append(trace.folds[-1].point)
        y_new, t_new, disc, fns, weights, est = _resolved(disc, y_new, t_new, last, settings, fns, weights,
                                                        trace)
        if est is None:
            return trace
        trace.accepted += 1
        trace.points.append(_point(disc, y_new, t_new, "regular", est, last, settings))
        y, t = y_new, t_new
        ds = min(settings.max_step, ds * float(np.clip(np.sqrt(settings.miss / max(miss, 1e-300)), 0.5, 2.0)))
    trace.end = BranchEnd.max_steps
    trace.message = f"{settings.max_steps} steps reached at lambda = {y[-1]:.12g}"
    return trace


def _resolved(disc, y, t, floor, settings, fns, weights, trace):
    """The point y on a discretisation fine enough for ``settings.tol`` (refined as needed).

    Returns (y, t, disc, fns, weights, estimate); estimate None when no discretisation meets the
    tolerance or the refined corrector failed (``trace`` then says why).
    """
    while True:
        est = float(disc.estimate(y[:-1], float(y[-1]), floor))
        if est <= settings.tol:
            return y, t, disc, fns, weights, est
        finer = disc.refine(y[:-1], float(y[-1]))
        if finer is None:
            trace.end = BranchEnd.max_refinements
            trace.message = (f"error estimate {est:.3g} > {settings.tol:.3g} at lambda = {y[-1]:.12g} "
                             f"with {disc.n} unknowns")
            return y, t, disc, fns, weights, None
        y0 = np.concatenate([disc.transfer(y[:-1], finer), y[-1:]])
        t0 = np.concatenate([disc.transfer(t[:-1], finer), t[-1:]])
        disc, fns = finer, compiled(finer)
        weights = _Weights(disc, 1.0 / np.sqrt(weights.wl))
        # Re-solved at the same lambda; the tangent (border e_lambda) oriented along the old one.
        y, t, ok, floor = _run(fns, disc, weights, y0, _fix_lambda(disc.n), t0, trace)
        if not ok:
            trace.end = BranchEnd.step_too_small
            trace.message = f"the corrector failed after refining to {disc.n} unknowns at lambda = {y0[-1]:.12g}"
            return y, t, disc, fns, weights, None


def _point(disc, y, t, kind, est, floor, settings) -> BranchPoint:
    eig = float("nan")
    if settings.stability and disc.mass is not None:
        Jx, _ = compiled(disc).jacobian(y, disc.params)
        eig = leading_eigenvalue(np.asarray(Jx), disc.mass)
    return BranchPoint(x=y[:-1].copy(), lam=float(y[-1]), tangent=t.copy(), disc=disc, kind=kind,
                       estimate=est, floor=floor, eigenvalue=eig)


def _land(disc, fns, weights, y, t, to, settings, trace) -> Trace:
    """The last point, at lambda = to exactly: Newton at fixed lambda from the linear predictor."""
    y0 = y + (to - y[-1]) / t[-1] * t
    y0[-1] = to
    y_new, t_new, ok, last = _run(fns, disc, weights, y0, _fix_lambda(disc.n), t, trace)
    if not ok:
        trace.end = BranchEnd.step_too_small
        trace.message = f"Newton at the target lambda = {to:.12g} did not converge"
        return trace
    y_new, t_new, disc, _, _, est = _resolved(disc, y_new, t_new, last, settings, fns, weights, trace)
    if est is None:
        return trace
    trace.accepted += 1
    trace.points.append(_point(disc, y_new, t_new, "end", est, last, settings))
    trace.end, trace.message = BranchEnd.completed, f"reached lambda = {to:.12g}"
    return trace


def _locate_fold(disc, fns, weights, ya, ta, yb, tb, settings) -> Fold:
    """The turning point between (ya, ta) and (yb, tb), whose t_lambda differ in sign.

    Start: the secant zero of t_lambda along the chord; v = the interpolated tangent's x part.
    Newton on the extended system (module doc); when it fails, the secant estimate is returned.
    """
    theta = ta[-1] / (ta[-1] - tb[-1])
    y0 = (1.0 - theta) * ya + theta * yb
    v0 = (1.0 - theta) * ta[:-1] + theta * tb[:-1]
    c = v0 / float(v0 @ v0)
    z, k, ok = fns.fold(np.concatenate([y0, v0 / float(c @ v0)]), c, disc.params)
    z = np.asarray(z)
    n = disc.n
    y_fold = z[: n + 1]
    # Accept the extended Newton result only if it lies between the two points on the branch
    # (beyond both in lambda, by less than the chord) rather than on another fold.
    chord = np.sqrt(weights.dot(yb - ya, yb - ya))
    near = np.sqrt(weights.dot(y_fold - y0, y_fold - y0)) <= chord
    located = bool(ok) and near
    if not located:
        y_fold = y0
    tangent = np.concatenate([z[n + 1:] if located else v0, [0.0]])
    tangent = tangent / np.sqrt(weights.dot(tangent, tangent))
    if weights.dot(tangent, ta) < 0.0:
        tangent = -tangent
    point = _point(disc, y_fold, tangent, "fold", float(disc.estimate(y_fold[:-1], float(y_fold[-1]), 0.0)),
                   0.0, settings)
    return Fold(point=point, located=located, iterations=int(k))
