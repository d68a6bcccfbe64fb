"""spectral on wall layers, near-fold fronts and the singular wall of D < 2 (the node map).

The scenes are the ones where a single Chebyshev interpolant needed hundreds of nodes and
spectral ended in ``max_refinements``: the free-volume law with p0 = 0.946 at phi_ref = phi_inf
= 0.62, phi_max = 0.64, rate_scale = 0.01 (a front of ~0.02 grains at r ~ 11, where the local
loop gain reaches 0.85), the D = 1.5 wall layer at p0 = 0.999, and D = 1.5 hemisphere cells.
"""

import itertools

import numpy as np
import pytest

from shearband import Status
from shearband.model import CoupledDensity, FreeVolumeP0, Model
from shearband.numerics._coupled import coupled_grid, coupled_power, layer_map, truncation
from shearband.numerics._map import IDENTITY, NodeMap
from shearband.solvers import METHODS, OutputGrid
from shearband.solvers import _spectral as spectral

GRID = OutputGrid(r=(0.0,))
#: Where V is compared with the reference: [0, R_END] in grain diameters (V < 1e-9 beyond).
FRONT_LAW = FreeVolumeP0(p0_ref=0.946, phi_ref=0.62, phi_max=0.64)
WALL_LAW = FreeVolumeP0(p0_ref=0.999, phi_ref=0.60, phi_max=0.64)


def _front_model(delta_phi: float = 0.02) -> Model:
    return Model(3.0, "flat", FRONT_LAW, CoupledDensity(0.62, delta_phi, 0.01, 0.0))


def _wall_model() -> Model:
    return Model(1.5, "flat", WALL_LAW, CoupledDensity(0.60, 0.05, 1.0, 0.0))


def local_reference(model: Model, r_points: np.ndarray):
    """A and V(r_points) of a flat-kernel unsmoothed coupled model, sharing no discretisation
    with the solvers: phi(r) by Brent's method on phi - phi_ss(A r^(D-2) exp(r^(D-1) ln p0(phi)))
    at each r, the rate integral by adaptive quadrature (QUADPACK) in u = r^(D-1), where
    K dr = exp(u ln p0(phi)) du / (D - 1) has no wall singularity for any D, and A by Brent's
    method on A Integral K dr = 1. V(r) = A Integral_r^inf K dr, summed over the segments
    between the points (each a positive piece). Lengths in grain diameters, V in wall speeds.
    """
    from scipy.integrate import quad
    from scipy.optimize import brentq

    D, density, log_p0 = model.dimension, model.density, model.p0.log_p0
    lo, hi = density.phi_inf - density.delta_phi, density.phi_inf
    u_end = 45.0 / -float(log_p0(np.float64(lo)))  # exp(u ln p0) < 3e-20 beyond, for every phi

    def phi_at(u: float, A: float) -> float:
        r = u ** (1.0 / (D - 1.0))

        def h(phi):
            P = A * r ** (D - 2.0) * np.exp(u * float(log_p0(np.float64(phi))))
            return phi - float(density.phi_ss(np.float64(P)))

        return brentq(h, lo, hi, xtol=1e-17, rtol=8.9e-16)

    def integrand(u: float, A: float) -> float:
        return np.exp(u * float(log_p0(np.float64(phi_at(u, A))))) / (D - 1.0)

    def integral(a: float, b: float, A: float) -> float:
        return quad(integrand, a, b, args=(A,), epsabs=1e-15, epsrel=1e-12, limit=400)[0]

    u_pts = np.asarray(r_points) ** (D - 1.0)
    edges = np.unique(np.concatenate([u_pts, [u_end]]))

    def total(A: float) -> float:
        return sum(integral(a, b, A) for a, b in itertools.pairwise(edges))

    a_lo = -(D - 1.0) * float(log_p0(np.float64(lo)))
    a_hi = -(D - 1.0) * float(log_p0(np.float64(hi)))
    A = brentq(lambda a: a * total(a) - 1.0, 0.99 * min(a_lo, a_hi), 1.01 * max(a_lo, a_hi),
               xtol=1e-17, rtol=1e-15, maxiter=200)
    pieces = [A * integral(a, b, A) for a, b in itertools.pairwise(edges)]
    tail = np.cumsum(pieces[::-1])[::-1]  # V at each edge but the last
    V = np.interp(u_pts, edges[:-1], tail)  # the points are edges: exact lookups
    return A, V


