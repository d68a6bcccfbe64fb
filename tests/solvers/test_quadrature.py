"""Quadrature: the uniform closed form to <= 1e-12, geometric convergence against mpmath."""

import json
import re
from pathlib import Path

import mpmath as mp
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


def test_interpolant_at_nodes_and_between_them():
    """_interpolate (per-row points, the feature check's path) and the shared interpolation
    matrix (the output path) reproduce a degree-20 polynomial from its values at 33 nodes, at
    points between the nodes and exactly on them (r = 0, the domain's end, an interior node),
    in rows with and without such hits: to round-off against numpy's Chebyshev evaluation, and
    exactly the node value on a node (no 0/0 in the barycentric sums)."""
    from numpy.polynomial import chebyshev as C

    from shearband.numerics._chebyshev import cc_nodes
    from shearband.solvers._quadrature import _interpolate

    n, rng = 33, np.random.default_rng(3)
    coef = rng.standard_normal((2, 21))
    nodes = cc_nodes(n)
    V = np.stack([C.chebval(nodes, c) for c in coef])
    x = np.array([[-0.93, -0.2, 0.31, 0.77, 0.999],   # no node in this row
                  [nodes[0], -0.41, nodes[12], 0.5, nodes[-1]]])
    exact = np.stack([C.chebval(x[i], coef[i]) for i in range(2)])
    scale = np.abs(coef).sum(axis=1, keepdims=True)  # bounds |p| on [-1, 1]
    for got in (_interpolate(V, x), np.stack([_interpolate(V[i:i + 1], x[i:i + 1], shared=True)[0]
                                              for i in range(2)])):
        assert np.max(np.abs(got - exact) / scale) <= 1e-14
        assert got[1, 0] == V[1, 0] and got[1, 2] == V[1, 12] and got[1, 4] == V[1, -1]


def test_band_radii_are_the_roots_of_the_interpolant():
    """_radii on V = exp(-c t), -dV/dt = A g = c exp(-c t) at 129 nodes of [0, T] (D = 2: r = t,
    A = 1): r_half = ln 2 / c to round-off, also when the root lies on a node
    or within an ulp of one (the Newton iterate then sits on the node: no 0/0 in the sums)."""
    from shearband.numerics._chebyshev import cc_nodes
    from shearband.solvers._quadrature import _radii

    errors = []
    for T in (20.0, 30.0, 40.0, 45.0):
        t = 0.5 * T * (1.0 + cc_nodes(129))[None, :]
        for k in range(12, 60):
            for eps in (0.0, 1e-16, -1e-16, 3e-16, -3e-16):
                c = np.log(2.0) / t[0, k] * (1.0 + eps)
                r_half, r_1e = _radii(np.array([T]), np.ones(1), np.exp(-c * t),
                                      c * np.exp(-c * t))[0]
                errors += [r_half * c / np.log(2.0) - 1.0, r_1e * c - 1.0]
    errors = np.abs(errors)
    assert np.all(np.isfinite(errors)) and errors.max() <= 1e-13, errors.max()


@pytest.mark.parametrize("D", [2.0, 3.0])
@pytest.mark.parametrize("p0", [0.3, 0.7, 0.9, 0.99])
def test_tail_to_relative_accuracy(D, p0):
    """Uniform case: |V/V_exact - 1| <= 1e-12 wherever V_exact >= 1e-12, in the single solve and
    in solve_batch. (V from the Clenshaw-Curtis weights alone is accurate to ~1e-16 absolute: a
    relative error of 1e-5 where V = 1e-11.)"""
    model = Model(D, "flat", ConstantP0(p0), UniformDensity(0.6))
    r_end = (np.log(1e12) / -np.log(p0)) ** (1.0 / (D - 1.0))
    r = np.linspace(0.0, 1.05 * r_end, 397)  # between the nodes, down to V = 4e-14
    sol = Quadrature(rtol=1e-10).solve(model, OutputGrid(r=tuple(r)))
    assert sol.success
    V_exact = np.array([float(mp.exp(mp.mpf(x) ** (D - 1) * mp.log(p0))) for x in r])
    check = V_exact >= 1e-12
    assert check.sum() >= 350 and V_exact.min() < 1e-12
    for V in (sol.V, Quadrature(rtol=1e-10).solve_batch([model, model], r).V[1]):
        assert np.max(np.abs(V[check] / V_exact[check] - 1.0)) / 1e-12 <= 1.0



