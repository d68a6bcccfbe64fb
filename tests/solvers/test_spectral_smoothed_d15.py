"""The smoothed coupled density at D = 1.5: the Green's-function route of spectral and picard.

Free-volume law (phi_ref = phi_inf = 0.60, phi_max = 0.64), flat kernel, D = 1.5 (r = t^2).
References: the closed forms (the Green's integral of f = exp(-r/w); the uniform state at
delta_phi = 0) and ``bench.smoothed_reference``, a ``solve_bvp`` in t at tol 1e-12, itself
checked against the closed form at delta_phi = 0.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

import shearband
from shearband import CaseFileError, Status, parse_case
from shearband.bench._reference import smoothed_reference
from shearband.model import CoupledDensity, FreeVolumeP0, Model
from shearband.numerics._coupled import coupled_grid, coupled_unsupported, first_guess, truncation
from shearband.numerics._map import IDENTITY, NodeMap
from shearband.numerics._smoothed_green import green_newton, green_operator, green_route
from shearband.solvers import METHODS, OutputGrid

TOL = 1e-10
GRID = OutputGrid(r=(0.0,))
#: The operator's quadrature is good to round-off (measured 1.4e-15 on these cases).
OPERATOR_TOL = 1e-14


def _cell(p0: float, delta_phi: float, rate_scale: float, smoothing: float,
          dimension: float = 1.5, kernel: str = "flat") -> Model:
    law = FreeVolumeP0(p0_ref=p0, phi_ref=0.60, phi_max=0.64)
    return Model(dimension, kernel, law, CoupledDensity(0.60, delta_phi, rate_scale, smoothing))


def _error(sol, ref) -> float:
    """max(|A / A_ref - 1|, max |V - V_ref|) on the reference's 100 radii."""
    return max(abs(sol.A / ref.A - 1.0), float(np.max(np.abs(sol.velocity(ref.r) - ref.V))))


@pytest.mark.parametrize("smoothing, width, T, node_map", [
    (0.5, 3.0, 10.0, IDENTITY),
    (2.0, 7.0, 20.0, IDENTITY),
    (0.5, 3.0, 10.0, NodeMap(((0.0, 0.01),))),  # a wall map: the panels follow the nodes
])
@pytest.mark.parametrize("n", [65, 129])
def test_green_operator_against_the_closed_form(smoothing, width, T, node_map, n):
    # f = exp(-r/w): smoothing^2 u'' = u - f, u'(0) = 0, u(inf) = 0 has
    # u = c (exp(-r/w) - (l/w) exp(-r/l)), c = 1 / (1 - l^2/w^2) (l = smoothing).
    grid = coupled_grid(n, 1, 1.5, "flat", 2.0, node_map)
    G = green_operator(grid, smoothing, T)
    r = (0.5 * T * grid.xi) ** 2
    c = 1.0 / (1.0 - (smoothing / width) ** 2)
    exact = c * (np.exp(-r / width) - (smoothing / width) * np.exp(-r / smoothing))
    assert float(np.max(np.abs(G @ np.exp(-r / width) - exact))) / OPERATOR_TOL <= 1.0
    # Integral_0^inf G(r, s) ds = 1: the rows sum to 1 where the kernel ends inside [0, T^2].
    inside = r < r[-1] - 47.0 * smoothing
    assert float(np.max(np.abs(G.sum(axis=1)[inside] - 1.0))) / OPERATOR_TOL <= 1.0


@pytest.fixture(scope="module")
def reference():
    # p0 0.3, delta_phi 0.05, rate_scale 0.01, smoothing 0.5: a front at r ~ 5 grains whose
    # forcing needs a node map (the plain nodes reach 3e-7 at 257 nodes).
    model = _cell(0.3, 0.05, 0.01, 0.5)
    return model, smoothed_reference(model)


@pytest.mark.parametrize("method", ["spectral", "picard"])
def test_d15_smoothed_case_against_solve_bvp(reference, method):
    model, ref = reference
    assert ref is not None and ref.tolerance == 1e-12, ref
    assert green_route(model) and METHODS[method].unsupported(model) is None
    sol = METHODS[method](rtol=TOL, atol=0.0).solve(model, GRID)
    assert sol.status is Status.success, sol.message
    assert "nodes clustered" in sol.message  # the map the forcing's score picks
    if method == "spectral":
        assert "Green's-function Newton" in sol.message
    # Measured: 1.1e-14 (spectral), 1.2e-14 (picard); estimates 2.5e-13, 4.4e-12.
    assert _error(sol, ref) / TOL <= 1.0
    assert sol.error_estimate <= TOL


@pytest.mark.parametrize("dimension", [1.25, 1.75])
def test_other_fractional_dimensions_against_solve_bvp(dimension):
    # r = t^4 (D - 1 = 1/4, 3/4): the same route with q = 4. Measured: 193 nodes, errors
    # 3.1e-15 and 2.7e-15 (the references at tol 1e-12 and 1e-11).
    model = _cell(0.3, 0.05, 0.01, 0.5, dimension=dimension)
    ref = smoothed_reference(model)
    assert ref is not None
    sol = METHODS["spectral"](rtol=TOL, atol=0.0).solve(model, GRID)
    assert sol.status is Status.success, sol.message
    assert _error(sol, ref) / TOL <= 1.0