def _errors(sol, A_ref, V_ref, r_points, tol):
    e_A = abs(sol.A / A_ref - 1.0) / tol
    e_V = float(np.max(np.abs(sol.velocity(r_points) - V_ref))) / tol
    return e_A, e_V


@pytest.mark.slow
def test_front_case_to_1e10_against_pointwise_quadrature():
    # rate_scale = 0.01, delta_phi = 0.02: on the plain Chebyshev nodes spectral ended in
    # max_refinements (estimate 4e-6 at 257 nodes); the map puts nodes at the front.
    model = _front_model()
    r = np.concatenate([np.linspace(0.0, 10.0, 11), np.linspace(10.5, 12.0, 7), [14.0, 18.0, 24.0]])
    A_ref, V_ref = local_reference(model, r)
    sol = METHODS["spectral"](rtol=1e-10, atol=0.0).solve(model, GRID)
    assert sol.status is Status.success, sol.message
    assert "nodes clustered at" in sol.message
    e_A, e_V = _errors(sol, A_ref, V_ref, r, 1e-10)
    assert e_A <= 1.0 and e_V <= 1.0
    # The estimate is honest: it bounds the error it claims.
    assert max(e_A, e_V) * 1e-10 <= max(sol.error_estimate, 1e-13)


@pytest.mark.slow
def test_wall_layer_d15_to_1e10_against_pointwise_quadrature():
    # D = 1.5, p0 = 0.999, rate_scale = 1: P ~ A r^(-1/2) crosses rate_scale at r ~ (A/rate_scale)^2
    # ~ 2.5e-7 grains, in a band 1e9 grains wide; max_refinements (estimate 5e-4) before the map.
    model = _wall_model()
    r = np.concatenate([[0.0], np.geomspace(1e-9, 1e-3, 7), np.geomspace(1e-2, 4e7, 12)])
    A_ref, V_ref = local_reference(model, r)
    sol = METHODS["spectral"](rtol=1e-10, atol=0.0).solve(model, GRID)
    assert sol.status is Status.success, sol.message
    e_A, e_V = _errors(sol, A_ref, V_ref, r, 1e-10)
    assert e_A <= 1.0 and e_V <= 1.0


def _map_errors(model, node_map, sizes, A_ref):
    T = truncation(model)
    out = []
    for n in sizes:
        grid = coupled_grid(n, 1, model.dimension, model.kernel, coupled_power(model)[0], node_map)
        level, _, why = spectral._pointwise_newton(model, grid, T, None)
        assert level is not None, why
        out.append(abs(level.A / A_ref - 1.0))
    return np.array(out)


def test_mapped_convergence_is_geometric_and_beats_the_plain_nodes():
    # Error of A against n on a fixed map (the one layer_map builds at the converged A): a
    # straight line in log(error) against n (geometric), compared with the plain nodes on the
    # same case. The reference is spectral's A at rtol = 1e-13 (mapped, up to 385 nodes).
    model = _front_model(0.016)
    T = truncation(model)
    ref = METHODS["spectral"](rtol=1e-13, atol=0.0, max_nodes=385).solve(model, GRID)
    assert ref.status is Status.success, ref.message
    q, _ = coupled_power(model)
    from shearband.model._coupled import local_phi

    node_map = layer_map(model, T, ref.A, lambda t: local_phi(model, t**q, ref.A))
    assert isinstance(node_map, NodeMap) and len(node_map.features) == 1
    sizes = np.array([25, 33, 49, 65])
    mapped = _map_errors(model, node_map, sizes, ref.A)
    plain = _map_errors(model, IDENTITY, np.array([129, 257]), ref.A)
    # Geometric: the rate per node, log(e_k / e_k+1) / (n_k+1 - n_k), is the same between
    # every pair of sizes (measured 0.36, 0.33, 0.33).
    rates = -np.diff(np.log(mapped)) / np.diff(sizes)
    assert np.all(np.abs(rates / rates.mean() - 1.0) < 0.15), rates
    assert mapped[-1] < 1e-12
    # The plain nodes: at 257 their error is still above 1e-7, 10^5 times that of 65 mapped nodes.
    assert plain[-1] > 1e5 * mapped[-1], (plain, mapped)