@pytest.mark.parametrize("D, kernel, p0, density", [
    (3.0, "flat", 0.98, ExponentialDensity(0.6, 0.03, 20.0)),
    (2.0, "hemisphere", 0.9, GaussianDensity(0.6, 0.03, 5.0)),
    (1.2, "uniform", 0.3, ExponentialDensity(0.6, 0.02, 30.0)),  # ln Pi's steepest groups
])
def test_grouped_far_panels_match_single_panels(D, kernel, p0, density, monkeypatch):
    """Beyond the last tail point the panels are summed four at a time under a 16-point rule;
    with one panel per 8-point rule (the former sums, checked against mpmath and QUADPACK by
    the tests above) V agrees to 1e-13 relative wherever V >= 1e-12. The reference comes from
    the same solve with one more radius near the band's end, which leaves no panel beyond it to
    group (every V depends only on the panels from its own on)."""
    from shearband.solvers import _quadrature

    model = Model(D, kernel, FreeVolumeP0(p0, 0.6, 0.64), density)
    solver = Quadrature(rtol=1e-10)
    q, a = _quadrature.radial_power(D)
    T = _quadrature.truncation_radius(model, q, a, 1)
    # Up to 0.8 of the band's end in t (r = t^q): groups of panels lie beyond the last radius.
    r = (np.linspace(0.02, 0.8, 60) * T) ** q
    groups = []
    gauss = _quadrature._gauss

    def counted(*args, gauss=gauss, groups=groups):
        groups.append(int(np.count_nonzero(args[8])))
        return gauss(*args)

    monkeypatch.setattr(_quadrature, "_gauss", counted)
    grouped = solver.solve(model, OutputGrid(r=tuple(r))).V
    assert sum(groups) >= 6  # the grouped rule was used (two rows a group)
    groups.clear()
    single = solver.solve(model, OutputGrid(r=(*r, (0.9999 * T) ** q))).V[:-1]
    assert sum(groups) == 0
    check = single >= 1e-12
    assert check.sum() >= 20 and np.any(single[check] < 1e-5)
    assert np.max(np.abs(grouped[check] / single[check] - 1.0)) / 1e-13 <= 1.0

def _standard_chop(coeffs, tol):
    """Chebfun's standardChop, transcribed line by line (1-based as in the MATLAB source)."""
    n = len(coeffs)
    if n < 17:
        return n
    b = np.abs(coeffs)
    m = np.maximum.accumulate(b[::-1])[::-1]
    if m[0] == 0:
        return 1
    envelope = m / m[0]
    for j in range(2, n + 1):
        j2 = round(1.25 * j + 5)
        if j2 > n:
            return n                                   # no plateau: not happy
        e1, e2 = envelope[j - 1], envelope[j2 - 1]
        r = 3 * (1 - np.log(e1) / np.log(tol)) if e1 > 0 else 0.0
        if e1 == 0 or e2 / e1 > r:
            return j - 1                               # a plateau: happy (cutoff < n)
    return n


def test_envelope_plateau_is_standard_chops_test(rng):
    """Happy exactly when standardChop's cutoff is below n, on 2000 random decaying series with
    noise plateaus (given as their envelopes, scaled at random: the test is scale-invariant), and
    never for fewer than 17 coefficients."""
    from shearband.numerics._chebyshev import envelope_plateau

    def envelope(c):
        return np.maximum.accumulate(np.abs(c)[::-1])[::-1][None, :]

    agree = 0
    for _ in range(2000):
        n = int(rng.choice([17, 33, 65, 129]))
        c = rng.uniform(0.5, 0.99) ** np.arange(n) * rng.uniform(0.5, 1.5, n)
        c += 10 ** rng.uniform(-17, -6) * rng.standard_normal(n)
        tol = 10 ** rng.uniform(-15, -4)
        scaled = envelope(c) * 2.0 ** rng.integers(-20, 20)
        agree += bool(envelope_plateau(scaled, tol)[0]) == (_standard_chop(c, tol) < n)
    assert agree == 2000
    assert not envelope_plateau(np.full((1, 16), 1e-20), 1e-10)[0]
    assert envelope_plateau(np.zeros((1, 17)), 1e-10)[0]


