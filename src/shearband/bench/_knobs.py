"""What to sweep for each registered method: THE one per-method table of the benchmark stage.

Every method in :data:`~shearband.solvers.METHODS` is benchmarked; a method with no entry here
gets :data:`DEFAULT`, a tolerance sweep (rtol from 1e-3 to 1e-13, atol = 1e-3 rtol), which works
for any solver because ``rtol``/``atol`` are fields of the base class. An entry is needed only to

- sweep a resolution option instead (``resolution=...``: the option name and its values, coarse
  to fine, and ``step`` mapping a value to the grid step h used for order fits), or
- declare that the method's numeric ``order`` is that of a tolerance-controlled adaptive
  integrator (``adaptive=True``): its refinement is not a step sequence, so the order test of
  ``tests/bench/test_orders.py`` exempts it.

``bench`` says which of the two the work-precision chart sweeps: ``"tolerance"`` (what a user
normally sets) or ``"resolution"``; ``converge`` and the order tests use the resolution when there
is one.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, Literal

__all__ = ["DEFAULT", "KNOBS", "TOLERANCES", "Knob", "Setting", "knob_for", "numeric_order"]

#: The default tolerance sweep, loosest first (atol = 1e-3 rtol at every point).
TOLERANCES = tuple(10.0**-k for k in range(3, 14))


@dataclass(frozen=True)
class Setting:
    """One point of a sweep: the options passed to the method and its x-value (a tolerance or a
    resolution value), with a short label for tables."""

    options: Mapping[str, Any]
    value: float
    label: str


@dataclass(frozen=True)
class Knob:
    """How one method is refined. See the module docstring."""

    bench: Literal["tolerance", "resolution", "none"] = "tolerance"
    tolerances: tuple[float, ...] = TOLERANCES
    resolution: str | None = None
    tied: tuple[str, ...] = ()
    """Further options set to the same resolution value (e.g. a cap that must equal it)."""
    levels: tuple[int, ...] = ()
    step: Callable[[int], float] | None = None
    fixed: Mapping[str, Any] = field(default_factory=dict)
    """Options held fixed while the resolution is swept (e.g. a tight rtol, so the method does
    not stop early on its own estimate)."""
    adaptive: bool = False
    """True when the declared numeric order is that of an adaptive integrator driven by rtol."""
    stability_rtol: float | None = None
    """The tolerance the stability map runs the method at (None: the method's own default).
    For a low-order method the default 1e-10 is out of reach everywhere, and a map of
    "reported failure" in every cell would say nothing about where it is trustworthy."""

    def tolerance_settings(self, tolerances: tuple[float, ...] | None = None) -> list[Setting]:
        return [Setting({"rtol": t, "atol": 1e-3 * t}, t, f"rtol={t:.0e}")
                for t in (self.tolerances if tolerances is None else tolerances)]

    def resolution_settings(self) -> list[Setting]:
        if self.resolution is None:
            raise ValueError("this method has no resolution option")
        return [Setting({**self.fixed, **dict.fromkeys((self.resolution, *self.tied), n)}, float(n),
                        f"{self.resolution}={n}") for n in self.levels]

    def bench_settings(self) -> list[Setting]:
        """The work-precision sweep."""
        if self.bench == "none":
            return [Setting({}, math.nan, "exact")]
        if self.bench == "resolution":
            return self.resolution_settings()
        return self.tolerance_settings()

    def refinement(self) -> tuple[str, list[Setting]]:
        """What ``converge`` refines: ("resolution", ...) if the method has one, else tolerance."""
        if self.resolution is not None:
            return "resolution", self.resolution_settings()
        return "tolerance", self.tolerance_settings(TOLERANCES[1:])


DEFAULT = Knob()

#: The per-method table. Methods not listed get DEFAULT.
KNOBS: dict[str, Knob] = {
    # Exact to round-off: one point, no refinement.
    "analytic": Knob(bench="none"),
    # Adaptive doubling 33, 65, 129, ... on the user's tolerance; ``nodes`` fixes n = 2^m + 1.
    "quadrature": Knob(
        bench="tolerance",
        tolerances=tuple(10.0**-k for k in range(3, 15)),
        resolution="nodes",
        levels=(9, 17, 33, 65, 129, 257),
        step=lambda n: 1.0 / (n - 1),
        fixed={"rtol": 1e-10},
    ),
    # solve_ivp and diffrax step-size controllers: the order is that of the Runge-Kutta pair, the
    # refinement is the tolerance (no fixed-step option), so there is no step sequence to fit.
    "scipy_ivp": Knob(adaptive=True),
    "diffrax": Knob(adaptive=True),
    # Coupled collocation: adaptive node counts on the tolerance; ``nodes`` fixes n (any n >= 9).
    # Below ~1e-12 the smoothed rows' round-off floor ends in max_refinements (a marker).
    "spectral": Knob(tolerances=tuple(10.0**-k for k in range(4, 14)), resolution="nodes",
                     levels=(17, 25, 33, 49, 65), step=lambda n: 1.0 / (n - 1), fixed={"rtol": 1e-9}),
    "picard": Knob(tolerances=tuple(10.0**-k for k in range(4, 14)), resolution="nodes",
                   levels=(17, 25, 33, 49, 65), step=lambda n: 1.0 / (n - 1), fixed={"rtol": 1e-9}),
    # solve_bvp's mesh is adapted to its tolerance (then halved for the estimate): no fixed mesh.
    "scipy_bvp": Knob(tolerances=tuple(10.0**-k for k in range(4, 11)), adaptive=True),
    # The hand-written solve_bvp baseline (``_baselines``): its tol is a residual tolerance and
    # its mesh adapts to it; below 1e-10 it needs tens of thousands of mesh nodes.
    "solve_bvp_local": Knob(tolerances=tuple(10.0**-k for k in range(4, 12)), adaptive=True),
    # Finite volumes, order 2 in the cell size; each tolerance point may refine up to 2048 cells
    # (a dense Jacobian per step), so the sweep stops at 1e-6.
    "pypde": Knob(tolerances=(1e-3, 1e-4, 1e-5, 1e-6), resolution="cells", tied=("max_cells",),
                  levels=(32, 64, 128, 256), step=lambda n: 1.0 / n, fixed={"rtol": 1e-3},
                  stability_rtol=1e-4),
}


def knob_for(name: str) -> Knob:
    """The sweep description of method ``name`` (DEFAULT when the table has no entry)."""
    return KNOBS.get(name, DEFAULT)


def numeric_order(order: str) -> float | None:
    """The declared order as a number (``"2"``, ``"4.0"``), or None (``"exact"``, ``"spectral"``,
    or a description such as ``"8 (DOP853), 5 (Radau)"``)."""
    try:
        return float(order)
    except (TypeError, ValueError):
        return None
