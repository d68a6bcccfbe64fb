"""Continuation: branch points against independent solves, folds against an independent fold
solve (mpmath), step-size control, stability against the local closed form, and failure paths."""

from __future__ import annotations

import functools

import mpmath
import numpy as np
import pytest

import shearband
from shearband import CaseFileError, parse_case
from shearband._continuation import BranchEnd
from shearband.numerics._continuation import ContinuationSettings, Discretisation, follow

#: 2-D Couette cell, flat kernel, smoothed coupled density: resolved with few nodes (fast).
SMOOTHED_2D = {
    "model": {"dimension": 2, "kernel": "flat"},
    "p0": {"law": "free_volume", "p0_ref": 0.7, "phi_ref": 0.80, "phi_max": 0.84},
    "density": {"profile": "coupled", "phi_inf": 0.80, "delta_phi": 0.01, "rate_scale": 0.2,
                "smoothing": 1.0},
    "solver": {"rtol": 1e-9},
}
R_CHECK = np.linspace(0.0, 12.0, 121)


def make_case(data=SMOOTHED_2D, **values):
    case = parse_case(data, source="smoothed_2d", base_dir=None)
    return case.with_values({k.replace("__", "."): v for k, v in values.items()}) if values else case


@functools.cache
def branch(key: str, to: float):
    return shearband.continuation(make_case(), key, to)


# -- the local scalar equation: a problem with two folds known to high precision -----------------
# h(phi; A) = phi - phi_ss(A K(r, phi)), K = r^(D-2) exp(r^(D-1) ln p0(phi)), at fixed r, swept in A.
# Free-volume law p0(0.62) = 0.946, phi_max = 0.64; phi_inf = 0.62, delta_phi = 0.05,
# rate_scale = 0.01, D = 3, r = 13 grains: three roots for A in about (0.041, 0.165).
LOCAL = {"D": 3.0, "r": 13.0, "phi_inf": 0.62, "delta_phi": 0.05, "rate_scale": 0.01,
         "p0_ref": 0.946, "phi_ref": 0.62, "phi_max": 0.64}


def _local_h(phi, A, xp, c=LOCAL):
    b = -xp.log(c["p0_ref"]) * (c["phi_max"] - c["phi_ref"]) / c["phi_ref"]
    P = A * c["r"] ** (c["D"] - 2.0) * xp.exp(c["r"] ** (c["D"] - 1.0) * (-b * phi / (c["phi_max"] - phi)))
    return phi - (c["phi_inf"] - c["delta_phi"] * P / (P + c["rate_scale"]))


def local_problem() -> Discretisation:
    from shearband._jax import jax_modules

    jax, jnp = jax_modules()

    def residual(x, lam, params):
        return _local_h(x, lam, jnp)

    def jacobian(x, lam, params):
        return jax.jacfwd(residual, argnums=(0, 1))(x, lam, params)

    return Discretisation(n=1, residual=residual, jacobian=jacobian, key=("local-h",),
                          x_scale=LOCAL["delta_phi"], mass=-np.eye(1))


def local_root(A: float) -> float:
    """The root of h(.; A) on the dense side (A below the lower fold: it is unique there)."""
    from scipy.optimize import brentq

    lo, hi = LOCAL["phi_inf"] - LOCAL["delta_phi"], LOCAL["phi_inf"]
    return brentq(lambda p: _local_h(p, A, np), lo, hi, xtol=1e-16, rtol=8.9e-16)


@functools.cache
def local_folds_mpmath() -> list[tuple[mpmath.mpf, mpmath.mpf]]:
    """(A, phi) of both turning points: h = 0 and dh/dphi = 0, by mpmath at 40 digits."""
    with mpmath.workdps(40):
        h = lambda phi, A: _local_h(phi, A, mpmath)  # noqa: E731
        dh = lambda phi, A: mpmath.diff(lambda p: h(p, A), phi)  # noqa: E731
        out = []
        for phi0, A0 in ((0.6171, 0.1649), (0.5913, 0.0409)):
            phi, A = mpmath.findroot([h, dh], (mpmath.mpf(phi0), mpmath.mpf(A0)), tol=mpmath.mpf(10) ** -35)
            out.append((A, phi))
        return out


