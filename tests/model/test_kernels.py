"""Kernel rules: normalized weights, exact moments, and the 2-D endpoint singularity."""

import mpmath as mp
import numpy as np
import pytest

from shearband.model import KERNELS, kernel_nodes


def hemisphere_moment(D, k):
    """Integral_0^1 s^k (1 - s^2)^((D-3)/2) ds / B_D = Beta((k+1)/2, (D-1)/2) / (2 B_D), 30 digits."""
    mp.mp.dps = 30
    half = (mp.mpf(D) - 1) / 2
    B = mp.sqrt(mp.pi) * mp.gamma(half) / (2 * mp.gamma(mp.mpf(D) / 2))
    return mp.beta(mp.mpf(k + 1) / 2, half) / (2 * B)


@pytest.mark.parametrize("kernel", KERNELS)
@pytest.mark.parametrize("D", [1.5, 2.0, 2.5, 3.0, 4.0])
def test_weights_sum_to_one(kernel, D):
    s, w = kernel_nodes(kernel, D, 12)
    assert np.all((s >= 0) & (s <= 1)) and np.all(w > 0)
    assert w.sum() == pytest.approx(1.0, abs=1e-15)


@pytest.mark.parametrize("D", [1.5, 2.0, 2.5, 3.0, 4.0])
def test_hemisphere_normalization_matches_B_D(D):
    """The rule's raw weights integrate (1 - s^2)^((D-3)/2) to B_D; normalized, moments match."""
    s, w = kernel_nodes("hemisphere", D, 24)
    for k in (1, 2, 5):
        assert float(w @ s**k) == pytest.approx(float(hemisphere_moment(D, k)), rel=1e-13)


def test_2d_hemisphere_is_arcsine_weight():
    """D = 2: w(s) = (2/pi)/sqrt(1 - s^2); its mean of s is 2/pi, of s^2 is 1/2."""
    s, w = kernel_nodes("hemisphere", 2.0, 16)
    assert w @ s == pytest.approx(2 / np.pi, rel=1e-14)
    assert w @ s**2 == pytest.approx(0.5, rel=1e-14)


def test_3d_hemisphere_and_uniform_are_lebesgue():
    for kernel in ("hemisphere", "uniform"):
        s, w = kernel_nodes(kernel, 3.0, 8)
        assert w @ s**3 == pytest.approx(0.25, rel=1e-14)


def test_flat_is_a_single_node_at_one():
    s, w = kernel_nodes("flat", 2.5, 50)
    assert s.tolist() == [1.0] and w.tolist() == [1.0]


def test_unknown_kernel():
    with pytest.raises(ValueError, match="unknown kernel 'flatt'"):
        kernel_nodes("flatt", 3.0, 4)
