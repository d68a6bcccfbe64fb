"""scipy_bvp: closed form, agreement with spectral and picard, solve_bvp failure statuses."""

import dataclasses
import math

import numpy as np
import pytest
from scipy.integrate import quad

from shearband import Status
from shearband.model import CoupledDensity, FreeVolumeP0, Model
from shearband.solvers import METHODS

from ._coupled_cases import COUPLED, GRID, case, check_uniform_closed_form, difference, local_3d_reference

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


def _layer_model(kernel: str) -> Model:
    """D = 3, p0 = 0.3, delta_phi = 0.05, rate_scale = 0.01: phi_ss(P) changes within r ~ 0.01
    of the wall, so the kernel average at r ~ 1 sees a layer at s < 0.01."""
    return Model(3.0, kernel, FreeVolumeP0(p0_ref=0.3, phi_ref=0.6, phi_max=0.64),
                 CoupledDensity(0.6, 0.05, 0.01, 0.0))


@pytest.mark.parametrize("rtol", [1e-8, 1e-10])
@pytest.mark.parametrize(("kernel", "rate_scale"), [("uniform", 0.01), ("hemisphere", 0.01),
                                                    ("hemisphere", 0.001)])
def test_w_one_kernels_resolve_the_rate_scale_layer(kernel, rate_scale, rtol):
    # w = 1 kernels carry L = Integral_0^r ln p0(phi) as a state: the mesh refinement sees the
    # layer of phi_ss(P) at r ~ rate_scale / A. (A 65-node kernel rule missed it by 1.3e-7 in A
    # under an estimate of 9e-9; the refined rule then took 56-770 s a cell at rate_scale 1e-3.)
    model = dataclasses.replace(_layer_model(kernel), density=CoupledDensity(0.6, 0.05, rate_scale, 0.0))
    A_ref, R, V_ref = local_3d_reference(model)
    sol = METHODS["scipy_bvp"](rtol=rtol).solve(model, GRID)
    assert sol.status is Status.success, sol.message
    r = np.linspace(0.0, R, 401)
    err = max(abs(sol.A / A_ref - 1.0), float(np.max(np.abs(sol.velocity(r) - V_ref(r)))))
    assert err / rtol <= 1.0
    assert err <= sol.error_estimate
    # The dense rate (from L on the mesh) is the density of the fracture positions.
    mass = quad(sol.rate, 0.0, R, limit=400, epsabs=0.0, epsrel=1e-13)[0]
    assert abs(mass - 1.0) / rtol <= 1.0


def test_kernel_rule_limit_is_reported():
    # The D = 2 hemisphere (w singular at s = 1) keeps the Gauss rule and its doubling.
    model = dataclasses.replace(_layer_model("hemisphere"), dimension=2.0)
    sol = METHODS["scipy_bvp"](rtol=1e-8, max_kernel_nodes=100).solve(model, GRID)
    assert sol.status is Status.max_refinements
    assert "max_kernel_nodes = 100" in sol.message and "unchecked" in sol.message
    with pytest.raises(ValueError, match="max_kernel_nodes = 0"):
        METHODS["scipy_bvp"](max_kernel_nodes=0)


def test_a_failed_run_with_a_nan_profile_is_a_status():
    """p0 = 0.05, delta_phi = 0.5 at rate_scale 0.001 next to phi_max: solve_bvp fails and its
    profile is NaN inside the band; the band-radius search raised ValueError from Brent's
    method (NaN in the bracket) instead of the run returning its status."""
    c = case("dilatancy_coupled_2d", p0__phi_max=0.801, p0__p0_ref=0.05, density__delta_phi=0.5,
             density__rate_scale=0.001)
    sol = METHODS["scipy_bvp"]().solve(c.model, GRID)
    assert not sol.success and sol.status is not Status.success


@pytest.mark.parametrize(("kernel", "dimension", "rate_scale"),
                         [("hemisphere", 2.0, 0.01), ("uniform", 3.0, 0.01), ("flat", 2.0, 1.0)])
