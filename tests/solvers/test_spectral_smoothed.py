"""spectral and picard on smoothed 3-D flat-kernel coupled cells of the extended stability grid.

Free-volume law (phi_ref = phi_inf = 0.60, phi_max = 0.64), flat kernel, D = 3. With smoothing > 0
the forcing phi_ss(P) of smoothing^2 phi'' = phi - phi_ss(P) has a wall layer of ~rate_scale / A
grains (P ~ A r) and a front where P falls through rate_scale in the band's tail; the smoothed
phi hides both. References: scipy_bvp at rtol 1e-12 (its own adaptive mesh, no Chebyshev nodes), the
Green's-function integral equation on graded Gauss panels (``bench._green``, no differentiation
matrix) and the closed form at delta_phi = 0.
"""

import math
from pathlib import Path

import numpy as np
import pytest

from shearband import Status
from shearband.bench._green import smoothed_reference_solution
from shearband.bench._reference import green_reference, reference_for
from shearband.model import CoupledDensity, FreeVolumeP0, Model
from shearband.numerics._coupled import coupled_grid, first_guess, smoothing_roundoff, truncation
from shearband.numerics._map import NodeMap
from shearband.numerics._newton import collocation_newton
from shearband.solvers import METHODS, OutputGrid
from shearband.solvers import _spectral as spectral

R = np.linspace(0.0, 6.0, 61)
GRID = OutputGrid(r=tuple(R))
TOL = 1e-10


def _cell(p0: float, delta_phi: float, rate_scale: float, smoothing: float) -> Model:
    law = FreeVolumeP0(p0_ref=p0, phi_ref=0.60, phi_max=0.64)
    return Model(3.0, "flat", law, CoupledDensity(0.60, delta_phi, rate_scale, smoothing))


@pytest.mark.parametrize("cell", [
    (0.3, 0.01, 0.1, 2.0),    # main: max_refinements, estimate 4.9e-7 at 257 nodes, error 1e-9
    (0.3, 0.05, 0.01, 0.5),   # main: max_refinements, estimate 2.1e-8 (the forcing's tail front)
    (0.99, 0.05, 0.001, 2.0),  # main: max_refinements, estimate 6.2e-9 (the wall layer)
])
def test_smoothed_3d_cells_against_scipy_bvp(cell):
    model = _cell(*cell)
    grid = OutputGrid(r=tuple(np.linspace(0.0, 6.0 if cell[0] < 0.5 else 60.0, 61)))
    ref = METHODS["scipy_bvp"](rtol=1e-12, atol=0.0).solve(model, grid)
    assert ref.status is Status.success, ref.message
    for name in ("spectral", "picard"):
        sol = METHODS[name](rtol=TOL, atol=0.0).solve(model, grid)
        assert sol.status is Status.success, (name, sol.message)
        e_A = abs(sol.A / ref.A - 1.0) / TOL
        e_V = float(np.max(np.abs(sol.V - ref.V))) / TOL
        assert e_A <= 1.0 and e_V <= 1.0, (name, e_A, e_V, sol.stats.nodes)


def test_smoothed_uniform_limit_is_the_closed_form_to_round_off():
    # delta_phi = 0: phi = phi_inf exactly, V = p0^(r^2), A = -2 ln p0. Once spectral ended
    # max_refinements (estimate 5.2e-7, A off by 1.3e-9 at 257 nodes) and picard at a fixed 385
    # nodes was off by 2e-8 under an estimate of 1e-13: the smoothing rows acted on phi ~ 0.6.
    # Both now drop the smoothing, which is inert at delta_phi = 0 (inert_smoothing_removed).
    model = _cell(0.3, 0.0, 0.1, 2.0)
    A_exact = -2.0 * math.log(0.3)
    V_exact = 0.3 ** (R**2)
    runs = [METHODS["spectral"](rtol=TOL, atol=0.0)] + [
        METHODS[name](nodes=385) for name in ("spectral", "picard")]
    for solver in runs:
        sol = solver.solve(model, GRID)
        assert sol.status is Status.success, sol.message
        assert abs(sol.A / A_exact - 1.0) <= 1e-13, (solver.name, sol.A)
        assert float(np.max(np.abs(sol.V - V_exact))) <= 1e-13, solver.name
    assert runs[0].solve(model, GRID).stats.nodes <= 65


