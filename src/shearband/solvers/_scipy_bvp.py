"""SciPy's collocation BVP solver (``solve_bvp``) for the coupled density: the library baseline."""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from .._result import Solution, Stats, Status
from ..model import CoupledDensity, Model, kernel_nodes
from ..model._coupled import local_phi
from ..numerics._coupled import coupled_unsupported, kernel_size, truncation
from ..numerics._output import OutputGrid, finish
from ..numerics._uniqueness import check_unique, early_non_unique
from ._base import AbstractSolver

__all__ = ["ScipyBVP"]

_STATUS = {1: Status.max_refinements, 2: Status.solver_failed, 3: Status.solver_failed}
#: solve_bvp warns below 100 machine epsilons; this is the tightest tolerance used.
BVP_TOL_FLOOR = 1e-13


@dataclass(frozen=True, kw_only=True)
class ScipyBVP(AbstractSolver):
    """``scipy.integrate.solve_bvp`` on the truncated interval [0, R] with A as a parameter.

    Equations (r and R in grain diameters, P in 1/tau0, MODEL.md ``coupled``):

        smoothing > 0:  V' = -P,  phi' = psi,  psi' = (phi - phi_ss(P)) / smoothing^2,
                        V(0) = 1, V(R) = 0, psi(0) = 0, smoothing psi(R) + phi(R) = phi_inf
                        (only the decaying mode beyond R);  unknown parameter A
        smoothing = 0:  V' = -P only, V(0) = 1, V(R) = 0; phi = phi_ss(P) is algebraic, not a
                        state: for the flat kernel P(r; A) = A r^(D-2) exp(r^(D-1) ln p0(phi))
                        with phi the root of the local equation at each r (``local_phi``).

    P = A r^(D-2) exp(r^(D-1) sum_j w_j ln p0(phi(s_j r))). The flat kernel is local (phi(r) is
    the state). A kernel with w = 1 (``uniform``, and ``hemisphere`` at D = 3) is local too once
    its integral is a state: ln Pi = r^(D-1) (1/r) Integral_0^r ln p0(phi(u)) du = r^(D-2) L(r),

        L' = ln p0(phi),  L(0) = 0,  P = A r^(D-2) exp(r^(D-2) L)   (L dimensionless x d_g)

    so those kernels are one BVP solve with L beside V (and phi, psi), no kernel rule and no
    outer loop. Any other nonlocal kernel (the D = 2 hemisphere) needs phi at s r < r, which a
    BVP right-hand side cannot see, so the kernel average uses the previous outer iterate's phi
    (a spline of the last ``solve_bvp`` solution; the average is computed once per mesh and
    profile and reused by solve_bvp's repeated calls) and the outer loop repeats until phi
    changes by less than 1e-3 (atol + rtol): a Picard iteration whose inner step is the BVP solve.

    Truncation: R = 40^(1/(D-1)) (-1/ln p0_max)^(1/(D-1)), the widest band scale the density
    allows ((-1/ln p0)^(1/(D-1)), ln p0_max the least negative ln p0 over
    [phi_inf - delta_phi, phi_inf]) times 40^(1/(D-1)): ln Pi(R) <= -40, V(R) < 1e-17, so the
    condition V(R) = 0 costs nothing (the same bound as ``quadrature`` and ``spectral``).

    Discretisation: solve_bvp's 4th-order collocation (cubic C1 splines, Lobatto IIIA) with
    mesh refinement to its relative residual tolerance; initial guess the uniform-p0 closed
    form; solve_bvp's residual tolerance 100 (atol + rtol). That tolerance bounds a residual,
    not the error of V, so the mesh is then halved (midpoints added, warm start) until A
    (relative) and V change by at most atol + rtol; the last change, a bound on the coarser
    solve's error, is the error estimate. solve_bvp's status and message are reported: 1 (mesh
    nodes exhausted) as ``max_refinements``, 2 and 3 (singular Jacobian, boundary residual) as
    ``solver_failed``; an outer loop that does not settle as ``max_iterations`` or
    ``diverged``. Flat kernel, smoothing 0: a run that ends in any failure is checked once more
    for several local roots at every A of a bracket that holds the A of every steady state
    (``check_unique(..., bracket=True)``, ~0.15 s CPU): its unconverged A is known only to
    ~1e-2, and a window of three roots 0.06 grains wide (D = 2, p0 = 0.7, delta_phi = 0.08,
    rate_scale = 0.01) vanishes within that margin; the bracket's width there is 1.2e-3 in ln A.
    Order 4 in the mesh width. Expected to be slow
    at tight tolerances (thousands of mesh nodes) and limited to D >= 2 (P is singular at the
    wall for D < 2).

    Kernel rule (nonlocal kernels other than w = 1): a Gauss rule of 65 nodes in s, doubled after the halving, on
    the last mesh, until A (relative) and V change by at most atol + rtol; the estimate is the
    sum of that change and the halving's. (65 nodes miss the rate_scale layer at the wall by
    7.6e-9 in A at D = 3, p0 = 0.3, rate_scale = 0.01, which no mesh refinement sees.) A rule
    that would exceed ``max_kernel_nodes`` ends in ``max_refinements``.

    Options: ``max_mesh`` (solve_bvp's max_nodes), ``max_outer`` outer iterations,
    ``max_kernel_nodes`` the largest kernel rule, ``max_seconds`` a wall-time budget (default
    60 s; None: none), checked in solve_bvp's callbacks and between its calls: a run over it
    stops with ``max_refinements`` (inside a call or before a finer mesh or rule; the last
    finished solve is kept, or NaN without one) or ``max_iterations`` (in the outer loop), its
    message saying so, and ``auto`` goes on to the next method. (One call refined its mesh for
    599 s to 100,000 nodes on a D = 2 flat cell whose local equation has several roots.) (Before the w = 1 state L,
    3-D nonlocal cells took 56-770 s here; none of the stability grid's rows needs the budget now.)
    """

    name: ClassVar[str] = "scipy_bvp"
    order: ClassVar[str] = "4"

    max_mesh: int = 100_000
    max_outer: int = 200
    max_kernel_nodes: int = 1040
    max_seconds: float | None = 60.0

    def __post_init__(self) -> None:
        for key, least in (("max_mesh", 2), ("max_outer", 1), ("max_kernel_nodes", 1)):
            value = getattr(self, key)
            if value < least:
                raise ValueError(f"scipy_bvp: {key} = {value}: expected >= {least}")
        if self.max_seconds is not None and not self.max_seconds > 0.0:
            raise ValueError(f"scipy_bvp: max_seconds = {self.max_seconds}: expected > 0 or None")

    @classmethod
    def unsupported(cls, model: Model) -> str | None:
        reason = coupled_unsupported(model)
        if reason is None and model.dimension < 2.0:
            reason = "P is singular at the wall for D < 2: solve_bvp's collocation cannot take it"
        return reason

    def solve(self, model: Model, grid: OutputGrid) -> Solution:
        from scipy.integrate import solve_bvp

        start = time.perf_counter()
        self.check(model)
        density = model.density
        assert isinstance(density, CoupledDensity)
        D, tol = model.dimension, self.atol + self.rtol
        R = truncation_radius(model)
        smoothed, local = density.smoothing > 0.0, model.kernel == "flat"
        # w = 1: the kernel average is the state L / r (see the docstring), no outer loop.
        integral = model.kernel == "uniform" or (model.kernel == "hemisphere" and D == 3.0)
        outer_loop = not (local or integral)
        n_kernel = kernel_size(model.kernel, 129) if outer_loop else 1
        log_p0 = model.p0.log_p0

        # A profile jumping between the branches of a non-unique local root is discontinuous,
        # and solve_bvp would refine its mesh at the jump up to max_mesh (minutes): check first.
        early = early_non_unique(self.name, model, grid, start, R / 40.0 ** (1.0 / (D - 1.0)))
        if early is not None:
            return early

        # Initial guess: the uniform closed form at phi_inf.
        A0 = -(D - 1.0) * float(log_p0(np.float64(density.phi_inf)))
        mesh = R * np.linspace(0.0, 1.0, 201) ** 1.5
        V0 = np.exp(-A0 / (D - 1.0) * mesh ** (D - 1.0))
        phi0 = density.phi_ss(A0 * mesh ** (D - 2.0) * V0)
        L0 = mesh * float(log_p0(np.float64(density.phi_inf)))

        def rate(r, mean_log, A):
            return A * r ** (D - 2.0) * np.exp(r ** (D - 1.0) * mean_log)

        def rate_L(r, L, A):
            """P from the state L = Integral_0^r ln p0(phi): ln Pi = r^(D-2) L (w = 1)."""
            return A * r ** (D - 2.0) * np.exp(r ** (D - 2.0) * L)

        phi_prev = _Profile(mesh, phi0, density.phi_inf)
        state = {"phi_prev": phi_prev, "kernel": kernel_nodes(model.kernel, D, n_kernel),
                 "means": {}}

        def mean_log_p0(r, phi_here):
            if local:
                return log_p0(phi_here)
            # solve_bvp evaluates fun on the same mesh and midpoints at every Newton step: the
            # average over (mesh x kernel rule) points is computed once per profile and rule.
            means, key = state["means"], r.tobytes()
            if key not in means:
                if len(means) >= 8:
                    means.clear()
                s, w = state["kernel"]
                means[key] = log_p0(state["phi_prev"](r[:, None] * s)) @ w
            return means[key]

        if smoothed:
            ell2 = density.smoothing**2

            def fun(r, y, p):
                if integral:
                    P = rate_L(r, y[3], p[0])
                    return np.vstack([-P, y[2], (y[1] - density.phi_ss(P)) / ell2, log_p0(y[1])])
                P = rate(r, mean_log_p0(r, y[1]), p[0])
                return np.vstack([-P, y[2], (y[1] - density.phi_ss(P)) / ell2])

            def bc(ya, yb, p):
                ends = [ya[0] - 1.0, yb[0], ya[2], density.smoothing * yb[2] + yb[1] - density.phi_inf]
                return np.array([*ends, ya[3]] if integral else ends)

            y0 = np.vstack([V0, phi0, np.gradient(phi0, mesh), *([L0] if integral else [])])
            fun_jac = None
        elif integral:
            def fun(r, y, p):
                P = rate_L(r, y[1], p[0])
                return np.vstack([-P, log_p0(density.phi_ss(P))])

            def bc(ya, yb, p):
                return np.array([ya[0] - 1.0, yb[0], ya[1]])

            y0 = np.vstack([V0, L0])
            fun_jac = None
        else:
            def phi_of(r, A):
                return local_phi(model, r, A) if local else None

            def fun(r, y, p):
                m = log_p0(phi_of(r, p[0])) if local else mean_log_p0(r, None)
                return -rate(r, m, p[0])[None, :]

            def fun_jac(r, y, p):
                # df/dA ~ -P/A: exact for a nonlocal kernel (phi_prev fixed), and for the flat one
                # it drops d phi / dA, which only slows Newton; solve_bvp checks the residual.
                m = log_p0(phi_of(r, p[0])) if local else mean_log_p0(r, None)
                P = rate(r, m, p[0])
                return np.zeros((1, 1, r.size)), (-P / p[0])[None, None, :]

            def bc(ya, yb, p):
                return np.array([ya[0] - 1.0, yb[0]])

            y0 = V0[None, :]

        def over_budget(what):
            """The note of a run past max_seconds, or "" within it."""
            spent = time.perf_counter() - start
            if self.max_seconds is None or spent <= self.max_seconds:
                return ""
            return f"{what}: stopped after {spent:.3g} s (max_seconds = {self.max_seconds:g})"

        def timed(f):
            """f, raising _OverBudget once the run is past max_seconds: one solve_bvp call may
            refine its mesh for minutes (599 s on a D = 2 flat cell at 100,000 nodes)."""
            if f is None or self.max_seconds is None:
                return f

            def g(*args):
                if time.perf_counter() - start > self.max_seconds:
                    raise _OverBudget
                return f(*args)

            return g

        def level(bvp_tol, mesh, y0, A0):
            """One solve_bvp solve at tolerance bvp_tol, inside the outer loop on phi; sol None
            when the wall-time budget ran out inside solve_bvp."""
            outer, changes = 0, []
            while True:
                outer += 1
                try:
                    with np.errstate(all="ignore"):  # trial Newton iterates may leave the domain
                        sol = solve_bvp(timed(fun), bc, mesh, y0, p=[A0], fun_jac=timed(fun_jac),
                                        tol=bvp_tol, max_nodes=self.max_mesh)
                except _OverBudget:
                    return None, outer, Status.max_refinements, over_budget(
                        f"solve_bvp at tol {bvp_tol:.3g} from {mesh.size} mesh nodes")
                if sol.status != 0:
                    return sol, outer, _STATUS.get(sol.status, Status.solver_failed), (
                        f"solve_bvp status {sol.status} at tol {bvp_tol:.3g}: {sol.message}")
                if not outer_loop:
                    return sol, outer, Status.success, ""
                # Outer iteration on the phi profile seen by the nonlocal kernel average.
                P_new = rate(sol.x, mean_log_p0(sol.x, None), sol.p[0])
                phi_new = sol.y[1] if smoothed else density.phi_ss(P_new)
                change = float(np.max(np.abs(phi_new - state["phi_prev"](sol.x))))
                changes.append(change)
                state["phi_prev"], state["means"] = _Profile(sol.x, phi_new, density.phi_inf), {}
                mesh, y0, A0 = sol.x, sol.y, sol.p[0]
                if change <= 1e-3 * tol:
                    return sol, outer, Status.success, ""
                if not np.isfinite(change) or (len(changes) > 3 and change > 10 * min(changes)):
                    return sol, outer, Status.diverged, (
                        f"the outer iteration on phi diverged (change {change:.3g} at "
                        f"iteration {outer})")
                if outer >= self.max_outer:
                    return sol, outer, Status.max_iterations, (
                        f"the outer iteration on phi did not settle in {outer} iterations "
                        f"(last change {change:.3g})")
                late = over_budget(f"the outer iteration on phi (change {change:.3g} after "
                                   f"{outer} iterations)")
                if late:
                    return sol, outer, Status.max_iterations, late

        # solve_bvp's tol bounds a relative residual, not the error of V, and a tighter tol from a
        # warm start may leave the mesh as it is. So the error is measured by halving the mesh:
        # solve on the last mesh with its midpoints added (warm-started) until V and A change by
        # at most atol + rtol. The change bounds the coarser solve's error (order 4: the finer
        # one's is ~16x smaller) and is the reported estimate.
        check = np.linspace(0.0, R, 2001)
        bvp_tol = float(np.clip(100.0 * tol, BVP_TOL_FLOOR, 1e-3))
        outer_total, previous, est, sol = 0, None, np.inf, None
        while True:
            new, outer, status, note = level(bvp_tol, mesh, y0, A0)
            outer_total += outer
            if new is None and sol is None:
                return self._stopped(model, grid, note, outer_total, R, start)
            sol = sol if new is None else new  # out of time: the last finished solve
            if status is not Status.success:
                break
            V_now = sol.sol(check)[0]
            if previous is not None:
                est = max(abs(sol.p[0] - previous[0]) / abs(sol.p[0]),
                          float(np.max(np.abs(V_now - previous[1]))))
                if est <= tol:
                    break
            if 2 * sol.x.size > self.max_mesh:
                status, note = Status.max_refinements, (
                    f"error estimate {est:.3g} > atol + rtol = {tol:.3g} with {sol.x.size} mesh "
                    f"nodes (max_mesh = {self.max_mesh})")
                break
            late = over_budget(f"error estimate {est:.3g} > atol + rtol = {tol:.3g} with "
                               f"{sol.x.size} mesh nodes")
            if late:
                status, note = Status.max_refinements, late
                break
            previous = (sol.p[0], V_now)
            mesh = np.sort(np.concatenate([sol.x, 0.5 * (sol.x[1:] + sol.x[:-1])]))
            y0, A0 = sol.sol(mesh), sol.p[0]

        # The halving does not see the kernel rule's error: a fixed Gauss rule in s misses a layer
        # of phi at the wall (the rate_scale layer, at r ~ rate_scale / A for D > 2) once r times
        # its first node exceeds the layer's width. So a nonlocal kernel's rule is doubled, on the
        # last mesh (warm-started), until A and V change by at most atol + rtol.
        mesh_est, change = est, np.inf
        while status is Status.success and outer_loop:
            n_kernel = state["kernel"][0].size
            if 2 * n_kernel > self.max_kernel_nodes:
                what = (f"changes V by {change:.3g} > atol + rtol = {tol:.3g}" if np.isfinite(change)
                        else "is unchecked: doubling it would exceed the limit")
                status, note = Status.max_refinements, (
                    f"the kernel rule with {n_kernel} nodes {what} "
                    f"(max_kernel_nodes = {self.max_kernel_nodes})")
                break
            late = over_budget(f"the kernel rule with {n_kernel} nodes is unchecked")
            if late:
                status, note = Status.max_refinements, late
                break
            coarse = (sol.p[0], sol.sol(check)[0])
            state["kernel"], state["means"] = kernel_nodes(model.kernel, D, 2 * n_kernel), {}
            new, outer, status, note = level(bvp_tol, sol.x, sol.y, sol.p[0])
            outer_total += outer
            sol = sol if new is None else new
            if status is not Status.success:
                break
            change = max(abs(sol.p[0] - coarse[0]) / abs(sol.p[0]),
                         float(np.max(np.abs(sol.sol(check)[0] - coarse[1]))))
            # The doubled rule's own error is far below the change (geometric convergence in
            # the nodes); the mesh error is the halving's estimate, on the coarser rule: the two
            # add.
            est = mesh_est + change
            if change <= tol:
                break

        A = float(sol.p[0])
        x = sol.x
        outer = outer_total
        phi_prev = state["phi_prev"]
        message = status.value + (f" {note}" if note else "") + (
            f" (solve_bvp: {sol.message.strip()}; tol {bvp_tol:.3g}, {outer} solve(s), "
            f"{x.size} mesh nodes)")

        final_phi = _Profile(x, sol.y[1], density.phi_inf) if smoothed else None
        phi_frozen = phi_prev
        s, w = state["kernel"]

        def phi_at(r):
            r = np.asarray(r, dtype=float)
            if smoothed:
                return final_phi(r)
            if local:
                return local_phi(model, np.minimum(r, R), A)
            return density.phi_ss(rate_at(r))

        L_end = float(sol.y[-1, -1])

        def rate_at(r):
            r = np.asarray(r, dtype=float)
            if local:
                m = log_p0(local_phi(model, r, A) if not smoothed else final_phi(r))
            elif integral:
                # Beyond R, phi = phi_inf to within e^-40 delta_phi: L grows at ln p0(phi_inf).
                L = np.where(r <= R, sol.sol(np.minimum(r, R))[-1],
                             L_end + (r - R) * float(log_p0(np.float64(density.phi_inf))))
                return rate_L(r, L, A)
            else:
                m = log_p0(phi_frozen(r[..., None] * s)) @ w
            return rate(r, m, A)

        def velocity(r):
            r = np.asarray(r, dtype=float)
            return np.where(r <= R, sol.sol(np.minimum(r, R))[0], 0.0)

        return check_unique(finish(
            method=self.name, grid=grid, velocity=velocity, rate=rate_at, phi=phi_at,
            log_p0=log_p0, A=A, r_scale=R / 40.0 ** (1.0 / (D - 1.0)), status=status,
            message=message, error_estimate=est,
            stats=Stats(evaluations=int(x.size * outer * len(s)), nodes=int(x.size),
                        iterations=outer, residual=float(np.max(sol.rms_residuals))),
            started=start,
        ), model, x, bracket=True)

    def _stopped(self, model: Model, grid: OutputGrid, note: str, outer: int, R: float,
                 start: float) -> Solution:
        """The result of a run out of time inside its first solve_bvp call (arrays of NaN)."""
        def nan(r: np.ndarray) -> np.ndarray:
            return np.full(np.shape(r), np.nan)

        D = model.dimension
        return check_unique(finish(
            method=self.name, grid=grid, velocity=nan, rate=nan, phi=nan, log_p0=model.p0.log_p0,
            A=np.nan, r_scale=R / 40.0 ** (1.0 / (D - 1.0)), status=Status.max_refinements,
            message=f"{Status.max_refinements.value} {note}", error_estimate=np.inf,
            stats=Stats(iterations=outer), started=start), model, bracket=True)


class _OverBudget(Exception):
    """Raised inside solve_bvp's callbacks once a run is past ``max_seconds``."""


def truncation_radius(model: Model) -> float:
    """R in grain diameters: where ln Pi <= -40 for every reachable phi (see :class:`ScipyBVP`)."""
    from ..numerics._coupled import coupled_power

    return truncation(model) ** coupled_power(model)[0]


class _Profile:
    """phi(r) from values on a mesh (cubic spline), phi_inf beyond the mesh."""

    def __init__(self, r: np.ndarray, phi: np.ndarray, phi_inf: float):
        from scipy.interpolate import CubicSpline

        self._spline = CubicSpline(r, phi)
        self._end = r[-1]
        self._phi_inf = phi_inf

    def __call__(self, r: np.ndarray) -> np.ndarray:
        r = np.asarray(r, dtype=float)
        return np.where(r <= self._end, self._spline(np.minimum(r, self._end)), self._phi_inf)
