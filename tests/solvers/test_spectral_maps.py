"""spectral's node-map policy on smoothed cells, and the kernel average as one matrix.

The smoothed scenes are cells of the extended stability grid (free-volume law, phi_ref = phi_inf
= 0.60, phi_max = 0.64, flat kernel, D = 2) that ended in ``max_refinements`` at 257 nodes: at
p0 = 0.99 the band is ~100 grains wide on a truncated domain of ~10^4 grains, and phi bends over
smoothing = 0.5 grains at the wall; at p0 = 0.3 the profile has a front that a 33-node level does
not show.
"""

import numpy as np
import pytest

from shearband import Status
from shearband.model import CoupledDensity, FreeVolumeP0, Model
from shearband.numerics._coupled import (
    _smoothed_wall_widths,
    coupled_grid,
    coupled_kernel_rule,
    truncation,
)
from shearband.numerics._levels import Level, run_levels
from shearband.numerics._map import IDENTITY, NodeMap
from shearband.solvers import METHODS, OutputGrid
from shearband.solvers import _spectral as spectral

R = np.linspace(0.0, 600.0, 61)
GRID = OutputGrid(r=tuple(R))


def _smoothed(p0: float, delta_phi: float, rate_scale: float, smoothing: float) -> Model:
    law = FreeVolumeP0(p0_ref=p0, phi_ref=0.60, phi_max=0.64)
    return Model(2.0, "flat", law, CoupledDensity(0.60, delta_phi, rate_scale, smoothing))


def _bvp_reference(model: Model):
    """scipy_bvp at rtol = 1e-12: collocation on its own adaptive mesh, no Chebyshev nodes."""
    ref = METHODS["scipy_bvp"](rtol=1e-12, atol=0.0).solve(model, GRID)
    assert ref.status is Status.success, ref.message
    return ref


@pytest.mark.slow
def test_smoothed_wall_map_converges_geometrically_where_plain_nodes_crawl():
    # p0 = 0.99, delta_phi = 0.05, rate_scale = 0.1, smoothing = 0.5 (T = 9800 grains): error of
    # A against n on the fourth wall width of the ladder (2.8e-3 in xi, ~14 grains) and on the
    # plain nodes. Measured: mapped 2.9e-8, 4.1e-11, 3.5e-13 at 33, 49, 65 nodes; plain 1.8e-6
    # at 33 and still 9e-9 at 129.
    model = _smoothed(0.99, 0.05, 0.1, 0.5)
    ref = _bvp_reference(model)
    T = truncation(model)
    widths = _smoothed_wall_widths(0.5, T, 1.0)
    # The ladder: from the smoothing width 2 smoothing / T up by factors of 3 below 0.05.
    np.testing.assert_allclose(widths[0], 1.0 / T, rtol=1e-14)
    assert np.all(widths < 0.05) and 3.0 * widths[-1] >= 0.05
    np.testing.assert_allclose(widths[1:] / widths[:-1], 3.0, rtol=1e-14)

    def errors(node_map, sizes):
        return np.array([abs(spectral._newton_level(model, T, n, None, node_map).A / ref.A - 1.0)
                         for n in sizes])

    sizes = np.array([33, 49, 65])
    mapped = errors(NodeMap(((0.0, float(widths[3])),)), sizes)
    plain = errors(IDENTITY, np.array([33, 129]))
    # Geometric: log10 of the error falls by at least 0.1 per node (measured 0.19, 0.13).
    slopes = -np.diff(np.log10(mapped)) / np.diff(sizes)
    assert np.all(slopes > 0.1), slopes
    assert mapped[-1] < 1e-12
    # The plain nodes: less than 0.03 per node (measured 0.02), 10^4 times worse at 129 nodes
    # than the map at 65.
    assert -np.diff(np.log10(plain))[0] / 96 < 0.03, plain
    assert plain[-1] > 1e4 * mapped[-1], (plain, mapped)


