"""The velocity ODE of a prescribed density, shared by the ODE-integrator solvers.

For a prescribed phi(r) the velocity obeys (MODEL.md)

    dV/dr = -P(r) = -A K(r),   K(r) = r^(D-2) Pi(r),   V(0) = 1,   V(inf) = 0.

The substitution r = t^q of :func:`~shearband.numerics._radial.radial_power` turns K dr into
g(t) dt with g(t) = q t^(a-1) Pi(t^q), a = q (D-1), which is analytic at the wall even where
K ~ r^(D-2) is singular (1 < D < 2). The integrators solve the linear ODE

    dI/dt = -g(t),   I(T) = Integral_T^inf g dt  (its asymptote, about 1e-18 of I(0)),

inward from the truncation bound T of the quadrature solver (where ln Pi <= -40 for any phi the
density can reach) to the wall. Then A = 1 / I(0) and V(r) = A I(r^(1/q)): one integration
fixes both A and V, and the integrator's dense output is V everywhere.

The ODE solvers estimate their error by a comparison run: the integration is repeated with the
tolerance divided by 16 until A (relative) and V of two consecutive runs differ by at most
atol + rtol. V is compared at 65 Chebyshev probe points in t and, where a run reports its steps
(``scipy_ivp``), at the step points of both runs. That difference bounds the error of the looser
run at those points; the tighter one is returned. A step controller bounds the error at its
steps, not that of its dense output between them, which can be ten times larger in a long last
step and changes little from one tolerance to the next: so the returned run's dense output is
also checked inside each of its steps (:func:`interpolation_error`) and that is added.

A density's features (``feature_radii``) can be far thinner than the band (a 3-grain layer at
the wall of a 10^6-grain band for D = 1.5, p0 -> 1), and a controller that starts at T steps
over them in every run alike, so the runs agree on a wrong answer. ``scipy_ivp`` and ``diffrax``
therefore split the integration at the features (:meth:`RadialODE.breakpoints`), each piece
starting with a fresh step; ``diffrax`` reports no steps.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from .._result import Solution, Stats, Status
from ..model import Model
from ._chebyshev import cc_nodes
from ._output import OutputGrid, finish
from ._radial import TRUNCATION, max_log_p0, radial_power

__all__ = ["RadialODE", "Run", "difference", "piecewise", "refine", "solve_ode"]

#: Each comparison run divides the integrator's tolerance by this.
TOLERANCE_STEP = 16.0
_PROBES = 65


@dataclass(frozen=True)
class RadialODE:
    """dI/dt = -g(t) on [0, T] for a prescribed density (see the module docstring)."""

    model: Model
    n_kernel: int
    q: float
    a: int
    T: float

    @classmethod
    def of(cls, model: Model, n_kernel: int) -> RadialODE:
        q, a = radial_power(model.dimension)
        T = (TRUNCATION / -max_log_p0(model)) ** (1.0 / a)
        return cls(model=model, n_kernel=n_kernel, q=q, a=a, T=T)

    @property
    def r_scale(self) -> float:
        """(-1/ln p0)^(1/(D-1)) at the least negative ln p0: the band width scale (d_g)."""
        return self.T**self.q / TRUNCATION ** (1.0 / (self.model.dimension - 1.0))

    @property
    def i_scale(self) -> float:
        """An upper bound on I(0) = 1/A (the uniform A at the least negative ln p0)."""
        return 1.0 / (-(self.model.dimension - 1.0) * max_log_p0(self.model))

    def g(self, t: Any, model: Model | None = None, xp: Any = np) -> Any:
        """The integrand g(t) = q t^(a-1) Pi(t^q); ``model`` may carry traced JAX parameters."""
        model = self.model if model is None else model
        return self.q * t ** (self.a - 1) * xp.exp(model.log_pi(t**self.q, self.n_kernel, xp))

    def tail(self, t: Any, model: Model | None = None, xp: Any = np) -> Any:
        """Integral_t^inf g ~ q t^a Pi(t^q) / (a |ln Pi(t^q)|), the leading asymptotic term."""
        model = self.model if model is None else model
        lp = model.log_pi(t**self.q, self.n_kernel, xp)
        return self.q * t**self.a * xp.exp(lp) / (self.a * -lp)

    def breakpoints(self) -> np.ndarray:
        """T, the density's feature radii in t (descending, inside (0, T)), and 0: the ends of
        the pieces the integration is split into."""
        r_p = np.ravel(self.model.density.feature_radii())
        t_p = np.unique(r_p[r_p > 0.0] ** (1.0 / self.q))[::-1]
        return np.concatenate([[self.T], t_p[t_p < self.T], [0.0]])

    def probes(self) -> np.ndarray:
        """Where two runs are compared: Chebyshev points in t on [0, T]."""
        return 0.5 * self.T * (1.0 + cc_nodes(_PROBES))

    def velocity(self, A: float, I_dense: Callable[[np.ndarray], np.ndarray]):
        """V(r) = A I(r^(1/q)) from the dense I(t); beyond T the asymptote A tail(t), in
        logarithms: far out (r = 1e200) t^a overflows and Pi underflows, and their product
        inf * 0 gave NaN where V is 0."""

        def velocity(r: np.ndarray) -> np.ndarray:
            r = np.asarray(r, dtype=float)
            with np.errstate(over="ignore"):
                t = r ** (1.0 / self.q)
            inside = t <= self.T
            out = np.empty_like(t)
            if np.any(inside):
                out[inside] = A * np.asarray(I_dense(t[inside]))
            if not np.all(inside):
                far = t[~inside]
                with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
                    lp = self.model.log_pi(far**self.q, self.n_kernel)
                    log_tail = math.log(self.q / self.a) + self.a * np.log(far) + lp - np.log(-lp)
                out[~inside] = A * np.exp(log_tail)
            return out

        return velocity

    def rate(self, A: float):
        """P(r) = A r^(D-2) Pi(r)."""
        dm1 = self.model.dimension - 1.0

        def rate(r: np.ndarray) -> np.ndarray:
            # In logarithms: P(0) is infinite for D < 2, and far out r^(D-2) * 0 is 0, not NaN.
            with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
                exponent = self.model.log_pi(r, self.n_kernel)
                if dm1 != 1.0:
                    exponent = exponent + (dm1 - 1.0) * np.log(r)
                return A * np.exp(exponent)

        return rate


@dataclass(frozen=True)
class Run:
    """One integration: A, the dense I(t), the integrand evaluations, and how it ended."""

    A: float
    I: Callable[[np.ndarray], np.ndarray]
    nfev: int
    ok: bool
    message: str
    tol: float
    """The integrator tolerance of this run."""
    steps: np.ndarray | None = None
    """The run's step points in t, where it reports them: the runs are compared there, and the
    dense output is checked inside each step."""


#: Where a step's dense output is checked, as fractions of the step, and the Gauss-Legendre
#: nodes of the check (order 16: far beyond the integrator's 8 on the same step).
_STEP_FRACTIONS = np.array([0.25, 0.5, 0.75])
_CHECK_NODES = 8


def difference(ode: RadialODE, one: Run, other: Run) -> float:
    """max(|A_1 / A_2 - 1|, max |V_1 - V_2|) at the probes and at both runs' steps."""
    t = np.concatenate([ode.probes()] + [run.steps for run in (one, other) if run.steps is not None])
    dV = np.max(np.abs(one.A * np.asarray(one.I(t)) - other.A * np.asarray(other.I(t))))
    return max(abs(one.A - other.A) / abs(one.A), float(dV))