@pytest.mark.parametrize("kernel", ["flat", "hemisphere", "uniform"])
@pytest.mark.parametrize("smoothing", [0.5, 2.0])
def test_inert_smoothing_at_d_1_5_is_the_closed_form(kernel, smoothing):
    # delta_phi = 0 at D = 1.5: phi = phi_inf whatever the smoothing, V = p0^(r^0.5), A =
    # -0.5 ln p0. On main spectral and picard refused these cells (smoothing > 0 needs D - 1
    # integer); the unsmoothed model they now solve has the same solution.
    law = FreeVolumeP0(p0_ref=0.3, phi_ref=0.60, phi_max=0.64)
    model = Model(1.5, kernel, law, CoupledDensity(0.60, 0.0, 0.01, smoothing))
    A_exact = -0.5 * math.log(0.3)
    V_exact = 0.3 ** np.sqrt(R)
    for name in ("spectral", "picard"):
        assert METHODS[name].unsupported(model) is None
        sol = METHODS[name](rtol=TOL, atol=0.0).solve(model, GRID)
        assert sol.status is Status.success, (name, sol.message)
        assert "smoothing is inert" in sol.message
        assert abs(sol.A / A_exact - 1.0) <= TOL, (name, sol.A)
        assert float(np.max(np.abs(sol.V - V_exact))) / TOL <= 1.0, name
    # delta_phi > 0 at D = 1.5 is the Green's-function route (test_spectral_smoothed_d15.py);
    # a non-integer D > 2 is still refused.
    smoothed = Model(2.5, kernel, law, CoupledDensity(0.60, 0.01, 0.01, smoothing))
    assert "integer dimension" in METHODS["spectral"].unsupported(smoothed)


@pytest.mark.parametrize("widening", [1.0, 9.0])
def test_roundoff_sample_against_the_measured_round_off(widening):
    # D = 3, smoothing 2, p0 0.3, delta_phi 0.01, rate_scale 1e-3 at 257 nodes on a wall map of
    # (widening x) the layer width 2 rate_scale / (A T): discretised to below 1e-12, so the
    # differential Newton's error (the continuation's residual; it starts spectral where the
    # integrated form fails) against the Green's-function reference (self-estimate ~1e-15) is
    # round-off, which the sample must be of the size of (the continuation uses it). spectral's
    # and picard's integrated solves on the same nodes are free of it: errors below 1e-13
    # (their differential forms before: 1.9e-10 and 1.9e-11 at 1x).
    model = _cell(0.3, 0.01, 0.001, 2.0)
    T = truncation(model)
    node_map = NodeMap(((0.0, widening * 2.0 * 0.001 / 2.031 / T),))
    grid = coupled_grid(257, 1, 3.0, "flat", 1.0, node_map)
    ref, ref_estimate = smoothed_reference_solution(model)
    assert ref_estimate <= 1e-14
    exact = ref.phi(0.5 * T * grid.xi)
    level = spectral._newton_level(model, T, 257, None, node_map)
    picard = METHODS["picard"]()._level(model, T, 257, None, 1e-12, node_map)  # iterated to 1e-15
    differential = collocation_newton(model, grid, T, first_guess(model, grid, T))
    assert differential.converged
    measured = float(np.max(np.abs(differential.phi - exact)))
    sample = smoothing_roundoff(grid, 2.0, T, differential.phi - 0.60)
    assert 0.2 <= sample / measured <= 5.0, (sample, measured)
    assert smoothing_roundoff(grid, 2.0, T, np.zeros(257)) == 0.0
    for integrated in (level, picard):
        assert float(np.max(np.abs(integrated.phi - exact))) <= 1e-13
        assert abs(integrated.A / ref.A - 1.0) <= 1e-13


#: The 8 smoothed 3-D cells at rate_scale 1e-3 that spectral did not solve correctly on 2dda490
#: (p0, delta_phi, smoothing; its status and estimate there, error against this reference).
WALL_LAYER_CELLS = [
    (0.3, 0.01, 0.5),   # success 2.2e-11 (no reference reached 1e-12)
    (0.3, 0.01, 2.0),   # success 6.3e-11, error 3.3e-11
    (0.3, 0.05, 0.5),   # max_refinements 3.2e-10 at 193 nodes, error 6.4e-12
    (0.3, 0.05, 2.0),   # max_refinements 2.1e-9 at 257 nodes, error 1.9e-9
    (0.3, 0.08, 0.5),   # max_refinements 2.5e-10 at 257 nodes, error 2.7e-12
    (0.3, 0.08, 2.0),   # max_refinements 9.9e-10 at 257 nodes, error 1.3e-10
    (0.99, 0.05, 0.5),  # success 1e-11 (no reference)
]


