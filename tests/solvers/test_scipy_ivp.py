"""scipy_ivp: closed forms, agreement with quadrature, options and failure statuses."""

import numpy as np
import pytest
import scipy.integrate

from shearband import METHODS, Status, solve
from shearband.bench._reference import prescribed_reference
from shearband.model import ExponentialDensity, FreeVolumeP0, Model
from shearband.numerics._ode import RadialODE, interpolation_error
from shearband.solvers import OutputGrid

from ._ode_cases import closed_form_errors, coupled_case, quadrature_reference, uniform_case

IVP_METHODS = ["DOP853", "LSODA", "Radau"]


@pytest.mark.parametrize("method", IVP_METHODS)
@pytest.mark.parametrize(("dimension", "p0"), [(1.5, 0.6), (2.0, 0.7), (3.0, 0.99)])
def test_uniform_closed_form_within_tolerance(method, dimension, p0):
    rtol = 1e-8
    sol = solve(uniform_case(dimension, p0), "scipy_ivp", rtol, options={"method": method})
    assert sol.status is Status.success
    dV, dA = closed_form_errors(sol, dimension, p0)
    assert dV / rtol <= 1.0
    assert dA / rtol <= 1.0
    assert sol.error_estimate <= rtol


@pytest.mark.parametrize("method", ["DOP853", "LSODA"])
@pytest.mark.parametrize("name", ["dilatancy_exponential_3d.toml",
                                  "dilatancy_gaussian_2d_hemisphere.toml"])
def test_prescribed_profile_agrees_with_quadrature(method, name):
    case, ref = quadrature_reference(name)
    rtol = 1e-9
    sol = solve(case, "scipy_ivp", rtol, options={"method": method})
    assert sol.status is Status.success
    assert np.max(np.abs(sol.V - ref.V)) / rtol <= 1.0
    assert abs(sol.A / ref.A - 1.0) / rtol <= 1.0
    assert np.max(np.abs(sol.velocity(ref.r) - ref.V)) / rtol <= 1.0
    # The error estimate is honest: it bounds the true error.
    assert np.max(np.abs(sol.V - ref.V)) <= sol.error_estimate + 1e-12


@pytest.mark.parametrize(("method", "rtol"), [("DOP853", 1e-8), ("DOP853", 1e-9), ("DOP853", 1e-10),
                                             ("LSODA", 1e-9), ("Radau", 1e-9)])
@pytest.mark.parametrize("name", ["dilatancy_exponential_3d.toml",
                                  "dilatancy_gaussian_2d_hemisphere.toml"])
def test_estimate_bounds_the_error_between_steps(method, rtol, name):
    # On 3001 points, not only at the probes: DOP853's dense output inside a long step is up to
    # 10x its error at the step (3.2e-10 against an estimate of 2.7e-10 at 1e-9, gaussian case,
    # before the interpolation check).
    case, ref = quadrature_reference(name)
    r = np.linspace(0.0, 30.0, 3001)
    sol = solve(case, "scipy_ivp", rtol, options={"method": method})
    assert sol.status is Status.success
    err = max(abs(sol.A / ref.A - 1.0), float(np.max(np.abs(sol.velocity(r) - ref.velocity(r)))))
    assert err <= sol.error_estimate + ref.error_estimate


def assert_within_estimate(dimension, kernel, p0, delta_phi, rtol=1e-10):
    """scipy_ivp on an exponential dilated layer (length 3) succeeds, within rtol of the
    tanh-sinh reference in u = r^(D-1), and its error estimate bounds its error."""
    law = FreeVolumeP0(p0_ref=p0, phi_ref=0.6, phi_max=0.64)
    model = Model(dimension, kernel, law, ExponentialDensity(0.6, delta_phi, 3.0))
    ref = prescribed_reference(model)
    sol = METHODS["scipy_ivp"](rtol=rtol).solve(model, OutputGrid(r=tuple(ref.r)))
    assert sol.status is Status.success, sol.message
    err = max(ref.errors(sol.A, sol.V))
    assert err / rtol <= 1.0
    assert err <= sol.error_estimate


@pytest.mark.parametrize("delta_phi", [0.01, 0.05])
def test_thin_layer_in_a_wide_band_is_resolved(delta_phi):
    # D = 1.5, p0 = 0.999: a 3-grain dilated layer at the wall of a ~10^6-grain band. Started at
    # T, both comparison runs stepped over it and agreed (errors 3.6e-7 and 1.3e-6 under
    # estimates of 4e-11); the integration is now split at the density's feature radii.
    assert_within_estimate(1.5, "flat", 0.999, delta_phi)


@pytest.mark.parametrize(("dimension", "kernel", "p0", "delta_phi"),
                         [(1.5, "uniform", 0.7, 0.05), (2.0, "hemisphere", 0.7, 0.01),
                          (2.0, "hemisphere", 0.99, 0.05)])
