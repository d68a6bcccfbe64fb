"""The discrete grain layers: where they stop, their sums, and the distance to the integrals."""

import numpy as np
import pytest
from _cases import solved

from shearband.forces import LAYER_TAIL, Layers, force_statistics, layers


def test_layer_count_follows_the_band_tail():
    # uniform 3-D: V = exp(-r^2 / (2 sigma^2)), so V(r_N) = 1e-12 at r = sigma sqrt(2 ln 1e12).
    _, sol = solved("uniform_3d")
    sigma2 = -1.0 / (2.0 * np.log(0.99))
    assert layers(sol, 3.0).n == int(np.ceil(np.sqrt(-2.0 * sigma2 * np.log(LAYER_TAIL)))) == 53
    lay = layers(sol, 3.0, 10)
    np.testing.assert_array_equal(lay.r, np.arange(10) + 0.5)
    np.testing.assert_allclose(lay.F, lay.r**2, rtol=0, atol=0)
    with pytest.raises(ValueError, match="at least one layer"):
        layers(sol, 3.0, 0)


def test_layer_sums_by_hand():
    lay = Layers(r=np.array([0.5, 1.5]), F=np.array([1.0, 2.0]), P=np.array([1.0, 0.25]))
    nu = np.array([0.5, 0.2])
    np.testing.assert_allclose(lay.nu, nu, rtol=1e-15)
    assert lay.mean_signal == pytest.approx(0.5 * 1.0 + 0.2 * 2.0, rel=1e-15)
    assert lay.F0 == pytest.approx((0.5 + 0.4) / 0.7, rel=1e-15)
    Q0, c, var = lay.limits()
    assert Q0 == pytest.approx(float(lay.spectrum(0.0)), rel=1e-14)
    assert c == pytest.approx(float(1e8**2 * lay.spectrum(1e8)), rel=1e-12)
    assert var == pytest.approx(np.sum(lay.F**2 * nu * (1 - nu)), rel=1e-14)


@pytest.mark.parametrize(("name", "bound"), [("uniform_3d", 1e-7), ("uniform_2d", 1e-4)])
def test_layer_sum_is_close_to_the_integral_for_wide_bands(name, bound):
    # The midpoint rule with a one-grain step: tiny error for the wide 3-D band (sigma = 7),
    # larger for the 2-D band (lambda = 2.8): the numbers docs/forces.md quotes.
    case, sol = solved(name)
    cmp = force_statistics(sol, case.model.dimension).layer_vs_integral
    assert abs(cmp["Q0"]) < bound
    assert abs(cmp["c_inf"]) < bound
    assert 0.5 < cmp["pulse_rate"] < 1.0
