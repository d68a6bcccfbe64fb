"""fit: recovers known parameters within its reported uncertainties; rejects bad data."""

import json
import math
import os

import numpy as np
import pytest
from scipy.stats import binom

import shearband
from shearband.cli import main
from shearband.errors import CaseFileError, DataFileError
from shearband.study._data import Measured, load_measured
from shearband.study._fit import fit_profile

TRUE = {"p0.p0_ref": 0.99, "density.delta_phi": 0.02}
START = {"p0.p0_ref": 0.985, "density.delta_phi": 0.01}


@pytest.fixture
def case(cases_dir):
    return shearband.load_case(os.path.join(cases_dir, "dilatancy_exponential_3d.toml"))


def synthetic(case, rng, sigma=1e-3, n=60):
    r = np.linspace(0.25, 25.0, n)
    V = shearband.solve(case.with_values(TRUE)).velocity(r)
    return r, V + sigma * rng.standard_normal(n), np.full(n, sigma)


def test_coverage_over_seeds(case):
    """20 seeds x 2 parameters: the fraction within 2 reported sigma is consistent with 95%."""
    start = case.with_values(START)
    inside = total = 0
    for seed in range(20):
        r, V, sigma = synthetic(case, np.random.default_rng(seed))
        res = fit_profile(start, Measured("synthetic", r, V, sigma), list(TRUE))
        assert res.success and res.jacobian.startswith("jax.jacfwd")
        for key, truth in TRUE.items():
            total += 1
            inside += abs(res.params[key] - truth) <= 2.0 * res.stderr[key]
        # chi2 of a correct model with the true sigma: mean dof, sd sqrt(2 dof).
        assert abs(res.chi2 - res.dof) < 5.0 * math.sqrt(2.0 * res.dof)
    # P(X <= inside) under Binomial(40, 0.9545) must not be tiny, nor all-inside impossible.
    assert binom.cdf(inside, total, 0.9545) > 1e-3, (inside, total)


def test_without_sigma_scales_by_reduced_chi2(case, rng):
    r, V, sigma = synthetic(case, rng, sigma=2e-3)
    start = case.with_values(START)
    with_sigma = fit_profile(start, Measured("a", r, V, sigma), list(TRUE))
    without = fit_profile(start, Measured("b", r, V, None), list(TRUE))
    assert with_sigma.absolute_sigma and not without.absolute_sigma
    for key in TRUE:
        assert without.params[key] == pytest.approx(with_sigma.params[key], rel=1e-8)
        ratio = without.stderr[key] / with_sigma.stderr[key]
        # Unweighted covariance is scaled by s^2 = chi2_unweighted/dof = sigma^2 * reduced chi2.
        expected = math.sqrt(without.reduced_chi2) / 2e-3
        assert ratio == pytest.approx(expected, rel=1e-6)


def test_finite_differences_when_not_differentiable(case, cases_dir, rng):
    res = fit_profile(case.with_values({"density.length": 2.5}),
                      Measured("c", *synthetic(case, rng)), ["density.length"],
                      bounds={"density.length": (0.5, 10.0)})
    assert res.jacobian.startswith("jax.jacfwd")
    assert abs(res.params["density.length"] - 3.0) < 4.0 * res.stderr["density.length"]
    # D enters the discretisation (r = t^q), not a law: finite differences, on the closed form.
    uniform = shearband.load_case(os.path.join(cases_dir, "uniform_3d.toml"))
    r = np.linspace(0.5, 25.0, 50)
    V = shearband.solve(uniform).velocity(r) + 1e-3 * rng.standard_normal(len(r))
    res = fit_profile(uniform.with_values({"model.dimension": 2.9, "p0.value": 0.985}),
                      Measured("d", r, V, np.full(len(r), 1e-3)), ["model.dimension", "p0.value"],
                      bounds={"model.dimension": (2.5, 3.5)})
    assert res.jacobian.startswith("finite differences") and res.method == "analytic"
    assert abs(res.params["model.dimension"] - 3.0) < 4.0 * res.stderr["model.dimension"]
    assert abs(res.params["p0.value"] - 0.99) < 4.0 * res.stderr["p0.value"]


