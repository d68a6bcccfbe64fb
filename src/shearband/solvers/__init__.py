"""The solver stage: one interface (:class:`AbstractSolver`), one registry (``METHODS``)."""

from ..numerics._output import OutputGrid as OutputGrid
from ._analytic import Analytic as Analytic
from ._base import AbstractSolver as AbstractSolver
from ._diffrax import Diffrax as Diffrax
from ._pypde import PyPDE as PyPDE
from ._quadrature import Quadrature as Quadrature
from ._registry import AUTO as AUTO
from ._registry import METHODS as METHODS
from ._registry import RETRY as RETRY
from ._registry import fallback_chain as fallback_chain
from ._registry import make_solver as make_solver
from ._registry import select_method as select_method
from ._registry import solve_auto as solve_auto
from ._scipy_ivp import ScipyIVP as ScipyIVP
