"""Packing-fraction profiles phi(r): prescribed (uniform, exponential, gaussian, table) or set by
the flow itself (coupled). r is the distance from the moving wall in grain diameters.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass, field
from typing import Any, ClassVar

import numpy as np

__all__ = [
    "AbstractDensity",
    "CoupledDensity",
    "ExponentialDensity",
    "GaussianDensity",
    "TableDensity",
    "UniformDensity",
]


class AbstractDensity(abc.ABC):
    """A density model. ``prescribed`` ones define phi(r); the coupled one defines phi_ss(P)."""

    name: ClassVar[str]
    prescribed: ClassVar[bool] = True

    @abc.abstractmethod
    def phi_range(self) -> tuple[float, float]:
        """The smallest and largest packing fraction the model can take anywhere."""

    @property
    @abc.abstractmethod
    def phi_far(self) -> float:
        """phi far from the wall (r -> infinity)."""

    @property
    def is_uniform(self) -> bool:
        """True when phi is the same everywhere."""
        lo, hi = self.phi_range()
        return lo == hi

    def phi(self, r: Any, xp: Any = np) -> Any:
        """phi(r), dimensionless; ``r`` in grain diameters."""
        raise TypeError(f"the {self.name!r} density has no prescribed profile phi(r)")

    def feature_radii(self) -> np.ndarray:
        """Radii (grain diameters) where phi(r) changes, shape (B or 1, m): where a solver checks
        that its nodes resolve the profile. Parameters may be (B, 1, 1) arrays (a model stack).
        """
        return np.zeros((1, 0))


@dataclass(frozen=True)
class UniformDensity(AbstractDensity):
    """phi(r) = phi_inf."""

    phi_inf: float
    name: ClassVar[str] = "uniform"

    def phi(self, r: Any, xp: Any = np) -> Any:
        return xp.zeros_like(r) + self.phi_inf

    def phi_range(self) -> tuple[float, float]:
        return (self.phi_inf, self.phi_inf)

    @property
    def is_uniform(self) -> bool:
        return True

    @property
    def phi_far(self) -> float:
        return self.phi_inf


#: Feature radii of the exponential and Gaussian profiles, in units of their length (built
#: once: a solver asks for them on every solve).
_EXPONENTIAL_FEATURES = np.array([0.25, 0.5, 1.0, 2.0, 4.0, 8.0])
_EXPONENTIAL_FEATURES.setflags(write=False)
_GAUSSIAN_FEATURES = np.array([0.5, 1.0, 1.5, 2.0, 3.0, 4.0])
_GAUSSIAN_FEATURES.setflags(write=False)


@dataclass(frozen=True)
class ExponentialDensity(AbstractDensity):
    """phi(r) = phi_inf - delta_phi exp(-r / length); length in grain diameters."""

    phi_inf: float
    delta_phi: float
    length: float
    name: ClassVar[str] = "exponential"

    def phi(self, r: Any, xp: Any = np) -> Any:
        return self.phi_inf - self.delta_phi * xp.exp(-r / self.length)

    def feature_radii(self) -> np.ndarray:
        return np.asarray(self.length).reshape(-1, 1) * _EXPONENTIAL_FEATURES

    def phi_range(self) -> tuple[float, float]:
        ends = (self.phi_inf, self.phi_inf - self.delta_phi)
        return (min(ends), max(ends))

    @property
    def phi_far(self) -> float:
        return self.phi_inf


@dataclass(frozen=True)
class GaussianDensity(AbstractDensity):
    """phi(r) = phi_inf - delta_phi exp(-r^2 / (2 length^2)); length in grain diameters."""

    phi_inf: float
    delta_phi: float
    length: float
    name: ClassVar[str] = "gaussian"

    def phi(self, r: Any, xp: Any = np) -> Any:
        return self.phi_inf - self.delta_phi * xp.exp(-(r**2) / (2.0 * self.length**2))

    def feature_radii(self) -> np.ndarray:
        return np.asarray(self.length).reshape(-1, 1) * _GAUSSIAN_FEATURES

    def phi_range(self) -> tuple[float, float]:
        ends = (self.phi_inf, self.phi_inf - self.delta_phi)
        return (min(ends), max(ends))

    @property
    def phi_far(self) -> float:
        return self.phi_inf


@dataclass(frozen=True)
class TableDensity(AbstractDensity):
    """phi(r) from a table (CSV columns ``r,phi``, r from 0 upward), PCHIP-interpolated.

    Beyond the last row phi keeps the last value.
    """

    r: tuple[float, ...]
    values: tuple[float, ...]
    source: str = ""
    name: ClassVar[str] = "table"
    _interp: Any = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        from scipy.interpolate import PchipInterpolator

        object.__setattr__(
            self, "_interp", PchipInterpolator(np.asarray(self.r), np.asarray(self.values))
        )

    def phi(self, r: Any, xp: Any = np) -> Any:
        if xp is not np:
            raise NotImplementedError("the table density is available on numpy solvers only")
        r = np.asarray(r, dtype=float)
        return np.where(r < self.r[-1], self._interp(np.minimum(r, self.r[-1])), self.values[-1])

    def phi_range(self) -> tuple[float, float]:
        return (min(self.values), max(self.values))

    def feature_radii(self) -> np.ndarray:
        r = np.asarray(self.r)
        return (0.5 * (r[1:] + r[:-1]))[None, :]  # between the knots, where PCHIP bends

    @property
    def phi_far(self) -> float:
        return self.values[-1]


@dataclass(frozen=True)
class CoupledDensity(AbstractDensity):
    """Dilatancy set by the flow: phi relaxes to phi_ss(gamma_dot), gamma_dot = P(r).

        phi_ss(g) = phi_inf - delta_phi * g / (g + rate_scale)
        smoothing^2 phi''(r) = phi(r) - phi_ss(P(r)),  phi'(0) = 0,  phi(inf) = phi_inf

    With smoothing = 0, phi = phi_ss(P) pointwise. rate_scale is in units of 1/tau0, smoothing in
    grain diameters.
    """

    phi_inf: float
    delta_phi: float
    rate_scale: float
    smoothing: float = 0.0
    name: ClassVar[str] = "coupled"
    prescribed: ClassVar[bool] = False

    def phi_ss(self, rate: Any, xp: Any = np) -> Any:
        """phi_ss(gamma_dot) = phi_inf - delta_phi gamma_dot / (gamma_dot + rate_scale)."""
        return self.phi_inf - self.delta_phi * rate / (rate + self.rate_scale)

    def phi_range(self) -> tuple[float, float]:
        ends = (self.phi_inf, self.phi_inf - self.delta_phi)
        return (min(ends), max(ends))

    @property
    def phi_far(self) -> float:
        return self.phi_inf