def test_cli_writes_fit_json_and_png(case, rng, tmp_path, cases_dir):
    r, V, sigma = synthetic(case, rng)
    data = tmp_path / "measured.csv"
    np.savetxt(data, np.column_stack([r, V, sigma]), delimiter=",", header="r,V,sigma",
               comments="")
    out = tmp_path / "fit"
    code = main(["fit", os.path.join(cases_dir, "dilatancy_exponential_3d.toml"), "--data",
                 str(data), "--free", "p0.p0_ref,density.delta_phi", "-o", str(out),
                 "--bounds", "density.delta_phi=0:0.05"])
    assert code == 0
    summary = json.loads((out / "fit.json").read_text())
    assert set(summary["params"]) == set(TRUE) and set(summary["stderr"]) == set(TRUE)
    assert summary["jacobian"].startswith("jax.jacfwd") and summary["success"]
    assert summary["bounds"]["density.delta_phi"] == [0.0, 0.05]
    assert len(summary["residuals"]) == len(r) and summary["nfev"] >= 1
    assert summary["correlation"][0][0] == pytest.approx(1.0)
    assert (out / "fit.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert (out / "fit.csv").read_text().startswith("r,V,sigma,V_fit,residual")


@pytest.mark.parametrize(
    ("text", "fragment"),
    [
        ("r,V\n0,1\n1,nan\n", "row 3, column V: 'nan'"),
        ("r,V\n0,1\n1,inf\n", "row 3, column V: 'inf'"),
        ("r,V\n0,1\n1,abc\n", "row 3, column V: 'abc'"),
        ("r,V\n-1,1\n1,0.5\n", "row 2, column r: -1.0: expected 0 <= r <= 1e+12"),
        # r = 1e308 was accepted: the fit warned of overflows and exited 0.
        ("r,V\n1,0.9\n1e308,0.5\n", "row 3, column r: 1e+308: expected 0 <= r <= 1e+12"),
        ("r,V\n0,1\n2,0.5\n1,0.2\n", "row 4, column r: 1.0: expected r strictly increasing"),
        ("r,V\n0,1\n1,0.5\n1,0.4\n", "row 4, column r: 1.0: expected r strictly increasing"),
        ("r,V,sigma\n0,1,0.1\n1,0.5,0\n", "row 3, column sigma: 0.0: expected sigma > 0"),
        ("r,V,sigma\n0,1,0.1\n1,0.5,-2\n", "row 3, column sigma: -2.0"),
        ("r,V\n0,1\n1\n", "row 3: 1 columns, expected 2"),
        ("x,V\n0,1\n", "row 1: header 'x,V'"),
        ("r,V\n", "no data rows"),
    ],
)
def test_bad_data_rejected(tmp_path, text, fragment):
    path = tmp_path / "bad.csv"
    path.write_text(text)
    with pytest.raises(DataFileError) as info:
        load_measured(path)
    assert str(path) in str(info.value) and fragment in str(info.value)
    assert "\n" not in str(info.value)


def test_noisy_V_outside_unit_interval_is_data(tmp_path):
    path = tmp_path / "ok.csv"
    path.write_text("# measured\nr,V\n0,1.004\n1,0.5\n30,-0.003\n")
    data = load_measured(path)
    assert list(data.V) == [1.004, 0.5, -0.003] and data.sigma is None


@pytest.mark.parametrize(
    ("free", "extra", "fragment"),
    [
        ("p0.p0_ref,density.delta_phi,density.length", "r,V\n0,1\n1,0.5\n",
         "2 data rows but 3 free parameters"),
        ("density.lenght", "", "density.lenght: no such key in the case (did you mean "
         "'density.length'?)"),
        ("model.kernel", "", "model.kernel: 'flat' is not a number"),
        ("delta_phi", "", "delta_phi: no such key"),
    ],
)
def test_bad_free_keys_and_too_few_points(tmp_path, cases_dir, capsys, free, extra, fragment):
    data = tmp_path / "d.csv"
    data.write_text(extra or "r,V\n0,1\n1,0.9\n2,0.8\n3,0.6\n")
    out = tmp_path / "out"
    code = main(["fit", os.path.join(cases_dir, "dilatancy_exponential_3d.toml"), "--data",
                 str(data), "--free", free, "-o", str(out)])
    err = capsys.readouterr().err
    assert code == 2 and fragment in err and err.count("\n") == 1
    assert not out.exists()


def test_bad_bounds(case, rng):
    r, V, sigma = synthetic(case, rng)
    data = Measured("e", r, V, sigma)
    with pytest.raises(CaseFileError, match=r"density\.delta_phi = 0\.02 lies outside"):
        fit_profile(case, data, ["density.delta_phi"], {"density.delta_phi": (0.03, 0.05)})
    with pytest.raises(CaseFileError, match="not a free key"):
        fit_profile(case, data, ["density.delta_phi"], {"p0.p0_ref": (0.9, 0.999)})
