"""shearband: velocity profiles and wall forces of dense granular shear flows.

The self-similar fracture model of Debregeas & Josserand, generalized to a density-dependent
slip probability p0(phi(r)). Lengths are in grain diameters, velocities in wall speeds V0, times
in tau0 = d_g / V0.

The pipeline: :func:`load_case` (case file) -> :class:`Case` (model) -> :func:`solve` (solver)
-> :class:`Solution` (result) -> ``shearband.io`` and the ``shearband`` command (outputs).
The transient scene: :func:`relax` -> :class:`Transient` (phi, V over t and r; r_half(t)).
"""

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

__version__ = "0.1.0"
