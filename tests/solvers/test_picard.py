"""picard: closed form, agreement with spectral, divergence and iteration-limit statuses."""

import numpy as np
import pytest

from shearband import Status
from shearband.solvers import METHODS

from ._coupled_cases import COUPLED, GRID, case, check_agreement, check_uniform_closed_form

RTOL = 1e-10


@pytest.mark.parametrize("name", COUPLED)
def test_uniform_closed_form(name):
    check_uniform_closed_form("picard", name, RTOL)


@pytest.mark.parametrize("name", COUPLED)
@pytest.mark.parametrize("options", [{}, {"anderson": 4}, {"damping": 0.7}])
def test_agrees_with_spectral(name, options):
    check_agreement(case(name), ("picard", {"rtol": RTOL, **options}),
                    ("spectral", {"rtol": RTOL}))


def test_divergence_is_detected():
    # phi_max a hair above phi_inf with strong dilatancy: the plain iteration overshoots out of
    # the law's domain within a few sweeps; the solver reports it instead of raising.
    c = case("dilatancy_coupled_2d", p0__phi_max=0.801, density__delta_phi=0.06,
             density__rate_scale=0.05)
    sol = METHODS["picard"](rtol=1e-8).solve(c.model, GRID)
    assert sol.status is Status.diverged
    assert "Picard diverged at iteration" in sol.message
    assert np.isnan(sol.A) and not sol.success


def test_iteration_limit_is_reported():
    c = case("dilatancy_coupled_smoothed_3d")
    sol = METHODS["picard"](rtol=RTOL, max_iterations=3).solve(c.model, GRID)
    assert sol.status is Status.max_iterations
    assert "did not converge in 3 iterations" in sol.message


def test_bad_options():
    with pytest.raises(TypeError):
        METHODS["picard"](mixing=0.5)
    with pytest.raises(ValueError, match="damping"):
        METHODS["picard"](damping=1.5)
