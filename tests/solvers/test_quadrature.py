"""Quadrature: the uniform closed form to <= 1e-12, geometric convergence against mpmath."""

import json
from pathlib import Path

import numpy as np
import pytest
from scipy.stats import linregress

from reference import exponential_phi, flat_reference, free_volume_log_p0, gaussian_phi
from shearband import Status
from shearband.model import (
    KERNELS,
    ConstantP0,
    ExponentialDensity,
    FreeVolumeP0,
    GaussianDensity,
    Model,
    UniformDensity,
)
from shearband.numerics._radial import radial_power
from shearband.solvers import OutputGrid, Quadrature


@pytest.mark.parametrize("kernel", KERNELS)
@pytest.mark.parametrize("D", [1.5, 2.0, 2.5, 3.0])
@pytest.mark.parametrize("p0", [0.3, 0.7, 0.9, 0.99])
def test_uniform_closed_form(D, p0, kernel):
    model = Model(D, kernel, ConstantP0(p0), UniformDensity(0.6))
    sol = Quadrature(rtol=1e-13).solve(model, OutputGrid(n_points=101))
    assert sol.status is Status.success
    A_exact = -(D - 1) * np.log(p0)
    V_exact = p0 ** (sol.r ** (D - 1))
    assert abs(sol.A - A_exact) / A_exact <= 1e-12
    assert np.max(np.abs(sol.V - V_exact)) <= 1e-12
    r_half = (np.log(2) / -np.log(p0)) ** (1 / (D - 1))
    assert abs(sol.r_half - r_half) / r_half <= 1e-12


@pytest.mark.parametrize("D, expected", [(2.0, (1.0, 1.0)), (3.0, (1.0, 2.0)), (1.5, (2.0, 1.0)),
                                         (2.5, (2.0, 3.0)), (2.3, (4.0, 5.2)), (2.99, (3.0, 5.97)),
                                         (1.2, (25.0, 5.0))])
def test_radial_power_makes_the_integrand_analytic(D, expected):
    """q is always an integer (phi(t^q) analytic at the wall); a = q (D - 1) is an integer for a
    rational D - 1 = a/q (q <= 4), else the least q with a >= 5."""
    q, a = radial_power(D)
    assert (q, a) == pytest.approx(expected, rel=1e-12)
    assert q == int(q)


# Prescribed profiles with the flat kernel, against mpmath at 30 digits (tests/reference.py).
SCENES = {
    "exponential_3d": (3.0, ExponentialDensity(0.6, 0.02, 3.0), FreeVolumeP0(0.99, 0.6, 0.64),
                       lambda r: free_volume_log_p0(exponential_phi(r, 0.6, 0.02, 3.0), 0.99, 0.6, 0.64)),
    "gaussian_2d": (2.0, GaussianDensity(0.8, 0.03, 2.0), FreeVolumeP0(0.7, 0.8, 0.84),
                    lambda r: free_volume_log_p0(gaussian_phi(r, 0.8, 0.03, 2.0), 0.7, 0.8, 0.84)),
}
RADII = (0.5, 2.0, 5.0, 9.0, 15.0)


def assert_geometric(ns, errors, floor=1e-13):
    """log(error) falls at least linearly in n until round-off (geometric or faster).

    Algebraic convergence e ~ n^-p would give a constant ratio e(n)/e(2n) = 2^p, so the digits
    gained per added node would fall as 1/n (a factor 8 over 4 doublings); geometric convergence
    e ~ rho^-n keeps them constant.
    """
    ns, errors = np.asarray(ns), np.asarray(errors)
    usable = errors > floor
    assert usable.sum() >= 3
    fit = linregress(ns[usable], np.log(errors[usable]))
    assert fit.slope < -0.1            # at least a factor 10 every 23 nodes (the slowest scene: 2-D)
    per_node = np.diff(-np.log(errors[usable])) / np.diff(ns[usable])
    assert per_node[-1] >= 0.4 * per_node[0]


@pytest.fixture(scope="module", params=sorted(SCENES))
def scene(request):
    D, density, law, log_p0_of_r = SCENES[request.param]
    A, V = flat_reference(D, log_p0_of_r, RADII)
    return Model(D, "flat", law, density), float(A), np.array(V, dtype=float)


def test_geometric_convergence_against_mpmath(scene):
    """The error falls geometrically in n against mpmath (tests/reference.py)."""
    model, A_ref, V_ref = scene
    ns = [9, 17, 33, 65, 129]
    errors = []
    for n in ns:
        sol = Quadrature(nodes=n).solve(model, OutputGrid(r=RADII))
        errors.append(max(abs(sol.A / A_ref - 1), np.max(np.abs(sol.V - V_ref))))
    assert errors[-1] <= 1e-10
    assert_geometric(ns, errors)


def test_adaptive_solve_meets_tolerance_and_estimate_is_honest(scene):
    model, A_ref, V_ref = scene
    for rtol in (1e-6, 1e-9, 1e-12):
        sol = Quadrature(rtol=rtol).solve(model, OutputGrid(r=RADII))
        assert sol.status is Status.success
        err = max(abs(sol.A / A_ref - 1), np.max(np.abs(sol.V - V_ref)))
        assert sol.error_estimate <= rtol
        assert err <= max(sol.error_estimate, 5e-16)   # the estimate bounds the true error
        assert err / rtol <= 1.0


