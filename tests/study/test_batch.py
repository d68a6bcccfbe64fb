"""quadrature.solve_batch: a stack solved at once equals each scene solved alone, bit for bit."""

import os

import numpy as np

import shearband
from shearband.numerics._batch import status_code
from shearband.numerics._stack import stack_models
from shearband.solvers import OutputGrid, Quadrature


def _case(cases_dir, name="dilatancy_exponential_3d.toml"):
    return shearband.load_case(os.path.join(cases_dir, name))


def _check(solver, models, r):
    batch = solver.solve_batch(models, r)
    for i, m in enumerate(models):
        sol = solver.solve(m, OutputGrid(r=tuple(r)))
        assert batch.status[i] == status_code(sol.status)
        assert (batch.A[i], batch.r_half[i], batch.r_1e[i], batch.error_estimate[i]) == (
            sol.A, sol.r_half, sol.r_1e, sol.error_estimate)
        assert np.array_equal(batch.V[i], sol.V) and np.array_equal(batch.phi[i], sol.phi)
        assert batch.message[i] == sol.message
    return batch


def test_stack_with_varying_laws_and_truncation(cases_dir):
    case = _case(cases_dir)
    models = [case.with_values({"p0.p0_ref": p, "density.delta_phi": d, "density.length": L}).model
              for p in (0.9, 0.99, 0.999) for d in (0.005, 0.03) for L in (0.3, 30.0)]
    stacked = stack_models(models)
    assert stacked is not None and stacked.p0.p0_ref.shape == (12, 1, 1)
    batch = _check(Quadrature(rtol=1e-12), models, np.linspace(0.0, 120.0, 25))
    assert len(set(batch.nodes)) > 1


def test_unstackable_models_fall_back_to_single_solves(cases_dir):
    a = _case(cases_dir).model
    b = _case(cases_dir, "dilatancy_gaussian_2d_hemisphere.toml").model
    assert stack_models([a, b]) is None
    _check(Quadrature(rtol=1e-10), [a, b, a], np.linspace(0.0, 10.0, 5))


def test_failures_in_a_batch_match_single_solves(cases_dir):
    case = _case(cases_dir)
    models = [case.with_values({"density.length": L}).model for L in (0.5, 3.0, 12.0)]
    # Tolerance below round-off: every level is tried, the status is max_refinements.
    batch = _check(Quadrature(rtol=1e-17, max_nodes=129), models, np.array([0.0, 3.0]))
    assert set(batch.status) == {status_code(shearband.Status.max_refinements)}
    # Fixed nodes: the estimate compares n with (n + 1)/2, per scene.
    _check(Quadrature(rtol=1e-6, nodes=65), models, np.array([0.0, 3.0, 1e4]))


def test_model_stack_rebuilds_the_models_it_holds(cases_dir):
    import pickle

    from shearband.numerics._stack import make_stack

    case = _case(cases_dir)
    models = [case.with_values({"density.delta_phi": d, "p0.p0_ref": p}).model
              for d in np.linspace(0.01, 0.03, 8) for p in np.linspace(0.98, 0.99, 8)]
    stack = make_stack(models)
    assert len(stack) == 64 and list(stack) == models
    assert len(pickle.dumps(stack)) < len(pickle.dumps(models)) / 2
    assert np.array_equal(stack.phi_ranges, [m.density.phi_range() for m in models])


def test_tail_panels_in_blocks_give_the_same_numbers(cases_dir, monkeypatch):
    """The tail's Gauss panels and the band radii's Newton iterations are computed in blocks
    (``_gauss_blocks``, ``_radii_blocks``, to stay in cache): a stack split into many blocks
    gives the numbers of one block, which are those of the single solves, for the flat kernel
    (pieces from the model) and a nonlocal one (pieces interpolated from their panel)."""
    from shearband.solvers import _quadrature

    r = np.linspace(0.0, 60.0, 31)
    for name in ("dilatancy_exponential_3d.toml", "dilatancy_gaussian_2d_hemisphere.toml"):
        case = _case(cases_dir, name)
        models = [case.with_values({"density.delta_phi": d, "density.length": L}).model
                  for d in (0.005, 0.02) for L in (0.7, 3.0, 9.0)]
        whole = _check(Quadrature(rtol=1e-10), models, r)
        assert np.any(whole.V < 1e-6)  # the tail is used
        blocks = []
        gauss = _quadrature._gauss

        def counted(*args, gauss=gauss, blocks=blocks):
            blocks.append(len(args[5]))
            return gauss(*args)

        monkeypatch.setattr(_quadrature, "_GAUSS_BLOCK", 7)
        monkeypatch.setattr(_quadrature, "_RADII_BLOCK", 4)
        monkeypatch.setattr(_quadrature, "_gauss", counted)
        split = Quadrature(rtol=1e-10).solve_batch(models, r)
        monkeypatch.undo()
        assert len(blocks) > 10 and max(blocks) == 7
        for var in ("V", "A", "r_half", "r_1e", "error_estimate", "status", "nodes"):
            assert np.array_equal(getattr(split, var), getattr(whole, var)), var