@functools.cache
def local_branch(A0: float = 0.02, to: float = 0.3, stability: bool = True):
    return follow(local_problem(), np.array([local_root(A0)]), A0, to,
                  ContinuationSettings(stability=stability))


def test_local_folds_located_to_round_off():
    trace = local_branch()
    assert trace.end is BranchEnd.completed, trace.message
    assert len(trace.folds) == 2 and all(f.located for f in trace.folds)
    for fold, (A_ref, phi_ref) in zip(trace.folds, local_folds_mpmath(), strict=True):
        tol = 1e-13
        assert abs(fold.point.lam - float(A_ref)) / (tol * float(A_ref)) <= 1.0
        assert abs(fold.point.x[0] - float(phi_ref)) / tol <= 1.0
    kinds = [p.kind for p in trace.points]
    assert kinds.count("fold") == 2 and kinds[-1] == "end" and trace.points[-1].lam == 0.3


def test_local_branch_points_solve_h_and_stability_is_minus_dh():
    """Every point is a root of h; the eigenvalue of phi_t = -h is -dh/dphi (mpmath), so the middle
    branch (between the folds) is exactly the unstable one."""
    trace = local_branch()
    fold_A = sorted(float(A) for A, _ in local_folds_mpmath())
    phi_folds = sorted(float(phi) for _, phi in local_folds_mpmath())
    for p in trace.points:
        assert abs(_local_h(p.x[0], p.lam, np)) <= 1e-14
        with mpmath.workdps(30):
            slope = float(mpmath.diff(lambda q, A=p.lam: _local_h(q, A, mpmath), mpmath.mpf(p.x[0])))
        assert abs(p.eigenvalue + slope) <= 1e-10
        assert fold_A[0] - 1e-12 <= p.lam or p.x[0] > phi_folds[1]  # no point below the lower fold
        if p.kind != "fold":
            middle = phi_folds[0] < p.x[0] < phi_folds[1]
            assert (p.eigenvalue > 0.0) == middle


def test_local_branch_turning_back_leaves_interval():
    """Started above the lower fold on the dense side, the branch turns back at the upper fold and
    goes below the start: it ends with left_interval and keeps the points and the fold found."""
    A0 = 0.1
    lo, hi = LOCAL["phi_inf"] - 0.0013, LOCAL["phi_inf"]  # the dense root (the largest)
    from scipy.optimize import brentq

    x0 = brentq(lambda p: _local_h(p, A0, np), lo, hi, xtol=1e-16)
    trace = follow(local_problem(), np.array([x0]), A0, 0.3, ContinuationSettings())
    assert trace.end is BranchEnd.left_interval
    assert len(trace.folds) == 1 and trace.folds[0].located
    assert abs(trace.folds[0].point.lam - float(local_folds_mpmath()[0][0])) <= 1e-13
    assert len(trace.points) > 3


def test_step_count_does_not_grow_when_the_range_doubles():
    """Smooth region (the dense branch below the lower fold, A in [0.002, 0.03]): the same
    settings need no more steps for twice the range, with the default cap (a tenth of the range)
    and without it (max_step 1: the steps then grow from the first, 0.01, by the predictor miss)."""
    for settings in (ContinuationSettings(), ContinuationSettings(step=0.01, max_step=1.0)):
        counts = []
        for to in (0.016, 0.03):
            trace = follow(local_problem(), np.array([local_root(0.002)]), 0.002, to, settings)
            assert trace.end is BranchEnd.completed, trace.message
            counts.append(trace.accepted + trace.rejected)
        assert counts[1] <= counts[0], (settings, counts)
    # Uncapped, the steps adapt: far fewer than the 100 of the first step's size...
    assert counts[0] <= 10, counts
    # ... and more when the predictor miss allowed (the step-control tolerance) is tightened.
    tight = follow(local_problem(), np.array([local_root(0.002)]), 0.002, 0.016,
                   ContinuationSettings(step=0.01, max_step=1.0, miss=1e-7))
    assert tight.end is BranchEnd.completed and tight.accepted >= 2 * counts[0], (tight.accepted, counts)


