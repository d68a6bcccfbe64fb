"""Laws p0(phi): the probability that one grain on a failure surface slips in one tau0.

All laws are written as ``log_p0(phi)`` (the natural logarithm, always < 0) because the model only
ever needs ln p0: ln Pi(r) = N_g(r) * <ln p0>. ``xp`` is the array namespace (``numpy`` or
``jax.numpy``) so the same law serves the numpy solvers and the JAX ones.
"""

from __future__ import annotations

import abc
import functools
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

__all__ = ["AbstractP0Law", "ConstantP0", "FreeVolumeP0", "TableP0"]


class AbstractP0Law(abc.ABC):
    """A slip probability law p0(phi) with 0 < p0 < 1 on its domain of packing fractions."""

    name: ClassVar[str]

    @abc.abstractmethod
    def log_p0(self, phi: Any, xp: Any = np) -> Any:
        """ln p0(phi), dimensionless, for packing fractions ``phi`` inside :meth:`domain`."""

    @abc.abstractmethod
    def domain(self) -> tuple[float, float, bool]:
        """``(lo, hi, hi_inclusive)``: the packing fractions the law accepts."""

    def p0(self, phi: Any, xp: Any = np) -> Any:
        """p0(phi) = exp(ln p0(phi))."""
        return xp.exp(self.log_p0(phi, xp))

    @property
    def is_constant(self) -> bool:
        """True when p0 does not depend on phi."""
        return False


@dataclass(frozen=True)
class ConstantP0(AbstractP0Law):
    """p0(phi) = value, the paper's uniform slip probability (0 < value < 1)."""

    value: float
    name: ClassVar[str] = "constant"

    def log_p0(self, phi: Any, xp: Any = np) -> Any:
        # xp.log, not np.log: under jax.jit the value may be a traced argument.
        return xp.zeros_like(phi) + xp.log(self.value)

    def domain(self) -> tuple[float, float, bool]:
        return (-np.inf, np.inf, True)

    @property
    def is_constant(self) -> bool:
        return True


@dataclass(frozen=True)
class FreeVolumeP0(AbstractP0Law):
    """Free-volume law: ln p0(phi) = -b phi / (phi_max - phi).

    b = -ln(p0_ref) (phi_max - phi_ref) / phi_ref, so that p0(phi_ref) = p0_ref. p0 falls to 0 as
    phi -> phi_max (a jammed packing cannot slip) and rises as the packing dilates.
    """

    p0_ref: float
    phi_ref: float
    phi_max: float
    name: ClassVar[str] = "free_volume"

    @functools.cached_property
    def b(self) -> Any:
        """The dimensionless free-volume coefficient b (a number, or an array in a model stack);
        computed once per law (ln p0 is evaluated several times per solve)."""
        return -np.log(self.p0_ref) * (self.phi_max - self.phi_ref) / self.phi_ref

    def log_p0(self, phi: Any, xp: Any = np) -> Any:
        # With another xp, b is recomputed with it so that the parameters may be traced JAX
        # arguments; with numpy it is the same expression, evaluated once (``b``).
        b = self.b if xp is np else -xp.log(self.p0_ref) * (self.phi_max - self.phi_ref) / self.phi_ref
        return -b * phi / (self.phi_max - phi)

    def domain(self) -> tuple[float, float, bool]:
        return (0.0, self.phi_max, False)


@dataclass(frozen=True)
class TableP0(AbstractP0Law):
    """p0(phi) from a table (CSV columns ``phi,p0``), interpolated monotonically by PCHIP.

    PCHIP keeps each interval's values between its end values, so p0 stays in (0, 1). phi outside
    the table is an error, raised when the case is loaded.
    """

    phi: tuple[float, ...]
    values: tuple[float, ...]
    source: str = ""
    name: ClassVar[str] = "table"
    _interp: Any = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        from scipy.interpolate import PchipInterpolator

        object.__setattr__(
            self, "_interp", PchipInterpolator(np.asarray(self.phi), np.asarray(self.values))
        )

    def log_p0(self, phi: Any, xp: Any = np) -> Any:
        if xp is not np:
            raise NotImplementedError("the table p0 law is available on numpy solvers only")
        return np.log(self._interp(phi))

    def domain(self) -> tuple[float, float, bool]:
        return (self.phi[0], self.phi[-1], True)

    @functools.cached_property
    def is_constant(self) -> bool:  # type: ignore[override]
        return len(set(self.values)) == 1