def interpolation_error(ode: RadialODE, run: Run) -> tuple[float, int]:
    """max A |I_dense(x) - I(t_k) - Integral_x^{t_k} g dt| inside the steps [t_k, t_k+1] of
    ``run`` (x at a quarter, half and three quarters of each), and the g evaluations spent.

    An integrator's step control bounds its error at the steps only; its dense output between
    them (order 7 for DOP853's 8) can be ten times worse, most of all in a long last step. The
    integral from the step's own start, by Gauss-Legendre, sees that error alone: the error at
    the step (the same for the dense output and the integral) is the comparison runs' business.
    """
    from scipy.special import roots_legendre

    if run.steps is None or run.steps.size < 2:
        return 0.0, 0
    t0 = run.steps[:-1, None]
    x = t0 + np.diff(run.steps)[:, None] * _STEP_FRACTIONS  # (steps, fractions)
    u, w = roots_legendre(_CHECK_NODES)
    half = 0.5 * (t0 - x)[..., None]
    nodes = 0.5 * (t0 + x)[..., None] + half * u
    integral = np.sum(half * w * ode.g(nodes), axis=-1)
    miss = run.A * np.abs(np.asarray(run.I(x.ravel())).reshape(x.shape) - run.I(t0[:, 0])[:, None]
                          - integral)
    return float(np.max(miss)), nodes.size


def piecewise(edges: np.ndarray, pieces: list[Callable[[np.ndarray], np.ndarray]]
              ) -> Callable[[np.ndarray], np.ndarray]:
    """I(t) from dense outputs on the segments [edges[k+1], edges[k]] (edges descending)."""

    def dense(t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, dtype=float)
        k = np.clip(np.searchsorted(-edges, -t, side="right") - 1, 0, len(pieces) - 1)
        out = np.empty(t.shape)
        for j in np.unique(k):
            out[k == j] = pieces[j](t[k == j])[0]
        return out

    return dense


