"""``shearband continue``: branch.csv, branch.json and branch.png; bad input writes nothing (exit 2);
a branch that ends early writes its points and exits 1."""

import csv
import json

import numpy as np
import pytest

from shearband.cli import main

SMALL = """
[model]
dimension = 2
kernel = "flat"
[p0]
law = "free_volume"
p0_ref = 0.7
phi_ref = 0.80
phi_max = 0.84
[density]
profile = "coupled"
phi_inf = 0.80
delta_phi = 0.01
rate_scale = 0.2
smoothing = 1.0
[solver]
rtol = 1e-9
"""


@pytest.fixture
def case(tmp_path):
    path = tmp_path / "small.toml"
    path.write_text(SMALL)
    return path


def read_csv(path):
    with path.open() as fh:
        return list(csv.DictReader(fh))


def test_continue_writes_branch_files(case, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["continue", str(case), "--param", "density.delta_phi", "--to", "0.02",
                 "--stability", "-o", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["branch.csv", "branch.json", "branch.png"]
    rows = read_csv(out / "branch.csv")
    assert list(rows[0]) == ["value", "A", "r_half", "r_1e", "phi_wall", "status", "stable"]
    values = np.array([float(r["value"]) for r in rows])
    assert values[0] == 0.01 and values[-1] == 0.02 and np.all(np.diff(values) > 0)
    assert {r["status"] for r in rows} == {"success"} and {r["stable"] for r in rows} == {"true"}
    # A falls as the band dilates (the loosened packing slips more, over a wider band).
    A = np.array([float(r["A"]) for r in rows])
    assert np.all(np.diff(A) < 0)
    summary = json.loads((out / "branch.json").read_text())
    assert summary["case"] == str(case) and summary["key"] == "density.delta_phi"
    assert summary["folds"] == [] and summary["end"] == "completed"
    assert summary["settings"]["stability"] is True and summary["points"] == len(rows)
    assert (out / "branch.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "completed" in capsys.readouterr().out


def test_branch_ending_early_exits_1_with_its_points(case, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["continue", str(case), "--param", "density.delta_phi", "--to", "0.02",
                 "--max-steps", "2", "-o", str(out)]) == 1
    rows = read_csv(out / "branch.csv")
    assert len(rows) == 3 and "stable" not in rows[0]
    assert json.loads((out / "branch.json").read_text())["end"] == "max_steps"
    assert "ended early" in capsys.readouterr().err


@pytest.mark.parametrize(("args", "text"), [
    (["--param", "density.profile", "--to", "1"], "not a numeric key"),
    (["--param", "density.lenght", "--to", "1"], "not a key of this case"),
    (["--param", "model.dimension", "--to", "3"], "not a key of [density] or [p0]"),
    (["--param", "density.delta_phi", "--to", "0.02", "--max-steps", "0"], "max_steps"),
    (["--param", "density.delta_phi", "--to", "0.85"], "outside the valid range"),
    (["--param", "density.delta_phi", "--to", "0.02", "--step", "0.5"], "step"),
    (["--param", "density.delta_phi", "--to", "0.02", "--rtol", "2"], "rtol"),
])
def test_bad_input_exit_2_nothing_written(case, tmp_path, capsys, args, text):
    out = tmp_path / "out"
    assert main(["continue", str(case), *args, "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert text in err and err.count("\n") == 1 and "Traceback" not in err
    assert not out.exists()


def test_prescribed_density_is_bad_input(tmp_path, capsys):
    path = tmp_path / "prescribed.toml"
    path.write_text(SMALL.replace('profile = "coupled"', 'profile = "exponential"')
                    .replace("rate_scale = 0.2\nsmoothing = 1.0", "length = 2.0"))
    out = tmp_path / "out"
    assert main(["continue", str(path), "--param", "density.delta_phi", "--to", "0.02", "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert "needs profile = 'coupled'" in err and err.count("\n") == 1 and "Traceback" not in err
    assert not out.exists()


def test_bad_input_leaves_an_earlier_branch_untouched(case, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["continue", str(case), "--param", "density.delta_phi", "--to", "0.02",
                 "--max-steps", "2", "-o", str(out)]) == 1
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    assert main(["continue", str(case), "--param", "density.delta_phi", "--to", "0.9", "-o", str(out)]) == 2
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


def test_a_failure_while_rendering_writes_nothing(case, tmp_path, monkeypatch):
    """The three files are rendered before the first is staged: a failing chart leaves no CSV."""
    import shearband
    from shearband import load_case
    from shearband.io import _branch

    branch = shearband.continuation(load_case(case), "density.delta_phi", 0.02, max_steps=2)

    def broken(b):
        raise RuntimeError("chart failed")

    monkeypatch.setattr(_branch, "plot_branch", broken)
    out = tmp_path / "out"
    with pytest.raises(RuntimeError, match="chart failed"):
        _branch.write_branch(branch, out)
    assert not out.exists()
