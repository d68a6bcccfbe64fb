"""The one interface every solver implements."""

from __future__ import annotations

import abc
from collections.abc import Sequence
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from .._result import Solution
from ..model import Model
from ..numerics._batch import SolutionBatch
from ..numerics._output import OutputGrid

__all__ = ["AbstractSolver"]


@dataclass(frozen=True, kw_only=True)
class AbstractSolver(abc.ABC):
    """A method that solves a :class:`~shearband.model.Model` for its velocity profile.

    Subclasses are final frozen dataclasses; their fields are the method's options, keyword-only,
    so an unknown option is a ``TypeError`` at construction. ``rtol`` and ``atol`` bound the
    error of V (in wall speeds) and the relative error of A: a solve succeeds when its error
    estimate is at most ``atol + rtol``.
    """

    name: ClassVar[str]
    order: ClassVar[str]
    """Convergence order: ``"exact"``, ``"spectral"`` (geometric in the node count) or a number."""

    dense_linear_algebra: ClassVar[bool] = True
    """Whether the method factors or multiplies dense matrices through BLAS/LAPACK (then
    :func:`shearband.solve` runs it with one BLAS thread, see ``numerics._threads``)."""

    rtol: float = 1e-10
    atol: float = 0.0

    @classmethod
    @abc.abstractmethod
    def unsupported(cls, model: Model) -> str | None:
        """Why this method cannot solve ``model``, or None when it can."""

    def working_memory(self) -> int | None:
        """Estimated bytes of the method's largest arrays at the finest resolution its options
        allow, or None where the method does not estimate it. A case file refuses a solver
        whose estimate exceeds ``[solver] max_memory`` before anything is allocated."""
        return None

    def check(self, model: Model) -> None:
        """Raise ``ValueError`` naming the method when it cannot solve ``model`` (an input error,
        not a numerical failure: :func:`shearband.solve` checks ``unsupported`` first)."""
        reason = self.unsupported(model)
        if reason is not None:
            raise ValueError(f"{self.name}: {reason}")

    @abc.abstractmethod
    def solve(self, model: Model, grid: OutputGrid) -> Solution:
        """Solve ``model`` and return the profile at the points ``grid`` chooses.

        Never raises on numerical failure: the returned solution's ``status`` says what happened.
        """

    def solve_batch(self, models: Sequence[Model], r: np.ndarray) -> SolutionBatch:
        """Solve every model in ``models`` and report V and phi at the radii ``r``.

        The default loops over :meth:`solve`. Methods that can solve a stack at once override
        it (``quadrature``: vectorized numpy over a stack of models; JAX methods: ``jax.vmap``);
        a sweep groups its points by method and :func:`~shearband.numerics._stack.stack_key`
        and calls this once per group. Never raises on numerical failure.
        """
        grid = OutputGrid(r=tuple(float(x) for x in np.asarray(r, dtype=float)))
        return SolutionBatch.from_solutions(self.name, r, [self.solve(m, grid) for m in models])
