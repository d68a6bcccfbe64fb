"""Atomic writes: all or nothing, ordinary permissions, no temporary files left behind."""

import os
import signal

import pytest

from shearband._interrupt import Interrupted, handling_signals
from shearband.errors import OutputPathError
from shearband.io import atomic_path, check_outdir, output_set, write_json, write_text
from shearband.io._atomic import remove_stale


def test_write_replaces_and_leaves_no_temporary(tmp_path):
    target = tmp_path / "sub" / "a.txt"
    write_text(target, "one")
    write_text(target, "two")
    assert target.read_text() == "two"
    assert os.listdir(target.parent) == ["a.txt"]
    umask = os.umask(0)
    os.umask(umask)
    assert target.stat().st_mode & 0o777 == 0o666 & ~umask


def test_failure_keeps_the_old_file(tmp_path):
    target = tmp_path / "a.txt"
    write_text(target, "old")
    with pytest.raises(RuntimeError), atomic_path(target) as tmp:
        tmp.write_text("half")
        raise RuntimeError("interrupted")
    assert target.read_text() == "old"
    assert os.listdir(tmp_path) == ["a.txt"]


def test_json_non_finite(tmp_path):
    target = tmp_path / "s.json"
    write_json(target, {"a": float("nan"), "b": float("inf"), "c": [1.0]})
    assert target.read_text() == '{\n  "a": null,\n  "b": "inf",\n  "c": [\n    1.0\n  ]\n}\n'


def _dead_pid():
    import subprocess
    import sys

    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def test_temporaries_are_named_and_stale_ones_removed(tmp_path):
    """SIGKILL during a write leaves ``.profile.csv.shearband-<pid>-*.tmp``; the next write into
    the directory removes those of dead processes, and keeps a live process's and other files."""
    dead = tmp_path / f".profile.csv.shearband-{_dead_pid()}-abc.tmp"
    live = tmp_path / f".profile.csv.shearband-{os.getppid()}-abc.tmp"
    other = tmp_path / ".profile.csv.abc.tmp"
    for p in (dead, live, other):
        p.write_text("x" * 1000)
    with atomic_path(tmp_path / "a.txt") as tmp:
        assert tmp.name.startswith(f".a.txt.shearband-{os.getpid()}-") and tmp.suffix == ".tmp"
        tmp.write_text("a")
    assert sorted(os.listdir(tmp_path)) == sorted(["a.txt", live.name, other.name])
    dead.write_text("x")
    assert remove_stale(tmp_path) == [dead] and not dead.exists()


def test_pending_interrupt_publishes_nothing(tmp_path):
    target = tmp_path / "a.txt"
    write_text(target, "old")
    with handling_signals():
        with pytest.raises(Interrupted), atomic_path(target) as tmp:
            tmp.write_text("new")
            os.kill(os.getpid(), signal.SIGINT)
        assert target.read_text() == "old" and os.listdir(tmp_path) == ["a.txt"]


def test_output_set_all_or_nothing(tmp_path):
    out = tmp_path / "new" / "deeper"
    with output_set(out) as files:
        files.text("a.csv", "1")
        files.json("b.json", {"x": float("nan")})
        files.bytes("c.png", b"png")
        assert not (out / "a.csv").exists()  # staged, not yet published
    assert sorted(os.listdir(out)) == ["a.csv", "b.json", "c.png"]
    assert (out / "b.json").read_text() == '{\n  "x": null\n}\n'


@pytest.mark.parametrize("how", ["exception", "interrupt"])
def test_failed_output_set_leaves_no_directory(tmp_path, how):
    """An interrupted ``simulate`` used to leave an empty OUTDIR: the directories the set
    created go again, with the temporaries; an existing directory and its files stay."""
    (tmp_path / "keep").mkdir()
    (tmp_path / "keep" / "a.csv").write_text("old")
    for out in (tmp_path / "new" / "deeper", tmp_path / "keep"):
        with handling_signals(), pytest.raises((RuntimeError, Interrupted)), output_set(out) as files:
            files.text("a.csv", "new")
            files.text("b.csv", "new")
            if how == "exception":
                raise RuntimeError("failed while writing")
            os.kill(os.getpid(), signal.SIGTERM)
    assert sorted(os.listdir(tmp_path)) == ["keep"]
    assert os.listdir(tmp_path / "keep") == ["a.csv"] and (tmp_path / "keep" / "a.csv").read_text() == "old"


def test_check_outdir(tmp_path):
    (tmp_path / "file").write_text("x")
    assert check_outdir(tmp_path / "new" / "dir") == tmp_path / "new" / "dir"
    assert not (tmp_path / "new").exists() and sorted(os.listdir(tmp_path)) == ["file"]
    for path, words in [("", "expected a directory path, got an empty one"),
                        ("   ", "expected a directory path, got an empty one"),
                        (str(tmp_path / "file"), "exists and is not a directory"),
                        (str(tmp_path / "file" / "sub"), "is a file, not a directory"),
                        ("/proc/shearband-out", "cannot create files in '/proc'")]:
        with pytest.raises(OutputPathError, match="^-o/--outdir .*" + words):
            check_outdir(path)