@pytest.mark.parametrize("cell", [
    (0.99, 0.05, 0.1, 0.5),  # before: max_refinements, estimate 1.4e-7 at 257 nodes
    (0.99, 0.08, 1.0, 0.5),  # before: max_refinements, estimate 6.2e-8 at 257 nodes
    (0.3, 0.08, 0.01, 0.5),  # a front: the first look (33 nodes) would map the wall instead
])
def test_smoothed_cells_solved_against_scipy_bvp(cell):
    model = _smoothed(*cell)
    ref = _bvp_reference(model)
    tol = 1e-10
    sol = METHODS["spectral"](rtol=tol, atol=0.0).solve(model, GRID)
    assert sol.status is Status.success, sol.message
    assert "nodes clustered at" in sol.message
    e_A = abs(sol.A / ref.A - 1.0) / tol
    e_V = float(np.max(np.abs(sol.V - ref.V))) / tol
    assert e_A <= 1.0 and e_V <= 1.0, (e_A, e_V)


@pytest.mark.parametrize("dimension, kernel", [(3.0, "hemisphere"), (2.0, "hemisphere"),
                                               (1.5, "uniform")])
def test_kernel_average_matrix_against_adaptive_quadrature(dimension, kernel):
    # Q applied to the node values of f(xi) = T_k(xi - 1), a polynomial of degree k < n, is the
    # kernel average Integral_0^1 w(s) f(xi(s r)) ds at each node, xi(s r) = s^(1/q) xi
    # (r = t^q): exact interpolation, and in u = s^(1/q) a polynomial the rule integrates to
    # round-off (a map's asinh terms would add the rule's own error in u). The
    # reference: QUADPACK (adaptive Gauss-Kronrod) in u, sharing no node with the Gauss-Jacobi
    # rule.
    from scipy.integrate import quad
    from scipy.special import eval_chebyt, gamma

    n = 33
    model_q = 2.0 * {3.0: 1.0, 2.0: 1.0, 1.5: 2.0}[dimension]  # unsmoothed: doubled exponent
    m = max(8, (n + 1) // 2)
    grid = coupled_grid(n, m, dimension, kernel, model_q)
    k = 12

    def f(xi):
        return eval_chebyt(k, np.asarray(xi, dtype=float) - 1.0)

    got = grid.average @ f(grid.xi)
    alpha = 0.5 * (dimension - 3.0) if kernel == "hemisphere" else 0.0
    norm = (np.sqrt(np.pi) * gamma(0.5 * (dimension - 1.0)) / (2.0 * gamma(0.5 * dimension))
            if kernel == "hemisphere" else 1.0)
    want = []
    for xi in grid.xi:
        # In u = s^(1/q): w(s) ds = q u^(q-1) (1 - u^(2q))^alpha du / norm, the (1 - u)^alpha
        # factor through quad's algebraic weight.
        def g(u, xi=xi):
            factor = (1.0 - u ** (2.0 * model_q)) / (1.0 - u) if u < 1.0 else 2.0 * model_q
            return model_q * u ** (model_q - 1.0) * float(f(u * xi)) * factor**alpha / norm
        if alpha == 0.0:
            value = quad(g, 0.0, 1.0, epsabs=1e-13, epsrel=0.0, limit=400)[0]
        else:
            value = quad(g, 0.0, 1.0, weight="alg", wvar=(0.0, alpha), epsabs=1e-13, epsrel=0.0,
                         limit=400)[0]
        want.append(value)
    np.testing.assert_allclose(got, np.array(want), rtol=0, atol=1e-11)
    # The flat kernel: the identity (f at the node itself).
    flat = coupled_grid(n, 1, dimension, "flat", model_q)
    assert np.array_equal(flat.average, np.eye(n))
    s, w = coupled_kernel_rule(kernel, dimension, m, model_q)
    assert grid.average.shape == (n, n) and len(s) == len(w) == m


@pytest.mark.slow
def test_interpolant_past_phi_max_no_longer_fails_newton():
    # 2-D hemisphere, phi_max = 0.801 just above phi_inf = 0.80, delta_phi = 0.06, rate_scale
    # 0.05: the interpolant of phi at the kernel points overshot phi_max, where ln p0 changes
    # sign, and Newton failed even with continuation (solver_failed at 33 nodes). ln p0 is now
    # taken at the nodes only (the kernel average interpolates ln p0(phi)); the answer against
    # scipy_bvp at rtol 1e-10 (measured: 2e-12 apart at 257 nodes).
    law = FreeVolumeP0(p0_ref=0.7, phi_ref=0.80, phi_max=0.801)
    model = Model(2.0, "hemisphere", law, CoupledDensity(0.80, 0.06, 0.05, 0.0))
    ref = METHODS["scipy_bvp"](rtol=1e-10, atol=0.0).solve(model, GRID)
    assert ref.status is Status.success, ref.message
    tol = 1e-6
    sol = METHODS["spectral"](rtol=tol, atol=0.0).solve(model, GRID)
    assert sol.status is Status.success, sol.message
    assert abs(sol.A / ref.A - 1.0) / tol <= 1.0
    assert float(np.max(np.abs(sol.V - ref.V))) / tol <= 1.0


def _fake_level(n, node_map, ok=True, tail=1e-3):
    """A level whose node values have Chebyshev coefficients c_k = tail^(k / n) (estimate ~tail)."""
    from numpy.polynomial import chebyshev as C

    from shearband.numerics._chebyshev import cc_nodes

    coef = tail ** (np.arange(n) / (n - 1))
    values = C.chebval(cc_nodes(n), coef)
    return Level(n, values, 1.0, values, ok, node_map=node_map,
                 note="" if ok else "Newton did not converge")


def test_run_levels_drops_a_map_whose_first_solve_fails():
    # The first look maps; the first solve on that map fails: the run goes back to the level
    # before it and refines there on the plain nodes, looking for no further map.
    feature = NodeMap(((0.0, 1e-3),))
    calls, looks = [], []

    def solve_level(n, previous, node_map):
        calls.append((n, node_map))
        return _fake_level(n, node_map, ok=node_map.identity, tail=1e-2 if n < 129 else 1e-14)

    def remap(level):
        looks.append(level.n)
        return feature

    run = run_levels(solve_level, 1e-10, None, 257, remap=remap)
    assert run.status is Status.success
    assert calls[0] == (33, IDENTITY) and calls[1] == (33, feature)
    assert all(m.identity for _, m in calls[2:]) and run.level.node_map.identity
    assert looks == [33]


def test_run_levels_looks_again_after_a_declined_map():
    # A look that finds nothing (None) is not one of the two; the next level is at most 129
    # nodes so that a second look sees a resolved profile.
    calls, looks = [], []

    def solve_level(n, previous, node_map):
        calls.append(n)
        return _fake_level(n, node_map, tail=1e-2 if n < 129 else 1e-6)

    def remap(level):
        looks.append(level.n)
        return None

    run = run_levels(solve_level, 1e-10, None, 257, remap=remap)
    assert calls[:2] == [33, 129]
    assert looks[:2] == [33, 129]
    assert run.status is Status.max_refinements


@pytest.mark.parametrize("failing_calls, status, expected", [
    ((1,), Status.solver_failed, Status.success),  # retried once, at the next size
    ((1, 2), Status.solver_failed, Status.solver_failed),  # one retry only
    ((1,), Status.diverged, Status.diverged),  # not a matter of resolution: no retry
])
def test_run_levels_retries_a_failed_solve_once_at_the_next_size(failing_calls, status, expected):
    from shearband.numerics._levels import SIZES

    calls = []

    def solve_level(n, previous, node_map):
        ok = len(calls) not in failing_calls
        calls.append((n, None if previous is None else previous.n))
        level = _fake_level(n, node_map, ok=ok, tail=1e-2 if len(calls) == 1 else 1e-14)
        level.status = status
        return level

    run = run_levels(solve_level, 1e-10, None, 257)
    assert run.status is expected
    assert len(calls) == 1 + len(failing_calls) + (expected is Status.success)
    if len(calls) > 2:
        # The retry: the next size up, from the same (first) level.
        assert calls[2] == (SIZES[SIZES.index(calls[1][0]) + 1], 33), calls
