"""The stability map: where each method is right, says it failed, or is silently wrong.

Cells: p0 (the free-volume law's p0 at the bulk packing phi_inf = phi_ref = 0.60, phi_max =
0.64) x delta_phi (the dilatancy at the wall) x D x kernel, for two density families:

- ``prescribed``: phi(r) = 0.60 - delta_phi exp(-r / 3);
- ``coupled``: phi = phi_ss(P) with rate_scale (a further axis) and no smoothing.

delta_phi = 0 is the uniform case (closed-form reference). Every registered method that can solve
a cell is run with its default options (rtol = 1e-10, atol = 0). Its class:

- ``correct``: success, and the error against the reference (the larger of |A/A_ref - 1| and
  max |V - V_ref| on 100 points) is at most max(100 x its error estimate, its tolerance);
- ``reported failure``: a non-success status (or an exception), with the reason;
- ``silently wrong``: success with an error above both bounds: the case the failure detection
  must catch;
- ``unchecked``: success, but no independent reference exists for the cell.
"""

from __future__ import annotations

import csv
import io
import itertools
import math
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass

from ..model import KERNELS, CoupledDensity, ExponentialDensity, FreeVolumeP0, Model
from ..solvers import METHODS, OutputGrid, make_solver
from ._knobs import knob_for
from ._reference import Reference, reference_for
from ._work_precision import csv_cell

__all__ = ["FULL", "REDUCED", "Cell", "Grid", "cell_models", "classify", "run_stability"]

PHI_INF, PHI_MAX, LENGTH = 0.60, 0.64, 3.0
#: A success is trusted up to this multiple of its own error estimate.
ESTIMATE_FACTOR = 100.0


@dataclass(frozen=True)
class Grid:
    p0: tuple[float, ...]
    delta_phi: tuple[float, ...]
    rate_scale: tuple[float, ...]
    dimension: tuple[float, ...]
    kernel: tuple[str, ...]


FULL = Grid(p0=(0.3, 0.7, 0.9, 0.99, 0.999), delta_phi=(0.0, 0.01, 0.05),
            rate_scale=(0.01, 0.1, 1.0), dimension=(1.5, 2.0, 3.0), kernel=KERNELS)
REDUCED = Grid(p0=(0.3, 0.99), delta_phi=(0.0, 0.05), rate_scale=(0.1,), dimension=(1.5, 3.0),
               kernel=("flat", "hemisphere"))


@dataclass(frozen=True)
class Cell:
    family: str
    method: str
    dimension: float
    kernel: str
    p0: float
    delta_phi: float
    rate_scale: float
    cls: str
    status: str
    error: float
    error_estimate: float
    tolerance: float
    reference: str
    reason: str


def cell_models(grid: Grid) -> list[tuple[dict, Model]]:
    """Every cell of ``grid`` as (its coordinates, its model)."""
    out = []
    for D, kernel, p0, dphi in itertools.product(grid.dimension, grid.kernel, grid.p0, grid.delta_phi):
        law = FreeVolumeP0(p0_ref=p0, phi_ref=PHI_INF, phi_max=PHI_MAX)
        coords = dict(dimension=D, kernel=kernel, p0=p0, delta_phi=dphi)
        out.append(({**coords, "family": "prescribed", "rate_scale": math.nan},
                    Model(D, kernel, law, ExponentialDensity(PHI_INF, dphi, LENGTH))))
        for rate in grid.rate_scale:
            out.append(({**coords, "family": "coupled", "rate_scale": rate},
                        Model(D, kernel, law, CoupledDensity(PHI_INF, dphi, rate, 0.0))))
    return out


def classify(success: bool, error: float, estimate: float, tolerance: float) -> str:
    """The class of a run that returned (see the module docstring)."""
    if not success:
        return "reported failure"
    if math.isnan(error):
        return "unchecked"
    bound = max(ESTIMATE_FACTOR * estimate, tolerance) if math.isfinite(estimate) else tolerance
    return "correct" if error <= bound else "silently wrong"


