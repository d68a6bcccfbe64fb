"""``shearband solve``: outputs, exit codes, one-line errors, nothing written on bad input."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from shearband.cli import main


def test_solve_writes_profile_summary_and_chart(tmp_path, cases_dir, capsys):
    out = tmp_path / "out"
    code = main(["solve", os.path.join(cases_dir, "uniform_3d.toml"), "-o", str(out)])
    assert code == 0
    assert sorted(p.name for p in out.iterdir()) == ["profile.csv", "profile.png", "summary.json"]
    table = np.genfromtxt(out / "profile.csv", delimiter=",", names=True)
    assert table.dtype.names == ("r", "V", "P", "phi", "p0")
    np.testing.assert_allclose(table["V"], 0.99 ** (table["r"] ** 2), rtol=1e-14)
    summary = json.loads((out / "summary.json").read_text())
    for key in ("A", "r_half", "r_1e", "method", "status", "error_estimate", "wall_time_s"):
        assert key in summary
    assert summary["method"] == "analytic" and summary["status"] == "success"
    assert "uniform" in summary["method_reason"]
    assert summary["A"] == pytest.approx(-2 * np.log(0.99), rel=1e-15)
    assert (out / "profile.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "analytic" in capsys.readouterr().out


def test_method_and_rtol_override(tmp_path, cases_dir):
    out = tmp_path / "q"
    code = main(["solve", os.path.join(cases_dir, "uniform_2d.toml"), "-o", str(out),
                 "--method", "quadrature", "--rtol", "1e-12"])
    assert code == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["method"] == "quadrature" and summary["method_reason"] == "requested"
    assert summary["A"] == pytest.approx(-np.log(0.7), rel=1e-12)


def run_cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "shearband", *args], capture_output=True,
                          text=True, cwd=cwd, env={**os.environ, "PYTHONPATH": _src()})


def _src():
    import shearband

    return os.path.dirname(os.path.dirname(shearband.__file__))


@pytest.mark.parametrize(
    "args, words",
    [
        (["solve", "{case}", "--rtol", "abc"], "argument --rtol: invalid tolerance 'abc'"),
        (["solve", "{case}", "--rtol", "2"], "argument --rtol: invalid tolerance '2'"),
        (["solve", "{case}", "--method", "magic"], "method = 'magic': expected one of"),
        (["solve", "{bad}"], "model.dimension: 0.5: expected a real number > 1"),
        (["solve", "{missing}"], "cannot read the case file"),
        (["solvee", "{case}"], "invalid choice: 'solvee'"),
    ],
)
def test_bad_input_exits_2_with_one_line(tmp_path, cases_dir, args, words):
    bad = tmp_path / "bad.toml"
    bad.write_text('[model]\ndimension = 0.5\n[p0]\nlaw = "constant"\nvalue = 0.5\n')
    fill = {"case": os.path.join(cases_dir, "uniform_2d.toml"), "bad": str(bad),
            "missing": str(tmp_path / "missing.toml")}
    out = tmp_path / "out"
    proc = run_cli(*[a.format(**fill) for a in args], "-o", str(out))
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert words in lines[0]
    assert "Traceback" not in proc.stderr
    assert not out.exists()


def test_numerical_failure_exits_1_and_records_status(tmp_path, cases_dir):
    with open(os.path.join(cases_dir, "dilatancy_exponential_3d.toml")) as fh:
        text = fh.read()
    text = text.replace('method = "auto"', 'method = "quadrature"\noptions = { max_nodes = 33 }')
    case = tmp_path / "hard.toml"
    case.write_text(text)
    out = tmp_path / "out"
    proc = run_cli("solve", str(case), "-o", str(out))
    assert proc.returncode == 1
    assert "did not converge" in proc.stderr
    assert json.loads((out / "summary.json").read_text())["status"] == "max_refinements"


def test_help():
    proc = run_cli("--help")
    assert proc.returncode == 0 and "solve" in proc.stdout
    proc = run_cli("solve", "--help")
    assert proc.returncode == 0 and "profile.csv" in proc.stdout


def test_numpy_path_never_imports_jax(tmp_path, cases_dir):
    """A cold ``shearband solve`` of a uniform or prescribed case stays on numpy."""
    uniform = os.path.join(cases_dir, "uniform_3d.toml")
    prescribed = os.path.join(cases_dir, "dilatancy_exponential_3d.toml")
    code = (
        "import sys; from shearband.cli import main; "
        f"rc = main(['solve', {uniform!r}, '-o', {str(tmp_path / 'a')!r}]); "
        f"rc += main(['solve', {prescribed!r}, '-o', {str(tmp_path / 'b')!r}]); "
        "heavy = {'jax', 'diffrax', 'pde', 'xarray', 'dask', 'numba'}; "
        "heavy = sorted({m.split('.')[0] for m in sys.modules} & heavy); "
        "print(rc, heavy)"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env={**os.environ, "PYTHONPATH": _src()})
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split("\n")[-2] == "0 []"


def test_a_missing_package_is_one_line_exit_2(tmp_path):
    """An install with --no-deps (or a broken environment) used to end in a ModuleNotFoundError
    traceback on the first JAX method; now one line names the package, exit 2, nothing written."""
    source = os.path.join(os.path.dirname(__file__), os.pardir, os.pardir, "cases",
                          "dilatancy_coupled_smoothed_3d.toml")
    case = tmp_path / "diffrax.toml"
    with open(source, encoding="utf-8") as f:
        case.write_text(f.read().replace('method = "auto"', 'method = "diffrax"'))
    out = tmp_path / "out"
    code = ("import sys; sys.modules['jax'] = None; from shearband.cli import main; "
            f"sys.exit(main(['solve', {str(case)!r}, '-o', {str(out)!r}]))")
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    err = run.stderr.strip().splitlines()
    assert run.returncode == 2, run.stderr
    assert len(err) == 1 and "the package 'jax' is not installed" in err[0], err
    assert "Traceback" not in run.stderr and not out.exists()


def test_coupled_spectral_runs_without_jax(tmp_path):
    """spectral's Newton core is numpy: a smoothed coupled case solves with JAX unimportable."""
    case = os.path.join(os.path.dirname(__file__), os.pardir, os.pardir, "cases",
                        "dilatancy_coupled_smoothed_3d.toml")
    out = tmp_path / "out"
    code = ("import sys; sys.modules['jax'] = None; from shearband.cli import main; "
            f"sys.exit(main(['solve', {case!r}, '-o', {str(out)!r}]))")
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    assert "success; spectral" in run.stdout and (out / "summary.json").exists()
