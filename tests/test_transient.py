"""The transient scene: bounds on phi(r, t), a steady late-time state equal to the coupled
steady solution, and failure statuses."""

import os

import numpy as np
import pytest

from shearband import METHODS, Status, load_case, solve
from shearband._transient import Transient, relax
from shearband.errors import CaseFileError
from shearband.numerics._relaxation import RadialGrid, domain_radius
from shearband.solvers._pypde import relax_to_steady

CASES = os.path.join(os.path.dirname(__file__), os.pardir, "cases")


@pytest.fixture(scope="module")
def scene():
    """transient_3d.toml on 128 cells (fast), and its run."""
    case = load_case(os.path.join(CASES, "transient_3d.toml")).with_values(
        {"transient.cells": 128, "transient.n_snapshots": 11})
    return case, relax(case)


def test_phi_stays_between_phi_inf_minus_delta_phi_and_phi_inf(scene):
    case, tr = scene
    density = case.model.density
    assert isinstance(tr, Transient) and tr.status is Status.success
    assert tr.phi.shape == tr.V.shape == (11, 129)
    assert np.all(tr.phi >= density.phi_inf - density.delta_phi - 1e-12)
    assert np.all(tr.phi <= density.phi_inf + 1e-12)
    assert np.all(tr.phi[0] == density.phi_inf)  # shearing starts from the bulk packing
    assert np.all(np.abs(tr.V[:, 0] - 1.0) < 1e-14)


def test_initial_state_is_the_uniform_band(scene):
    case, tr = scene
    log_p0 = case.model.far_log_p0
    assert tr.r_half[0] == pytest.approx((np.log(2.0) / -log_p0) ** 0.5, rel=1e-3)


def test_late_time_state_is_steady_and_equals_the_discrete_steady_state(scene):
    """After 20 relaxation times the state is steady and equals pypde's steady state on the
    same grid to the relaxation tolerance."""
    case, tr = scene
    delta = case.model.density.delta_phi
    tau = case.transient.relaxation_time
    assert tr.residual * tau <= 1e-7 * delta
    grid = RadialGrid(case.model, case.transient.cells, domain_radius(case.model))
    phi, _, steady, message, _ = relax_to_steady(grid, np.full(grid.cells, 0.6), 1e-12, 1e4, "BDF")
    assert steady, message
    assert np.max(np.abs(tr.phi[-1] - grid.phi_at(phi, grid.faces))) <= 1e-6 * delta
    _, V = grid.velocity_faces(phi)
    assert np.max(np.abs(tr.V[-1] - V)) <= 1e-6


def test_late_time_state_equals_the_steady_coupled_solution_on_a_finer_grid(scene):
    """Against pypde's adaptive steady solve at rtol 1e-5, within the 128-cell grid's error
    (bounded by its difference from the 64-cell grid, for an order-2 scheme) plus that
    solve's estimate."""
    case, tr = scene
    fine = solve(case, "pypde", 1e-5)
    grid64 = RadialGrid(case.model, 64, domain_radius(case.model))
    phi64, _, steady, _, _ = relax_to_steady(grid64, np.full(64, 0.6), 1e-12, 1e4, "BDF")
    assert steady
    _, V64 = grid64.velocity_faces(phi64)
    bound_128 = np.max(np.abs(tr.V[-1][::2] - V64))
    error = np.max(np.abs(tr.V[-1] - fine.velocity(tr.r)))
    assert error <= bound_128 + fine.error_estimate
    assert tr.r_half[-1] == pytest.approx(fine.r_half, rel=3.0 * bound_128)


@pytest.mark.skipif("spectral" not in METHODS, reason="the spectral coupled solver is not merged")
def test_late_time_state_equals_the_spectral_coupled_solution(scene):
    case, tr = scene
    # The steady reference needs an accuracy far below the 128-cell bound (~1e-6), not 1e-10:
    # at 1e-10 spectral's estimate on this case sits at the tolerance (1.08e-10 at 129 nodes,
    # then its round-off floor grows with n) and it ends max_refinements.
    spectral = solve(case, "spectral", 1e-9)
    grid64 = RadialGrid(case.model, 64, domain_radius(case.model))
    phi64, _, _, _, _ = relax_to_steady(grid64, np.full(64, 0.6), 1e-12, 1e4, "BDF")
    bound_128 = np.max(np.abs(tr.V[-1][::2] - grid64.velocity_faces(phi64)[1]))
    error = np.max(np.abs(tr.V[-1] - spectral.velocity(tr.r)))
    assert error <= bound_128 + spectral.error_estimate


def test_auto_solves_the_steady_state_with_pypde(scene):
    case, _ = scene
    sol = solve(case.with_values({"solver.rtol": 1e-3}))
    assert sol.method == "pypde"
    assert "transient scene" in sol.method_reason


def test_time_integration_failure_is_solver_failed(scene, monkeypatch):
    from pde.solvers import scipy as pde_scipy

    case, _ = scene

    def fail(*args, **kwargs):
        raise pde_scipy.ScipySolverError("Required step size is less than spacing between numbers.")

    monkeypatch.setattr(pde_scipy.ScipySolver, "make_stepper", lambda self, state, dt=None: fail)
    tr = relax(case, throw=False)
    assert tr.status is Status.solver_failed
    assert "Required step size" in tr.message


def test_relax_needs_a_transient_table():
    case = load_case(os.path.join(CASES, "uniform_3d.toml"))
    with pytest.raises(CaseFileError, match="missing table \\[transient\\]"):
        relax(case)
