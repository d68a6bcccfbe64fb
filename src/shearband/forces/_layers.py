"""The discrete-layer version of the force statistics: what a finite pile of grains produces.

The paper integrates over the distance r; a real pile (and :mod:`shearband.forces._simulate`) has
grain layers. Layer i is the slab i <= r < i + 1 (width one grain diameter); it is represented by
its midpoint r_i = i + 1/2, so that the sum over layers is the midpoint rule of the paper's
integral with step one grain (error O(h^2) for a smooth integrand, and no layer sits at r = 0,
where F = 0 in D > 1 and P may be singular for D < 2). Layer i has the height F_i = r_i^(D-1) and
the off-rate P_i = P(r_i) (mean off time tau'_i = 1/P_i); its pulses start at the renewal rate

    nu_i = 1 / (tau0 + tau'_i) = P_i / (1 + P_i)     (tau0 = 1),

because a layer cannot fail again while it is slipping. Hence, for the layered pile,

- peak heights: Prob(F = F_i) = nu_i / sum_j nu_j (the discrete rho(F)),
- the mean signal: <F(t)> = sum_i F_i nu_i (= sum_i F_i tau0 / (tau0 + tau'_i)),
- the spectrum: Q_sum(w) = sum_i Q_{r_i}(w), with Q_r of either pulse shape.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from .._result import Solution
from ._pdf import ForcePDF, force_radius
from ._spectrum import LAYER_SPECTRA, Spectrum

__all__ = ["LAYER_TAIL", "MAX_FORCE", "Layers", "check_force_range", "compare_sum_integral", "layers"]

#: Layers are kept while the fractures beyond them carry more than this probability (V(r_N) <=).
LAYER_TAIL = 1e-12
#: The largest wall force F = r^(D-1) (one-grain forces) the statistics accept: the spectrum sums
#: F^2 P, which overflows float64 beyond F ~ 1e154.
MAX_FORCE = 1e150


@dataclass(frozen=True)
class Layers:
    """Grain layers r_i = i + 1/2 (grain diameters) with heights F_i and off-rates P_i (1/tau0)."""

    r: np.ndarray
    F: np.ndarray
    P: np.ndarray

    @property
    def n(self) -> int:
        return int(self.r.size)

    @property
    def nu(self) -> np.ndarray:
        """Pulse rate of each layer, P_i / (1 + P_i) (per tau0)."""
        return self.P / (1.0 + self.P)

    @property
    def pmf(self) -> np.ndarray:
        """Probability that a peak comes from layer i (height F_i)."""
        return self.nu / self.nu.sum()

    @property
    def mean_signal(self) -> float:
        """sum_i F_i tau0 / (tau0 + tau'_i), the time-averaged force (one-grain forces)."""
        return float(np.sum(self.F * self.nu))

    @property
    def F0(self) -> float:
        """The mean peak height sum_i F_i pmf_i."""
        return float(np.sum(self.F * self.pmf))

    def spectrum(self, omega: Any, pulses: str = "exponential") -> np.ndarray:
        """Q_sum(w) = sum_i Q_{r_i}(w), paper normalisation; ``pulses``: 'exponential'/'fixed'."""
        omega = np.asarray(omega, dtype=float)
        flat = omega.ravel()
        out = np.empty_like(flat)
        # Blocks of frequencies keep the (frequency x layer) table near 32 MB however many
        # layers a wide band needs.
        step = max(1, (1 << 22) // self.n)
        for i in range(0, flat.size, step):
            block = flat[i:i + step, None]
            out[i:i + step] = LAYER_SPECTRA[pulses](block, self.F, self.P).sum(axis=-1)
        return out.reshape(omega.shape)

    def limits(self) -> tuple[float, float, float]:
        """(Q0, c_inf, variance) of the telegraph sum, as in :func:`spectrum_limits`."""
        F2P = self.F**2 * self.P
        g = 1.0 + self.P
        return (float(np.sum(F2P / g**3) / np.pi), float(np.sum(F2P / g) / np.pi),
                float(np.sum(F2P / g**2)))


def check_force_range(sol: Solution, dimension: float, n: int | None = None) -> None:
    """ValueError (naming the dimension) when the largest layer force r^(D-1) exceeds MAX_FORCE.

    A very large D makes the band a step at r = 1 (r_half -> 1): the layers beyond it carry
    forces r^(D-1) that no float64 holds (D = 1e6: F ~ 10^176091 at r = 1.5).
    """
    if n is None:
        n = int(np.ceil(force_radius(sol, LAYER_TAIL)))
    r_last = max(n, 1) - 0.5
    log10_F = (dimension - 1.0) * np.log10(r_last) if r_last > 1.0 else 0.0
    if not log10_F <= np.log10(MAX_FORCE):
        raise ValueError(
            f"model.dimension = {dimension:g}: the force of the outermost grain layer, "
            f"F = r^(D-1) at r = {r_last:g}, is 10^{log10_F:.6g}, beyond the {MAX_FORCE:g} "
            f"float64 can hold in F^2: expected D <= {1.0 + np.log10(MAX_FORCE) / np.log10(r_last):.4g} "
            "for this band")


def layers(sol: Solution, dimension: float, n: int | None = None) -> Layers:
    """The layers r_i = i + 1/2, i < n, of ``sol``; by default n = ceil(r) where V(r) = 1e-12."""
    if n is None:
        n = int(np.ceil(force_radius(sol, LAYER_TAIL)))
    if n < 1:
        raise ValueError(f"layers: n = {n}: expected at least one layer")
    check_force_range(sol, dimension, n)
    r = np.arange(n) + 0.5
    P = np.asarray(sol.rate(r), dtype=float)
    return Layers(r=r, F=r ** (dimension - 1.0), P=P)


def compare_sum_integral(lay: Layers, pdf: ForcePDF, spec: Spectrum) -> dict[str, float]:
    """How far the layer sum is from the paper's integral (relative differences, sum/integral - 1).

    ``Q0``, ``c_inf``, ``variance``: the spectrum's limits; ``Q_max``: max over the frequency grid
    of |Q_sum/Q - 1|; ``F0``: the mean peak height; ``rate``: sum_i P_i - 1 (Integral P dr = 1);
    ``pulse_rate``: sum_i nu_i, the peaks per tau0 the layered pile produces.
    """
    Q0, c, var = lay.limits()
    Q_sum = lay.spectrum(spec.omega)
    return {
        "layers": lay.n,
        "Q0": Q0 / spec.Q0 - 1.0,
        "c_inf": c / spec.c_inf - 1.0,
        "variance": var / spec.variance - 1.0,
        "Q_max": float(np.max(np.abs(Q_sum / spec.Q - 1.0))),
        "F0": lay.F0 / pdf.F0 - 1.0,
        "rate": float(lay.P.sum() - 1.0),
        "pulse_rate": float(lay.nu.sum()),
    }
