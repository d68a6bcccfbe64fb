"""The level ladder's predicted first level (``run_levels(first=...)``, ``predicted_nodes``).

A predicted start only moves where the ladder begins: the estimate still decides acceptance, a
failed predicted solve falls back to the plain ladder, and on the coupled scenes the answer and
status are those of the plain ladder (from 33 nodes), within the tolerance.
"""

import math
from pathlib import Path

import numpy as np
import pytest

from shearband import Status, load_case
from shearband.model import CoupledDensity, FreeVolumeP0, Model
from shearband.numerics._chebyshev import cc_nodes
from shearband.numerics._coupled import PREDICT_NODES, predicted_nodes, truncation
from shearband.numerics._levels import FIRST, SIZES, Level, coefficient_envelope, run_levels
from shearband.solvers import METHODS, OutputGrid
from shearband.solvers import _spectral as spectral

CASES = Path(__file__).resolve().parents[2] / "cases"
TOL = 1e-10


def _fake_level(n, node_map, ok=True, tail=1e-3):
    """A level whose node values have Chebyshev coefficients c_k = tail^(k / (n - 1))."""
    from numpy.polynomial import chebyshev as C

    coef = tail ** (np.arange(n) / (n - 1))
    values = C.chebval(cc_nodes(n), coef)
    return Level(n, values, 1.0, values, ok, node_map=node_map,
                 note="" if ok else "Newton did not converge")


def _ladder(first=None, fail_at=None, nodes=None, max_nodes=257):
    """The (n, previous n) of every solve of a run on fake levels that meet 1e-10 from 129 on."""
    calls = []

    def solve_level(n, previous, node_map):
        calls.append((n, None if previous is None else previous.n))
        ok = not (fail_at == n and previous is None)
        return _fake_level(n, node_map, ok=ok, tail=1e-2 if n < 129 else 1e-15)

    run = run_levels(solve_level, TOL, nodes, max_nodes, first=first)
    return calls, run


def test_the_run_starts_at_the_predicted_size_and_the_estimate_still_decides():
    calls, run = _ladder(first=129)
    assert calls == [(129, None)] and run.status is Status.success and run.levels == 1
    # A prediction below what the tolerance needs: the ladder goes on from there, as from 33.
    calls, run = _ladder(first=65)
    assert calls[0] == (65, None) and calls[1][1] == 65 and calls[1][0] > 65
    assert run.status is Status.success and run.level.n >= 129 and run.estimate <= TOL


def test_a_failed_predicted_start_falls_back_to_the_plain_ladder():
    plain, plain_run = _ladder()
    calls, run = _ladder(first=97, fail_at=97)
    assert calls[0] == (97, None)
    assert calls[1:] == plain, (calls, plain)
    assert run.status is plain_run.status is Status.success
    assert run.levels == plain_run.levels + 1  # the failed solve is counted


def test_fixed_nodes_ignore_the_prediction_and_max_nodes_caps_it():
    calls, run = _ladder(first=129, nodes=49)
    assert calls == [(49, None)] and run.status is Status.max_refinements
    calls, _ = _ladder(first=129, max_nodes=65)
    assert calls[0] == (65, None)


def test_the_envelope_is_the_running_maximum_of_the_weighted_coefficients():
    from numpy.polynomial import chebyshev as C

    n = 33
    rng = np.random.default_rng(3)
    coef = rng.standard_normal((n, 2)) * np.exp(-0.5 * np.arange(n))[:, None]
    values = np.stack([C.chebval(cc_nodes(n), coef[:, i]) for i in range(2)], axis=1)
    env = coefficient_envelope(values, np.array([1.0, 2.0]))
    summed = np.abs(coef[:, 0]) + 2.0 * np.abs(coef[:, 1])
    expected = np.array([summed[k:].max() for k in range(n)])
    np.testing.assert_allclose(env, expected, rtol=0.0, atol=64 * np.finfo(float).eps)


def _model(D, kernel, p0, delta_phi, rate_scale, smoothing):
    law = FreeVolumeP0(p0_ref=p0, phi_ref=0.60, phi_max=0.64)
    return Model(D, kernel, law, CoupledDensity(0.60, delta_phi, rate_scale, smoothing))


def _levels_and_solution(model, grid, monkeypatch, plain):
    """spectral(rtol=TOL) on ``model``: (the n of each level, the solution); ``plain`` starts
    the ladder at FIRST (no prediction), as before the prediction existed."""
    seen = []
    newton_level = spectral._newton_level

    def counting(model, T, n, previous, node_map, **options):
        seen.append(n)
        return newton_level(model, T, n, previous, node_map, **options)

    with monkeypatch.context() as m:
        m.setattr(spectral, "_newton_level", counting)
        if plain:
            m.setattr(spectral, "predicted_nodes", lambda *args: FIRST)
        sol = METHODS["spectral"](rtol=TOL, atol=0.0).solve(model, grid)
    return seen, sol