@pytest.mark.parametrize("cell", WALL_LAYER_CELLS)
def test_wall_layer_cells_against_the_green_reference(cell):
    p0, delta_phi, smoothing = cell
    model = _cell(p0, delta_phi, 0.001, smoothing)
    ref, ref_estimate = smoothed_reference_solution(model)
    assert ref_estimate <= 1e-14
    r = np.linspace(0.0, 6.0 if p0 < 0.5 else 60.0, 61)
    sol = METHODS["spectral"](rtol=TOL, atol=0.0).solve(model, OutputGrid(r=tuple(r)))
    assert sol.status is Status.success, sol.message
    assert sol.error_estimate <= TOL
    error = max(abs(sol.A / ref.A - 1.0), float(np.max(np.abs(sol.V - ref.velocity(r)))))
    assert error / max(sol.error_estimate, 1e-14) <= 1.0, (error, sol.error_estimate)


def test_green_reference_against_scipy_bvp_and_its_refinement():
    # The reference is independent of the collocation solvers: scipy_bvp (4th-order collocation
    # on its own mesh, rtol 1e-12) agrees with it to 1e-13 in A and V, and the panel halving
    # behind its self-estimate converges (the coarse panels are already at round-off).
    from shearband.bench import _green

    model = _cell(0.3, 0.01, 0.001, 2.0)
    r = np.linspace(0.0, 6.0, 61)
    ref, estimate = smoothed_reference_solution(model)
    bvp = METHODS["scipy_bvp"](rtol=1e-12, atol=0.0, max_mesh=60_000).solve(model, OutputGrid(r=tuple(r)))
    error = max(abs(bvp.A / ref.A - 1.0), float(np.max(np.abs(bvp.V - ref.velocity(r)))))
    assert error <= 1e-13, error
    coarse = _green._solve(model, 0, None)
    assert abs(coarse.A / ref.A - 1.0) <= 1e-14
    assert estimate <= 1e-14
    with pytest.raises(ValueError, match="smoothing > 0"):
        smoothed_reference_solution(_cell(0.3, 0.01, 0.001, 0.0))
    # The benchmarks and the stability map take it for every method (it is none of them).
    shared = reference_for(model, "spectral")
    assert shared.label.startswith("Green's-function") and shared.method is None
    assert abs(shared.A / ref.A - 1.0) == 0.0
    hemisphere = Model(3.0, "hemisphere", model.p0, model.density)
    assert green_reference(hemisphere) is None


def test_the_integrated_polish_is_skipped_only_on_plain_levels_with_negligible_round_off(monkeypatch):
    # The 2-D speed scene is solved on one plain 129-node level, whose differential round-off
    # (sampled 1.3e-15) is far below Newton's floor: no polish, and the answer still agrees with
    # the Green's-function reference. A 3-D wall-layer cell at rate_scale 1e-3 is solved on
    # clustered maps: polished there.
    from shearband import load_case

    calls = []
    polish = spectral.integral_newton

    def counting(*args, **kwargs):
        calls.append(args[1].n)
        return polish(*args, **kwargs)

    monkeypatch.setattr(spectral, "integral_newton", counting)
    model = load_case(Path(__file__).parents[2] / "cases" / "dilatancy_coupled_smoothed_2d.toml").model
    ref = green_reference(model)
    assert ref is not None
    sol = METHODS["spectral"](rtol=TOL, atol=0.0).solve(model, OutputGrid(r=tuple(ref.r)))
    assert sol.status is Status.success and calls == []
    assert abs(sol.A / ref.A - 1.0) / TOL <= 1.0
    assert float(np.max(np.abs(sol.V - ref.V))) / TOL <= 1.0
    wall = _cell(0.3, 0.05, 0.001, 2.0)
    assert METHODS["spectral"](rtol=TOL, atol=0.0).solve(wall, GRID).status is Status.success
    assert calls, "the wall-layer cell's mapped levels were not polished"