def test_max_steps_keeps_the_points():
    trace = follow(local_problem(), np.array([local_root(0.02)]), 0.02, 0.3,
                   ContinuationSettings(max_steps=5))
    assert trace.end is BranchEnd.max_steps
    assert len(trace.points) == 6  # the start and five accepted steps


def test_pending_signal_stops_the_branch_between_steps():
    """SIGINT during a branch (here sent from the third point's error estimate) raises Interrupted
    at the next step instead of being held until the branch ends."""
    import dataclasses
    import os
    import signal

    from shearband._interrupt import Interrupted, handling_signals

    calls = []

    def estimate(x, lam, floor):
        calls.append(lam)
        if len(calls) == 3:
            os.kill(os.getpid(), signal.SIGINT)
        return 0.0

    disc = dataclasses.replace(local_problem(), estimate=estimate)
    with handling_signals(), pytest.raises(Interrupted):
        follow(disc, np.array([local_root(0.02)]), 0.02, 0.3, ContinuationSettings())
    assert len(calls) == 3


def test_unresolved_point_ends_the_branch_and_keeps_the_points():
    """A discretisation whose error estimate (here 1e-9 A, 1/tau0) passes the tolerance 1e-10
    beyond A = 0.1 and that cannot be refined: the branch ends there with max_refinements."""
    import dataclasses

    disc = dataclasses.replace(local_problem(), estimate=lambda x, lam, floor: 1e-9 * lam)
    trace = follow(disc, np.array([local_root(0.02)]), 0.02, 0.3, ContinuationSettings(tol=1e-10))
    assert trace.end is BranchEnd.max_refinements and "error estimate" in trace.message
    assert len(trace.points) >= 3 and all(p.lam <= 0.1 for p in trace.points)


# -- the coupled model ----------------------------------------------------------------------------


@pytest.mark.parametrize(("key", "to"), [("density.delta_phi", 0.03), ("p0.p0_ref", 0.8)])
def test_branch_points_equal_independent_solves(key, to):
    """Each point equals spectral at that parameter within the tolerance (A, V, r_half, r_1e)."""
    b = branch(key, to)
    assert b.end is BranchEnd.completed, b.message
    assert b.value[0] == b.case.model.density.delta_phi or key != "density.delta_phi"
    assert b.value[-1] == to and len(b.value) >= 5
    rtol = b.settings["rtol"]
    for i, value in enumerate(b.value):
        sol = shearband.solve(b.case.with_values({key: float(value)}), method="spectral")
        velocity = b.profiles(i)[0]
        e_A = abs(b.A[i] - sol.A) / (rtol * sol.A)
        e_V = np.max(np.abs(velocity(R_CHECK) - sol.velocity(R_CHECK))) / rtol
        e_r = max(abs(b.r_half[i] - sol.r_half) / sol.r_half, abs(b.r_1e[i] - sol.r_1e) / sol.r_1e) / rtol
        assert max(e_A, e_V, e_r) <= 1.0, (i, value, e_A, e_V, e_r)


def test_coupled_branch_stability_matches_relaxation_decay():
    """The leading eigenvalue at the end of the delta_phi branch against the decay rate of a
    perturbation in the transient equation (finite volumes, shearband.relax's machinery), on two
    grids: the finite-volume rate converges to the collocation eigenvalue at second order."""
    from shearband.numerics._relaxation import RadialGrid, domain_radius, make_pde

    b = shearband.continuation(make_case(), "density.delta_phi", 0.03, stability=True)
    assert b.end is BranchEnd.completed and bool(np.all(b.stable))
    mu = b.eigenvalue[-1]
    model = b.case.with_values({"density.delta_phi": 0.03}).model
    phi_steady = b.profiles(len(b.value) - 1)[2]
    errors = []
    for cells in (64, 128):
        grid = RadialGrid(model, cells, domain_radius(model))
        eq, _ = make_pde(grid, 1.0)
        phi0 = phi_steady(grid.x)
        # The slowest decay of the linearised operator of the grid equation.
        lam = np.linalg.eigvals(eq.jacobian(phi0))
        errors.append(abs(np.max(lam.real) - mu))
    order = np.log2(errors[0] / errors[1])
    assert 1.8 <= order <= 2.2, (errors, order)
    assert errors[1] <= 1e-2 * abs(mu)


