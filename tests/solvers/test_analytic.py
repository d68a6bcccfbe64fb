"""The closed form: V = p0^(r^(D-1)), A = -(D-1) ln p0, checked against mpmath at 30 digits."""

import mpmath as mp
import numpy as np
import pytest

from shearband.model import KERNELS, ConstantP0, FreeVolumeP0, Model, UniformDensity
from shearband.solvers import Analytic, OutputGrid

DIMENSIONS = [1.5, 2.0, 2.5, 3.0]
P0S = [0.3, 0.5, 0.7, 0.9, 0.99]


def exact(D, p0, r):
    """mpmath: V(r) = exp(r^(D-1) ln p0) and A at 30 digits."""
    mp.mp.dps = 30
    lp = mp.log(mp.mpf(p0))
    V = [mp.exp(mp.mpf(x) ** (mp.mpf(D) - 1) * lp) for x in r]
    return -(mp.mpf(D) - 1) * lp, V


@pytest.mark.parametrize("kernel", KERNELS)
@pytest.mark.parametrize("D", DIMENSIONS)
@pytest.mark.parametrize("p0", P0S)
def test_closed_form_to_round_off(D, p0, kernel):
    model = Model(D, kernel, ConstantP0(p0), UniformDensity(0.6))
    sol = Analytic().solve(model, OutputGrid(n_points=101))
    A_ref, V_ref = exact(D, p0, sol.r)
    V_ref = np.array(V_ref, dtype=float)
    assert abs(sol.A - float(A_ref)) / float(A_ref) <= 1e-14
    keep = V_ref > 1e-300
    assert np.max(np.abs(sol.V[keep] / V_ref[keep] - 1.0)) <= 1e-14
    lp = -np.log(p0)
    assert sol.r_half == pytest.approx((np.log(2) / lp) ** (1 / (D - 1)), rel=1e-15)
    assert sol.velocity(np.array([sol.r_half, sol.r_1e])) == pytest.approx([0.5, np.exp(-1)], rel=1e-14)


@pytest.mark.parametrize("p0", P0S)
def test_paper_2d_exponential(p0):
    """D = 2: V = exp(-r/lambda), lambda = -1/ln p0, A = 1/lambda (paper, section 2)."""
    lam = -1.0 / np.log(p0)
    r = np.linspace(0.0, 30.0 * lam, 61)
    sol = Analytic().solve(Model(2.0, "flat", ConstantP0(p0), UniformDensity(0.6)), OutputGrid(r=tuple(r)))
    np.testing.assert_allclose(sol.V, np.exp(-r / lam), rtol=1e-14, atol=0)
    assert sol.A == pytest.approx(1.0 / lam, rel=1e-15)
    np.testing.assert_allclose(sol.P, np.exp(-r / lam) / lam, rtol=1e-14, atol=0)
    assert sol.r_1e == pytest.approx(lam, rel=1e-15)


@pytest.mark.parametrize("p0", P0S)
def test_paper_3d_gaussian(p0):
    """D = 3: V = exp(-r^2/(2 sigma^2)), sigma^2 = -1/(2 ln p0), A = 1/sigma^2."""
    sigma2 = -1.0 / (2.0 * np.log(p0))
    r = np.linspace(0.0, 8.0 * np.sqrt(sigma2), 61)
    sol = Analytic().solve(Model(3.0, "hemisphere", ConstantP0(p0), UniformDensity(0.6)), OutputGrid(r=tuple(r)))
    np.testing.assert_allclose(sol.V, np.exp(-(r**2) / (2 * sigma2)), rtol=1e-14, atol=0)
    assert sol.A == pytest.approx(1.0 / sigma2, rel=1e-15)
    np.testing.assert_allclose(sol.P, r / sigma2 * np.exp(-(r**2) / (2 * sigma2)), rtol=1e-14, atol=1e-300)
    assert sol.r_1e == pytest.approx(np.sqrt(2 * sigma2), rel=1e-15)


def test_uniform_density_with_a_density_law_is_uniform():
    """A free-volume law on a uniform packing is a uniform p0 = p0(phi_inf)."""
    law = FreeVolumeP0(p0_ref=0.9, phi_ref=0.6, phi_max=0.64)
    model = Model(3.0, "flat", law, UniformDensity(0.61))
    sol = Analytic().solve(model, OutputGrid(r=(1.0, 2.0)))
    lp = float(law.log_p0(np.float64(0.61)))
    assert sol.A == pytest.approx(-2.0 * lp, rel=1e-15)
    np.testing.assert_allclose(sol.V, np.exp(np.array([1.0, 4.0]) * lp), rtol=1e-15)


def test_wall_rate_is_infinite_below_two_dimensions():
    """K ~ r^(D-2): P(0) is infinite for 1 < D < 2, finite for D = 2, zero above."""
    for D, expected in [(1.5, np.inf), (2.0, -np.log(0.7)), (3.0, 0.0)]:
        sol = Analytic().solve(Model(D, "flat", ConstantP0(0.7), UniformDensity(0.6)), OutputGrid(r=(0.0,)))
        assert sol.P[0] == pytest.approx(expected, rel=1e-15)


def test_refuses_a_varying_p0():
    from shearband.model import ExponentialDensity

    model = Model(3.0, "flat", FreeVolumeP0(0.9, 0.6, 0.64), ExponentialDensity(0.6, 0.01, 2.0))
    assert "varies" in Analytic.unsupported(model)
    with pytest.raises(ValueError, match="analytic"):
        Analytic().solve(model, OutputGrid())
