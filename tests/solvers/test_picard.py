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


def test_smoothed_wall_layer_estimate_is_honest():
    """3-D flat kernel, smoothing 2, rate_scale 0.1: phi_ss(P) has a ~0.05-grain wall layer that
    the smoothed phi does not show. Judged by the tails of V and phi alone, picard stopped at 65
    nodes with an estimate of 5.7e-11 and A off by 2.3e-8 (the stability grid's silently wrong
    cells); the forcing's tail in the estimate refines it. Reference: scipy_bvp at rtol 1e-12."""
    from shearband.model import CoupledDensity, FreeVolumeP0, Model

    model = Model(3.0, "flat", FreeVolumeP0(p0_ref=0.3, phi_ref=0.60, phi_max=0.64),
                  CoupledDensity(0.60, 0.01, 0.1, 2.0))
    ref = METHODS["scipy_bvp"](rtol=1e-12).solve(model, GRID)
    sol = METHODS["picard"](rtol=RTOL).solve(model, GRID)
    assert ref.success and sol.success
    error = max(abs(sol.A / ref.A - 1.0), float(np.max(np.abs(sol.V - ref.V))))
    assert error / max(sol.error_estimate, RTOL) <= 10.0, (error, sol.error_estimate, sol.stats.nodes)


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
