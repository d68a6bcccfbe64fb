"""Extreme but valid requests (issue 14): radii near the float range, and D -> 1."""

import os

import numpy as np
import pytest

import shearband
from shearband import Status
from shearband.cli import main
from shearband.model import ConstantP0, FreeVolumeP0, GaussianDensity, Model, UniformDensity
from shearband.solvers import Analytic, OutputGrid, Quadrature

FAR = (0.0, 1.0, 1e200, 1e300)


@pytest.mark.parametrize("solver", [Analytic(), Quadrature()], ids=["analytic", "quadrature"])
@pytest.mark.parametrize("D", [1.5, 2.0, 3.0, 4.0])
def test_far_radii_give_zero_not_nan(solver, D):
    """V and P at r = 1e200 are 0 (r^(D-1) overflows: ln Pi = -inf), not inf * 0 = NaN, and such
    an output radius leaves a converged solve a success."""
    model = Model(D, "flat", ConstantP0(0.7), UniformDensity(0.6))
    sol = solver.solve(model, OutputGrid(r=FAR))
    assert sol.status is Status.success
    np.testing.assert_array_equal(sol.V[2:], 0.0)
    np.testing.assert_array_equal(sol.P[2:], 0.0)
    np.testing.assert_array_equal(sol.velocity(np.array([1e200, 1e300])), 0.0)
    assert sol.V[1] == pytest.approx(0.7, rel=1e-12)


def test_far_radii_prescribed_and_batched():
    model = Model(2.0, "flat", FreeVolumeP0(0.7, 0.8, 0.84), GaussianDensity(0.8, 0.03, 2.0))
    sol = Quadrature().solve(model, OutputGrid(r=FAR))
    assert sol.success and np.all(sol.V[2:] == 0.0) and np.all(sol.P[2:] == 0.0)
    batch = Quadrature().solve_batch([model, model], np.array(FAR))
    assert np.all(batch.status == 0)
    np.testing.assert_array_equal(batch.V[0], sol.V)


def test_coupled_dense_profile_far_out(cases_dir):
    """The coupled methods' dense output (numerics/_coupled.py: dense_profiles) had the same
    inf * 0 beyond its domain."""
    sol = shearband.solve(shearband.load_case(os.path.join(cases_dir, "dilatancy_coupled_3d.toml")))
    assert sol.success
    np.testing.assert_array_equal(sol.velocity(np.array([1e200, 1e300])), 0.0)
    np.testing.assert_array_equal(sol.rate(np.array([1e200, 1e300])), 0.0)


@pytest.mark.parametrize("case, method", [
    ("uniform_3d.toml", "analytic"), ("uniform_3d.toml", "quadrature"),
    ("uniform_3d.toml", "scipy_ivp"), ("uniform_3d.toml", "diffrax"),
    ("dilatancy_coupled_3d.toml", "spectral"), ("dilatancy_coupled_3d.toml", "picard"),
    ("dilatancy_coupled_3d.toml", "scipy_bvp"), ("transient_3d.toml", "pypde"),
], ids=lambda v: v.removesuffix(".toml"))
def test_every_method_is_zero_far_out_and_at_infinity(cases_dir, case, method):
    """V and P at r = 1e200, 1e300 and inf are 0 for every method's dense output, with no
    floating-point warning (the conftest raises on overflow). scipy_ivp and diffrax gave NaN at
    1e200 (t^a * Pi = inf * 0 in their asymptotic tail), every method but quadrature gave NaN
    at inf, and scipy_bvp and pypde warned of an overflow on their way to 0. Inside the band
    the uniform case still matches the closed form V = p0^(r^2) to the case's tolerance."""
    sol = shearband.solve(shearband.load_case(os.path.join(cases_dir, case)), method=method)
    assert sol.success
    far = np.array([1e200, 1e300, np.inf])
    np.testing.assert_array_equal(sol.velocity(far), 0.0)
    np.testing.assert_array_equal(sol.rate(far), 0.0)
    assert sol.velocity(np.inf) == 0.0 and sol.velocity(np.inf).shape == ()
    if case == "uniform_3d.toml":
        r = np.array([0.0, 5.0, 10.0, 20.0])
        exact = 0.99 ** (r**2)
        err = np.abs(sol.velocity(r) - exact) / (1e-9 + 1e-6 * exact)
        assert err.max() < 1.0, err


@pytest.mark.parametrize("method", ["auto", "analytic", "quadrature"])
def test_dimension_near_one_is_a_case_error(tmp_path, capsys, method):
    """D = 1.0001, p0 = 0.7: the band reaches V = e^-40 only at r = 10^20498 grains, so no
    float radius describes it (was OverflowError). Exit 2, one line naming the key and the
    value, nothing written."""
    case = tmp_path / "near_one.toml"
    case.write_text('[model]\ndimension = 1.0001\nkernel = "flat"\n[p0]\nlaw = "constant"\n'
                    'value = 0.7\n[density]\nprofile = "uniform"\nphi_inf = 0.6\n')
    out = tmp_path / "out"
    assert main(["solve", str(case), "--method", method, "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "Traceback" not in err
    assert "model.dimension = 1.0001" in err and "floating-point range" in err
    assert not out.exists()
