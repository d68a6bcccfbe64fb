"""Shared helpers of the coupled-density solver tests: the case files, closed forms and errors."""

from __future__ import annotations

import functools
import os

import numpy as np

from shearband import load_case
from shearband.solvers import METHODS, OutputGrid

CASES_DIR = os.path.join(os.path.dirname(__file__), os.pardir, os.pardir, "cases")
COUPLED = ("dilatancy_coupled_3d", "dilatancy_coupled_smoothed_3d", "dilatancy_coupled_2d")
#: Where profiles are compared (grain diameters): the band and its tail.
R_CHECK = np.linspace(0.0, 40.0, 401)
GRID = OutputGrid(r_max=30.0, n_points=31)


def case(name: str, **values):
    """The case file ``name`` with dotted keys replaced (``density__delta_phi=0`` style)."""
    c = load_case(os.path.join(CASES_DIR, f"{name}.toml"))
    return c.with_values({k.replace("__", "."): v for k, v in values.items()}) if values else c


def uniform_errors(sol, model, rtol: float) -> tuple[float, float]:
    """Errors of A and V against the closed form V = p0^(r^(D-1)), normalised by the tolerance."""
    D = model.dimension
    log_p0 = model.uniform_log_p0
    V_true = np.exp(R_CHECK ** (D - 1.0) * log_p0)
    A_true = -(D - 1.0) * log_p0
    e_V = np.max(np.abs(sol.velocity(R_CHECK) - V_true)) / rtol
    e_A = abs(sol.A - A_true) / (rtol * A_true)
    return float(e_A), float(e_V)


def check_uniform_closed_form(method: str, name: str, rtol: float) -> None:
    """``method`` at delta_phi = 0 (p0 uniform) reproduces the closed form within ``rtol``.

    Called on the solver directly: ``auto`` would pick ``analytic``.
    """
    from shearband import Status

    c = case(name, density__delta_phi=0.0)
    sol = METHODS[method](rtol=rtol).solve(c.model, GRID)
    assert sol.status is Status.success, sol.message
    e_A, e_V = uniform_errors(sol, c.model, rtol)
    assert e_A <= 1.0 and e_V <= 1.0


def check_agreement(c, first: tuple[str, dict], second: tuple[str, dict]) -> None:
    """Two methods (name, options) both succeed on case ``c`` and agree within the sum of their
    error estimates."""
    from shearband import Status

    a = METHODS[first[0]](**first[1]).solve(c.model, GRID)
    b = METHODS[second[0]](**second[1]).solve(c.model, GRID)
    assert a.status is Status.success, a.message
    assert b.status is Status.success, b.message
    assert difference(a, b) <= a.error_estimate + b.error_estimate


def difference(a, b) -> float:
    """max(|A_a - A_b| / A_b, max |V_a - V_b|): the quantity every error estimate bounds."""
    return max(abs(a.A - b.A) / abs(b.A),
               float(np.max(np.abs(a.velocity(R_CHECK) - b.velocity(R_CHECK)))))


@functools.cache
def reference(name: str):
    """The reference of a coupled case, computed once per session: where the smoothed local ODE
    system applies, the hand-written ``solve_bvp`` of it (``bench._baselines``) at tol = 1e-12
    (an independent method, within 2e-14 of tol = 1e-13 on the 3-D case), since spectral's own
    smoothed rows reach their round-off floor (~1e-11 at 257 nodes); else spectral at 257 nodes
    (far above what rtol = 1e-10 needs)."""
    from shearband.bench._baselines import HandWrittenBVP

    c = case(name)
    if HandWrittenBVP.unsupported(c.model) is None:
        return HandWrittenBVP(rtol=1e-12).solve(c.model, GRID)
    return METHODS["spectral"](nodes=257).solve(c.model, GRID)


def local_3d_reference(model, tol: float = 1e-13):
    """A and V(r) of an unsmoothed coupled model in D = 3 with w(s) = 1 (the uniform kernel, and
    the hemisphere's at D = 3), by an ODE that shares no discretisation with the solvers.

    With w = 1, ln Pi(r) = r^2 Integral_0^1 ln p0(phi(s r)) ds = r L(r), L(r) = Integral_0^r
    ln p0(phi(x)) dx, and phi = phi_ss(P), P = A r exp(r L). So for a given A the outward IVP

        L' = ln p0(phi_ss(A r exp(r L))),   J' = r exp(r L),   L(0) = J(0) = 0

    (DOP853 at ``tol``, from the wall to R where ln Pi < -78) gives V(r) = 1 - A J(r), and A is
    the root of A J(R) = 1 (brentq). Lengths in grain diameters, V in wall speeds.
    """
    from scipy.integrate import solve_ivp
    from scipy.optimize import brentq

    density, log_p0 = model.density, model.p0.log_p0
    assert model.dimension == 3.0 and density.smoothing == 0.0
    assert model.kernel == "uniform" or model.kernel == "hemisphere"
    log_p0_inf = float(log_p0(np.float64(density.phi_inf)))
    R = 1.3 * np.sqrt(60.0 / -log_p0_inf)

    def run(A: float):
        def f(r, y):
            P = A * r * np.exp(r * y[0])
            return [float(log_p0(np.float64(density.phi_ss(P)))), r * np.exp(r * y[0])]

        return solve_ivp(f, (0.0, R), [0.0, 0.0], method="DOP853", rtol=tol, atol=1e-16,
                         dense_output=True)

    A0 = -2.0 * log_p0_inf  # the uniform A at phi_inf
    A = brentq(lambda a: a * run(a).y[1, -1] - 1.0, 0.2 * A0, 5.0 * A0, xtol=1e-16, rtol=1e-15)
    sol = run(A)
    return A, R, lambda r: 1.0 - A * sol.sol(np.asarray(r, dtype=float))[1]
