"""spectral: closed form, honest error estimate, geometric convergence, routes, auto choice."""

import numpy as np
import pytest

from shearband import Status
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
    # Newton cannot converge even with continuation (at 129 nodes; the numpy core converges at
    # 33); the solver says so instead of raising.
    c = case("dilatancy_coupled_2d", p0__phi_max=0.801, p0__p0_ref=0.05, density__delta_phi=0.5,
             density__rate_scale=0.001)
    sol = METHODS["spectral"]().solve(c.model, GRID)
    assert sol.status is Status.solver_failed
    assert "continuation" in sol.message and np.isnan(sol.A)


def test_bad_options():
    with pytest.raises(TypeError):
        METHODS["spectral"](node=33)
    with pytest.raises(ValueError, match="nodes = 40"):
        METHODS["spectral"](nodes=40)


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
    # (Found by a scan: with the numpy Newton core the cases used before converge without it.)
    c = case("dilatancy_coupled_2d", p0__phi_max=0.801, p0__p0_ref=0.05, density__delta_phi=0.15,
             density__rate_scale=0.05)
    spec = METHODS["spectral"](rtol=1e-8, nodes=33).solve(c.model, GRID)
    assert "Newton needed continuation in delta_phi" in spec.message
    pic = METHODS["picard"](rtol=1e-12, nodes=33).solve(c.model, GRID)  # iterated to 1e-15
    assert abs(spec.A - pic.A) / pic.A < 1e-12
    np.testing.assert_allclose(spec.V, pic.V, rtol=0, atol=1e-12)


def test_table_law_refused_on_the_collocation_route(tmp_path):
    # PCHIP is only C1 at its knots: measured on this case (17 knots) spectral's estimate was
    # 1.2e-10 and it differed from scipy_bvp by 8.3e-10, so the route refuses the law and says why.
    from shearband import parse_case

    base = case("dilatancy_coupled_smoothed_2d")
    phi = np.linspace(0.75, 0.83, 17)
    table = tmp_path / "p0.csv"
    table.write_text("phi,p0\n" + "".join(f"{x:.17g},{v:.17g}\n" for x, v in
                                           zip(phi, base.model.p0.p0(phi), strict=True)))
    tabled = parse_case({**base.data, "p0": {"law": "table", "file": str(table)}},
                        source="table", base_dir=None)
    assert "only C1 at its knots" in METHODS["spectral"].unsupported(tabled.model)
    pointwise = tabled.with_values({"density.smoothing": 0.0})
    assert METHODS["spectral"].unsupported(pointwise.model) is None


@pytest.mark.parametrize("name", ["dilatancy_coupled_smoothed_2d", "dilatancy_coupled_smoothed_3d",
                                  "dilatancy_coupled_3d"])
def test_band_radii_are_roots_of_the_dense_profile(name):
    # r_half and r_1e come from Newton on the node interpolants started at the cubic Hermite
    # root (two evaluations); they must be where the reported V(r) takes the two levels.
    from scipy.optimize import brentq

    sol = METHODS["spectral"](rtol=RTOL).solve(case(name).model, GRID)
    for radius, level in ((sol.r_half, 0.5), (sol.r_1e, np.exp(-1.0))):
        root = brentq(lambda r, v=level: float(sol.velocity(np.array([r]))[0]) - v,
                      0.5 * radius, 1.5 * radius, xtol=1e-15, rtol=8.9e-16)
        assert abs(radius - root) <= 1e-13 * root