def test_estimate_bounds_the_kernel_rules_error(dimension, kernel, p0, delta_phi):
    # Stability-map cells where the run with 48 kernel nodes was returned under an estimate
    # 1-50% below its error (the 48/96 difference bounds the 48-node rule's error only up to
    # the 96-node rule's own); the 96-node run is now returned with the sum as its estimate.
    assert_within_estimate(dimension, kernel, p0, delta_phi)


def test_interpolation_error_is_that_of_the_dense_output_inside_the_steps():
    # Uniform p0 in 2-D: g(t) = p0^t, I(t) = p0^t / -ln p0 exactly, so the dense output's error
    # relative to its step's start, e(x) - e(t_k), is known at every point.
    p0 = 0.7
    case = uniform_case(2.0, p0)
    ode = RadialODE.of(case.model, 1)
    run = METHODS["scipy_ivp"]()._run(ode, 1e-9)
    t0 = run.steps[:-1, None]
    x = t0 + np.diff(run.steps)[:, None] * np.array([0.25, 0.5, 0.75])

    def e(t):
        return run.A * (run.I(t.ravel()).reshape(t.shape) - p0**t / -np.log(p0))

    exact = float(np.max(np.abs(e(x) - e(t0))))
    miss, evaluations = interpolation_error(ode, run)
    assert exact > 0.0 and evaluations > 0
    assert abs(miss - exact) <= 1e-3 * exact


def test_dense_velocity_beyond_the_domain_follows_the_asymptote():
    case = uniform_case(2.0, 0.7)
    sol = solve(case, "scipy_ivp", 1e-9, options={"method": "DOP853"})
    r = np.array([200.0, 400.0])  # beyond the truncation bound (r = 112)
    exact = 0.7**r
    assert np.all(np.abs(sol.velocity(r) / exact - 1.0) < 0.01)


def test_tolerance_below_the_floor_is_max_refinements():
    case, _ = quadrature_reference("dilatancy_exponential_3d.toml")
    sol = solve(case, "scipy_ivp", 1e-15, throw=False)
    assert sol.status is Status.max_refinements
    assert "tightest integrator tolerance" in sol.message
    assert sol.error_estimate > 1e-15


def test_solve_ivp_failure_is_reported(monkeypatch):
    real = scipy.integrate.solve_ivp

    def failing(*args, **kwargs):
        out = real(*args, **kwargs)
        out.success, out.status, out.message = False, -1, "Required step size is too small."
        return out

    monkeypatch.setattr(scipy.integrate, "solve_ivp", failing)
    sol = solve(uniform_case(3.0, 0.99), "scipy_ivp", 1e-8, throw=False)
    assert sol.status is Status.solver_failed
    assert "solve_ivp (DOP853) status -1: Required step size is too small." in sol.message


def test_options_and_support():
    cls = METHODS["scipy_ivp"]
    with pytest.raises(TypeError):
        cls(methd="LSODA")
    with pytest.raises(ValueError, match="expected one of: DOP853, LSODA, Radau"):
        cls(method="RK45")
    assert "not a prescribed profile" in cls.unsupported(coupled_case().model)
    case, _ = quadrature_reference("dilatancy_exponential_3d.toml")
    assert cls.unsupported(case.model) is None
    sol = cls(rtol=1e-8).solve(case.model, OutputGrid(r=(0.0, 1.0)))
    assert sol.V[0] == pytest.approx(1.0, abs=1e-8)


def test_failed_doubled_kernel_run_is_solver_failed():
    """The kernel rule is checked by a run with twice its nodes; when that run fails the rule is
    unchecked, and the solve says so (solver_failed with the run's message), not 'changes V by
    inf'."""
    import dataclasses
    import time

    from shearband.numerics._ode import solve_ode
    from shearband.solvers._scipy_ivp import ScipyIVP

    model = Model(3.0, "hemisphere", FreeVolumeP0(0.99, 0.6, 0.64), ExponentialDensity(0.6, 0.02, 3.0))
    solver = ScipyIVP(rtol=1e-8)

    def run(ode, tol):
        out = solver._run(ode, tol)
        if ode.n_kernel == 2 * solver.kernel_nodes:
            return dataclasses.replace(out, ok=False, message="integrator refused (test)")
        return out

    sol = solve_ode("scipy_ivp", run, model, OutputGrid(r=(1.0,)), rtol=1e-8, atol=0.0,
                    kernel_nodes=solver.kernel_nodes, floor=2.5e-14, started=time.perf_counter())
    assert sol.status is Status.solver_failed
    assert "integrator refused (test)" in sol.message and not np.isfinite(sol.error_estimate)
