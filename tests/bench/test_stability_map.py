"""The stability map on the reduced grid: no method may be silently wrong.

A success whose error against the reference exceeds max(100 x its own error estimate, its
tolerance) fails this test; the full grid runs in ``shearband stability`` (the benchmark).
"""

import dataclasses
import math

import pytest

from shearband import Status
from shearband.bench import reference_for
from shearband.bench._stability import (
    AUTO_ROW,
    REDUCED,
    Grid,
    cell_is_unique,
    cell_models,
    classify,
    coverage,
    coverage_markdown,
    run_cell,
    run_stability,
)
from shearband.model import ExponentialDensity, FreeVolumeP0, Model
from shearband.solvers import METHODS, Quadrature, _registry


@pytest.fixture(scope="module")
def cells():
    return run_stability(REDUCED, log=lambda _: None)


@pytest.mark.parametrize("name", sorted(METHODS))
def test_no_silently_wrong_cell(cells, name):
    mine = [c for c in cells if c.method == name]
    if not mine:
        pytest.skip(f"{name} solves no cell of the reduced grid")
    wrong = [c for c in mine if c.cls == "silently wrong"]
    assert not wrong, "\n".join(f"{c.family} D={c.dimension} {c.kernel} p0={c.p0} dphi={c.delta_phi} "
                                f"rate={c.rate_scale}: {c.reason}" for c in wrong)
    # A reported failure must carry its reason.
    assert all(c.reason for c in mine if c.cls == "reported failure")


def test_every_cell_with_a_method_is_classified(cells):
    assert {c.cls for c in cells} <= {"correct", "reported failure", "silently wrong", "unchecked"}
    # Every coupled cell of the reduced grid has auto's row, and it says whether anyone is correct.
    coupled = {(c.dimension, c.kernel, c.p0, c.delta_phi) for c in cells if c.family == "coupled"}
    autos = {(c.dimension, c.kernel, c.p0, c.delta_phi) for c in cells if c.method == AUTO_ROW
             and c.family == "coupled"}
    assert autos == coupled
    assert any(c.method == "analytic" and c.cls == "correct" for c in cells)


def test_classes():
    assert classify(True, 1e-12, 1e-13, 1e-10) == "correct"      # below the tolerance
    assert classify(True, 5e-9, 1e-10, 1e-10) == "correct"       # within 100 x the estimate
    assert classify(True, 2e-8, 1e-10, 1e-10) == "silently wrong"
    assert classify(True, 1e-8, math.inf, 1e-10) == "silently wrong"
    assert classify(False, 1.0, 1e-10, 1e-10) == "reported failure"
    assert classify(True, math.nan, 1e-10, 1e-10) == "unchecked"


@dataclasses.dataclass(frozen=True, kw_only=True)
class _Overconfident(Quadrature):
    """A deliberately broken method: 9 nodes, and it claims success with a zero estimate."""

    name = "overconfident"

    def solve(self, model, grid):
        sol = Quadrature(nodes=9, rtol=0.5).solve(model, grid)
        return dataclasses.replace(sol, status=Status.success, error_estimate=0.0)


def test_the_map_catches_an_overconfident_method(monkeypatch):
    monkeypatch.setitem(_registry.METHODS, "overconfident", _Overconfident)
    model = Model(3.0, "flat", FreeVolumeP0(0.99, 0.6, 0.64), ExponentialDensity(0.6, 0.05, 3.0))
    cls, status, err, est, _tol, reason = run_cell("overconfident", model, reference_for(model))
    assert status == "success" and est == 0.0 and err > 1e-6
    assert cls == "silently wrong" and "100 x estimate" in reason


def test_quadrature_sees_a_thin_layer_in_a_wide_band():
    """D = 1.5, p0 = 0.999: the band (~1e6 grains) dwarfs the 3-grain layer. Levels of 33 and 65
    nodes both stepped over it and agreed (error 4e-7, estimate 1e-10) until the solver checked
    its interpolant at the density's feature radii; now the estimate sees the layer, and at the
    default 1025 nodes the solve is an honest max_refinements (resolving it cheaply would need a
    domain split at the layer)."""
    model = Model(1.5, "flat", FreeVolumeP0(0.999, 0.6, 0.64), ExponentialDensity(0.6, 0.01, 3.0))
    cls, _, error, estimate, _, reason = run_cell("quadrature", model, reference_for(model))
    assert cls != "silently wrong", reason
    assert error <= 10 * estimate


def test_stability_cli_writes_map(tmp_path, capsys):
    from shearband.cli import main

    out = tmp_path / "s"
    assert main(["stability", "--reduced", "--methods", "analytic", "-o", str(out)]) == 0
    # auto's rows: on the uniform cells its chain is analytic alone, which the map ran.
    assert sorted(p.name for p in out.iterdir()) == ["stability.csv", "stability.md", "stability_analytic.png",
                                                      "stability_auto.png"]
    lines = (out / "stability.csv").read_text().splitlines()
    assert lines[0].startswith("family,method,dimension,kernel,p0,delta_phi,rate_scale,smoothing,class,")
    assert lines[0].endswith(",unique,any_correct,seconds,cpu_seconds")
    assert len(lines) == 1 + 2 * 16 and all(",correct," in line for line in lines[1:])
    assert main(["stability", "--methods", "nope", "-o", str(tmp_path / "x")]) == 2
    assert not (tmp_path / "x").exists()


