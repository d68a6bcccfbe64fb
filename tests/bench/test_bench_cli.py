"""``shearband bench`` and ``shearband converge``: outputs, verdicts, exit codes, bad input."""

import csv
import dataclasses
import io
import os
import shutil
from types import SimpleNamespace

import numpy as np
import pytest

from reference import exponential_phi, flat_reference, free_volume_log_p0
from shearband import load_case
from shearband.bench import reference_for
from shearband.bench._converge import _verdict
from shearband.bench._knobs import TOLERANCES, Setting
from shearband.bench._work_precision import run_scene
from shearband.cli import main
from shearband.model import ConstantP0, ExponentialDensity, FreeVolumeP0, Model, UniformDensity
from shearband.solvers import Quadrature, _registry


def test_bench_writes_csv_charts_summary_and_notes_missing_cases(tmp_path, cases_dir, capsys):
    cases = tmp_path / "cases"
    cases.mkdir()
    shutil.copy(os.path.join(cases_dir, "uniform_2d.toml"), cases)
    out = tmp_path / "out"
    code = main(["bench", "uniform_2d", "coupled_3d", "-o", str(out), "--cases", str(cases),
                 "--methods", "analytic,quadrature"])
    assert code == 0
    assert sorted(p.name for p in out.iterdir()) == ["summary.md", "uniform_2d.png", "work_precision.csv"]
    rows = list(csv.DictReader(io.StringIO((out / "work_precision.csv").read_text())))
    analytic = [r for r in rows if r["method"] == "analytic"]
    assert len(analytic) == 1 and analytic[0]["reference"] == "closed form"
    assert float(analytic[0]["error"]) <= 1e-14
    quad = [r for r in rows if r["method"] == "quadrature"]
    assert len(quad) >= 10 and all(float(r["time_s"]) > 0 for r in quad)
    assert all(int(r["evaluations"]) > 0 for r in quad)
    text = capsys.readouterr().out
    assert "coupled_3d" in text and "does not exist yet" in text
    summary = (out / "summary.md").read_text()
    assert "| uniform_2d | analytic" in summary and "| coupled_3d | skipped" in summary


@pytest.mark.parametrize("argv", [["bench", "nope"], ["bench", "uniform_2d", "--methods", "rk4"]])
def test_bench_bad_input_exits_2_and_writes_nothing(tmp_path, argv, capsys):
    out = tmp_path / "out"
    assert main([*argv, "-o", str(out)]) == 2
    assert not out.exists()
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "expected" in err


def test_converge_table_and_outputs(tmp_path, cases_dir, capsys):
    out = tmp_path / "c"
    code = main(["converge", os.path.join(cases_dir, "dilatancy_exponential_3d.toml"), "-o", str(out)])
    assert code == 0
    assert sorted(p.name for p in out.iterdir()) == ["convergence.csv", "convergence.png"]
    rows = list(csv.DictReader(io.StringIO((out / "convergence.csv").read_text())))
    assert [r["setting"] for r in rows][:2] == ["nodes=9", "nodes=17"]
    assert "digits/node" in capsys.readouterr().out
    rate = float(rows[0]["digits/node"])
    assert rate > 0.1
    changes = [float(r["change_V"]) for r in rows]
    assert changes[-1] == 0.0 and changes[0] > changes[2]


@pytest.mark.parametrize("extra", [["--method", "nope"], ["--method", "analytic"]])
def test_converge_bad_input(tmp_path, cases_dir, extra, capsys):
    out = tmp_path / "c"
    assert main(["converge", os.path.join(cases_dir, "dilatancy_exponential_3d.toml"), *extra,
                 "-o", str(out)]) == 2
    assert not out.exists()
    assert capsys.readouterr().err.count("\n") == 1


def test_converge_says_when_changes_grow():
    settings = [Setting({}, n, f"n={n}") for n in (1, 2, 3, 4)]
    sols = [SimpleNamespace(A=1.0, success=True, error_estimate=1e-9, status=None, message="")] * 4
    ok, text = _verdict("resolution", settings, sols, np.array([1e-6, 1e-8, 1e-5, 0.0]))
    assert not ok and text.startswith("NOT CONVERGING") and "grows" in text
    ok, text = _verdict("resolution", settings, sols, np.array([1e-6, 1e-8, 1e-10, 0.0]))
    assert ok and text.startswith("converging")
    failed = [*sols[:3], SimpleNamespace(A=1.0, success=False, error_estimate=1.0,
                                         status=SimpleNamespace(name="max_iterations"), message="m")]
    ok, text = _verdict("resolution", settings, failed, np.array([1e-6, 1e-8, 1e-10, 0.0]))
    assert not ok and "max_iterations" in text