@pytest.mark.parametrize("n", [49, 65, 97, 129])
def test_error_estimate_is_honest_at_fixed_nodes(reference, n):
    # On the plain nodes the front is under-resolved: the estimate (coefficient tails of V, phi
    # and the forcing, the Newton floor) must bound the error against solve_bvp, and fall with n.
    # (At 33 nodes, error 1.04e-2 and estimate 9.3e-3: a 1.1x miss, inside the map's 100x.)
    model, ref = reference
    sol = METHODS["spectral"](nodes=n).solve(model, GRID)
    assert sol.status is Status.max_refinements, sol.message
    assert _error(sol, ref) <= sol.error_estimate
    coarser = METHODS["spectral"](nodes=33).solve(model, GRID)
    assert sol.error_estimate <= coarser.error_estimate


def test_the_reference_against_the_closed_form():
    # delta_phi = 0: V = p0^(r^0.5), A = -0.5 ln p0 (MODEL.md), whatever the smoothing.
    model = _cell(0.3, 0.0, 0.01, 0.5)
    ref = smoothed_reference(model)
    assert ref is not None
    log_p0 = math.log(0.3)
    # Measured 2.2e-15 and 5.1e-15.
    assert abs(ref.A / (-0.5 * log_p0) - 1.0) / 1e-13 <= 1.0
    assert float(np.max(np.abs(ref.V - np.exp(np.sqrt(ref.r) * log_p0)))) / 1e-13 <= 1.0


@pytest.mark.parametrize("smoothing", [0.5, 2.0])
@pytest.mark.parametrize("p0", [0.3, 0.99])
def test_delta_phi_zero_through_the_green_route(smoothing, p0):
    # The route itself at delta_phi = 0 (not the inert shortcut spectral takes there): phi_ss =
    # phi_inf, so the fixed point is phi = phi_inf and the closed form V = p0^(r^0.5).
    model = _cell(p0, 0.0, 0.01, smoothing)
    T = truncation(model)
    grid = coupled_grid(129, 1, 1.5, "flat", 2.0)
    start = np.full(grid.n, 0.59)  # off the answer: Newton has to move
    out = green_newton(model, grid, T, start)
    assert out.converged
    assert float(np.max(np.abs(out.phi - 0.60))) <= 1e-15
    log_p0 = math.log(p0)
    t = 0.5 * T * grid.xi
    assert abs(out.A / (-0.5 * log_p0) - 1.0) / 1e-13 <= 1.0
    assert float(np.max(np.abs(out.V - np.exp(t * log_p0)))) / 1e-13 <= 1.0


def test_refusals_and_failure_statuses():
    model = _cell(0.3, 0.05, 0.01, 0.5)
    # Too few nodes for the front: max_refinements, with an estimate above the tolerance.
    sol = METHODS["spectral"](max_nodes=33).solve(model, GRID)
    assert sol.status is Status.max_refinements
    assert sol.error_estimate > TOL and "error estimate" in sol.message
    # A non-integer D > 2 with smoothing has no route; scipy_bvp and diffrax refuse D < 2.
    assert "integer dimension" in coupled_unsupported(_cell(0.3, 0.05, 0.01, 0.5, dimension=2.5))
    for name in ("scipy_bvp", "diffrax", "pypde"):
        assert METHODS[name].unsupported(model) is not None, name
    with pytest.raises(ValueError, match="flat kernel"):
        smoothed_reference(_cell(0.3, 0.05, 0.01, 0.5, kernel="hemisphere"))
    with pytest.raises(ValueError, match="D < 2"):
        smoothed_reference(_cell(0.3, 0.05, 0.01, 0.5, dimension=2.0))


def test_green_newton_reports_non_convergence():
    # The strongest front of the grid (delta_phi 0.08, rate_scale 1e-3) from the uniform start
    # without continuation: plain Newton stalls (the level then continues in delta_phi).
    model = _cell(0.3, 0.08, 0.001, 0.5)
    grid = coupled_grid(257, 1, 1.5, "flat", 2.0)
    T = truncation(model)
    out = green_newton(model, grid, T, first_guess(model, grid, T))
    assert not out.converged and out.floor == math.inf


@pytest.mark.slow
def test_strongest_front_against_solve_bvp():
    # delta_phi 0.08, rate_scale 1e-3, smoothing 0.5: a front 6e-4 of the domain wide (xi),
    # solve_bvp only by its delta_phi continuation (28,528 mesh nodes, ~18 s). Measured: spectral
    # 257 nodes, error 1.3e-15, estimate 2.7e-12.
    model = _cell(0.3, 0.08, 0.001, 0.5)
    ref = smoothed_reference(model)
    assert ref is not None
    for name in ("spectral", "picard"):
        sol = METHODS[name](rtol=TOL, atol=0.0).solve(model, GRID)
        assert sol.status is Status.success, (name, sol.message)
        assert _error(sol, ref) / TOL <= 1.0, name


def test_continuation_refuses_the_green_route():
    # shearband continue follows spectral's collocation residual, not the Green's-function one.
    data = {"model": {"dimension": 1.5, "kernel": "flat"},
            "p0": {"law": "free_volume", "p0_ref": 0.3, "phi_ref": 0.60, "phi_max": 0.64},
            "density": {"profile": "coupled", "phi_inf": 0.60, "delta_phi": 0.05,
                        "rate_scale": 0.01, "smoothing": 0.5}}
    case = parse_case(data, source="d15.toml", base_dir=None)
    with pytest.raises(CaseFileError, match="Green's function"):
        shearband.continuation(case, "density.delta_phi", 0.06)