# -- bad input ------------------------------------------------------------------------------------


@pytest.mark.parametrize(("key", "to", "text"), [
    ("density.profile", 0.1, "not a numeric key"),
    ("p0.law", 0.1, "not a numeric key"),
    ("density.length", 3.0, "not a key of this case"),
    ("model.dimension", 3.0, "not a key of \\[density\\] or \\[p0\\]"),
    ("density.delta_phi", 0.9, "outside the valid range"),
    ("p0.p0_ref", 1.5, "outside the valid range"),
    ("density.delta_phi", 0.01, "other than the case's own"),
    ("density.rate_scale", float("nan"), "finite number"),
])
def test_bad_keys_and_targets(key, to, text):
    with pytest.raises(CaseFileError, match=text) as info:
        shearband.continuation(make_case(), key, to)
    assert "\n" not in str(info.value) and "smoothed_2d" in str(info.value)


def test_density_not_coupled():
    data = {**SMOOTHED_2D, "density": {"profile": "exponential", "phi_inf": 0.8, "delta_phi": 0.01,
                                       "length": 2.0}}
    with pytest.raises(CaseFileError, match="needs profile = 'coupled'"):
        shearband.continuation(make_case(data), "density.delta_phi", 0.02)


def test_smoothing_zero_is_another_equation():
    data = {**SMOOTHED_2D, "density": {**SMOOTHED_2D["density"], "smoothing": 0.0}}
    with pytest.raises(CaseFileError, match="smoothing > 0 at both ends"):
        shearband.continuation(make_case(data), "density.smoothing", 1.0)


def test_resolution_limit_ends_the_branch():
    """With max_nodes capped below what the tolerance needs, the start is already unresolved."""
    b = shearband.continuation(make_case(), "density.delta_phi", 0.03, max_nodes=17)
    assert b.end is BranchEnd.start_failed and "max_refinements" in b.message
    assert len(b.value) == 0 and "smoothing > 0" not in b.message


def test_max_nodes_defaults_to_the_case_spectral_option():
    """A case that caps spectral at 17 nodes caps the branch too (the start is then unresolved)."""
    data = {**SMOOTHED_2D, "solver": {"method": "spectral", "rtol": 1e-9, "options": {"max_nodes": 17}}}
    b = shearband.continuation(make_case(data), "density.delta_phi", 0.03)
    assert b.end is BranchEnd.start_failed and "max_refinements" in b.message
    assert b.settings["max_nodes"] == 17


def test_unsmoothed_flat_branch_that_ends_says_why():
    """Flat kernel, smoothing 0: a branch that cannot be resolved points at the local equation's
    several roots and at smoothing > 0 (the smoothed case above does not get that hint)."""
    data = {**SMOOTHED_2D, "density": {**SMOOTHED_2D["density"], "smoothing": 0.0}}
    b = shearband.continuation(make_case(data), "density.delta_phi", 0.03, max_nodes=17)
    assert b.end is BranchEnd.start_failed and "several roots" in b.message
    assert "smoothing > 0" in b.message


#: The 3-D scene of docs/studies/fronts.md at smoothing 1: a front that spectral's node map
#: clusters the nodes at.
FRONT_3D = {
    "model": {"dimension": 3, "kernel": "flat"},
    "p0": {"law": "free_volume", "p0_ref": 0.946, "phi_ref": 0.62, "phi_max": 0.64},
    "density": {"profile": "coupled", "phi_inf": 0.62, "delta_phi": 0.04, "rate_scale": 0.02,
                "smoothing": 1.0},
    "solver": {"rtol": 1e-6},
}