def test_tanh_sinh_reference_against_mpmath_and_closed_form():
    law = FreeVolumeP0(0.99, 0.6, 0.64)
    ref = reference_for(Model(3.0, "flat", law, ExponentialDensity(0.6, 0.02, 3.0)))
    radii = ref.r[[5, 20, 40, 70]]
    A, V = flat_reference(3, lambda r: free_volume_log_p0(exponential_phi(r, 0.6, 0.02, 3.0), 0.99, 0.6, 0.64),
                          radii)
    assert abs(ref.A / float(A) - 1) <= 1e-14
    np.testing.assert_allclose(ref.V[[5, 20, 40, 70]], np.array(V, dtype=float), rtol=0, atol=1e-15)
    # A hemisphere kernel with a uniform p0 goes through the same tanh-sinh path (phi is uniform,
    # but the law is not constant) and must give the closed form.
    from shearband.bench._reference import prescribed_reference

    model = Model(2.0, "hemisphere", ConstantP0(0.7), UniformDensity(0.6))
    ref = prescribed_reference(model)
    assert abs(ref.A / -np.log(0.7) - 1) <= 1e-14
    np.testing.assert_allclose(ref.V, 0.7**ref.r, rtol=0, atol=1e-15)


@dataclasses.dataclass(frozen=True, kw_only=True)
class _Landing(Quadrature):
    """Stands for a method another branch registers later, with no entry in the knob table."""

    name = "landing"


def test_a_newly_registered_method_is_benchmarked_with_the_default_sweep(monkeypatch, cases_dir):
    monkeypatch.setitem(_registry.METHODS, "landing", _Landing)
    case = load_case(os.path.join(cases_dir, "dilatancy_exponential_3d.toml"))
    points = run_scene("s", case, ["landing"], log=lambda _: None)
    assert [p.setting for p in points] == [f"rtol={t:.0e}" for t in TOLERANCES]
    assert all(p.success and p.error <= max(p.value, 1e-14) for p in points)
    assert all(p.reference.startswith("tanh-sinh") for p in points)


def test_method_reference_never_uses_the_measured_method():
    from shearband.bench._reference import method_reference, prescribed_reference

    model = Model(3.0, "flat", FreeVolumeP0(0.99, 0.6, 0.64), ExponentialDensity(0.6, 0.02, 3.0))
    ref = method_reference(model)
    assert ref is not None and ref.method == "quadrature" and ref.label.startswith("quadrature at rtol=")
    assert abs(ref.A / prescribed_reference(model).A - 1) <= 1e-13
    other = method_reference(model, exclude=("quadrature",))
    assert other is None or other.method not in ("quadrature", "analytic")


def test_scipy_bvp_is_the_last_reference_where_spectral_and_picard_stop_short():
    # D = 3 uniform, p0 = 0.999, delta_phi = 0.08, rate_scale = 1e-3: spectral and picard stop at
    # estimates ~2e-11 (257 nodes) at rtol 1e-12, so the stability grid's cell had no reference.
    from shearband.bench._reference import method_reference
    from shearband.model import CoupledDensity
    from solvers._coupled_cases import local_3d_reference

    model = Model(3.0, "uniform", FreeVolumeP0(0.999, 0.6, 0.64), CoupledDensity(0.6, 0.08, 0.001, 0.0))
    ref = method_reference(model, exclude=("spectral",))
    assert ref is not None and ref.method == "scipy_bvp" and ref.tolerance == 1e-13
    A_ref, _, V_ref = local_3d_reference(model)
    assert abs(ref.A / A_ref - 1.0) <= 1e-12
    assert float(np.max(np.abs(ref.V - V_ref(ref.r)))) <= 1e-12


@pytest.mark.parametrize("D", [1.5, 2.0, 2.5, 3.0])
def test_graded_kernel_rule_exact_moments_and_thin_layers(D):
    from scipy.special import beta

    from shearband.bench._reference import graded_kernel_rule

    a = 0.5 * (D - 3.0)
    s, w = graded_kernel_rule("hemisphere", D)
    for j in (1, 2, 5, 20):   # E[s^j] = B((j+1)/2, a+1) / B(1/2, a+1) for w ~ (1 - s^2)^a
        assert abs(np.sum(w * s**j) / (beta((j + 1) / 2, a + 1) / beta(0.5, a + 1)) - 1) <= 1e-14
    # A layer of length 3 at r = 1e9: Integral_0^1 exp(-s r / 3) ds = 3/r (uniform kernel).
    s, w = graded_kernel_rule("uniform", D)
    r = 1e9
    assert abs(np.sum(w * np.exp(-s * r / 3.0)) / (3.0 / r) - 1) <= 1e-13


def test_converge_refines_the_tolerance_of_a_method_without_a_resolution(monkeypatch, cases_dir):
    from shearband.bench._converge import converge

    monkeypatch.setitem(_registry.METHODS, "landing", _Landing)
    case = load_case(os.path.join(cases_dir, "dilatancy_exponential_3d.toml"))
    result, sols = converge(case, "landing")
    assert result.kind == "tolerance" and result.rate_name == "rate"
    assert [r.setting for r in result.rows] == [f"rtol={t:.0e}" for t in TOLERANCES[1:]]
    assert result.converging and all(s.success for s in sols)
    assert result.rows[-1].change_V == 0.0