@pytest.mark.parametrize("method", ["spectral", "picard"])
def test_coupled_wall_singularity_is_not_silent(method):
    """D = 1.5, hemisphere kernel: the Chebyshev tails once said 1e-12 while the error was 1e-7
    (a kernel rule in s converges algebraically, phi(s r) being a function of s^(1/4)). With the
    rule in u = s^(1/q) the solve succeeds, and its error against the other method's reference
    (the stability map's) is within the map's bound: correct, not silently wrong."""
    from shearband.model import CoupledDensity

    model = Model(1.5, "hemisphere", FreeVolumeP0(0.7, 0.6, 0.64), CoupledDensity(0.6, 0.01, 0.1, 0.0))
    cls, status, error, estimate, tol, reason = run_cell(method, model, reference_for(model, method))
    assert status == "success", reason
    assert cls == "correct", (error, estimate)
    assert error <= tol


def test_a_non_unique_cell_is_classified_as_such():
    """D = 3, flat, p0 = 0.3, delta_phi = 0.05, rate_scale = 0.01, no smoothing: three local roots
    near r = 2.8 (tests/numerics/test_uniqueness.py). Every method must say non_unique."""
    grid = Grid(p0=(0.3,), delta_phi=(0.05,), rate_scale=(0.01,), dimension=(3.0,), kernel=("flat",))
    rows = [c for c in run_stability(grid, ["spectral", "picard", "scipy_bvp", "pypde"],
                                     log=lambda _: None) if c.family == "coupled"]
    assert {c.method for c in rows} == {"spectral", "picard", "scipy_bvp", "pypde", AUTO_ROW}
    assert all(c.unique == "no" and c.status == "non_unique" and c.cls == "correct" for c in rows)
    assert all(c.any_correct for c in rows)
    assert "by every method that runs them: 1/1" in coverage_markdown(rows)
    assert classify(True, 0.0, 0.0, 1e-10, "success", unique=False) == "silently wrong"
    assert classify(False, math.nan, math.inf, 1e-10, "max_refinements", unique=False) == (
        "reported failure")
    assert classify(False, math.nan, math.inf, 1e-10, "non_unique", unique=True) == "reported failure"


def test_a_narrow_window_of_several_roots_is_seen_by_the_map():
    """D = 2, flat, p0 = 0.7, delta_phi = 0.08, rate_scale = 0.01: three local roots only for r
    in a window ~0.06 grains wide near r = 16.3, between two of the methods' 257 check radii.
    The methods see it at their own nodes and answer non_unique; the map, with no reference
    there, counted roots at the pilot's A on the methods' radii and called the cell unique."""
    [model] = [m for c, m in cell_models(Grid(p0=(0.7,), delta_phi=(0.08,), rate_scale=(0.01,),
                                              dimension=(2.0,), kernel=("flat",)))
               if c["family"] == "coupled"]
    assert not cell_is_unique(model, None)


def test_coverage_counts_auto_and_spectral_on_unique_cells():
    grid = Grid(p0=(0.99,), delta_phi=(0.01,), rate_scale=(0.1, 1.0), dimension=(3.0,), kernel=("flat",))
    rows = [c for c in run_stability(grid, ["spectral", "scipy_bvp", "picard"], log=lambda _: None)
            if c.family == "coupled"]
    assert all(c.unique == "yes" for c in rows)
    assert coverage(rows, "spectral", (3.0,)) == (2, 2)
    assert coverage(rows, AUTO_ROW, (3.0,)) == (2, 2)
    assert coverage(rows, "spectral", (1.5,)) == (0, 0)
    table = coverage_markdown(rows)
    assert "| D = 3 | 2 | 0 | 2/2 (100.0 %) | 2/2 (100.0 %) | 2/2 (100.0 %) |" in table
    assert "| D in {2, 3} | 2 |" in table and "D = 1.5" not in table and "| D = 2 |" not in table
    assert "Silently wrong: 0 rows on 0 cells." in table
    # One spectral row made silently wrong: the coverage and the count both see it.
    bad = [dataclasses.replace(c, cls="silently wrong") if c.method == "spectral" and c.rate_scale == 1.0 else c
           for c in rows]
    assert coverage(bad, "spectral", (3.0,)) == (1, 2)
    assert "Silently wrong: 1 rows on 1 cells." in coverage_markdown(bad)
    # Prescribed cells (rate_scale and smoothing NaN) are one cell per coordinates too.
    pres = [dataclasses.replace(c, family="prescribed", rate_scale=math.nan, smoothing=math.nan, cls="silently wrong")
            for c in rows if c.rate_scale == 1.0]
    assert len(pres) > 1 and f"Silently wrong: {len(pres)} rows on 1 cells." in coverage_markdown(pres)


def test_the_full_grid_has_its_smoothed_cells_where_a_method_runs_them():
    from shearband.bench._stability import FULL, cell_models

    coupled = [c for c, _ in cell_models(FULL) if c["family"] == "coupled"]
    smoothed = [c for c in coupled if c["smoothing"] > 0]
    assert {c["smoothing"] for c in coupled} == {0.0, 0.5, 2.0}
    assert {c["kernel"] for c in smoothed} == {"flat"} and {c["p0"] for c in smoothed} == {0.3, 0.99}
    assert min(c["rate_scale"] for c in coupled) == 1e-3 and max(c["delta_phi"] for c in coupled) == 0.08
