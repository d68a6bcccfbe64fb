"""Output paths are checked before any work, for every command; one summary line per command."""

import os
import re

import pytest

from shearband.cli import main

CASES = os.path.abspath(os.path.join(os.path.dirname(__file__), os.pardir, os.pardir, "cases"))
CASE = os.path.join(CASES, "uniform_2d.toml")

COMMANDS = {
    "solve": ["solve", CASE],
    "relax": ["relax", os.path.join(CASES, "transient_3d.toml")],
    "forces": ["forces", CASE],
    "simulate": ["simulate", CASE, "--duration", "500", "--nperseg", "512", "--no-progress"],
    "fit": ["fit", CASE, "--data", "measured.csv", "--free", "p0.value"],
    "converge": ["converge", CASE],
    "bench": ["bench", "uniform_2d"],
    "stability": ["stability", "--reduced"],
    "continue": ["continue", os.path.join(CASES, "dilatancy_coupled_smoothed_3d.toml"),
                 "--param", "density.delta_phi", "--to", "0.01"],
}


@pytest.mark.parametrize("command", COMMANDS)
@pytest.mark.parametrize("kind", ["empty", "file", "under a file", "unwritable"])
def test_bad_output_path_exits_2_before_any_work(tmp_path, monkeypatch, capsys, command, kind):
    """``-o ""`` used to write profile.csv, summary.json and profile.png into the cwd (exit 0);
    an existing file or an unwritable place gave FileExistsError / FileNotFoundError tracebacks
    after the whole computation."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "taken").write_text("keep")
    target = {"empty": "", "file": "taken", "under a file": "taken/out",
              "unwritable": "/proc/shearband-out"}[kind]
    assert main([*COMMANDS[command], "-o", target]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"shearband {command}: error: -o/--outdir "), err
    assert os.listdir(tmp_path) == ["taken"] and (tmp_path / "taken").read_text() == "keep"


SUMMARY = re.compile(r"^shearband (\w+): (.+?): (\w+|NOT CONVERGING); (.+) -> (.+)$")


@pytest.mark.parametrize("command", ["solve", "forces", "simulate", "converge"])
def test_every_command_ends_with_one_summary_line(tmp_path, capsys, command):
    out = tmp_path / "out"
    assert main([*COMMANDS[command], "-o", str(out)]) == 0
    last = capsys.readouterr().out.strip().splitlines()[-1]
    match = SUMMARY.match(last)
    assert match, last
    assert match[1] == command and match[3] in ("success", "converging") and match[5] == str(out)


def test_bench_outside_the_source_tree_is_an_error(tmp_path, monkeypatch, capsys):
    """Installed, with no ./cases, bench used to skip every scene and exit 0."""
    import shearband.bench

    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(shearband.bench, "cases_dir", lambda: tmp_path / "site-packages" / "cases")
    assert main(["bench", "-o", "b"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no case file 'uniform_2d.toml'" in err[0] and "--cases" in err[0]
    assert os.listdir(tmp_path) == []
    (tmp_path / "empty").mkdir()
    assert main(["bench", "uniform_2d", "-o", "b", "--cases", "empty"]) == 2
    assert os.listdir(tmp_path) == ["empty"]


@pytest.mark.parametrize("kind", ["empty", "file", "under a file", "unwritable"])
def test_bad_sweep_store_path_exits_2_before_any_work(tmp_path, monkeypatch, capsys, kind):
    """``-o ""`` used to be read as the current directory ('.: already exists')."""
    monkeypatch.chdir(tmp_path)
    (tmp_path / "taken").write_text("keep")
    target = {"empty": "", "file": "taken", "under a file": "taken/out",
              "unwritable": "/proc/shearband-out"}[kind]
    sweep = os.path.join(CASES, "sweeps", "dilatancy_prescribed_2d.toml")
    assert main(["sweep", sweep, "-o", target, "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("shearband sweep: error: -o/--out "), err
    assert os.listdir(tmp_path) == ["taken"] and (tmp_path / "taken").read_text() == "keep"


@pytest.mark.parametrize("command, taken", [("solve", "profile.png"), ("forces", "forces.csv")])
def test_an_output_name_taken_by_a_directory_is_one_line_and_nothing_written(
        tmp_path, capsys, command, taken):
    """A directory OUTDIR/profile.png made os.replace fail after the work: IsADirectoryError,
    a traceback, exit 1. Now exit 2 with one line, and none of the command's files appear."""
    out = tmp_path / "out"
    (out / taken).mkdir(parents=True)
    assert main([*COMMANDS[command], "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and f"{out / taken}: a directory is where this output file goes" in err[0]
    assert os.listdir(out) == [taken] and os.listdir(out / taken) == []


def test_a_single_atomic_write_onto_a_directory_is_refused(tmp_path):
    from shearband.errors import OutputPathError
    from shearband.io import write_text

    (tmp_path / "x.csv").mkdir()
    with pytest.raises(OutputPathError, match="a directory is where this output file goes"):
        write_text(tmp_path / "x.csv", "a,b\n")
    assert os.listdir(tmp_path) == ["x.csv"]
