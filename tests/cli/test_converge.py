"""``shearband converge`` refines the method ``solve`` runs, over the resolutions ``solve`` uses."""

import csv
import io
import os
from types import SimpleNamespace

import numpy as np

from shearband import load_case, solve
from shearband._result import Status
from shearband.bench._converge import _verdict, ladder, resolve_method
from shearband.bench._knobs import Setting
from shearband.cli import main

CASES = os.path.join(os.path.dirname(__file__), os.pardir, os.pardir, "cases")


def test_a_transient_scene_refines_pypde_as_solve_does():
    """It used to refine ``spectral`` on transient_3d.toml, where solve's auto picks pypde."""
    case = load_case(os.path.join(CASES, "transient_3d.toml"))
    assert resolve_method(case, None) == "pypde"
    assert resolve_method(case, "spectral") == "spectral"


def test_coupled_3d_converges_over_the_nodes_solve_uses(tmp_path, capsys):
    """The spectral ladder stopped at 65 nodes, where solve needs 193 and reaches 3e-12: the case
    that solve solves was NOT CONVERGING (exit 1)."""
    path = os.path.join(CASES, "dilatancy_coupled_3d.toml")
    case = load_case(path)
    sol = solve(case)
    kind, settings = ladder(case, "spectral")
    nodes = [int(s.value) for s in settings]
    assert kind == "resolution" and nodes[0] == 17
    assert sol.stats.nodes in nodes and nodes[-1] > sol.stats.nodes
    assert all(s.options["rtol"] == case.solver.rtol for s in settings)
    out = tmp_path / "c"
    assert main(["converge", path, "-o", str(out)]) == 0
    assert capsys.readouterr().out.strip().splitlines()[-1].startswith(
        f"shearband converge: {path}: converging; spectral")
    rows = list(csv.DictReader(io.StringIO((out / "convergence.csv").read_text())))
    at_solve = next(r for r in rows if r["setting"] == f"nodes={sol.stats.nodes}")
    # solve's resolution agrees with the finer run to solve's own tolerance (1e-10 normalised).
    assert float(at_solve["change_V"]) / (case.solver.rtol + case.solver.atol) < 1.0
    assert abs(float(at_solve["A"]) / sol.A - 1.0) / case.solver.rtol < 1.0


def test_fixed_resolution_without_own_estimate_is_judged_by_the_ladder():
    """pypde on one fixed grid has no estimate (max_refinements): the ladder's changes decide."""
    settings = [Setting({}, n, f"cells={n}") for n in (32, 64, 128)]
    run = SimpleNamespace(A=1.0, success=False, error_estimate=np.inf,
                          status=Status.max_refinements, message="estimate inf")
    ok, text = _verdict("resolution", settings, [run] * 3, np.array([4e-4, 1e-4, 0.0]))
    assert ok and "no estimate of its own" in text
    ok, text = _verdict("tolerance", settings, [run] * 3, np.array([4e-4, 1e-4, 0.0]))
    assert not ok and "max_refinements" in text
    grows = np.array([1e-4, 4e-4, 0.0])
    assert not _verdict("resolution", settings, [run] * 3, grows)[0]


def test_an_exact_method_says_it_has_nothing_to_refine(tmp_path, capsys):
    """The summary line read 'analytic, refining its exact: exact (closed form): ...'."""
    out = tmp_path / "out"
    assert main(["converge", os.path.join(CASES, "uniform_3d.toml"), "-o", str(out)]) == 0
    last = capsys.readouterr().out.strip().splitlines()[-1]
    assert last.endswith(f": converging; analytic: exact (closed form): nothing to refine -> {out}")
