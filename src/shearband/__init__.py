"""shearband: velocity profiles and wall forces of dense granular shear flows.

The self-similar fracture model of Debregeas & Josserand, generalized to a density-dependent
slip probability p0(phi(r)). Lengths are in grain diameters, velocities in wall speeds V0, times
in tau0 = d_g / V0.

The pipeline: :func:`load_case` (case file) -> :class:`Case` (model) -> :func:`solve` (solver)
-> :class:`Solution` (result) -> ``shearband.io`` and the ``shearband`` command (outputs).
The transient scene: :func:`relax` -> :class:`Transient` (phi, V over t and r; r_half(t)).

The public names are imported on first use (PEP 562), so that importing the package itself
needs only the standard library: the ``shearband`` command can then report a missing numpy
in one line instead of a traceback.
"""

import importlib
from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"

#: The public names and the modules they live in, imported on first use (PEP 562). The
#: ``shearband`` command imports this package before it can install its SIGINT handler, and
#: the eager imports (numpy, the case parser: about 0.5 s on a loaded machine) made a Ctrl-C
#: in that time a KeyboardInterrupt traceback, sometimes exit 1.
_EXPORTS = {
    "solve": "._api",
    "Case": "._case",
    "load_case": "._case",
    "parse_case": "._case",
    "continuation": "._continuation",
    "Solution": "._result",
    "Stats": "._result",
    "Status": "._result",
    "Transient": "._transient",
    "relax": "._transient",
    "CaseFileError": ".errors",
    "ConvergenceError": ".errors",
    "ShearbandError": ".errors",
    "METHODS": ".solvers",
}

__all__ = ["__version__", *_EXPORTS]

if TYPE_CHECKING:
    from ._api import solve as solve
    from ._case import Case as Case
    from ._case import load_case as load_case
    from ._case import parse_case as parse_case
    from ._continuation import continuation as continuation
    from ._result import Solution as Solution
    from ._result import Stats as Stats
    from ._result import Status as Status
    from ._transient import Transient as Transient
    from ._transient import relax as relax
    from .errors import CaseFileError as CaseFileError
    from .errors import ConvergenceError as ConvergenceError
    from .errors import ShearbandError as ShearbandError
    from .solvers import METHODS as METHODS


def __getattr__(name: str) -> Any:
    if name in _EXPORTS:
        value = getattr(importlib.import_module(_EXPORTS[name], __name__), name)
        globals()[name] = value
        return value
    try:  # a submodule, as after the eager imports: shearband.errors, shearband.io, ...
        return importlib.import_module(f".{name}", __name__)
    except ModuleNotFoundError as exc:
        if exc.name != f"{__name__}.{name}":
            raise
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted({*globals(), *_EXPORTS})
