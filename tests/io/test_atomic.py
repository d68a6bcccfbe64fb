"""Atomic writes: all or nothing, ordinary permissions, no temporary files left behind."""

import os

import pytest

from shearband.io import atomic_path, write_json, write_text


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
