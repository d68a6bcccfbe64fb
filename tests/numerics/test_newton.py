"""The spectral Newton core: its residual is the shared one, its analytic Jacobian is the
residual's derivative, and chord steps reach the same root as full Newton steps."""

from pathlib import Path

import numpy as np
import pytest

from shearband import load_case
from shearband.numerics import _newton
from shearband.numerics._coupled import (
    collocation_residual,
    coupled_grid,
    coupled_power,
    first_guess,
    kernel_size,
    mean_log_p0_at_nodes,
    node_rates,
    truncation,
)
from shearband.numerics._newton import collocation_newton, collocation_system

CASES = Path(__file__).resolve().parents[2] / "cases"

CONFIGS = {
    "2-D flat smoothed": ("dilatancy_coupled_2d", {"model.kernel": "flat", "density.smoothing": 1.0,
                                                   "density.rate_scale": 0.1,
                                                   "density.delta_phi": 0.02}),
    "3-D hemisphere smoothed": ("dilatancy_coupled_smoothed_3d", {}),
    "D = 1.5 hemisphere": ("dilatancy_coupled_2d", {"model.dimension": 1.5}),
    "3-D uniform kernel": ("dilatancy_coupled_3d", {"model.kernel": "uniform"}),
}


def _system(name, n=33):
    file, values = CONFIGS[name]
    c = load_case(CASES / f"{file}.toml")
    model = (c.with_values(values) if values else c).model
    T, (q, _) = truncation(model), coupled_power(model)
    grid = coupled_grid(n, kernel_size(model.kernel, n), model.dimension, model.kernel, q)
    phi = first_guess(model, grid, T)
    # A generic point near the solution, not the solution itself (every term of J matters).
    phi = phi + 1e-3 * model.density.delta_phi * np.cos(np.arange(n))
    if model.dimension != 2.0:
        phi[0] = first_guess(model, grid, T)[0]
    return model, grid, T, phi


@pytest.mark.parametrize("name", CONFIGS)
def test_residual_is_the_shared_collocation_residual(name):
    model, grid, T, phi = _system(name)
    residual, _ = collocation_system(model, grid, T)
    smoothed = model.density.smoothing > 0.0
    mlp = mean_log_p0_at_nodes(phi, grid, model.p0)
    shared = collocation_residual(phi, mlp, model.p0, model.density, T, grid, smoothed)
    scale = np.max(np.abs(shared)) + 1e-300
    assert np.max(np.abs(residual(phi)[1] - shared)) <= 1e-13 * max(scale, 1.0)


@pytest.mark.parametrize("name", CONFIGS)
def test_jacobian_is_the_residual_derivative(name):
    # Independent reference: central differences of the residual, column by column (step h,
    # truncation error ~h^2, round-off ~eps |R| / h), error normalised by that tolerance.
    model, grid, T, phi = _system(name)
    residual, jacobian = collocation_system(model, grid, T)
    J = jacobian(residual(phi)[0])
    h, n = 1e-6, grid.n
    fd = np.empty((n, n))
    for k in range(n):
        e = np.zeros(n)
        e[k] = h
        fd[:, k] = (residual(phi + e)[1] - residual(phi - e)[1]) / (2.0 * h)
    tol = 1e-7 * np.max(np.abs(fd), axis=1, keepdims=True) + 1e-9
    assert np.max(np.abs(J - fd) / tol) <= 1.0


@pytest.mark.parametrize("name", ["2-D flat smoothed", "3-D hemisphere smoothed"])
def test_chord_steps_reach_the_full_newton_root(name, monkeypatch):
    model, grid, T, phi0 = _system(name, n=49)
    chord = collocation_newton(model, grid, T, phi0)
    monkeypatch.setattr(_newton, "REFRESH", 0.0)  # a fresh Jacobian at every step
    full = collocation_newton(model, grid, T, phi0)
    assert chord.converged and full.converged
    # (the first step always keeps its factors: there is no earlier step to compare with)
    assert chord.jacobians < chord.iterations - 1 and full.jacobians == full.iterations - 1
    assert np.max(np.abs(chord.phi - full.phi)) <= 10.0 * max(chord.floor, full.floor)
    assert abs(chord.A - full.A) <= 1e-12 * full.A


def test_non_finite_start_is_not_converged():
    model, grid, T, phi = _system("3-D hemisphere smoothed")
    out = collocation_newton(model, grid, T, np.full_like(phi, np.nan))
    assert not out.converged and out.iterations == 0


@pytest.mark.parametrize("name", CONFIGS)
def test_result_profiles_are_node_rates_at_the_root(name):
    # A, V, P and phi_ss(P) come from the last residual's state; node_rates is the shared definition.
    model, grid, T, phi0 = _system(name)
    out = collocation_newton(model, grid, T, phi0)
    assert out.converged
    rates = node_rates(out.phi, grid, model.p0, model.density, T)
    assert abs(out.A - rates.A) <= 1e-14 * rates.A
    np.testing.assert_allclose(out.V, rates.V, rtol=1e-13, atol=1e-16)
    np.testing.assert_allclose(out.P, rates.P, rtol=1e-13, atol=1e-16)
    np.testing.assert_allclose(out.target, rates.phi_target, rtol=1e-14, atol=0.0)