def test_hemisphere_kernel_agrees_with_flat_where_density_is_uniform_far_out():
    """Flat and hemisphere kernels differ only through the dilated layer: same far field."""
    law = FreeVolumeP0(0.99, 0.6, 0.64)
    flat = Model(3.0, "flat", law, ExponentialDensity(0.6, 0.02, 3.0))
    hemi = Model(3.0, "hemisphere", law, ExponentialDensity(0.6, 0.02, 3.0))
    s_f = Quadrature(rtol=1e-12).solve(flat, OutputGrid(r=(60.0,)))
    s_h = Quadrature(rtol=1e-12).solve(hemi, OutputGrid(r=(60.0,)))
    assert s_f.success and s_h.success
    assert s_f.A != pytest.approx(s_h.A, rel=1e-6)    # the kernel matters...
    # ... yet both decay with the bulk p0 at large r: ln V / r^2 -> ln p0(phi_inf).
    for s in (s_f, s_h):
        assert np.log(s.V[0]) / 60.0**2 == pytest.approx(np.log(0.99), rel=0.05)


HEMISPHERE = json.loads((Path(__file__).parents[1] / "data" / "hemisphere_reference.json").read_text())


@pytest.mark.parametrize("name", sorted(HEMISPHERE))
def test_hemisphere_converges_against_committed_mpmath(name):
    """Hemisphere kernel (2-D weight (2/pi)/sqrt(1 - s^2) singular at s = 1: Gauss-Jacobi),
    against tests/data/hemisphere_reference.json (mpmath, 25 digits, make_hemisphere_reference.py).
    """
    ref = HEMISPHERE[name]
    kind, phi_inf, dphi, length = ref["density"]
    density = (ExponentialDensity if kind == "exponential" else GaussianDensity)(phi_inf, dphi, length)
    model = Model(float(ref["D"]), "hemisphere", FreeVolumeP0(*ref["law"]), density)
    A_ref, V_ref = float(ref["A"]), np.array([float(v) for v in ref["V"]])
    ns, errs = (9, 17, 33, 65, 129, 257), []
    for n in ns:
        sol = Quadrature(nodes=n).solve(model, OutputGrid(r=tuple(ref["r"])))
        errs.append(max(abs(sol.A / A_ref - 1), np.max(np.abs(sol.V - V_ref))))
        assert errs[-1] <= max(sol.error_estimate, 1e-15)   # the estimate is an upper bound
    assert errs[-1] <= 1e-13
    assert_geometric(ns, errs)
    sol = Quadrature(rtol=1e-12).solve(model, OutputGrid(r=tuple(ref["r"])))
    assert sol.success and abs(sol.A / A_ref - 1) <= 1e-12 and np.max(np.abs(sol.V - V_ref)) <= 1e-12


def test_max_refinements_is_reported():
    model = Model(2.0, "hemisphere", FreeVolumeP0(0.7, 0.8, 0.84), GaussianDensity(0.8, 0.03, 2.0))
    sol = Quadrature(rtol=1e-14, max_nodes=65).solve(model, OutputGrid(r=RADII))
    assert sol.status is Status.max_refinements
    assert "error estimate" in sol.message and "65 nodes" in sol.message
    assert sol.error_estimate > 1e-14


def test_options_are_validated():
    with pytest.raises(TypeError):
        Quadrature(nodez=33)
    with pytest.raises(ValueError, match="2\\^m \\+ 1"):
        Quadrature(nodes=32)


def test_velocity_beyond_the_domain_follows_the_asymptote():
    """Past the truncation radius V is below 1e-17 and still decreasing and positive."""
    model = Model(2.0, "flat", ConstantP0(0.7), UniformDensity(0.6))
    sol = Quadrature(rtol=1e-12).solve(model, OutputGrid(r=(1.0,)))
    r = np.array([200.0, 400.0])
    V = sol.velocity(r)
    assert np.all(V > 0) and V[1] < V[0] < 1e-17
    np.testing.assert_allclose(np.log(V), r * np.log(0.7), rtol=0.02)


def test_band_radii_are_the_roots_of_the_interpolant():
    """_radii on V = exp(-c t), -dV/dt = A g = c exp(-c t) at 129 nodes of [0, T] (D = 2: r = t,
    A = 1, ln Pi = ln c - c t): r_half = ln 2 / c to round-off, also when the root lies on a node
    or within an ulp of one (the Newton iterate then sits on the node: no 0/0 in the sums)."""
    from shearband.numerics._chebyshev import cc_nodes
    from shearband.solvers._quadrature import _radii

    errors = []
    for T in (20.0, 30.0, 40.0, 45.0):
        t = 0.5 * T * (1.0 + cc_nodes(129))[None, :]
        for k in range(12, 60):
            for eps in (0.0, 1e-16, -1e-16, 3e-16, -3e-16):
                c = np.log(2.0) / t[0, k] * (1.0 + eps)
                r_half, r_1e = _radii(1.0, 1, np.array([T]), np.ones(1), np.exp(-c * t),
                                      np.log(c) - c * t)[0]
                errors += [r_half * c / np.log(2.0) - 1.0, r_1e * c - 1.0]
    errors = np.abs(errors)
    assert np.all(np.isfinite(errors)) and errors.max() <= 1e-13, errors.max()
