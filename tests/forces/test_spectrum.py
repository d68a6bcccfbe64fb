"""Q_r's normalisation, the fixed-pulse spectrum, Q(w) against mpmath, and its two limits."""

import mpmath
import numpy as np
import pytest
from _cases import solved, uniform_case
from scipy.integrate import quad

from shearband.forces import (
    fixed_pulse_spectrum,
    one_sided_from_paper,
    spectrum,
    telegraph_spectrum,
)

CASES = ["uniform_2d", "uniform_3d", "dilatancy_exponential_3d",
         "dilatancy_gaussian_2d_hemisphere"]


@pytest.mark.parametrize("P", [1e-3, 0.3, 5.0])
def test_telegraph_integrates_to_the_layer_variance(P):
    F = 3.0
    p = P / (1.0 + P)  # fraction of time on: tau0 / (tau0 + tau')
    var = F**2 * p * (1.0 - p)
    total = 2.0 * quad(lambda w: float(telegraph_spectrum(w, F, P)), 0.0, np.inf,
                       epsabs=0.0, epsrel=1e-13)[0]
    assert abs(total / var - 1.0) < 1e-12
    # One-sided in ordinary frequency: Integral_0^inf G(f) df = variance.
    G_total = quad(lambda f: float(one_sided_from_paper(telegraph_spectrum(2 * np.pi * f, F, P))),
                   0.0, np.inf, epsabs=0.0, epsrel=1e-13)[0]
    assert abs(G_total / var - 1.0) < 1e-12


@pytest.mark.parametrize("P", [0.05, 0.3, 2.0])
def test_fixed_pulse_spectrum_integrates_to_the_same_variance(P):
    F = 2.0
    nu = P / (1.0 + P)
    var = F**2 * nu * (1.0 - nu)
    K = 2000
    parts = [quad(lambda w: float(fixed_pulse_spectrum(w, F, P)), 2 * np.pi * k,
                  2 * np.pi * (k + 1), epsabs=0.0, epsrel=1e-12)[0] for k in range(K)]
    # Beyond W = 2 pi K the spectrum averages F^2 nu / (pi w^2): tail F^2 nu / (pi W) + O(W^-2).
    W = 2 * np.pi * K
    total = 2.0 * (np.sum(parts) + F**2 * nu / (np.pi * W))
    assert abs(total / var - 1.0) < 1e-7


def test_fixed_pulse_limits_differ_from_the_lorentzian():
    F, P = 1.5, 0.4
    lor0 = float(telegraph_spectrum(0.0, F, P))
    assert float(fixed_pulse_spectrum(0.0, F, P)) == pytest.approx(0.5 * lor0, rel=1e-14)
    assert float(fixed_pulse_spectrum(1e-3, F, P)) == pytest.approx(0.5 * lor0, rel=1e-6)
    k = np.arange(1, 6)
    assert np.all(fixed_pulse_spectrum(2 * np.pi * k, F, P) < 1e-30 * lor0)


def _mp_spectrum(omega, p0):
    """Q(w) of uniform 2-D (P = A exp(-A r), F = r) by mpmath to 30 digits."""
    mpmath.mp.dps = 30
    A = -mpmath.log(mpmath.mpf(p0))

    def q(r):
        P = A * mpmath.exp(-A * r)
        return r**2 * P / (mpmath.pi * (1 + P) * (omega**2 + (1 + P) ** 2))

    return float(mpmath.quad(q, [0, 5 / A, 20 / A, mpmath.inf]))


def test_uniform_2d_spectrum_against_mpmath():
    _, sol = uniform_case(2.0, 0.7)
    omega = np.array([1e-2, 0.3, 1.0, 3.0, 100.0])
    spec = spectrum(sol, 2.0, omega)
    ref = np.array([_mp_spectrum(mpmath.mpf(w), "0.7") for w in omega])
    assert np.max(np.abs(spec.Q / ref - 1.0)) < 1e-11
    assert spec.Q0 == pytest.approx(_mp_spectrum(mpmath.mpf(0), "0.7"), rel=1e-11)


@pytest.mark.parametrize("name", CASES)
def test_spectrum_reaches_both_asymptotes(name):
    case, sol = solved(name)
    spec = spectrum(sol, case.model.dimension)
    assert abs(spec.Q[0] / spec.Q0 - 1.0) < 1e-6
    assert abs(spec.omega[-1] ** 2 * spec.Q[-1] / spec.c_inf - 1.0) < 1e-6
    # Monotone decreasing, and the crossover near omega_0 = 1/tau0 (P << 1 in these cases).
    assert np.all(np.diff(spec.Q) < 0.0)
    assert 1.0 < spec.crossover < 1.1