@pytest.mark.parametrize("case", ["dilatancy_coupled_smoothed_2d.toml",
                                  "dilatancy_coupled_smoothed_3d.toml"])
def test_the_speed_scenes_are_solved_in_one_level_at_the_plain_ladders_last_size(case, monkeypatch):
    # The issue 11 speed scenes: the plain ladder went 33 -> 129 (2-D) and 33 -> 65 -> 97 (3-D);
    # the prediction starts where it ended, with the same status and the same answer to within
    # the tolerance (errors normalised by it).
    model = load_case(CASES / case).model
    grid = OutputGrid(r=tuple(np.linspace(0.0, 30.0, 61)))
    plain_levels, plain = _levels_and_solution(model, grid, monkeypatch, plain=True)
    levels, sol = _levels_and_solution(model, grid, monkeypatch, plain=False)
    assert len(plain_levels) >= 2 and plain.status is Status.success
    assert levels == [plain_levels[-1]], (levels, plain_levels)
    assert sol.status is plain.status and sol.stats.nodes == plain.stats.nodes
    assert abs(sol.A / plain.A - 1.0) / TOL <= 0.1
    assert float(np.max(np.abs(sol.V - plain.V))) / TOL <= 0.1


@pytest.mark.parametrize("cell", [
    (2.0, "flat", 0.3, 0.05, 0.1, 2.0),       # smoothed 2-D
    (2.0, "flat", 0.99, 0.01, 0.01, 0.5),     # smoothed 2-D, a wall map after the prediction
    (3.0, "flat", 0.99, 0.05, 1.0, 0.5),      # smoothed 3-D
    (3.0, "hemisphere", 0.7, 0.05, 0.1, 0.0),  # nonlocal, unsmoothed
    (1.5, "uniform", 0.9, 0.01, 0.01, 0.0),   # D < 2, unsmoothed
])
def test_a_predicted_start_keeps_the_status_and_the_answer(cell, monkeypatch):
    model = _model(*cell)
    grid = OutputGrid(r=tuple(np.linspace(0.0, 6.0, 61)))
    _, plain = _levels_and_solution(model, grid, monkeypatch, plain=True)
    levels, sol = _levels_and_solution(model, grid, monkeypatch, plain=False)
    assert levels[0] == predicted_nodes(model, truncation(model), TOL, 257)
    assert sol.status is plain.status, (sol.message, plain.message)
    assert abs(sol.A / plain.A - 1.0) / TOL <= 1.0
    assert float(np.max(np.abs(sol.V - plain.V))) / TOL <= 1.0


@pytest.mark.parametrize("D, kernel", [(2.0, "hemisphere"), (3.0, "uniform"), (3.0, "hemisphere"),
                                       (1.5, "uniform")])
def test_the_uniform_state_is_solved_at_the_predicted_size_to_its_closed_form(D, kernel, monkeypatch):
    # delta_phi = 0: the proxy is the solution itself (V = p0^(r^(D-1)), A = -(D-1) ln p0), so
    # the predicted level meets the tolerance at once, and matches the closed form. (Kernels
    # other than flat: the flat one takes the pointwise route; with delta_phi = 0 a smoothing
    # is dropped, inert_smoothing_removed.)
    p0 = 0.7
    model = _model(D, kernel, p0, 0.0, 0.1, 0.0)
    r = np.linspace(0.0, 6.0, 61)
    levels, sol = _levels_and_solution(model, OutputGrid(r=tuple(r)), monkeypatch, plain=False)
    assert len(levels) == 1 and FIRST <= levels[0] <= PREDICT_NODES
    assert sol.status is Status.success, sol.message
    A_exact = -(D - 1.0) * math.log(p0)
    assert abs(sol.A / A_exact - 1.0) / TOL <= 1.0
    assert float(np.max(np.abs(sol.V - p0 ** (r ** (D - 1.0))))) / TOL <= 1.0


def test_the_prediction_is_a_size_of_the_ladder_within_its_caps():
    model = load_case(CASES / "dilatancy_coupled_smoothed_3d.toml").model
    T = truncation(model)
    for max_nodes in (17, 33, 65, 257):
        n = predicted_nodes(model, T, TOL, max_nodes)
        assert n in SIZES and n <= max(max_nodes, 17) and n <= PREDICT_NODES
        assert n >= min(FIRST, max_nodes)
    # A looser tolerance never predicts more nodes.
    sizes = [predicted_nodes(model, T, tol, 257) for tol in (1e-4, 1e-6, 1e-8, 1e-10, 1e-12)]
    assert sizes == sorted(sizes)