def test_wall_time_budget_is_reported(kernel, dimension, rate_scale):
    # A budget far below one solve_bvp call: the run stops inside the first call (the callbacks
    # check the clock), with the reason. (One call refined its mesh for 599 s on a D = 2 flat cell.)
    model = dataclasses.replace(_layer_model(kernel), dimension=dimension,
                                density=CoupledDensity(0.6, 0.05, rate_scale, 0.0))
    sol = METHODS["scipy_bvp"](rtol=1e-10, max_seconds=1e-6).solve(model, GRID)
    assert sol.status is Status.max_refinements and not sol.success
    assert "max_seconds = 1e-06" in sol.message and "solve_bvp at tol 1e-08" in sol.message
    assert np.isnan(sol.A) and np.all(np.isnan(sol.V))
    with pytest.raises(ValueError, match="max_seconds = 0"):
        METHODS["scipy_bvp"](max_seconds=0.0)


def _flat_model(p0_ref, delta_phi, rate_scale, D=2.0):
    return Model(D, "flat", FreeVolumeP0(p0_ref, 0.6, 0.64), CoupledDensity(0.6, delta_phi, rate_scale, 0.0))


#: Three local roots only for r in a window 0.06 grains wide at r = 16.3 (the stability grid).
NARROW_WINDOW = _flat_model(0.7, 0.08, 0.01)


def test_a_narrow_window_of_roots_is_non_unique_after_a_failed_run():
    """The pilot's radii miss the window, solve_bvp refines its mesh at the jump until it runs
    out (max_refinements, 47 s at the default budget), and at the accuracy assumed for its
    unconverged A (1e-2) the window is within the tangency margin: the run ended
    max_refinements on a cell every other method reports non_unique. It is now checked again
    at every A of the bracket that holds the A of every steady state."""
    sol = METHODS["scipy_bvp"](max_seconds=1.0).solve(NARROW_WINDOW, GRID)
    assert sol.status is Status.non_unique, sol.message
    assert "3 roots for r in [16.29, 16.35]" in sol.message and "for every A in [" in sol.message
    assert "scipy_bvp ended max_refinements" in sol.message


@pytest.mark.parametrize("rate_scale", [0.012, 1.0])
def test_a_failed_run_on_a_unique_cell_stays_a_failure(rate_scale):
    """rate_scale = 0.012 is the narrow-window cell just past the end of its window (one root at
    every r, counted on 400,000 radii at the pointwise reference's A): the bracketed check must
    not call it non_unique."""
    sol = METHODS["scipy_bvp"](max_seconds=1e-3).solve(_flat_model(0.7, 0.08, rate_scale), GRID)
    assert sol.status is Status.max_refinements, sol.message


def test_the_A_bracket_holds_the_steady_states():
    from shearband.bench._reference import pointwise_reference
    from shearband.numerics._uniqueness import steady_A_bracket

    # Unique cells: the bracket holds the pointwise reference's A, and is tight where the
    # fixed-point sweeps converge (a slope near 1 near a fold, D = 1.5, converges slowly).
    for model, width in [(_flat_model(0.9, 0.05, 0.01), 1e-11), (_flat_model(0.3, 0.05, 1.0, D=3.0), 1e-11),
                         (_flat_model(0.3, 0.05, 1e-3, D=1.5), 1e-4), (_flat_model(0.7, 0.08, 0.012), 1e-4)]:
        A_lo, A_hi = steady_A_bracket(model)
        A = pointwise_reference(model).A
        assert A_lo <= A <= A_hi and A_hi / A_lo - 1.0 <= width, (A_lo, A, A_hi)
    # The narrow window: the A of spectral's profile (on one choice of branches, unconverged at
    # the jump: an estimate of 8e-4) lies inside, and the bracket is narrower than the window's
    # depth (at a margin of 3e-3 in ln A the counter still sees three roots there).
    A_lo, A_hi = steady_A_bracket(NARROW_WINDOW)
    spectral = METHODS["spectral"]().solve(NARROW_WINDOW, GRID)
    assert A_lo <= spectral.A <= A_hi and math.log(A_hi / A_lo) <= 3e-3, (A_lo, spectral.A, A_hi)
    for model in (_flat_model(0.7, 0.0, 0.01), dataclasses.replace(NARROW_WINDOW, kernel="hemisphere")):
        assert steady_A_bracket(model) is None
