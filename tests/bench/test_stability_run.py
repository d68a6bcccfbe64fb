"""The stability grid's runner: worker processes, the per-cell results file, the progress log."""

import json

from shearband.bench import _stability_run
from shearband.bench._stability import Grid, cells_csv, run_stability
from shearband.bench._stability_run import cell_costs, cell_key, load_results, run_grid

# Two D values x two p0 x two delta_phi: 8 prescribed cells, 8 coupled cells no method of the
# two runs (quadrature is prescribed-only), the uniform ones solved by analytic.
GRID = Grid(p0=(0.3, 0.99), delta_phi=(0.0, 0.05), rate_scale=(0.1,), dimension=(2.0, 3.0), kernel=("flat",))
METHODS = ["analytic", "quadrature"]


def _csv(cells):
    """The CSV without the wall and CPU times (the two columns that differ between runs)."""
    lines = cells_csv(cells).splitlines()
    assert lines[0].endswith(",seconds,cpu_seconds")
    return [line.rsplit(",", 2)[0] for line in lines]


def test_parallel_run_equals_the_serial_run_and_resumes(tmp_path, monkeypatch):
    serial = run_stability(GRID, METHODS, log=lambda _: None)
    results, progress = tmp_path / "cells.jsonl", tmp_path / "progress.log"
    parallel = run_grid(GRID, METHODS, jobs=2, results=results, progress=progress, log=lambda _: None)
    assert _csv(parallel) == _csv(serial)  # grid order, whatever order the cells finished in
    assert all(c.seconds >= 0.0 and c.cpu_seconds >= 0.0 for c in parallel)
    wall, cpu = cell_costs(results, GRID, METHODS)
    assert wall >= sum(c.seconds for c in parallel if c.method != "auto") and cpu > 0.0
    stored = results.read_text().splitlines()
    cells = {(c.family, c.dimension, c.p0, c.delta_phi) for c in serial}
    assert len(stored) == len(cells) == 12  # 8 prescribed + the 4 uniform coupled cells
    log = progress.read_text()
    assert log.count("\n[") == 12 and "quadrature  correct" in log and "analytic    correct" in log

    # Resumed: nothing is solved again (the worker function would raise), rows are identical.
    def boom(*args):
        raise AssertionError("a finished cell was solved again")

    monkeypatch.setattr(_stability_run, "_solve_index", boom)
    lines = []
    again = run_grid(GRID, METHODS, jobs=1, results=results, log=lines.append)
    assert _csv(again) == _csv(parallel)
    assert [c.seconds for c in again] == [c.seconds for c in parallel]
    assert "12 reused" in lines[0] and "0 to run" in lines[0]


def test_an_interrupted_run_keeps_its_finished_cells(tmp_path, monkeypatch):
    results = tmp_path / "cells.jsonl"
    full = run_grid(GRID, METHODS, jobs=1, results=results, log=lambda _: None)
    stored = results.read_text().splitlines()
    # Cut after five cells, the sixth line half written (the process was killed mid-write).
    results.write_text("\n".join(stored[:5]) + "\n" + stored[5][: len(stored[5]) // 2])
    assert len(load_results(results)) == 5
    solved, solve = [], _stability_run._solve_index

    def count(grid, index, names):
        solved.append(index)
        return solve(grid, index, names)

    monkeypatch.setattr(_stability_run, "_solve_index", count)
    again = run_grid(GRID, METHODS, jobs=1, results=results, log=lambda _: None)
    assert len(solved) == 7 and _csv(again) == _csv(full)


def test_results_of_other_source_or_methods_are_never_reused(tmp_path, monkeypatch):
    results = tmp_path / "cells.jsonl"
    run_grid(GRID, METHODS, jobs=1, results=results, log=lambda _: None)
    keys = [json.loads(line)["key"] for line in results.read_text().splitlines()]
    assert all(k.endswith("source=" + _stability_run.source_hash()) for k in keys)
    lines = []
    run_grid(GRID, ["analytic"], jobs=1, results=results, log=lines.append)
    assert "0 reused" in lines[0]  # other methods: another key
    monkeypatch.setattr(_stability_run, "source_hash", lambda: "0123456789abcdef")
    lines = []
    run_grid(GRID, METHODS, jobs=1, results=results, log=lines.append)
    assert "0 reused" in lines[0] and "12 to run" in lines[0]
    coords = dict(family="prescribed", dimension=2.0, kernel="flat", p0=0.3, delta_phi=0.0,
                  rate_scale=float("nan"), smoothing=float("nan"))
    assert cell_key(coords, METHODS) != cell_key({**coords, "p0": 0.99}, METHODS)


def test_the_source_hash_sees_every_module(tmp_path, monkeypatch):
    pkg = tmp_path / "pkg"
    (pkg / "sub").mkdir(parents=True)
    (pkg / "a.py").write_text("x = 1\n")
    (pkg / "sub" / "b.py").write_text("y = 2\n")
    first = _stability_run.tree_hash(pkg)
    (pkg / "sub" / "b.py").write_text("y = 3\n")
    second = _stability_run.tree_hash(pkg)
    (pkg / "sub" / "b.py").rename(pkg / "b.py")
    assert len({first, second, _stability_run.tree_hash(pkg)}) == 3
    assert len(first) == 16


def test_only_runs_the_cells_its_specs_match():
    import math

    import pytest

    from shearband.bench._stability_run import parse_only

    keep = parse_only(["family=prescribed,dimension=3", "family=coupled,p0=0.99,delta_phi=0.05"])
    rows = run_grid(GRID, METHODS, jobs=1, log=lambda _: None, only=keep)
    cells = {(c.family, c.dimension, c.p0, c.delta_phi) for c in rows}
    # 4 prescribed D = 3 cells; the coupled p0 = 0.99, delta_phi = 0.05 ones no method here runs.
    assert cells == {("prescribed", 3.0, p0, d) for p0 in (0.3, 0.99) for d in (0.0, 0.05)}
    assert all(math.isnan(c.rate_scale) for c in rows)
    assert not parse_only(["smoothing=0"])({"family": "prescribed", "smoothing": math.nan})
    with pytest.raises(ValueError, match="'dimenson=3' is not key=value"):
        parse_only(["dimenson=3"])
    with pytest.raises(ValueError, match="p0 = 'x': expected a number"):
        parse_only(["p0=x"])
