"""The result of solving a stack of scenes at once: :class:`SolutionBatch`.

A sweep needs, per point, the scalars (A, band radii, status, error estimate) and V and phi on
one fixed r grid; a batch holds exactly those as arrays, so a batched solver never builds B
:class:`~shearband.Solution` objects. ``SolutionBatch.from_solutions`` assembles one from single
solves (the default ``solve_batch``), so every method can feed a sweep.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .._result import Solution, Status

__all__ = ["STATUSES", "SolutionBatch", "status_code"]

#: Status codes used in arrays (a sweep's ``status`` variable): the index in this tuple, in the
#: enum's definition order. New statuses are appended (``non_unique`` is 7), so stored codes keep
#: their meaning.
STATUSES: tuple[Status, ...] = tuple(Status)
_CODE = {s: i for i, s in enumerate(STATUSES)}


def status_code(status: Status) -> int:
    """The integer code of ``status`` (its index in :data:`STATUSES`)."""
    return _CODE[status]


@dataclass(frozen=True, eq=False)
class SolutionBatch:
    """B solutions on one output grid ``r`` (grain diameters).

    ``V`` and ``phi`` have shape (B, len(r)); ``A``, ``r_half``, ``r_1e``, ``error_estimate``,
    ``evaluations`` and ``nodes`` shape (B,); ``status`` holds codes into :data:`STATUSES`.
    """

    method: str
    r: np.ndarray
    V: np.ndarray
    phi: np.ndarray
    A: np.ndarray
    r_half: np.ndarray
    r_1e: np.ndarray
    error_estimate: np.ndarray
    status: np.ndarray
    message: tuple[str, ...]
    evaluations: np.ndarray
    nodes: np.ndarray

    def __len__(self) -> int:
        return len(self.A)

    @classmethod
    def from_solutions(
        cls, method: str, r: np.ndarray, solutions: Sequence[Solution]
    ) -> SolutionBatch:
        """Stack single solves that were all reported on the points ``r``."""

        def col(name: str, dtype: type = float) -> np.ndarray:
            return np.array([getattr(s, name) for s in solutions], dtype=dtype)

        return cls(
            method=method,
            r=np.asarray(r, dtype=float),
            V=np.array([s.V for s in solutions], dtype=float).reshape(len(solutions), -1),
            phi=np.array([s.phi for s in solutions], dtype=float).reshape(len(solutions), -1),
            A=col("A"),
            r_half=col("r_half"),
            r_1e=col("r_1e"),
            error_estimate=col("error_estimate"),
            status=np.array([status_code(s.status) for s in solutions], dtype=np.int8),
            message=tuple(s.message for s in solutions),
            evaluations=np.array([s.stats.evaluations for s in solutions], dtype=np.int64),
            nodes=np.array([s.stats.nodes for s in solutions], dtype=np.int64),
        )
