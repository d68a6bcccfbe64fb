"""scipy_ivp: closed forms, agreement with quadrature, options and failure statuses."""

import numpy as np
import pytest
import scipy.integrate

from shearband import METHODS, Status, solve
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
