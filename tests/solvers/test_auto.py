"""``auto`` falls back along its chain (issue 10, item 4) and pypde refuses what it cannot reach
(item 5).

The fallback scene is the issue's 3-D flat unsmoothed dilatancy cell (free-volume p0 = 0.946 at
phi = 0.62, phi_max = 0.64, delta_phi = 0.02, rate_scale = 0.01). Its internal front needs ~129
clustered nodes; with ``spectral`` capped at ``max_nodes = 33`` (fixture ``spectral_capped``) it
ends in max_refinements at the default rtol, as it did uncapped before the node maps, and
``scipy_bvp`` succeeds. The reference is independent of both: the bracketed local root at each
point of a graded composite Gauss-Legendre rule in r, and A by Brent's method on A Integral K = 1.
The slow test falls back on a real failure of the uncapped method (rtol below its floor).
"""

import math

import numpy as np
import pytest
from scipy.optimize import brentq

from shearband import solve
from shearband.model._coupled import local_phi
from shearband.numerics._relaxation import domain_radius
from shearband.solvers import RETRY, OutputGrid, fallback_chain, make_solver
from shearband.solvers._pypde import floor_error

from ._coupled_cases import case

SCENE = {"p0.p0_ref": 0.946, "p0.phi_ref": 0.62, "density.phi_inf": 0.62,
         "density.delta_phi": 0.02, "density.rate_scale": 0.01}


def scene(**values):
    return case("dilatancy_coupled_3d").with_values({**SCENE, **values})


def pointwise_A(model, panels):
    """A of the flat unsmoothed problem: local roots on a graded Gauss-Legendre rule in r."""
    x, w = np.polynomial.legendre.leggauss(20)
    edges = np.r_[0.0, np.geomspace(1e-6, 1.0, panels), np.linspace(1.0, 60.0, 4 * panels)[1:]]
    a, b = edges[:-1, None], edges[1:, None]
    r = (a + 0.5 * (b - a) * (1 + x)).ravel()
    wr = (0.5 * (b - a) * w).ravel()
    D = model.dimension

    def mismatch(A):
        phi = local_phi(model, r, A)
        return A * np.sum(wr * r ** (D - 2.0) * np.exp(r ** (D - 1.0) * model.p0.log_p0(phi))) - 1

    return brentq(mismatch, 0.03, 0.1, xtol=1e-16, rtol=1e-15)


@pytest.fixture
def spectral_capped(monkeypatch):
    """Every ``spectral`` that auto or a sweep builds gets ``max_nodes = 33``."""
    import shearband.solvers._registry as registry
    import shearband.study._engine as engine

    def capped(name, options=None):
        extra = {"max_nodes": 33} if name == "spectral" else {}
        return make_solver(name, {**(options or {}), **extra})

    monkeypatch.setattr(registry, "make_solver", capped)
    monkeypatch.setattr(engine, "make_solver", capped)


def test_auto_falls_back_to_scipy_bvp_and_records_it(spectral_capped):
    c = scene()
    assert [name for name, _ in fallback_chain(c.model)] == ["spectral", "scipy_bvp", "picard",
                                                             "pypde"]
    sol = solve(c, throw=False)
    assert sol.success and sol.method == "scipy_bvp"
    assert [(a.method, a.status.name) for a in sol.attempts] == [("spectral", "max_refinements"),
                                                                 ("scipy_bvp", "success")]
    assert all(a.wall_time_s > 0 for a in sol.attempts)
    assert "auto ran spectral (max_refinements" in sol.method_reason
    assert [a["method"] for a in sol.summary()["attempts"]] == ["spectral", "scipy_bvp"]
    A_ref, A_check = pointwise_A(c.model, 40), pointwise_A(c.model, 80)
    assert abs(A_ref / A_check - 1) < 1e-13  # the reference's own convergence
    assert abs(sol.A / A_ref - 1) / c.solver.rtol <= 1.0


def test_non_unique_and_success_are_not_retried():
    assert {s.name for s in RETRY} == {"max_refinements", "max_iterations", "diverged",
                                        "nonfinite", "unstable", "solver_failed"}


def test_pypde_refuses_an_unreachable_tolerance_at_once():
    c = case("dilatancy_coupled_2d").with_values({"model.kernel": "flat", "density.smoothing": 1.0})
    sol = make_solver("pypde", {}).solve(c.model, OutputGrid(r=(0.0, 1.0)))
    assert sol.status.name == "max_refinements"
    assert "cannot reach atol + rtol = 1e-10" in sol.message and "Refused before relaxing" in sol.message
    assert sol.stats.iterations == 0 and sol.stats.evaluations == 0  # nothing was relaxed
    assert math.isnan(sol.A)


def test_pypde_floor_is_second_order_and_a_lower_bound():
    c = case("dilatancy_coupled_2d").with_values({"model.kernel": "flat", "density.smoothing": 1.0})
    # Order 2 on the default domain (truncated where ln Pi <= -ln(1e3 / 1e-10): no truncation
    # error at these cell counts).
    R_tight = domain_radius(c.model, truncation=float(np.log(1e3 / 1e-10)))
    floors = [floor_error(c.model, n, R_tight) for n in (64, 128, 256, 512)]
    orders = np.log2(np.array(floors[:-1]) / np.array(floors[1:]))
    assert np.all(np.abs(orders - 2.0) < 0.05)
    tol = 1e-2
    R = domain_radius(c.model, truncation=float(np.log(1e3 / tol)))
    # Reachable at 128 cells (3 x floor = 1.0e-3 < 1e-2): relaxed, and the coupled run's
    # two-level estimate there is at least 3 x the floor.
    sol = make_solver("pypde", {"rtol": tol, "atol": 0.0, "cells": 64, "max_cells": 128}).solve(
        c.model, OutputGrid(r=(0.0, 1.0)))
    assert sol.stats.iterations == 2 and np.isfinite(sol.error_estimate)
    assert sol.error_estimate >= 3.0 * floor_error(c.model, 128, R) * 0.9
    # Below that, refused: 5e-4 < 3 x floor(128).
    refused = make_solver("pypde", {"rtol": 5e-4, "atol": 0.0, "cells": 64, "max_cells": 128}).solve(
        c.model, OutputGrid(r=(0.0, 1.0)))
    assert refused.stats.iterations == 0 and "Refused" in refused.message


@pytest.mark.slow
def test_auto_falls_back_below_the_spectral_round_off_floor():
    """rtol = 1e-13 on a smoothed case: below spectral's round-off floor (a marker), scipy_bvp."""
    c = case("dilatancy_coupled_smoothed_3d")
    sol = solve(c, rtol=1e-13, throw=False)
    assert sol.attempts[0].method == "spectral" and sol.attempts[0].status.name in {
        s.name for s in RETRY}
    assert len(sol.attempts) >= 2 and sol.success
    spectral = make_solver("spectral", {})
    ref = spectral.solve(c.model, OutputGrid(r=(0.0,)))
    assert ref.success and abs(sol.A / ref.A - 1) <= spectral.rtol
