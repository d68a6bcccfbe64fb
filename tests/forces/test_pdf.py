"""rho(F): the paper's exponential for uniform p0 (to round-off), F0, and dilatancy departures."""

import numpy as np
import pytest
from _cases import solved, uniform_case
from scipy.integrate import quad

from shearband.forces import force_pdf

EPS = np.finfo(float).eps


@pytest.mark.parametrize("dimension", [2.0, 3.0])
@pytest.mark.parametrize("p0", [0.7, 0.99])
def test_uniform_rho_is_exponential_to_round_off(dimension, p0):
    _, sol = uniform_case(dimension, p0)
    pdf = force_pdf(sol, dimension)
    F0 = -1.0 / np.log(p0)
    F = np.linspace(0.0, 40.0 * F0, 2001)[1:]
    exact = np.exp(-F / F0) / F0
    # Round-off of r = F^(1/(D-1)), r^(D-1) and exp(F ln p0): a few ulps times (1 + F/F0).
    err = np.abs(pdf.rho(F) - exact) / (exact * EPS * (1.0 + F / F0))
    assert np.max(err) < 64.0
    assert abs(pdf.F0 / F0 - 1.0) < 1e-13
    assert abs(pdf.norm - 1.0) < 1e-13
    assert pdf.max_rel_departure < 1e-12
    assert pdf.l1_distance < 1e-12
    assert abs(pdf.kl_divergence) < 1e-12


def test_uniform_rho_through_the_quadrature_solver():
    # The generic (non closed-form) path: the solver's dense rate, accurate to its rtol.
    _, sol = uniform_case(3.0, 0.99, method="quadrature")
    assert sol.method == "quadrature"
    pdf = force_pdf(sol, 3.0)
    F0 = -1.0 / np.log(0.99)
    F = np.linspace(0.0, 20.0 * F0, 501)[1:]
    assert np.max(np.abs(pdf.rho(F) / (np.exp(-F / F0) / F0) - 1.0)) < 1e-8
    assert abs(pdf.F0 / F0 - 1.0) < 1e-9


@pytest.mark.parametrize("name", ["dilatancy_exponential_3d", "dilatancy_gaussian_2d_hemisphere"])
def test_mean_force_is_the_integral_of_the_survival_function(name):
    # Independent route to F0: Prob(F' > F) = V(r), so F0 = Integral V dF, from sol.velocity
    # (the solver's cumulative integral), not from the rate that force_pdf uses.
    case, sol = solved(name)
    D = case.model.dimension
    pdf = force_pdf(sol, D)
    r_end = pdf.F_end ** (1.0 / (D - 1.0))
    ref = quad(lambda r: float(sol.velocity(np.asarray(r))) * (D - 1.0) * r ** (D - 2.0),
               0.0, r_end, epsabs=0.0, epsrel=1e-13, limit=200)[0]
    assert abs(pdf.F0 / ref - 1.0) < 1e-9
    assert abs(pdf.norm - 1.0) < 1e-9
    # Dilatancy is a real departure, well above round-off, and the measures agree in sign.
    assert pdf.max_rel_departure > 1e-3
    assert pdf.l1_distance > 1e-4
    assert pdf.kl_divergence > 0.0


def test_kl_equals_the_entropy_gap():
    # The exponential is the maximum-entropy law with mean F0: KL = ln(e F0) - h(rho).
    _, sol = solved("dilatancy_gaussian_2d_hemisphere")
    pdf = force_pdf(sol, 2.0)
    h = quad(lambda F: -float(pdf.rho(F)) * np.log(float(pdf.rho(F))), 0.0, pdf.F_end,
             epsabs=1e-15, epsrel=1e-13, limit=400)[0]
    assert abs(pdf.kl_divergence - (np.log(np.e * pdf.F0) - h)) < 1e-10
