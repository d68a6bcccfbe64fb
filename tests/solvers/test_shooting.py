"""Coupled shooting (diffrax + optimistix): agreement where it is stable, refusal where not."""

import numpy as np
import pytest

from shearband import Status
from shearband.model import CoupledDensity, FreeVolumeP0, Model
from shearband.numerics._shooting import shooting_unsupported, solve_coupled_shooting
from shearband.solvers import METHODS

from ._coupled_cases import GRID, case, difference, uniform_errors

# A smoothing of 8 grains: R / smoothing ~ 7.5, so the growing mode is harmless.
WIDE = {"density__smoothing": 8.0}


def test_uniform_closed_form():
    c = case("dilatancy_coupled_smoothed_3d", density__delta_phi=0.0, **WIDE)
    sol = solve_coupled_shooting(c.model, GRID, rtol=1e-9)
    assert sol.status is Status.success, sol.message
    e_A, e_V = uniform_errors(sol, c.model, 1e-9)
    assert e_A <= 1.0 and e_V <= 1.0


@pytest.mark.parametrize(
    "kernel", ["hemisphere", pytest.param("flat", marks=pytest.mark.slow)]  # flat: 2nd compile
)
def test_agrees_with_spectral_on_a_wide_smoothing(kernel):
    c = case("dilatancy_coupled_smoothed_3d", model__kernel=kernel, **WIDE)
    shot = solve_coupled_shooting(c.model, GRID, rtol=1e-9)
    spec = METHODS["spectral"](rtol=1e-10).solve(c.model, GRID)
    assert shot.status is Status.success, shot.message
    assert difference(shot, spec) <= shot.error_estimate + spec.error_estimate


def test_growing_mode_is_detected_on_the_case_file():
    # smoothing = 3 grains over R ~ 65: exp(R / smoothing) ~ 3e9 amplifies round-off past 1e-10.
    c = case("dilatancy_coupled_smoothed_3d")
    sol = solve_coupled_shooting(c.model, GRID, rtol=1e-10)
    assert sol.status is Status.unstable
    assert "growing mode" in sol.message
    assert np.all(np.isnan(sol.V))


def test_blow_up_is_reported():
    c = case("dilatancy_coupled_smoothed_3d", density__smoothing=0.5)
    sol = solve_coupled_shooting(c.model, GRID, rtol=1e-8)
    assert sol.status in (Status.unstable, Status.nonfinite)
    assert "exp(R/smoothing)" in sol.message and not sol.success


def test_unsupported_without_smoothing_or_with_a_weighted_kernel():
    assert "no ODE for phi" in shooting_unsupported(case("dilatancy_coupled_3d").model)
    two_d = case("dilatancy_coupled_2d", density__smoothing=2.0)
    assert "kernel" in shooting_unsupported(two_d.model)


def test_hopeless_growth_is_refused_before_integrating():
    # smoothing = 0.5 over R ~ 60 (p0 = 0.99 at 3-D): exp(R / smoothing) ~ e^118 carries round-off
    # of phi(0) far past any tolerance; the run ended nonfinite or unstable after 4-45 s.
    c = case("dilatancy_coupled_smoothed_3d", density__smoothing=0.5)
    sol = solve_coupled_shooting(c.model, GRID, rtol=1e-10)
    assert sol.status is Status.unstable and not sol.success
    assert "refused before integrating" in sol.message and "exp(R/smoothing)" in sol.message
    assert sol.stats.iterations == 0 and np.all(np.isnan(sol.V)) and np.isnan(sol.A)


@pytest.mark.slow  # compiles the flat-kernel shooter
@pytest.mark.parametrize(("p0", "delta_phi", "rate_scale", "smoothing", "rtol"),
                         [(0.3, 0.01, 1.0, 0.5, 1e-10), (0.99, 0.0, 0.1, 2.0, 1e-6)])
def test_measured_gain_is_the_growing_mode_the_refusal_assumes(p0, delta_phi, rate_scale, smoothing,
                                                               rtol):
    # Below the refusal threshold the shooting runs and measures its gain G (the Jacobian of the
    # far-end conditions in phi(0)); the refusal assumes G ~ exp(R / smoothing). Measured:
    # 4.33e4 against e^10.8 = 4.9e4, 1.98e9 against e^21.4 = 1.97e9.
    import re

    model = Model(3.0, "flat", FreeVolumeP0(p0_ref=p0, phi_ref=0.6, phi_max=0.64),
                  CoupledDensity(0.6, delta_phi, rate_scale, smoothing))
    sol = solve_coupled_shooting(model, GRID, rtol=rtol)
    assert sol.status is Status.unstable, sol.message
    growth = float(re.search(r"exp\(R/smoothing\) = exp\(([-\d.e+]+)\)", sol.message).group(1))
    gain = float(re.search(r"move by ([-\d.e+]+)", sol.message).group(1))
    assert 0.5 * np.exp(growth) <= gain <= 2.0 * np.exp(growth)
