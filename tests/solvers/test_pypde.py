"""pypde: closed forms, the measured order of its grid, failure statuses."""

import itertools

import numpy as np
import pytest
from scipy.stats import linregress

from shearband import METHODS, Status, solve
from shearband.numerics._relaxation import RadialGrid, domain_radius
from shearband.solvers._pypde import relax_to_steady

from ._ode_cases import closed_form_errors, coupled_case, quadrature_reference


@pytest.mark.parametrize(("dimension", "smoothing"), [(2.0, 1.0), (3.0, 2.0), (3.0, 0.0)])
def test_uniform_closed_form_within_tolerance(dimension, smoothing):
    """delta_phi = 0: phi stays phi_inf, and V = p0^(r^(D-1)), A = -(D-1) ln p0."""
    rtol = 1e-4
    case = coupled_case(dimension, delta_phi=0.0, smoothing=smoothing)
    sol = solve(case, "pypde", rtol)
    assert sol.status is Status.success
    dV, dA = closed_form_errors(sol, dimension, 0.99 if dimension == 3.0 else 0.7)
    assert dV / rtol <= 1.0
    assert dA / rtol <= 1.0
    assert dV <= sol.error_estimate


@pytest.mark.parametrize(("dimension", "smoothing", "kernel"), [
    (3.0, 2.0, "flat"), (3.0, 0.0, "flat"), (2.0, 1.0, "hemisphere")])
def test_observed_order_of_the_grid_is_two(dimension, smoothing, kernel):
    """Refinement study on a fixed domain: differences of consecutive levels scale as h^2."""
    case = coupled_case(dimension, delta_phi=0.02, smoothing=smoothing, kernel=kernel)
    R = domain_radius(case.model, 20.0)
    levels = []
    for cells in (32, 64, 128, 256):
        grid = RadialGrid(case.model, cells, R)
        phi, _, steady, message, _ = relax_to_steady(grid, np.full(cells, 0.6), 1e-12, 1e4, "BDF")
        assert steady, message
        levels.append(grid.velocity_faces(phi))
    h = R / np.array([32.0, 64.0, 128.0])
    dA = [abs(a[0] - b[0]) for a, b in itertools.pairwise(levels)]
    dV = [np.max(np.abs(a[1] - b[1][::2])) for a, b in itertools.pairwise(levels)]
    assert linregress(np.log(h), np.log(dA)).slope == pytest.approx(2.0, abs=0.1)
    assert linregress(np.log(h), np.log(dV)).slope == pytest.approx(2.0, abs=0.1)


def test_coupled_estimate_is_honest():
    """The refinement estimate bounds the error against a run at 1/50 of the tolerance."""
    case = coupled_case(3.0, delta_phi=0.03, smoothing=2.0)
    sol = solve(case, "pypde", 1e-3)
    ref = solve(case, "pypde", 2e-5)
    assert sol.success and ref.success
    error = np.max(np.abs(sol.V - ref.velocity(sol.r)))
    assert error <= sol.error_estimate + ref.error_estimate
    assert sol.error_estimate <= 1e-3
    # Dilatancy widens the band: the looser packing slips more easily.
    assert sol.r_half > solve(coupled_case(3.0, delta_phi=0.0), "pypde", 1e-3).r_half


@pytest.mark.parametrize("delta_phi", [0.01, 0.08])
def test_smoothed_tail_beyond_the_domain_against_spectral(delta_phi):
    """A narrow band (D = 3, p0 = 0.3: R ~ 4 grains at rtol 1e-4) under a long smoothing (2
    grains): phi - phi_inf decays as exp(-r / smoothing) beyond R, which the far condition
    smoothing phi' + phi = phi_inf keeps. With phi(R) = phi_inf every grid was off by 2e-3 to
    1e-2 while consecutive grids agreed to 5e-5. Reference: spectral at rtol 1e-12."""
    case = coupled_case(3.0, delta_phi=delta_phi, smoothing=2.0, p0_ref=0.3, rate_scale=1.0)
    ref = solve(case, "spectral", 1e-12)
    sol = solve(case, "pypde", 1e-4)
    assert ref.success and sol.success
    error = max(abs(sol.A / ref.A - 1.0), float(np.max(np.abs(sol.V - ref.velocity(sol.r)))))
    assert error <= sol.error_estimate <= 1e-4
    assert np.max(np.abs(sol.phi - ref.phi)) <= 10.0 * sol.error_estimate


def test_not_steady_by_max_time_is_max_iterations():
    case = coupled_case(3.0, delta_phi=0.03, smoothing=2.0)
    sol = solve(case, "pypde", 1e-3, options={"max_time": 0.5}, throw=False)
    assert sol.status is Status.max_iterations
    assert "not steady on 64 cells" in sol.message


def test_too_few_cells_is_max_refinements():
    case = coupled_case(3.0, delta_phi=0.03, smoothing=2.0)
    sol = solve(case, "pypde", 1e-6, options={"cells": 32, "max_cells": 64}, throw=False)
    assert sol.status is Status.max_refinements
    # Known before relaxing (issue 10, item 5): refused at once, naming the cap.
    assert "max_cells = 64 cells" in sol.message and "Refused before relaxing" in sol.message
    assert sol.error_estimate > 1e-6


def test_options_and_support():
    cls = METHODS["pypde"]
    with pytest.raises(TypeError):
        cls(cell=32)
    with pytest.raises(ValueError, match="expected an integer >= 8"):
        cls(cells=4)
    with pytest.raises(ValueError, match="BDF, LSODA, Radau"):
        cls(method="RK45")
    case, _ = quadrature_reference("dilatancy_exponential_3d.toml")
    assert "nothing to relax" in cls.unsupported(case.model)
    assert cls.unsupported(coupled_case().model) is None


def test_refuses_a_wall_singularity():
    """D < 2: K ~ r^(D-2) is infinite at the wall; the finite volumes do not converge there."""
    from shearband.solvers import METHODS

    case = coupled_case(1.5, delta_phi=0.02, smoothing=0.0)
    assert "singular at the wall" in METHODS["pypde"].unsupported(case.model)