def test_layer_map_finds_the_wall_layer_from_a_and_rate_scale():
    # D = 1.5: phi_ss(P) has its pole where A t^-2 = -rate_scale (r = t^4, Pi ~ 1), at
    # |t| = (A / rate_scale)^(1/2); in xi = 2 t / T that is the feature's width. Scored against
    # the plain nodes on the local profile, the wall map wins.
    from shearband.model._coupled import local_phi

    model = _wall_model()
    T, (q, _) = truncation(model), coupled_power(model)
    A = 5.0025e-4
    node_map = layer_map(model, T, A, lambda t: local_phi(model, t**q, A))
    assert node_map is not None
    (xi0, eps), = node_map.features
    assert xi0 == 0.0
    assert abs(eps / (2.0 * np.sqrt(A / 1.0) / T) - 1.0) < 1e-14
    # A flat profile and no wall layer (D = 2): nothing to cluster at, no map.
    smooth = Model(2.0, "flat", FRONT_LAW, CoupledDensity(0.62, 0.005, 1.0, 0.0))
    assert layer_map(smooth, truncation(smooth), 0.1, lambda t: np.full(np.shape(t), 0.62)) is None


def test_node_map_inverse_and_derivatives():
    # g = h^-1 to round-off, h' and h'' against central differences of h, g(0) = 0, g(2) = 2.
    node_map = NodeMap(((0.0, 1e-6), (1.2, 3e-3)))
    eta = np.linspace(0.0, 2.0, 1001)
    xi = node_map.xi(eta)
    assert xi[0] == 0.0 and xi[-1] == 2.0
    assert np.all(np.diff(xi) > 0.0)
    # To the round-off of h: its asinh terms reach ~15 before the scaling to [0, 2].
    np.testing.assert_allclose(node_map.eta(xi), eta, rtol=0, atol=1e-14)
    x = np.linspace(0.05, 1.95, 39)  # x = 1.2 is the front feature itself
    d = 1e-7
    np.testing.assert_allclose(node_map.dh(x), (node_map.eta(x + d) - node_map.eta(x - d)) / (2 * d),
                               rtol=1e-7)
    np.testing.assert_allclose(node_map.dh(x, 2),
                               (node_map.dh(x + d) - node_map.dh(x - d)) / (2 * d), rtol=1e-6, atol=1e-5)
    with pytest.raises(ValueError, match="eps_k > 0"):
        NodeMap(((0.5, 0.0),))


def test_kernel_rule_in_u_integrates_branch_functions_geometrically():
    # f(s) = sqrt(s) (phi analytic in t = r^(1/4) makes phi(s r) a function of s^(1/4)):
    # the rule in u = s^(1/q) is exact to round-off at 16 nodes for the D = 1.5 hemisphere weight;
    # the reference moment Integral_0^1 (1 - s^2)^(-3/4) s^(1/2) ds / B = B(3/4, 1/4) / (2 B)
    # (Euler's Beta function), B = Integral_0^1 (1 - s^2)^(-3/4) ds = B(1/2, 1/4) / 2.
    from scipy.special import beta

    from shearband.numerics._coupled import coupled_kernel_rule

    s, w = coupled_kernel_rule("hemisphere", 1.5, 16, 4.0)
    exact = beta(0.75, 0.25) / beta(0.5, 0.25)
    assert abs(w @ np.sqrt(s) - exact) < 1e-13
    s, w = coupled_kernel_rule("uniform", 1.5, 16, 4.0)
    assert abs(w @ s**0.25 - 0.8) < 1e-14


@pytest.mark.slow
def test_d15_hemisphere_to_1e8():
    # D = 1.5, hemisphere kernel, p0 = 0.7, delta_phi = 0.05, rate_scale = 0.1: every D = 1.5
    # hemisphere cell with delta_phi > 0 ended in max_refinements before the kernel rule in u
    # (estimate 9e-8 at 257 nodes here). Reference: picard (a different iteration) on 385 plain
    # Chebyshev nodes (a different discretisation: no map, 193 kernel nodes), iterated to 1e-14.
    law = FreeVolumeP0(p0_ref=0.7, phi_ref=0.60, phi_max=0.64)
    model = Model(1.5, "hemisphere", law, CoupledDensity(0.60, 0.05, 0.1, 0.0))
    ref = METHODS["picard"](rtol=1e-14, atol=0.0, nodes=385).solve(model, GRID)
    assert ref.status is Status.success, ref.message
    assert ref.error_estimate < 1e-11
    sol = METHODS["spectral"](rtol=1e-8, atol=0.0).solve(model, GRID)
    assert sol.status is Status.success, sol.message
    r = np.concatenate([[0.0], np.geomspace(1e-4, 600.0, 40)])
    e_A = abs(sol.A / ref.A - 1.0) / 1e-8
    e_V = float(np.max(np.abs(sol.velocity(r) - ref.velocity(r)))) / 1e-8
    assert e_A <= 1.0 and e_V <= 1.0
