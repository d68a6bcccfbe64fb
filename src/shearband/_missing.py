"""The one-line report of a package that shearband needs but cannot import.

Every package a shipped case, sweep or documented command needs is in the base install
(``pip install shearband``). An install with ``--no-deps``, or a broken environment (a package
removed, or half-installed so that its own import fails), still ends in an ``ImportError``;
the command line turns it into one line naming the package and how to install it, exit 2,
instead of a traceback. This module imports nothing beyond the standard library, so that it
works when numpy itself is missing.
"""

from __future__ import annotations

import traceback

__all__ = ["missing_package"]

#: Import names whose distribution (what ``pip install`` takes) is spelled differently.
DISTRIBUTIONS = {
    "pde": "py-pde",
    "dask": "dask[distributed]",
    "distributed": "dask[distributed]",
    "PIL": "pillow",
    "dateutil": "python-dateutil",
    "yaml": "pyyaml",
}


def missing_package(exc: ImportError) -> str | None:
    """The one-line message for ``exc``, or None when the failing module is shearband's own
    (a bug, whose traceback must show) or cannot be named.

    A module that is absent (:class:`ModuleNotFoundError`)::

        the package 'py-pde' (module 'pde') is not installed; shearband needs it: run
        `pip install py-pde` (or install shearband again without --no-deps)

    (one line). A package that is present but fails to import names the package whose import
    failed (from ``exc.name``, else from the traceback) and the first line of the error.
    """
    name = exc.name if isinstance(exc, ModuleNotFoundError) else exc.name or _failing_package(exc)
    if not name:
        return None
    module = name.partition(".")[0]
    if module == "shearband":
        return None
    package = DISTRIBUTIONS.get(module, module)
    called = f"the package {package!r}" + (f" (module {module!r})" if package != module else "")
    if isinstance(exc, ModuleNotFoundError):
        return (f"{called} is not installed; shearband needs it: run `pip install {package}` "
                "(or install shearband again without --no-deps)")
    reason = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
    return (f"{called} is installed but cannot be imported ({reason}); reinstall it: "
            f"`pip install --force-reinstall {package}`")


def _failing_package(exc: ImportError) -> str | None:
    """The package whose own import raised ``exc``: the top-level package of the first module
    body (``<module>`` frame) in its traceback outside shearband, else of the first frame there."""
    outside = [(frame, module) for frame, _ in traceback.walk_tb(exc.__traceback__)
               if (module := str(frame.f_globals.get("__name__", "")).partition(".")[0])
               not in ("shearband", "__main__", "")]
    for frame, module in outside:
        if frame.f_code.co_name == "<module>":
            return module
    return outside[0][1] if outside else None
