"""All force statistics of one solved profile at once (what ``shearband forces`` reports)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from .._result import Solution
from ._layers import Layers, check_force_range, compare_sum_integral, layers
from ._pdf import ForcePDF, force_pdf
from ._spectrum import Spectrum, spectrum

__all__ = ["ForceStatistics", "force_statistics"]


@dataclass(frozen=True)
class ForceStatistics:
    """rho(F), Q(w) (the paper's integrals), the grain layers and how far their sums are."""

    solution: Solution
    dimension: float
    pdf: ForcePDF
    spectrum: Spectrum
    layers: Layers
    layer_vs_integral: dict[str, float]

    def summary(self) -> dict[str, Any]:
        sol = self.solution
        return {
            **self.pdf.summary(),
            **self.spectrum.summary(),
            "layers": self.layers.n,
            "layer_F0": self.layers.F0,
            "layer_mean_signal": self.layers.mean_signal,
            "layer_vs_integral": self.layer_vs_integral,
            "method": sol.method,
            "method_reason": sol.method_reason,
            "status": sol.status.name,
            "solver_error_estimate": sol.error_estimate,
            "A": sol.A,
        }


def force_statistics(sol: Solution, dimension: float, omega: Any = None,
                     n_layers: int | None = None) -> ForceStatistics:
    """:func:`force_pdf`, :func:`spectrum`, :func:`layers` and their comparison for ``sol``.

    A ValueError names what makes the statistics undefined (a profile that never decays, forces
    beyond float64: :func:`check_force_range`).
    """
    check_force_range(sol, dimension, n_layers)
    pdf = force_pdf(sol, dimension)
    spec = spectrum(sol, dimension, omega)
    lay = layers(sol, dimension, n_layers)
    return ForceStatistics(solution=sol, dimension=dimension, pdf=pdf, spectrum=spec, layers=lay,
                           layer_vs_integral=compare_sum_integral(lay, pdf, spec))
