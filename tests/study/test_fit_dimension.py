"""fit with model.dimension free (issue 14): the quadrature converges at every D near 3."""

import os

import numpy as np

import shearband
from shearband.study._data import Measured
from shearband.study._fit import fit_profile


def test_fit_frees_the_dimension_at_the_default_tolerance(cases_dir, rng):
    """The docs' fit of dilatancy_exponential_3d.toml with --free model.dimension used to abort:
    every non-integer D gave a quadrature estimate of 1.46e-10 > rtol = 1e-10 (r = t^(1/(D-1))
    left phi(t^q) non-analytic at the wall). At the case's own rtol it succeeds and recovers
    D = 3 and p0_ref within 4 standard errors, by finite differences in D."""
    case = shearband.load_case(os.path.join(cases_dir, "dilatancy_exponential_3d.toml"))
    assert case.solver.rtol == 1e-10
    r = np.linspace(0.25, 25.0, 60)
    V = shearband.solve(case).velocity(r) + 1e-3 * rng.standard_normal(len(r))
    res = fit_profile(case.with_values({"model.dimension": 2.9, "p0.p0_ref": 0.985}),
                      Measured("synthetic", r, V, np.full(len(r), 1e-3)),
                      ["model.dimension", "p0.p0_ref"])
    assert res.success and res.method == "quadrature"
    assert res.jacobian.startswith("finite differences")
    assert abs(res.params["model.dimension"] - 3.0) < 4.0 * res.stderr["model.dimension"]
    assert abs(res.params["p0.p0_ref"] - 0.99) < 4.0 * res.stderr["p0.p0_ref"]