def run_cell(method: str, model: Model, ref: Reference | None) -> tuple[str, str, float, float, float, str]:
    """(class, status, error, estimate, tolerance, reason) of ``method``'s default solve (at its
    knob's ``stability_rtol`` where one is set)."""
    rtol = knob_for(method).stability_rtol
    solver = make_solver(method, None if rtol is None else {"rtol": rtol, "atol": 1e-3 * rtol})
    tol = solver.atol + solver.rtol
    grid = OutputGrid(r=tuple(ref.r) if ref is not None else (0.0,))
    try:
        sol = solver.solve(model, grid)
    except Exception as exc:  # a crash is reported (not silent), and named as such
        return "reported failure", "exception", math.nan, math.nan, tol, f"{type(exc).__name__}: {exc}"
    error = max(ref.errors(sol.A, sol.V)) if ref is not None else math.nan
    cls = classify(sol.success, error, sol.error_estimate, tol)
    reason = "" if sol.success else sol.message
    if cls == "silently wrong":
        reason = f"error {error:.2e} > max(100 x estimate {sol.error_estimate:.2e}, tolerance {tol:.0e})"
    return cls, sol.status.name, error, sol.error_estimate, tol, reason


def run_stability(grid: Grid, methods: Sequence[str] | None = None,
                  log: Callable[[str], None] = print) -> list[Cell]:
    """Every cell of ``grid`` for every method (of ``methods``) that can solve it."""
    names = list(METHODS) if methods is None else list(methods)
    cells = []
    for coords, model in cell_models(grid):
        able = [m for m in names if METHODS[m].unsupported(model) is None]
        if not able:
            continue
        shared = reference_for(model)
        for method in able:
            ref = shared if shared is None or shared.method != method else reference_for(model, method)
            cls, status, err, est, tol, reason = run_cell(method, model, ref)
            cells.append(Cell(method=method, cls=cls, status=status, error=err, error_estimate=est,
                              tolerance=tol, reference=ref.label if ref else "none", reason=reason, **coords))
            if cls != "correct":
                log(f"  {method:<12} {_where(cells[-1])}: {cls}: {status} {reason[:110]}")
    return cells


def _where(c: Cell) -> str:
    rate = "" if c.family == "prescribed" else f" rate_scale={c.rate_scale:g}"
    return f"{c.family} D={c.dimension:g} {c.kernel} p0={c.p0:g} delta_phi={c.delta_phi:g}{rate}"


def cells_csv(cells: Iterable[Cell]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    names = list(Cell.__dataclass_fields__)
    w.writerow(["class" if n == "cls" else n for n in names])
    for c in cells:
        w.writerow([csv_cell(getattr(c, n)) for n in names])
    return buf.getvalue()


def panels(cells: Sequence[Cell], grid: Grid) -> dict[str, tuple[list[str], list[str], list[list[str]]]]:
    """The chart panels of one method: per family, D, kernel (and rate_scale), p0 x delta_phi."""
    out: dict[str, tuple[list[str], list[str], list[list[str]]]] = {}
    index: Mapping = {(c.family, c.dimension, c.kernel, c.rate_scale, c.p0, c.delta_phi): c.cls for c in cells}
    keys = dict.fromkeys((c.family, c.dimension, c.kernel, c.rate_scale) for c in cells)
    for family, D, kernel, rate in keys:
        title = f"{family}, D={D:g}, {kernel}" + ("" if family == "prescribed" else f", rate={rate:g}")
        classes = [[index.get((family, D, kernel, rate, p0, d), "unchecked") for d in grid.delta_phi]
                   for p0 in grid.p0]
        out[title] = ([f"{p:g}" for p in grid.p0], [f"{d:g}" for d in grid.delta_phi], classes)
    return out


def summary_markdown(cells: Sequence[Cell]) -> str:
    """Counts per method and class, then every cell that is not correct, with its reason."""
    methods = list(dict.fromkeys(c.method for c in cells))
    classes = ("correct", "reported failure", "silently wrong", "unchecked")
    lines = ["| method | cells | " + " | ".join(classes) + " |", "|" + " --- |" * (len(classes) + 2)]
    for m in methods:
        mine = [c for c in cells if c.method == m]
        lines.append(f"| {m} | {len(mine)} | " + " | ".join(str(sum(c.cls == k for c in mine)) for k in classes) + " |")
    odd = [c for c in cells if c.cls != "correct"]
    if odd:
        lines += ["", "Cells that are not `correct`:", ""]
        lines += [f"- `{c.method}` {_where(c)}: **{c.cls}** ({c.status}) {c.reason}" for c in odd]
    return "\n".join(lines) + "\n"