def test_branch_on_node_maps_equals_independent_solves():
    """A branch through the several-roots region follows spectral's clustered nodes (the front
    map), and each point equals spectral at that parameter within the tolerance."""
    case = make_case(FRONT_3D)
    b = shearband.continuation(case, "density.delta_phi", 0.05, max_nodes=513)
    assert b.end is BranchEnd.completed, b.message
    assert all(b.node_maps) and max(b.nodes) <= 129, (b.node_maps, b.nodes)
    rtol = b.settings["rtol"]
    r = np.linspace(0.0, 25.0, 251)
    for i, value in enumerate(b.value):
        sol = shearband.solve(case.with_values({"density.delta_phi": float(value)}), method="spectral")
        e_A = abs(b.A[i] - sol.A) / (rtol * sol.A)
        e_V = np.max(np.abs(b.profiles(i)[0](r) - sol.velocity(r))) / rtol
        e_r = abs(b.r_half[i] - sol.r_half) / (rtol * sol.r_half)
        assert max(e_A, e_V, e_r) <= 1.0, (i, value, e_A, e_V, e_r)


def test_relax_reaches_the_branch_point_at_its_eigenvalue():
    """``shearband.relax`` from phi = phi_inf (a perturbed start) ends at the branch's steady state
    (within its second-order finite-volume error), and the distance to it decays at the branch's
    leading eigenvalue (1/relaxation_time), within the same order of error."""
    b = shearband.continuation(make_case(), "density.delta_phi", 0.03, stability=True)
    i = len(b.value) - 1
    mu, phi_steady = b.eigenvalue[i], b.profiles(i)[2]
    case = make_case().with_values({"density.delta_phi": 0.03})
    errors, rates = [], []
    for cells in (128, 256):
        data = {**SMOOTHED_2D, "density": {**SMOOTHED_2D["density"], "delta_phi": 0.03},
                "transient": {"relaxation_time": 1.0, "t_end": 40.0, "cells": cells,
                              "snapshots": [*(float(t) for t in np.arange(0.0, 20.0, 0.5)), 40.0]}}
        tr = shearband.relax(make_case(data))
        assert tr.success, tr.message
        errors.append(float(np.max(np.abs(tr.phi[-1] - phi_steady(tr.r)))))
        dist = np.max(np.abs(tr.phi - tr.phi[-1]), axis=1)
        late = (dist > 1e-8) & (dist < 1e-3)
        assert late.sum() >= 6, dist
        rates.append(float(np.polyfit(tr.t[late], np.log(dist[late]), 1)[0]))
    assert case.model.density.delta_phi == b.value[i] == 0.03
    assert errors[1] <= 1e-2 * 0.03 and 1.8 <= np.log2(errors[0] / errors[1]) <= 2.2, errors
    assert abs(rates[1] - mu) <= 1e-2 * abs(mu), (rates, mu)
    assert abs(rates[1] - mu) < abs(rates[0] - mu), (rates, mu)


@pytest.mark.slow
@pytest.mark.parametrize("smoothing", [1.0, 0.25])
def test_strong_feedback_branch_has_no_fold(smoothing):
    """docs/studies/fronts.md: 3-D flat kernel, rate_scale 0.02, delta_phi 0.005 -> 0.08 crosses
    into the region where the local equation has three roots; the smoothed branch has no turning
    point and stays stable, and every point's estimate meets the tolerance. (At smoothing 0.25 the
    branch needs spectral's front map: on plain nodes it ended max_refinements at 513 nodes.)"""
    data = {
        "model": {"dimension": 3, "kernel": "flat"},
        "p0": {"law": "free_volume", "p0_ref": 0.946, "phi_ref": 0.62, "phi_max": 0.64},
        "density": {"profile": "coupled", "phi_inf": 0.62, "delta_phi": 0.005, "rate_scale": 0.02,
                    "smoothing": smoothing},
        "solver": {"rtol": 1e-6},
    }
    b = shearband.continuation(make_case(data), "density.delta_phi", 0.08, stability=True, max_nodes=513)
    assert b.end is BranchEnd.completed, b.message
    assert b.folds == () and bool(np.all(b.stable))
    assert np.all(np.diff(b.value) > 0) and np.all(np.diff(b.A) < 0)
    assert np.all(b.error_estimate <= 1e-6)
