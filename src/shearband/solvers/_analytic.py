"""The paper's closed form, exact for a uniform p0 in any dimension and with any kernel."""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from .._result import Solution, Stats, Status
from ..model import Model
from ..numerics._output import OutputGrid, finish
from ..numerics._radial import band_too_wide
from ._base import AbstractSolver

__all__ = ["Analytic"]


@dataclass(frozen=True, kw_only=True)
class Analytic(AbstractSolver):
    """Closed-form solution for a uniform p0 (Debregeas & Josserand, eqs. 2-3).

    With p0 the same everywhere every kernel gives Pi(r) = p0^N_g, N_g = r^(D-1), and

        V(r) = p0^(r^(D-1)),   A = -(D-1) ln p0,   P(r) = A r^(D-2) p0^(r^(D-1)),
        r_half = (ln 2 / -ln p0)^(1/(D-1)),   r_1e = (1 / -ln p0)^(1/(D-1)).

    D = 2 is the exponential V = exp(-r/lambda), lambda = -1/ln p0; D = 3 the Gaussian
    V = exp(-r^2 / (2 sigma^2)), sigma^2 = -1/(2 ln p0). Lengths in grain diameters, V in wall
    speeds, P in 1/tau0 per grain diameter. ``rtol``/``atol`` are accepted and unused: the result
    is exact to round-off. As D -> 1 the band widens without bound (V -> p0 for every r > 0);
    a band beyond the float range is refused (``unsupported``, see :func:`band_too_wide`).
    """

    name: ClassVar[str] = "analytic"
    order: ClassVar[str] = "exact"
    dense_linear_algebra: ClassVar[bool] = False  # closed form: no matrices

    @classmethod
    def unsupported(cls, model: Model) -> str | None:
        log_p0 = model.uniform_log_p0
        if log_p0 is None:
            return "p0 varies across the band (no closed form)"
        return band_too_wide(model.dimension, log_p0)

    def solve(self, model: Model, grid: OutputGrid) -> Solution:
        start = time.perf_counter()
        self.check(model)
        log_p0 = model.uniform_log_p0
        assert log_p0 is not None
        dm1 = model.dimension - 1.0
        A = -dm1 * log_p0
        phi_inf = model.density.phi_far

        def velocity(r: np.ndarray) -> np.ndarray:
            with np.errstate(over="ignore"):  # r^(D-1) = inf far out: V = 0
                return np.exp(r**dm1 * log_p0)

        def rate(r: np.ndarray) -> np.ndarray:
            # In logarithms: P(0) is infinite for D < 2, and far out r^(D-2) * 0 is 0, not NaN.
            with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
                exponent = r**dm1 * log_p0
                if dm1 != 1.0:
                    exponent = exponent + (dm1 - 1.0) * np.log(r)
                return A * np.exp(exponent)

        def phi(r: np.ndarray) -> np.ndarray:
            return np.full_like(r, phi_inf)

        def const_log_p0(phi_r: np.ndarray) -> np.ndarray:
            return np.full_like(phi_r, log_p0)

        scale = (-1.0 / log_p0) ** (1.0 / dm1)
        return finish(
            method=self.name,
            grid=grid,
            velocity=velocity,
            rate=rate,
            phi=phi,
            log_p0=const_log_p0,
            A=A,
            r_scale=scale,
            status=Status.success,
            message=Status.success.value,
            error_estimate=0.0,
            stats=Stats(),
            started=start,
            r_half=(np.log(2.0) / -log_p0) ** (1.0 / dm1),
            r_1e=scale,
        )
