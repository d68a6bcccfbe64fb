"""Non-unique steady states (issue 10, item 3): the local root count and the ``non_unique`` status.

The references are independent of the counter: a dense sign count of h(phi) = phi - phi_ss(P(phi))
in phi itself (not in ln P, no refinement), and a tangency built by hand (brentq on G' = 0).
"""

import json
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import brentq

from shearband import load_case
from shearband.cli import main
from shearband.model import CoupledDensity, FreeVolumeP0, Model
from shearband.model._coupled import local_root_count
from shearband.numerics._uniqueness import applies, multiple_root_radii
from shearband.solvers import OutputGrid, make_solver

LAW = FreeVolumeP0(p0_ref=0.3, phi_ref=0.60, phi_max=0.64)
#: A stability-grid cell with three local roots near r = 2.8 (D = 3, flat, no smoothing).
BISTABLE = Model(3.0, "flat", LAW, CoupledDensity(0.60, 0.05, 0.01, 0.0))
#: The same law with weak coupling: one root everywhere.
UNIQUE = Model(3.0, "flat", LAW, CoupledDensity(0.60, 0.05, 1.0, 0.0))
A_BISTABLE = 1.0263  # spectral's A on BISTABLE (any nearby A shows the same fold)


def dense_phi_count(model, r, A, samples=200_001):
    """Sign changes of h(phi) = phi - phi_ss(A r^(D-2) exp(r^(D-1) ln p0(phi))) on a dense phi grid."""
    d, D = model.density, model.dimension
    phi = np.linspace(d.phi_inf - d.delta_phi, d.phi_inf, samples)
    with np.errstate(over="ignore"):
        h = phi - d.phi_ss(A * r ** (D - 2.0) * np.exp(r ** (D - 1.0) * model.p0.log_p0(phi)))
    s = np.where(h >= 0.0, 1, -1)  # h(phi_inf) rounds to 0 where P underflows: a root there
    return int(np.count_nonzero(s[1:] != s[:-1]))


def test_root_count_matches_a_dense_count_in_phi():
    r = np.array([0.5, 1.5, 2.6, 2.75, 2.8, 2.9, 3.5, 6.0])
    counts = local_root_count(BISTABLE, r, A_BISTABLE, 1e-12)
    expected = [dense_phi_count(BISTABLE, x, A_BISTABLE) for x in r]
    assert counts.tolist() == expected
    assert 3 in expected and 1 in expected  # the case has both


def _tangent_A(model, r):
    """A at which G(x) = x - ln A - (D-2) ln r - r^(D-1) L(x) has a double root (its local minimum
    touches zero), built from G' = 0 by brentq: independent of the counter's sampling."""
    d, D = model.density, model.dimension

    def L(x):
        return model.p0.log_p0(d.phi_ss(np.exp(x)))

    def dG(x, h=1e-6):
        return 1.0 - r ** (D - 1.0) * (L(x + h) - L(x - h)) / (2 * h)

    x = np.log(d.rate_scale) + np.linspace(-15, 15, 30001)
    g = dG(x)
    up = np.nonzero((g[:-1] < 0) & (g[1:] >= 0))[0]  # G' from - to +: G's local minimum
    assert up.size == 1
    x_min = brentq(dG, x[up[0]], x[up[0] + 1], xtol=1e-14)
    return float(np.exp(x_min - (D - 2.0) * np.log(r) - r ** (D - 1.0) * L(x_min)))


@pytest.mark.parametrize("r", [2.75, 3.0])
def test_a_tangency_is_neither_missed_nor_misflagged(r):
    A_star = _tangent_A(BISTABLE, r)
    rr = np.array([r])
    # Larger A lowers G by ln(1 + d): the minimum dips below zero by ~d, far narrower than a sample.
    assert local_root_count(BISTABLE, rr, A_star * (1 + 1e-6), 1e-9)[0] == 3
    assert local_root_count(BISTABLE, rr, A_star * (1 - 1e-6), 1e-9)[0] == 1
    # At the tangency itself, and for a dip within the margin: one root (not counted).
    assert local_root_count(BISTABLE, rr, A_star, 1e-9)[0] == 1
    assert local_root_count(BISTABLE, rr, A_star * (1 + 1e-6), 1e-5)[0] == 1
    # The dense count in phi agrees away from the tangency.
    assert dense_phi_count(BISTABLE, r, A_star * (1 + 1e-4)) == 3


def test_unique_cell_has_one_root_everywhere():
    r, counts = multiple_root_radii(UNIQUE, 0.5, 1e-10)
    assert np.all(counts == 1) and r.size > 200


def test_only_flat_unsmoothed_cells_are_checked():
    assert applies(BISTABLE)
    smoothed = Model(3.0, "flat", LAW, CoupledDensity(0.60, 0.05, 0.01, 0.5))
    hemisphere = Model(3.0, "hemisphere", LAW, CoupledDensity(0.60, 0.05, 0.01, 0.0))
    assert not applies(smoothed) and not applies(hemisphere)


@pytest.mark.parametrize("method, options", [
    ("spectral", {}), ("picard", {}), ("scipy_bvp", {}), ("pypde", {"rtol": 1e-4}),
])
def test_every_coupled_method_reports_non_unique(method, options):
    sol = make_solver(method, options).solve(BISTABLE, OutputGrid(r=(0.0, 1.0)))
    assert sol.status.name == "non_unique", sol.message
    assert not sol.success
    assert "smoothing > 0" in sol.message
    # The radii named lie where the dense count in phi finds three roots.
    text = sol.message.split("for r in [", 1)[1]
    lo, hi = (float(v) for v in text.split("]", 1)[0].split(","))
    for x in (lo, hi):
        assert dense_phi_count(BISTABLE, x, sol.A) == 3


def test_solve_cli_exits_1_with_non_unique_in_summary(tmp_path, cases_dir, capsys):
    src = (Path(cases_dir) / "dilatancy_coupled_3d.toml").read_text()
    path = tmp_path / "bistable.toml"
    path.write_text(src.replace("p0_ref = 0.99", "p0_ref = 0.3")
                    .replace("delta_phi = 0.02", "delta_phi = 0.05")
                    .replace("rate_scale = 0.05", "rate_scale = 0.01"))
    case = load_case(path)
    assert case.model == BISTABLE
    out = tmp_path / "out"
    assert main(["solve", str(path), "-o", str(out)]) == 1
    summary = json.loads((out / "summary.json").read_text())
    assert summary["status"] == "non_unique" and summary["method"] == "spectral"
    # non_unique is an answer: auto does not retry it.
    assert [a["method"] for a in summary["attempts"]] == ["spectral"]
    assert "not unique" in capsys.readouterr().err
