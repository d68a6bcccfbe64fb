"""The py-pde grid machinery: the analytic Jacobian and the discrete rate integral."""

import numpy as np
import pytest
from tests.solvers._ode_cases import coupled_case

from shearband.numerics._relaxation import RadialGrid, domain_radius, make_pde


@pytest.mark.parametrize(("dimension", "smoothing", "kernel"), [
    (3.0, 2.0, "flat"), (2.0, 1.0, "hemisphere"), (3.0, 0.0, "uniform")])
def test_jacobian_matches_central_differences(dimension, smoothing, kernel):
    case = coupled_case(dimension, delta_phi=0.02, smoothing=smoothing, kernel=kernel)
    grid = RadialGrid(case.model, 40, domain_radius(case.model, 20.0))
    eq, _ = make_pde(grid, relaxation_time=3.0)
    phi = 0.6 - 0.02 * np.exp(-grid.x / 5.0)
    J = eq.jac(0.0, phi)
    step = 1e-6
    fd = np.column_stack([(eq.rate_data(phi + e) - eq.rate_data(phi - e)) / (2.0 * step)
                          for e in step * np.eye(grid.cells)])
    assert np.max(np.abs(J - fd)) <= 1e-7 * np.max(np.abs(J))


def test_velocity_is_one_at_the_wall_and_zero_at_the_far_end():
    case = coupled_case(3.0, delta_phi=0.02)
    grid = RadialGrid(case.model, 64, domain_radius(case.model))
    _, V = grid.velocity_faces(0.6 - 0.02 * np.exp(-grid.x / 5.0))
    assert V[0] == pytest.approx(1.0, abs=1e-15)
    assert V[-1] == 0.0
    assert np.all(np.diff(V) <= 0.0)
