"""scipy_bvp: closed form, agreement with spectral and picard, solve_bvp failure statuses."""

import pytest

from shearband import Status
from shearband.solvers import METHODS

from ._coupled_cases import COUPLED, GRID, case, check_uniform_closed_form, difference

RTOL = 1e-9


@pytest.mark.parametrize("name", COUPLED)
def test_uniform_closed_form(name):
    check_uniform_closed_form("scipy_bvp", name, RTOL)


@pytest.mark.parametrize("name", COUPLED)
def test_agrees_with_spectral_and_picard(name):
    c = case(name)
    bvp = METHODS["scipy_bvp"](rtol=RTOL).solve(c.model, GRID)
    spec = METHODS["spectral"](rtol=1e-10).solve(c.model, GRID)
    pic = METHODS["picard"](rtol=1e-10).solve(c.model, GRID)
    assert bvp.status is Status.success, bvp.message
    assert difference(bvp, spec) <= bvp.error_estimate + spec.error_estimate
    assert difference(bvp, pic) <= bvp.error_estimate + pic.error_estimate


def test_mesh_limit_is_reported():
    c = case("dilatancy_coupled_smoothed_3d")
    sol = METHODS["scipy_bvp"](rtol=1e-10, max_mesh=300).solve(c.model, GRID)
    assert sol.status is Status.max_refinements
    assert "solve_bvp" in sol.message and not sol.success


def test_fractional_dimension_below_two_is_unsupported():
    c = case("dilatancy_coupled_2d", model__dimension=1.5)
    assert "D < 2" in METHODS["scipy_bvp"].unsupported(c.model)