def refine(
    run: Callable[[float], Run], ode: RadialODE, tol: float, floor: float
) -> tuple[Run, float, Status, str, int, int]:
    """Comparison runs at tolerances tol, tol/16, ... (not below ``floor``) until two agree.

    Returns the last run, the error estimate (the difference of the last two runs plus the
    returned run's :func:`interpolation_error`), the status, its message, the number of runs and
    the integrand evaluations summed over them (the checks' included).
    """
    tol_k = max(tol, floor)
    prev = run(tol_k)
    runs, nfev, err = 1, prev.nfev, np.inf
    if not prev.ok:
        return prev, np.inf, Status.solver_failed, prev.message, runs, nfev
    while True:
        tol_next = max(tol_k / TOLERANCE_STEP, floor)
        if tol_next >= tol_k and runs > 1:  # at the floor: no tighter run can confirm tol
            message = (f"the error estimate {err:.3g} (the last runs' difference and the dense "
                       f"output's error) > atol + rtol = {tol:.3g}, and "
                       f"{floor:.3g} is the tightest integrator tolerance allowed. "
                       f"{Status.max_refinements.value}")
            return prev, err, Status.max_refinements, message, runs, nfev
        # Already at the floor on the first run: compare with a looser run instead; the
        # difference then bounds the looser run's error, a fortiori the returned one's.
        cur = run(tol_next if tol_next < tol_k else tol_k * TOLERANCE_STEP)
        runs, nfev = runs + 1, nfev + cur.nfev
        if not cur.ok:
            return cur, np.inf, Status.solver_failed, cur.message, runs, nfev
        if not (np.isfinite(cur.A) and np.isfinite(prev.A)):
            return cur, np.inf, Status.nonfinite, Status.nonfinite.value, runs, nfev
        err = difference(ode, cur, prev)
        if cur.tol > prev.tol:
            cur, prev = prev, cur  # keep the tighter run
        if err <= tol:
            # The error of the returned run between its steps: at most its error at the step
            # (bounded by the difference) plus that of its interpolant from there.
            dense, evaluations = interpolation_error(ode, cur)
            err, nfev = err + dense, nfev + evaluations
            if err <= tol:
                return cur, err, Status.success, Status.success.value, runs, nfev
        prev, tol_k = cur, cur.tol


def solve_ode(
    method: str,
    run: Callable[[RadialODE, float], Run],
    model: Model,
    grid: OutputGrid,
    *,
    rtol: float,
    atol: float,
    kernel_nodes: int,
    floor: float,
    started: float,
) -> Solution:
    """The ODE solvers' common driver: comparison runs, the kernel-rule check and the Solution.

    ``run(ode, tol)`` integrates ``ode`` at integrator tolerance ``tol``. For a non-flat kernel
    the error the tolerance runs cannot see (the kernel rule's) is checked by one more run with
    twice the kernel nodes at the final tolerance, and that run is returned. The difference of
    the two runs bounds the first rule's error; the doubled rule's is far smaller (the rules
    converge geometrically in their nodes), and the tolerance runs' estimate carries over (same
    integrator tolerance); so the estimate is the sum of the two, plus the doubled run's own
    dense-output error (:func:`interpolation_error`). When that exceeds atol + rtol only because
    the tolerance runs used up the budget (the difference is below half of it), the tolerance
    runs are repeated once to atol + rtol less the difference. A failed doubled run is
    ``solver_failed``: the kernel rule is then unchecked.
    """
    n_s = 1 if model.kernel == "flat" else kernel_nodes
    ode = RadialODE.of(model, n_s)
    tol = target = atol + rtol
    runs = evaluations = 0
    retried = False
    while True:
        best, err, status, message, n_runs, nfev = refine(functools.partial(run, ode), ode, target, floor)
        runs, evaluations = runs + n_runs, evaluations + nfev * n_s
        if status is not Status.success or n_s == 1:
            break
        fine_ode = RadialODE.of(model, 2 * n_s)
        fine = run(fine_ode, best.tol)
        runs, evaluations = runs + 1, evaluations + fine.nfev * 2 * n_s
        if not fine.ok:
            status, err = Status.solver_failed, np.inf
            message = f"the run with twice the kernel nodes ({2 * n_s}) failed: {fine.message}"
            break
        change = difference(ode, fine, best)
        if err + change > tol and change <= 0.5 * tol and not retried:
            target, retried = tol - change, True
            continue
        dense, checks = interpolation_error(fine_ode, fine)
        err, evaluations = err + change + dense, evaluations + checks * 2 * n_s
        ode, best = fine_ode, fine
        if not err <= tol:
            status = Status.max_refinements
            message = (f"the kernel rule with {n_s} nodes changes V by {change:.3g}, error estimate "
                       f"{err:.3g} > atol + rtol = {tol:.3g}: try a larger kernel_nodes. {status.value}")
        break
    return finish(
        method=method,
        grid=grid,
        velocity=ode.velocity(best.A, best.I),
        rate=ode.rate(best.A),
        phi=model.density.phi,
        log_p0=model.p0.log_p0,
        A=best.A,
        r_scale=ode.r_scale,
        status=status,
        message=message,
        error_estimate=err,
        stats=Stats(evaluations=evaluations, iterations=runs),
        started=started,
    )
