"""diffrax (prescribed profiles): closed forms, agreement with quadrature, one compile per
configuration, and failure statuses."""

import numpy as np
import pytest

from shearband import METHODS, Status, solve
from shearband.solvers import _diffrax

from ._ode_cases import closed_form_errors, coupled_case, quadrature_reference, uniform_case

SOLVERS = ["tsit5", "dopri8"]


# Each (solver, D) pair compiles once (about 2-3 s): cover every D and both solvers in 4.
@pytest.mark.parametrize(("solver", "dimension", "p0"), [
    ("dopri8", 1.5, 0.6), ("tsit5", 2.0, 0.7), ("dopri8", 3.0, 0.99), ("tsit5", 3.0, 0.99)])
def test_uniform_closed_form_within_tolerance(solver, dimension, p0):
    rtol = 1e-9
    sol = solve(uniform_case(dimension, p0), "diffrax", rtol, options={"solver": solver})
    assert sol.status is Status.success
    dV, dA = closed_form_errors(sol, dimension, p0)
    assert dV / rtol <= 1.0
    assert dA / rtol <= 1.0


@pytest.mark.parametrize("solver", SOLVERS)
def test_prescribed_profile_agrees_with_quadrature(solver):
    case, ref = quadrature_reference("dilatancy_exponential_3d.toml")
    rtol = 1e-9
    sol = solve(case, "diffrax", rtol, options={"solver": solver})
    assert sol.status is Status.success
    assert np.max(np.abs(sol.V - ref.V)) / rtol <= 1.0
    assert abs(sol.A / ref.A - 1.0) / rtol <= 1.0
    assert np.max(np.abs(sol.V - ref.V)) <= sol.error_estimate + 1e-12


def test_hemisphere_kernel_agrees_with_quadrature():
    case, ref = quadrature_reference("dilatancy_gaussian_2d_hemisphere.toml")
    rtol = 1e-8
    sol = solve(case, "diffrax", rtol, options={"kernel_nodes": 24})
    assert sol.status is Status.success
    assert np.max(np.abs(sol.V - ref.V)) / rtol <= 1.0


def test_new_parameters_do_not_recompile():
    case, _ = quadrature_reference("dilatancy_exponential_3d.toml")
    solve(case, "diffrax", 1e-8)
    compiled = _diffrax._integrator(type(case.model.p0), type(case.model.density), 3.0, "flat",
                                    1, "dopri8", 4096)
    size = compiled._cache_size()
    misses = _diffrax._integrator.cache_info().misses
    for values in ({"p0.p0_ref": 0.98}, {"density.delta_phi": 0.03, "density.length": 2.0}):
        sol = solve(case.with_values(values), "diffrax", 1e-8)
        assert sol.success
    assert compiled._cache_size() == size
    assert _diffrax._integrator.cache_info().misses == misses


def test_max_steps_is_solver_failed_with_diffrax_message():
    case, _ = quadrature_reference("dilatancy_exponential_3d.toml")
    sol = solve(case, "diffrax", 1e-8, options={"max_steps": 5}, throw=False)
    assert sol.status is Status.solver_failed
    assert "maximum number of solver steps was reached" in sol.message


def test_unsupported_models_say_why(tmp_path):
    cls = METHODS["diffrax"]
    coupled = coupled_case()
    assert cls.unsupported(coupled.model) is None      # smoothed coupled: shooting (_shooting.py)
    assert "no ODE for phi to shoot" in cls.unsupported(coupled.with_values({"density.smoothing": 0.0}).model)
    table = tmp_path / "p0.csv"
    table.write_text("phi,p0\n0.5,0.9\n0.7,0.6\n")
    case, _ = quadrature_reference("dilatancy_exponential_3d.toml")
    data = {**case.data, "p0": {"law": "table", "file": str(table)}}
    from shearband import parse_case

    tabled = parse_case(data, source="table", base_dir=None)
    assert "numpy-only" in cls.unsupported(tabled.model)
    with pytest.raises(ValueError, match="tsit5, dopri8"):
        cls(solver="euler")
    with pytest.raises(TypeError):
        cls(rtoll=1e-3)
