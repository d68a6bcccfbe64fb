"""A package shearband needs that cannot be imported: one line naming it, exit 2, nothing written.

An install with ``pip install --no-deps .`` into a fresh virtual environment has no numpy; the
``shearband`` command used to end in a ``ModuleNotFoundError: No module named 'numpy'``
traceback (exit 1) at its first import, before the command line ran. Each test here runs a new
interpreter in which a module is made unimportable (a ``None`` entry in ``sys.modules``) or
broken (a package on the path whose own import raises).
"""

import os
import subprocess
import sys
import textwrap

import pytest

import shearband
from shearband._missing import missing_package

SRC = os.path.dirname(os.path.dirname(shearband.__file__))
CASES = os.path.join(os.path.dirname(__file__), os.pardir, "cases")


def run(code, *path):
    """Run ``code`` in a new interpreter with shearband's source (and ``path``) importable."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([*path, SRC])}
    return subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True,
                          env=env, timeout=300)


def assert_one_line(proc, start, *words):
    err = proc.stderr.splitlines()
    assert proc.returncode == 2, proc.stderr
    assert len(err) == 1 and err[0].startswith(start), proc.stderr
    for word in words:
        assert word in err[0], err[0]
    assert "Traceback" not in proc.stderr


@pytest.mark.parametrize("entry", ["console script", "python -m"])
def test_no_numpy_is_one_line_before_the_command_line_starts(tmp_path, entry):
    out = tmp_path / "out"
    argv = ["shearband", "solve", os.path.join(CASES, "uniform_3d.toml"), "-o", str(out)]
    start = ("from shearband.__main__ import main; sys.exit(main())" if entry == "console script"
             else "import runpy; runpy.run_module('shearband', run_name='__main__')")
    proc = run(f"import sys; sys.modules['numpy'] = None; sys.argv = {argv!r}; {start}")
    assert_one_line(proc, "shearband: error: the package 'numpy' is not installed; shearband needs it: "
                    "run `pip install numpy`", "without --no-deps")
    assert not out.exists()


def test_the_package_imports_without_numpy_and_fails_on_first_use():
    proc = run("""
        import sys
        sys.modules['numpy'] = None
        import shearband
        assert shearband.__version__ == '0.1.0' and 'solve' in dir(shearband)
        try:
            shearband.solve
        except ModuleNotFoundError as exc:
            print(exc.name)
    """)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout == "numpy\n"


def test_the_public_names_resolve_to_their_modules():
    from shearband._api import solve
    from shearband.errors import CaseFileError
    from shearband.solvers import METHODS

    assert shearband.solve is solve and shearband.CaseFileError is CaseFileError
    assert shearband.METHODS is METHODS
    assert set(shearband.__all__) <= set(dir(shearband))
    with pytest.raises(AttributeError, match="module 'shearband' has no attribute 'solver'"):
        shearband.solver  # noqa: B018


def test_a_broken_package_at_run_time_is_named_by_its_distribution(tmp_path):
    """py-pde present but failing in its own import (a missing shared library, say): the
    transient case reaches py-pde only when it solves; the line names the distribution."""
    broken = tmp_path / "pde"
    broken.mkdir()
    (broken / "__init__.py").write_text("raise ImportError('libfoo.so: cannot open shared object file')\n")
    out = tmp_path / "out"
    case = os.path.join(CASES, "transient_3d.toml")
    proc = run(f"import sys; from shearband.__main__ import main; "
               f"sys.argv = ['shearband', 'relax', {case!r}, '-o', {str(out)!r}]; sys.exit(main())", str(tmp_path))
    assert_one_line(proc, "shearband relax: error: the package 'py-pde' (module 'pde') is installed but cannot be "
                    "imported (libfoo.so: cannot open shared object file); reinstall it: "
                    "`pip install --force-reinstall py-pde`")
    assert not out.exists()


def test_messages_name_the_distribution_and_leave_shearband_bugs_alone(tmp_path):
    message = missing_package(ModuleNotFoundError("No module named 'distributed'", name="distributed"))
    assert message == ("the package 'dask[distributed]' (module 'distributed') is not installed; shearband needs "
                       "it: run `pip install dask[distributed]` (or install shearband again without --no-deps)")
    assert "the package 'jaxlib' is not installed" in missing_package(ModuleNotFoundError(name="jaxlib.xla"))
    assert missing_package(ModuleNotFoundError(name="shearband.solvers._gone")) is None
    assert missing_package(ImportError("cannot import name 'x' from 'shearband.model'", name="shearband.model")) is None
    assert missing_package(ImportError("something went wrong")) is None   # no name, no traceback
    assert missing_package(ModuleNotFoundError("no name")) is None


def test_a_half_installed_package_is_found_from_the_traceback(tmp_path):
    """An ImportError without a module name (an extension's init failing) is attributed to the
    package the import statement entered, not to the importer nor to the submodule that raised."""
    (tmp_path / "brokenpkg").mkdir()
    (tmp_path / "brokenpkg" / "__init__.py").write_text("from . import _core\n")
    (tmp_path / "brokenpkg" / "_core.py").write_text("raise ImportError('init failed:\\n  details')\n")
    sys.path.insert(0, str(tmp_path))
    try:
        with pytest.raises(ImportError) as info:
            import brokenpkg  # noqa: F401
    finally:
        sys.path.remove(str(tmp_path))
        for name in ("brokenpkg", "brokenpkg._core"):
            sys.modules.pop(name, None)
    assert missing_package(info.value) == ("the package 'brokenpkg' is installed but cannot be imported (init "
                                           "failed:); reinstall it: `pip install --force-reinstall brokenpkg`")
