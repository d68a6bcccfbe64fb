"""spectral's pointwise route (flat kernel, smoothing 0): Newton on all nodes, bracketed fallback."""

import numpy as np
import pytest

from shearband import Status
from shearband.numerics._coupled import coupled_grid, coupled_power, truncation
from shearband.solvers import METHODS
from shearband.solvers import _spectral as spectral

from ._coupled_cases import GRID, case, difference

FLAT = "dilatancy_coupled_3d"


def _grid(model, n):
    return coupled_grid(n, 1, model.dimension, model.kernel, coupled_power(model)[0])


@pytest.mark.parametrize("dimension", [1.5, 2.0, 3.0])
def test_newton_solves_the_bracketed_routes_equations(dimension):
    # Same discrete equations, two algorithms: Newton on all nodes with the rank-one Jacobian,
    # and Chandrupatla per node inside Brent on A. They agree to round-off (D = 1.5: the
    # singular wall, where P(0) is infinite and phi(0) = phi_inf - delta_phi).
    model = case(FLAT, model__dimension=dimension).model
    T, grid = truncation(model), _grid(model, 65)
    fast, steps, why = spectral._pointwise_newton(model, grid, T, None)
    assert fast is not None and fast.ok, why
    assert steps <= 8
    slow = spectral._pointwise_bracketed(model, grid, T, None)
    assert slow.ok, slow.note
    assert abs(fast.A / slow.A - 1.0) <= 1e-14
    assert np.max(np.abs(fast.phi - slow.phi)) <= 1e-14
    assert np.max(np.abs(fast.V - slow.V)) <= 1e-14
    assert fast.floor <= 1e-15


@pytest.mark.parametrize(("dimension", "rtol"), [(1.5, 1e-6), (2.0, 1e-10), (3.0, 1e-10)])
def test_agrees_with_picard_iterated_to_round_off(dimension, rtol):
    # picard at rtol = 1e-14 on up to 257 nodes: an independent iteration, far tighter. Its own
    # estimate (1e-11 where D = 1.5 stops at 257 nodes) is added to the bound.
    model = case(FLAT, model__dimension=dimension).model
    sol = METHODS["spectral"](rtol=rtol).solve(model, GRID)
    assert sol.status is Status.success, sol.message
    assert "route: pointwise Newton" in sol.message and "bracketed" not in sol.message
    ref = METHODS["picard"](rtol=1e-14, atol=0.0).solve(model, GRID)
    assert ref.error_estimate <= 1e-3 * rtol
    assert difference(sol, ref) <= sol.error_estimate + ref.error_estimate
    assert sol.error_estimate <= rtol


def test_fallback_takes_over_when_newton_fails(monkeypatch):
    # One Newton step cannot converge: every level goes to the bracketed route, which says so in
    # the message and reproduces the Newton solution to round-off.
    model = case(FLAT).model
    newton = METHODS["spectral"](nodes=97, rtol=1e-6).solve(model, GRID)
    monkeypatch.setattr(spectral, "POINT_MAX_NEWTON", 1)
    bracketed = METHODS["spectral"](nodes=97, rtol=1e-6).solve(model, GRID)
    assert bracketed.status is newton.status is Status.success
    assert "pointwise Newton did not converge in 1 steps on 97 nodes" in bracketed.message
    assert "the bracketed route (a root per node, Brent on A) solved it" in bracketed.message
    assert difference(bracketed, newton) <= 1e-14


def test_fallback_where_the_local_equation_has_two_stable_branches():
    # dphi = 0.05 with rate_scale = 0.01 (a stability-grid cell): in the wall layer the local
    # equation has three roots at some nodes, two with slope < 1, so the slope check passes and
    # Newton hops between the branches (no convergence at 257 nodes). The bracketed route takes
    # over; the resolution does not settle (the branch chosen changes with n). The steady state
    # is not unique there, and the solve says so (issue 10, item 3): non_unique, not success and
    # not max_refinements, with the run's estimate far above the tolerance in the message.
    model = case(FLAT, p0__p0_ref=0.7, density__delta_phi=0.05, density__rate_scale=0.01).model
    T, grid = truncation(model), _grid(model, 257)
    fast, steps, why = spectral._pointwise_newton(model, grid, T, None)
    assert fast is None and steps == spectral.POINT_MAX_NEWTON
    assert "did not converge in 30 steps on 257 nodes" in why
    solver = METHODS["spectral"]()
    sol = solver.solve(model, GRID)
    assert sol.status is Status.non_unique
    assert "spectral ended max_refinements" in sol.message
    assert sol.error_estimate > 1e3 * solver.rtol
    assert "the bracketed route (a root per node, Brent on A) solved it" in sol.message


def test_bistable_local_equation_is_reported():
    # phi_max just above phi_inf: d ln p0 / d phi is large and the local map phi -> phi_ss(P(phi))
    # has slope > 1 at a root, so the root is not unique. Newton hands the level to the
    # bracketed route, which lands on such a root too and fails the level (no A); checked at the
    # pilot's A, the local equation has several roots: non_unique (issue 10, item 3).
    model = case(FLAT, p0__phi_max=0.601, p0__p0_ref=0.9, density__rate_scale=0.01).model
    T, grid = truncation(model), _grid(model, 33)
    fast, _, why = spectral._pointwise_newton(model, grid, T, None)
    assert fast is None and "pointwise Newton reached a root where the local equation" in why
    level = spectral._pointwise_bracketed(model, grid, T, None)
    assert not level.ok and "bistable dilatancy" in level.note and np.isnan(level.A)
    sol = METHODS["spectral"]().solve(model, GRID)
    assert sol.status is Status.non_unique
    assert "ended solver_failed (at a pilot's A)" in sol.message
    assert "has slope" in sol.message and "bistable dilatancy" in sol.message
