"""Helpers for the study tests: sweep files written into tmp_path."""

import os
import textwrap
from pathlib import Path

import pytest

SRC = os.path.abspath(os.path.join(os.path.dirname(__file__), os.pardir, os.pardir, "src"))


@pytest.fixture
def write_sweep(tmp_path, cases_dir):
    """write_sweep(body, base=...) -> path of a sweep file whose base is a case in cases/."""

    def write(body: str, base: str = "dilatancy_exponential_3d.toml", name: str = "s.toml"):
        path = Path(tmp_path) / name
        text = f'base = "{os.path.join(cases_dir, base)}"\n' + textwrap.dedent(body)
        path.write_text(text, encoding="utf-8")
        return path

    return write


@pytest.fixture
def subprocess_env():
    env = dict(os.environ)
    env["PYTHONPATH"] = SRC + os.pathsep + env.get("PYTHONPATH", "")
    return env
