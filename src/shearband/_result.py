"""The one result type every solver returns: a frozen :class:`Solution` with a :class:`Status`."""

from __future__ import annotations

import enum
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["Attempt", "Solution", "Stats", "Status"]


class Status(enum.Enum):
    """How a solve ended. The value is the message a user reads."""

    success = "The solver reached the requested tolerance."
    max_refinements = (
        "The error estimate did not reach the tolerance at the largest allowed resolution. "
        "Try a looser rtol or a larger max_nodes."
    )
    max_iterations = (
        "The iteration did not converge within the allowed number of iterations. "
        "Try a larger max_iterations, a damping/mixing option or another method."
    )
    diverged = "The iteration diverged: its residual grew instead of shrinking."
    nonfinite = "A non-finite value (inf or NaN) appeared in the solution."
    unstable = "The integration is unstable on this domain: the result cannot be trusted."
    solver_failed = "The underlying solver reported a failure; see the message."
    non_unique = (
        "The steady state is not unique: the local equation phi = phi_ss(A K(r, phi)) has several "
        "roots at some r, and a profile may jump between its branches there. Set smoothing > 0, "
        "which selects one solution (a front of width ~ smoothing)."
    )
    # Append new statuses here: a member's position is its code in sweep stores (STATUSES).

    @property
    def success_flag(self) -> bool:
        return self is Status.success


@dataclass(frozen=True)
class Stats:
    """Machine-independent cost figures of one solve, and its wall time."""

    evaluations: int = 0
    """Evaluations of ln p0 (kernel nodes times radial nodes, summed over refinements)."""
    nodes: int = 0
    """Radial nodes (or grid points) of the finest discretisation used."""
    iterations: int = 0
    """Nonlinear iterations or refinement levels."""
    residual: float = float("nan")
    """Final residual of the nonlinear system (NaN where there is none)."""
    wall_time_s: float = 0.0
    """Wall time of the solve in seconds."""


@dataclass(frozen=True)
class Attempt:
    """One method ``auto`` ran for a solution: how it ended and what it cost."""

    method: str
    status: Status
    wall_time_s: float
    """Wall time of that method's solve in seconds."""
    error_estimate: float

    def summary(self) -> dict[str, Any]:
        return {"method": self.method, "status": self.status.name,
                "wall_time_s": self.wall_time_s, "error_estimate": self.error_estimate}


_FLOAT64 = np.dtype(np.float64)


def _readonly(a: Any) -> np.ndarray:
    """A read-only float64 copy of ``a``; an array that is one already (read-only, owning its
    data, e.g. another result's, as in ``dataclasses.replace``) is shared, not copied."""
    if type(a) is np.ndarray and a.dtype is _FLOAT64:  # the native float64 dtype is one object
        flags = a.flags
        if not flags.writeable and flags.owndata:
            return a
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class Solution:
    """A solved velocity profile.

    Arrays are values at the output points ``r`` (grain diameters): V (wall speeds), P (fracture
    rate, 1/tau0 per grain diameter), phi (packing fraction) and p0 at phi. ``velocity(r)``
    evaluates V anywhere. A failed solve has ``status`` other than ``Status.success`` and a
    ``message`` saying why; its arrays hold whatever the solver reached (possibly NaN).
    """

    r: np.ndarray
    V: np.ndarray
    P: np.ndarray
    phi: np.ndarray
    p0: np.ndarray
    A: float
    r_half: float
    r_1e: float
    method: str
    status: Status
    message: str
    error_estimate: float
    stats: Stats
    method_reason: str = ""
    attempts: tuple[Attempt, ...] = ()
    """Every method ``auto`` ran, in order (its fallback chain); empty for an explicit method."""
    _velocity: Callable[[np.ndarray], np.ndarray] | None = field(
        default=None, repr=False, compare=False
    )
    _rate: Callable[[np.ndarray], np.ndarray] | None = field(
        default=None, repr=False, compare=False
    )

    def __post_init__(self) -> None:
        for name in ("r", "V", "P", "phi", "p0"):
            object.__setattr__(self, name, _readonly(getattr(self, name)))

    @property
    def success(self) -> bool:
        return self.status is Status.success

    def velocity(self, r: Any) -> np.ndarray:
        """V(r) in wall speeds at any ``r >= 0`` (grain diameters)."""
        if self._velocity is None:
            raise ValueError(f"{self.method} returned no dense velocity profile")
        return self._velocity(np.asarray(r, dtype=float))

    def rate(self, r: Any) -> np.ndarray:
        """P(r), the fracture rate in 1/tau0 per grain diameter, at any ``r >= 0``."""
        if self._rate is None:
            raise ValueError(f"{self.method} returned no dense rate profile")
        return self._rate(np.asarray(r, dtype=float))

    def summary(self) -> dict[str, Any]:
        """The scalar results as a JSON-ready mapping."""
        return {
            "A": self.A,
            "r_half": self.r_half,
            "r_1e": self.r_1e,
            "method": self.method,
            "method_reason": self.method_reason,
            "attempts": [a.summary() for a in self.attempts],
            "status": self.status.name,
            "message": self.message,
            "success": self.success,
            "error_estimate": self.error_estimate,
            "evaluations": self.stats.evaluations,
            "nodes": self.stats.nodes,
            "iterations": self.stats.iterations,
            "residual": self.stats.residual,
            "wall_time_s": self.stats.wall_time_s,
        }