def test_levels_double_only_when_the_coefficients_say_so(scene):
    """A level whose coefficients pass standardChop's test is the answer, and n doubles only past
    levels that fail it: the accepted n is the first adaptive level (65, 129, ...) that passes
    on its own (``nodes = n``), the one below fails, and the error against mpmath is far below
    rtol. The 3-D scene needs one level of 65 nodes; the 2-D one, a thin wall layer in a band
    of T = 128 grains, needs 257 (the old three-level comparison needed 257 too)."""
    model, A_ref, V_ref = scene
    sol = Quadrature(rtol=1e-10).solve(model, OutputGrid(r=RADII))
    err = max(abs(sol.A / A_ref - 1), np.max(np.abs(sol.V - V_ref)))
    n = sol.stats.nodes
    assert sol.success and sol.stats.iterations == {65: 1, 129: 2, 257: 3}[n]
    assert err <= max(sol.error_estimate, 5e-16) and err / 1e-10 <= 1e-3
    assert Quadrature(rtol=1e-10, nodes=n).solve(model, OutputGrid(r=RADII)).success
    if n > 65:
        below = Quadrature(rtol=1e-10, nodes=(n + 1) // 2).solve(model, OutputGrid(r=RADII))
        assert below.status is Status.max_refinements and below.error_estimate > 1e-10
    assert n == (65 if model.dimension == 3.0 else 257)


@pytest.mark.parametrize("D", [2.9, 2.99, 3.001, 2.3])
def test_non_integer_dimension_converges_at_the_default_tolerance(D):
    """Issue 14: with q = 1/(D-1) for these D, phi(t^q) had a branch point at the wall and every
    solve stopped at 1025 nodes with estimates of 1.4e-10 > 1e-10. An integer q (a = q (D-1)
    >= 5) restores fast convergence: success at rtol 1e-10, error <= 1e-12 against mpmath."""
    law, density = FreeVolumeP0(0.99, 0.6, 0.64), ExponentialDensity(0.6, 0.02, 3.0)
    A_ref, V_ref = flat_reference(
        D, lambda r: free_volume_log_p0(exponential_phi(r, 0.6, 0.02, 3.0), 0.99, 0.6, 0.64), RADII)
    sol = Quadrature().solve(Model(D, "flat", law, density), OutputGrid(r=RADII))
    err = max(abs(sol.A / float(A_ref) - 1), np.max(np.abs(sol.V - np.array(V_ref, dtype=float))))
    assert sol.success and sol.stats.nodes <= 129
    assert err <= max(sol.error_estimate, 5e-16) and err / 1e-10 <= 1e-2


def test_band_beyond_the_float_range_is_unsupported():
    """Issue 14: D = 1.0001 with p0 = 0.7 raised OverflowError. The band reaches ln Pi = -40 at
    r = (40 / -ln p0)^(1/(D-1)) = 10^20498 grains: no float radius reaches it (as D -> 1,
    V -> p0 for every r > 0). Both methods refuse it, naming D; D = 1.01 is still solved."""
    from shearband.solvers import Analytic

    for model in (Model(1.0001, "flat", ConstantP0(0.7), UniformDensity(0.6)),
                  Model(1.0001, "flat", FreeVolumeP0(0.7, 0.6, 0.64), ExponentialDensity(0.6, 0.02, 3.0))):
        why = Quadrature.unsupported(model)
        assert "model.dimension = 1.0001" in why and "floating-point" in why
        assert re.search(r"r = 10\^2\d{4} grain diameters", why)
        with pytest.raises(ValueError, match=r"model\.dimension = 1\.0001"):
            Quadrature().solve(model, OutputGrid(r=(1.0,)))
        with pytest.raises(ValueError, match=r"model\.dimension = 1\.0001"):
            Quadrature().solve_batch([model, model], np.array([1.0]))
    assert "model.dimension = 1.0001" in Analytic.unsupported(
        Model(1.0001, "flat", ConstantP0(0.7), UniformDensity(0.6)))
    wide = Model(1.01, "flat", ConstantP0(0.7), UniformDensity(0.6))
    assert Quadrature.unsupported(wide) is None and Analytic.unsupported(wide) is None
    sol = Quadrature().solve(wide, OutputGrid(r=(0.0, 1.0, 1e100)))
    assert sol.success
    np.testing.assert_allclose(sol.V, 0.7 ** (np.array([0.0, 1.0, 1e100]) ** 0.01), rtol=1e-10)


@pytest.mark.parametrize("kernel", ["uniform", "hemisphere"])
def test_thin_layer_with_a_nonlocal_kernel_below_d2_is_confirmed(kernel):
    """D = 1.5, p0 = 0.99, a 3-grain layer in a band of ~10^4 grains: the kernel rule converges
    algebraically, unseen by the coefficients in t (the uniform kernel once succeeded with an
    estimate of 1e-13 and an error of 2.3e-10, a silently wrong cell of the stability map).
    Such levels must agree with the level below: here they never do by 1025 nodes, and the
    failure is reported with an estimate that bounds the error (against the tanh-sinh reference
    with a graded kernel rule)."""
    from shearband.bench._reference import reference_for

    model = Model(1.5, kernel, FreeVolumeP0(0.99, 0.6, 0.64), ExponentialDensity(0.6, 0.01, 3.0))
    ref = reference_for(model)
    sol = Quadrature().solve(model, OutputGrid(r=tuple(ref.r)))
    assert sol.status is Status.max_refinements
    assert max(ref.errors(sol.A, sol.V)) <= sol.error_estimate


@pytest.mark.parametrize("kernel", ["flat", "hemisphere"])
@pytest.mark.parametrize("D", [2.0, 3.0])
@pytest.mark.parametrize("density", [ExponentialDensity(0.6, 0.02, 3.0), ExponentialDensity(0.6, -0.02, 3.0),
                                     GaussianDensity(0.6, 0.03, 5.0), GaussianDensity(0.6, -0.01, 2.0)],
                         ids=["exp-dilated", "exp-compacted", "gauss-dilated", "gauss-compacted"])
def test_closed_form_truncation_bounds_ln_pi_and_is_tight(density, D, kernel):
    """T in closed form (no scan) where ln p0(phi(r)) is monotone: ln Pi(t^q) <= -40 for every
    t >= T (on a dense grid to 20 T, the kernel rule of the 65-node level), and T is at most
    2^(1/8) (the rounding) times 1.1 past the root of ln Pi = -44 (dilated: the one step from
    the far value) or -40 (compacted: the bound), found by Brent."""
    from scipy.optimize import brentq

    from shearband.numerics._radial import log_p0_falls
    from shearband.solvers._quadrature import truncation_radius

    model = Model(D, kernel, FreeVolumeP0(0.99, 0.6, 0.64), density)
    assert bool(log_p0_falls(model, 1)[0]) == (density.delta_phi > 0)
    q, a = radial_power(D)
    n_s = 1 if kernel == "flat" else 33
    T = truncation_radius(model, q, a, n_s)

    def log_pi(t):
        return model.log_pi(np.asarray(t, dtype=float) ** q, n_s)

    t = np.geomspace(T, 20.0 * T, 2000)
    assert np.all(log_pi(t) <= -40.0)
    # Dilated: one step from the far value to ln Pi = -44; compacted: the bound, ln Pi = -40.
    level = 44.0 if density.delta_phi > 0 else 40.0
    root = brentq(lambda s: float(log_pi(np.array([s]))[0]) + level, 1e-6, T)
    assert root <= T <= 2.0 ** 0.125 * 1.1 * root


def test_log_p0_trend_is_known_only_for_monotone_laws():
    from shearband.model import TableP0
    from shearband.numerics._radial import log_p0_falls

    law = FreeVolumeP0(0.99, 0.6, 0.64)
    constant = Model(3.0, "flat", ConstantP0(0.9), ExponentialDensity(0.6, 0.02, 3.0))
    assert log_p0_falls(constant, 2).tolist() == [False, False]
    assert log_p0_falls(Model(3.0, "flat", law, UniformDensity(0.6)), 1).tolist() == [False]
    table = TableP0((0.5, 0.6, 0.7), (0.999, 0.99, 0.9))
    assert log_p0_falls(Model(3.0, "flat", table, ExponentialDensity(0.6, 0.02, 3.0)), 1) is None


def test_cached_state_is_shared_by_structure_only():
    """Two models that differ in one number (p0_ref) give bit-identical results whichever is
    solved first and whatever the caches hold (node sets, level operators, kernel rules and
    output interpolation matrices are keyed on sizes and points, never on a model)."""
    from shearband.model._kernels import kernel_nodes
    from shearband.solvers import _quadrature as quad

    density = GaussianDensity(0.8, 0.03, 2.0)
    models = [Model(2.0, "hemisphere", FreeVolumeP0(p, 0.8, 0.84), density) for p in (0.7, 0.75)]
    grid = OutputGrid(r=(0.0, 1.0, 5.0, 30.0, 60.0))

    def solve(m):
        return Quadrature(rtol=1e-10).solve(m, grid)

    first = [solve(m) for m in models]
    assert first[0].A != first[1].A and first[0].stats.nodes == first[1].stats.nodes == 257
    for cached in (quad._level_operators, quad._shifted_nodes, quad._level_sizes, quad._shared_weights,
                   quad._lagrange_weights, kernel_nodes):
        cached.cache_clear()
    second = [solve(m) for m in reversed(models)][::-1]
    for a, b in zip(first, second, strict=True):
        assert (a.A, a.r_half, a.r_1e, a.error_estimate) == (b.A, b.r_half, b.r_1e, b.error_estimate)
        assert np.array_equal(a.V, b.V) and np.array_equal(a.P, b.P)


def test_tail_on_coarse_panels_with_a_nonlocal_kernel_to_relative_accuracy():
    """The 2-D hemisphere scene (257 nodes, a 129-point kernel rule: tail panels on the 65-node
    level's nodes, pieces interpolated from their panel): |V/V_ref - 1| <= 1e-12 where
    1e-12 <= V <= 1e-3, V_ref the same model's K = exp(ln Pi) (its 129-point kernel rule)
    integrated by QUADPACK to 2e-14 from r outward."""
    from scipy.integrate import quad

    model = Model(2.0, "hemisphere", FreeVolumeP0(0.7, 0.8, 0.84), GaussianDensity(0.8, 0.03, 2.0))
    r = np.array([22.0, 31.7, 43.3, 58.9, 71.0, 76.0])
    sol = Quadrature(rtol=1e-10).solve(model, OutputGrid(r=tuple(r)))
    assert sol.success and sol.stats.nodes == 257

    def K(x):
        return float(np.exp(model.log_pi(np.array([x]), 129))[0])

    def integral(lo, hi):
        return quad(K, lo, hi, epsabs=0.0, epsrel=2e-14, limit=400)[0]

    end = 200.0  # ln Pi(200) ~ -71: the rest is below 1e-30 of every V here
    A_ref = 1.0 / (integral(0.0, 10.0) + integral(10.0, end))
    V_ref = np.array([A_ref * integral(x, end) for x in r])
    assert np.all((V_ref >= 1e-12) & (V_ref <= 1e-3))
    assert abs(sol.A / A_ref - 1.0) <= 1e-12
    assert np.max(np.abs(sol.V / V_ref - 1.0)) / 1e-12 <= 1.0


def test_end_slope_differentiates_the_interpolant_at_one():
    """sum_j d_j f_j = p'(1): T_k'(1) = k^2 for every Chebyshev polynomial up to degree n - 1,
    and the slope of exp(sin 3x) to its interpolation error (65 nodes), against the closed
    form."""
    from numpy.polynomial import chebyshev as C

    from shearband.numerics._chebyshev import cc_nodes, end_slope

    for n in (9, 33, 65):
        x = cc_nodes(n)
        slopes = [end_slope(n) @ C.chebval(x, np.eye(n)[k]) for k in range(n)]
        # Errors normalised by the largest slope, (n - 1)^2: the sums cancel terms that size.
        assert np.max(np.abs(np.array(slopes) - np.arange(n) ** 2)) / (n - 1) ** 2 <= 1e-13
    x = cc_nodes(65)
    exact = 3.0 * np.cos(3.0) * np.exp(np.sin(3.0))
    assert abs(end_slope(65) @ np.exp(np.sin(3.0 * x)) / exact - 1.0) <= 1e-11


def test_batch_with_both_trends_matches_single_solves():
    """A stack mixing dilated and compacted layers (ln p0(phi(r)) falling in some scenes, rising
    in others: both branches of the closed-form T in one stack) and varying phi_inf, with
    Gaussian and exponential profiles and a nonlocal kernel: every scene bit-identical to its
    single solve, V in the tail included."""
    r = np.linspace(0.0, 120.0, 41)
    for kernel, density in (("flat", ExponentialDensity), ("hemisphere", GaussianDensity)):
        models = [Model(3.0, kernel, FreeVolumeP0(0.99, 0.6, 0.64), density(phi, d, L))
                  for phi in (0.58, 0.6) for d in (-0.02, 0.01, 0.03) for L in (0.7, 6.0)]
        batch = Quadrature(rtol=1e-10).solve_batch(models, r)
        assert np.any(batch.V < 1e-8)
        for i, m in enumerate(models):
            sol = Quadrature(rtol=1e-10).solve(m, OutputGrid(r=tuple(r)))
            assert (batch.A[i], batch.r_half[i], batch.r_1e[i], batch.error_estimate[i]) == (
                sol.A, sol.r_half, sol.r_1e, sol.error_estimate)
            assert np.array_equal(batch.V[i], sol.V) and batch.message[i] == sol.message


def test_steep_coefficient_fall_is_trusted_without_a_plateau():
    """_estimate on a series c_k = rho^k at 65 coefficients and tol = 1e-12: standardChop's
    plateau test needs the envelope below tol by j = 48 (j2 = 1.25 j + 5 <= 65), which rho = 0.6
    reaches only at k = 54, so it says not converged. Falling by 0.6^32 = 8e-8 over the upper
    half, the series is accepted on its extrapolated tail, which bounds the true tail beyond n
    (the geometric sum); rho = 0.75 (a fall of 1e-4) is not, and neither is a stalled series."""
    from shearband.numerics._chebyshev import envelope_plateau
    from shearband.solvers._quadrature import _estimate

    n, tol, one = 65, 1e-12, np.ones(1)
    V = np.zeros((1, n))
    for rho, trusted in ((0.6, True), (0.75, False)):
        c = rho ** np.arange(n)[None, :]
        assert not envelope_plateau(np.maximum.accumulate(c[:, ::-1], axis=1)[:, ::-1], tol)[0]
        est, happy = _estimate(c, one, np.full((1, 1), 1.0), V, tol)
        assert bool(happy[0]) is trusted
        assert est[0] >= rho**n / (1.0 - rho)   # the tail the 65 coefficients miss
    stalled = np.concatenate([0.6 ** np.arange(33), np.full(32, 0.6**32)])[None, :]
    assert not _estimate(stalled, one, np.full((1, 1), 1.0), V, tol)[1][0]


def test_one_level_at_rtol_1e12_against_mpmath(scene):
    """The 3-D scene's 65 nodes are accepted at rtol 1e-12 (they were refused for want of a
    plateau, and 129 nodes taken, at an error of 4e-16): the error against mpmath stays below
    the estimate and 1e-3 rtol. The 2-D scene's thin layer still needs 257 nodes."""
    model, A_ref, V_ref = scene
    sol = Quadrature(rtol=1e-12).solve(model, OutputGrid(r=RADII))
    err = max(abs(sol.A / A_ref - 1), np.max(np.abs(sol.V - V_ref)))
    assert sol.success and sol.stats.nodes == (65 if model.dimension == 3.0 else 257)
    assert err <= max(sol.error_estimate, 5e-16) and err / 1e-12 <= 1e-3


def test_free_volume_b_is_per_law():
    """b is computed once per law (a cached property): laws that differ in one number, a copy
    made by dataclasses.replace and a stacked law each have their own, equal to the formula."""
    import dataclasses
    import math

    from shearband.numerics._stack import stack_models

    laws = [FreeVolumeP0(p, 0.6, 0.64) for p in (0.99, 0.98)]
    laws.append(dataclasses.replace(laws[0], p0_ref=0.97))
    for law in laws:
        law.log_p0(0.6)  # fills the cache
        b = -math.log(law.p0_ref) * (0.64 - 0.6) / 0.6
        assert abs(law.b / b - 1) <= 1e-15
        assert abs(law.log_p0(0.62) / (-b * 0.62 / (0.64 - 0.62)) - 1) <= 1e-15
    assert len({law.b for law in laws}) == 3
    stacked = stack_models([Model(3.0, "flat", law, ExponentialDensity(0.6, 0.02, 3.0))
                            for law in laws]).p0
    assert np.array_equal(np.ravel(stacked.b), [law.b for law in laws])
