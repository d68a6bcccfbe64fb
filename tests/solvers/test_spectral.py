"""spectral: closed form, honest error estimate, geometric convergence, routes, auto choice."""

import numpy as np
import pytest

from shearband import Status
from shearband.numerics._newton import newton_solver
from shearband.solvers import METHODS, select_method

from ._coupled_cases import (
    COUPLED,
    GRID,
    case,
    check_agreement,
    check_uniform_closed_form,
    difference,
    reference,
)

RTOL = 1e-10


@pytest.mark.parametrize("name", COUPLED)
def test_uniform_closed_form(name):
    check_uniform_closed_form("spectral", name, RTOL)


@pytest.mark.parametrize("name", COUPLED)
def test_error_estimate_is_honest(name):
    c = case(name)
    sol = METHODS["spectral"](rtol=RTOL).solve(c.model, GRID)
    assert sol.status is Status.success, sol.message
    assert sol.error_estimate <= RTOL
    ref = reference(name)
    assert ref.stats.nodes > 1.3 * sol.stats.nodes
    assert difference(sol, ref) <= sol.error_estimate


def test_geometric_convergence():
    # Chebyshev collocation of analytic profiles: the error falls geometrically in n, so
    # log(error) is linear in n with a clearly negative slope (measured, not assumed).
    c = case("dilatancy_coupled_smoothed_3d")
    ref = reference("dilatancy_coupled_smoothed_3d")
    ns = np.array([25, 33, 49, 65])
    errs = np.array([difference(METHODS["spectral"](nodes=int(n)).solve(c.model, GRID), ref)
                     for n in ns])
    slope, intercept = np.polyfit(ns, np.log(errs), 1)
    fit = np.exp(intercept + slope * ns)
    assert slope < -0.25  # at least a factor 10 every 9 nodes
    assert np.all(np.abs(np.log(errs / fit)) < np.log(10.0))


def test_routes_named_in_message():
    flat = METHODS["spectral"]().solve(case("dilatancy_coupled_3d").model, GRID)
    assert "route: pointwise Newton on all nodes" in flat.message
    smooth = METHODS["spectral"]().solve(case("dilatancy_coupled_smoothed_3d").model, GRID)
    assert "route: collocation Newton with smoothing" in smooth.message


def test_compiled_once_per_configuration():
    c = case("dilatancy_coupled_smoothed_3d")
    solver = METHODS["spectral"](nodes=49)
    solver.solve(c.model, GRID)
    before = newton_solver.cache_info()
    other = case("dilatancy_coupled_smoothed_3d", density__delta_phi=0.015,
                 density__rate_scale=0.07)
    solver.solve(other.model, GRID)
    after = newton_solver.cache_info()
    assert after.misses == before.misses and after.hits > before.hits


def test_auto_selects_spectral_for_coupled_and_analytic_for_uniform():
    assert select_method(case("dilatancy_coupled_smoothed_3d").model)[0] == "spectral"
    assert select_method(case("dilatancy_coupled_2d", density__delta_phi=0.0).model)[0] == (
        "analytic")


def test_max_refinements_when_nodes_capped():
    c = case("dilatancy_coupled_smoothed_3d")
    sol = METHODS["spectral"](rtol=RTOL, max_nodes=33).solve(c.model, GRID)
    assert sol.status is Status.max_refinements
    assert "error estimate" in sol.message and "33 nodes" in sol.message


def test_newton_failure_is_reported():
    # phi_max just above phi_inf, p0 = 0.05 and a wall dilatancy of 0.5 at rate_scale 0.001:
    # Newton cannot converge even with continuation; the solver says so instead of raising.
    c = case("dilatancy_coupled_2d", p0__phi_max=0.801, p0__p0_ref=0.05, density__delta_phi=0.5,
             density__rate_scale=0.001)
    sol = METHODS["spectral"](nodes=33).solve(c.model, GRID)
    assert sol.status is Status.solver_failed
    assert "continuation" in sol.message and np.isnan(sol.A)


def test_bad_options():
    with pytest.raises(TypeError):
        METHODS["spectral"](node=33)
    with pytest.raises(ValueError, match="nodes = 40"):
        METHODS["spectral"](nodes=40)


def test_newton_core_vmaps_over_parameters():
    # The compiled core is a pure function of (phi0, params): a batch of parameter sets solves
    # in one vmapped call, each as it would alone (what a sweep helper relies on).
    import jax
    import jax.numpy as jnp

    from shearband.numerics._coupled import (
        coupled_grid,
        coupled_power,
        first_guess,
        kernel_size,
        truncation,
    )
    from shearband.numerics._newton import grid_arrays, model_params

    model = case("dilatancy_coupled_smoothed_3d").model
    T, (q, _), n = truncation(model), coupled_power(model), 49
    m = kernel_size(model.kernel, n)
    newton = newton_solver(n, m, model.dimension, model.kernel, q, type(model.p0), True)
    grid = coupled_grid(n, m, model.dimension, model.kernel, q)
    phi0, arrays = first_guess(model, grid, T), grid_arrays(grid)
    singles = [model_params(model, T, d) for d in (0.01, 0.02)]
    batch = jax.tree.map(lambda *xs: jnp.stack(xs), *singles)
    out = jax.vmap(newton, in_axes=(None, 0, None))(phi0, batch, arrays)
    assert bool(np.all(out["converged"]))
    for phi, A, params in zip(out["phi"], out["A"], singles, strict=True):
        alone = newton(phi0, params, arrays)
        np.testing.assert_allclose(phi, alone["phi"], rtol=0, atol=1e-12)
        assert abs(A - alone["A"]) <= 1e-12 * abs(alone["A"])


@pytest.mark.parametrize(("dimension", "rtol"), [(1.5, 1e-6), (2.5, RTOL)])
def test_fractional_dimension_agrees_with_picard(dimension, rtol):
    # r = t^q with q from D - 1 = 1/2 or 3/2 (doubled without smoothing); for D < 2 P(0) is
    # infinite and the wall node takes the limit phi = phi_inf - delta_phi. The kernel rule in
    # u = s^(1/q) keeps the kernel average geometric there too (it converged algebraically in
    # s, to about 1e-8 at 257 nodes); the D = 1.5 comparison still runs at 1e-6 here, and
    # test_spectral_layers checks D = 1.5 to 1e-8 against an independent reference.
    check_agreement(case("dilatancy_coupled_2d", model__dimension=dimension),
                    ("spectral", {"rtol": rtol}), ("picard", {"rtol": rtol}))


def test_continuation_rescues_newton():
    # Strong dilatancy near phi_max: plain Newton from the first guess fails at 33 nodes and the
    # continuation in delta_phi reaches the discrete solution, which picard (same nodes, same
    # equations, a different iteration) confirms.
    c = case("dilatancy_coupled_2d", p0__phi_max=0.81, p0__p0_ref=0.05, density__delta_phi=0.08,
             density__rate_scale=0.001)
    spec = METHODS["spectral"](rtol=1e-8, nodes=33).solve(c.model, GRID)
    assert "Newton needed continuation in delta_phi" in spec.message
    pic = METHODS["picard"](rtol=1e-12, nodes=33).solve(c.model, GRID)  # iterated to 1e-15
    assert abs(spec.A - pic.A) / pic.A < 1e-12
    np.testing.assert_allclose(spec.V, pic.V, rtol=0, atol=1e-12)
