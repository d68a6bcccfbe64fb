"""The stability map: where each method is right, says it failed, or is silently wrong.

Cells: p0 (the free-volume law's p0 at the bulk packing phi_inf = phi_ref = 0.60, phi_max =
0.64) x delta_phi (the dilatancy at the wall) x D x kernel, for two density families:

- ``prescribed``: phi(r) = 0.60 - delta_phi exp(-r / 3);
- ``coupled``: phi relaxes to phi_ss(P) with rate_scale and smoothing (further axes).

delta_phi = 0 is the uniform case (closed-form reference). Every registered method that can solve
a cell is run with its default options (rtol = 1e-10, atol = 0). Its class:

- ``correct``: success, and the error against the reference (the larger of |A/A_ref - 1| and
  max |V - V_ref| on 100 points) is at most max(100 x its error estimate, its tolerance); on a
  non-unique cell, the status ``non_unique`` (the expected answer of every method);
- ``reported failure``: a non-success status (or an exception), with the reason; ``non_unique``
  on a cell whose solution is unique is one too;
- ``silently wrong``: success with an error above both bounds, or success on a non-unique
  cell: the case the failure detection must catch;
- ``unchecked``: success, but no independent reference exists for the cell.

A coupled cell is non-unique when the local equation has several roots at the reference's A (or,
without a reference, at the pilot A of :mod:`~shearband.numerics._uniqueness`): flat kernel,
smoothing = 0 only. Each row also says whether the cell is unique and whether any method is
correct on it; the row of ``auto`` is derived from the others: the first method of
:func:`~shearband.solvers.fallback_chain` whose status is not retried (pypde, mapped at its
knob's rtol, is left out: at the default rtol it refuses at once).
"""

from __future__ import annotations

import csv
import dataclasses
import io
import itertools
import math
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from .._result import Solution, Status
from ..model import KERNELS, CoupledDensity, ExponentialDensity, FreeVolumeP0, Model
from ..numerics._radial import TRUNCATION, max_log_p0
from ..numerics._threads import blas_limited
from ..numerics._uniqueness import applies, non_unique_note, pilot_solution
from ..solvers import METHODS, RETRY, OutputGrid, fallback_chain, make_solver
from ._knobs import knob_for
from ._reference import Reference, reference_for
from ._work_precision import csv_cell

__all__ = ["AUTO_ROW", "FULL", "REDUCED", "Cell", "Grid", "cell_models", "classify", "coverage",
           "run_stability"]

PHI_INF, PHI_MAX, LENGTH = 0.60, 0.64, 3.0
#: A success is trusted up to this multiple of its own error estimate.
ESTIMATE_FACTOR = 100.0


#: The pseudo-method of the rows derived from the fallback chain.
AUTO_ROW = "auto"


@dataclass(frozen=True)
class Grid:
    p0: tuple[float, ...]
    delta_phi: tuple[float, ...]
    rate_scale: tuple[float, ...]
    dimension: tuple[float, ...]
    kernel: tuple[str, ...]
    smoothing: tuple[float, ...] = (0.0,)
    """Coupled family only. At D = 1.5 smoothing > 0 is spectral's and picard's Green's-function
    route, checked against ``smoothed_reference``."""
    smoothed_p0: tuple[float, ...] | None = None
    """The p0 values of the smoothed coupled cells (None: all of ``p0``), to keep the budget."""
    smoothed_kernels: tuple[str, ...] | None = None
    """The kernels of the smoothed coupled cells (None: all of ``kernel``), to keep the budget:
    a smoothed nonlocal cell compiles a Newton solver per node count with max(8, n/2) kernel
    nodes (minutes each on a shared machine) and its reference tries three tolerances."""


FULL = Grid(p0=(0.3, 0.7, 0.9, 0.99, 0.999), delta_phi=(0.0, 0.01, 0.05, 0.08),
            rate_scale=(0.001, 0.01, 0.1, 1.0), dimension=(1.5, 2.0, 3.0), kernel=KERNELS,
            smoothing=(0.0, 0.5, 2.0), smoothed_p0=(0.3, 0.99), smoothed_kernels=("flat",))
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
    smoothing: float
    cls: str
    status: str
    error: float
    error_estimate: float
    tolerance: float
    reference: str
    reason: str
    unique: str = "yes"
    """"yes", or "no" (several local roots: non_unique expected from every method)."""
    any_correct: bool = False
    """Whether any method (auto aside) is correct on this cell."""
    seconds: float = math.nan
    """The method's wall time on the cell (s), its own reference excluded; auto's row has the
    sum over the methods its chain ran."""
    cpu_seconds: float = math.nan
    """The same in CPU time of the process (s, every thread): what the run costs on idle cores,
    whatever else shares the machine."""


def cell_models(grid: Grid) -> list[tuple[dict, Model]]:
    """Every cell of ``grid`` as (its coordinates, its model)."""
    out = []
    for D, kernel, p0, dphi in itertools.product(grid.dimension, grid.kernel, grid.p0, grid.delta_phi):
        law = FreeVolumeP0(p0_ref=p0, phi_ref=PHI_INF, phi_max=PHI_MAX)
        coords = dict(dimension=D, kernel=kernel, p0=p0, delta_phi=dphi)
        out.append(({**coords, "family": "prescribed", "rate_scale": math.nan, "smoothing": math.nan},
                    Model(D, kernel, law, ExponentialDensity(PHI_INF, dphi, LENGTH))))
        for rate, smooth in itertools.product(grid.rate_scale, grid.smoothing):
            if smooth > 0.0 and not _smoothed_cell(grid, p0, kernel):
                continue
            out.append(({**coords, "family": "coupled", "rate_scale": rate, "smoothing": smooth},
                        Model(D, kernel, law, CoupledDensity(PHI_INF, dphi, rate, smooth))))
    return out


def _smoothed_cell(grid: Grid, p0: float, kernel: str) -> bool:
    """Whether the grid has smoothed coupled cells at this p0 and kernel."""
    p0_ok = grid.smoothed_p0 is None or p0 in grid.smoothed_p0
    return p0_ok and (grid.smoothed_kernels is None or kernel in grid.smoothed_kernels)


#: Radii r = R u^2 (u uniform, R the root count's truncation bound) on which the map counts
#: local roots, besides the methods' own check radii: 32x denser than theirs, since the map
#: judges the methods' answers. Measured: the window of three roots on D = 2, flat, p0 = 0.7,
#: delta_phi = 0.08, rate_scale = 0.01 is 0.06 grains wide at r = 16.3, between two of the 257
#: check radii (0.33 grains apart there); 8192 radii find it, ~20 ms a cell.
MAP_ROOT_RADII = 8192


def cell_is_unique(model: Model, ref: Reference | None) -> bool:
    """False where the local equation has several roots (see the module docstring), counted
    at the reference's A, or the pilot's, on :data:`MAP_ROOT_RADII` extra radii."""
    if not applies(model):
        return True
    R = (TRUNCATION / -max_log_p0(model)) ** (1.0 / (model.dimension - 1.0))
    dense = R * np.linspace(0.0, 1.0, MAP_ROOT_RADII + 1)[1:] ** 2
    if ref is not None:
        return non_unique_note(model, ref.A, max(ref.tolerance, 1e-15), dense) is None
    pilot = pilot_solution(model)
    return pilot is None or non_unique_note(model, pilot.A, 0.0,
                                            np.concatenate([pilot.r, dense])) is None


def classify(success: bool, error: float, estimate: float, tolerance: float,
             status: str = "", unique: bool = True) -> str:
    """The class of a run that returned (see the module docstring)."""
    if not unique:
        return "correct" if status == "non_unique" else (
            "silently wrong" if success else "reported failure")
    if not success:
        return "reported failure"
    if math.isnan(error):
        return "unchecked"
    bound = max(ESTIMATE_FACTOR * estimate, tolerance) if math.isfinite(estimate) else tolerance
    return "correct" if error <= bound else "silently wrong"


@dataclass(frozen=True)
class Run:
    """One method's default solve of a cell, before it is checked against a reference."""

    method: str
    tolerance: float
    solution: Solution | None
    """None when the solve raised (``error`` says what)."""
    error: str
    seconds: float
    cpu_seconds: float

    @property
    def broke_down(self) -> bool:
        """An exception or a breakdown status (not a lack of resolution or iterations)."""
        return self.solution is None or self.solution.status in BREAKDOWN


#: Statuses after which the method is not tried as a reference on the same cell: its runs at
#: tighter tolerances would break down the same way (:func:`~shearband.bench.method_reference`).
BREAKDOWN = frozenset({Status.nonfinite, Status.diverged, Status.unstable, Status.solver_failed})


def solve_default(method: str, model: Model) -> Run:
    """``method``'s default solve (at its knob's ``stability_rtol`` where one is set), timed."""
    rtol = knob_for(method).stability_rtol
    solver = make_solver(method, None if rtol is None else {"rtol": rtol, "atol": 1e-3 * rtol})
    tol = solver.atol + solver.rtol
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        sol, error = solver.solve(model, OutputGrid(r=(0.0,))), ""
    except Exception as exc:  # a crash is reported (not silent), and named as such
        sol, error = None, f"{type(exc).__name__}: {exc}"
    return Run(method, tol, sol, error, time.perf_counter() - t0, time.process_time() - c0)


def check_run(run: Run, ref: Reference | None,
              unique: bool = True) -> tuple[str, str, float, float, float, str]:
    """(class, status, error, estimate, tolerance, reason) of a run against ``ref`` (its V at
    the reference's points from the solution's dense profile, which is what it returns on an
    output grid)."""
    sol, tol = run.solution, run.tolerance
    if sol is None:
        return "reported failure", "exception", math.nan, math.nan, tol, run.error
    error = max(ref.errors(sol.A, sol.velocity(ref.r))) if ref is not None else math.nan
    cls = classify(sol.success, error, sol.error_estimate, tol, sol.status.name, unique)
    reason = "" if sol.success else sol.message
    if cls == "silently wrong" and not unique:
        reason = "success on a cell whose local equation has several roots"
    elif cls == "silently wrong":
        reason = f"error {error:.2e} > max(100 x estimate {sol.error_estimate:.2e}, tolerance {tol:.0e})"
    return cls, sol.status.name, error, sol.error_estimate, tol, reason


def run_cell(method: str, model: Model, ref: Reference | None,
             unique: bool = True) -> tuple[str, str, float, float, float, str]:
    """(class, status, error, estimate, tolerance, reason) of ``method``'s default solve."""
    return check_run(solve_default(method, model), ref, unique)


def solve_cell(coords: Mapping, model: Model, names: Sequence[str],
               log: Callable[[str], None] = print) -> list[Cell]:
    """The rows of one cell: every method of ``names`` that can solve it, then auto's row (none
    where no method can). ``seconds`` is each method's wall time (its reference excluded).

    The methods run first; a method whose run broke down (:data:`BREAKDOWN`, or an exception)
    is then not tried as the cell's reference, which would repeat the breakdown at three tighter
    tolerances (the diffrax shooting on the smoothed 3-D cells: ~50 s per attempt, ``nonfinite``
    each time). Runs with one BLAS thread, as ``shearband solve`` does (:func:`blas_limited`):
    pypde's dense LU steps were 1.7-5x slower threaded beside another job on 2 cores."""
    return blas_limited(_solve_cell, coords, model, names, log)


def _solve_cell(coords: Mapping, model: Model, names: Sequence[str], log: Callable[[str], None]) -> list[Cell]:
    able = [m for m in names if METHODS[m].unsupported(model) is None]
    if not able:
        return []
    runs = [solve_default(method, model) for method in able]
    broken = [r.method for r in runs if r.broke_down]
    shared = reference_for(model, skip=broken)
    unique = cell_is_unique(model, shared)
    mine = []
    for run in runs:
        ref = shared
        if shared is not None and shared.method == run.method:
            ref = reference_for(model, run.method, skip=broken)
        cls, status, err, est, tol, reason = check_run(run, ref, unique)
        mine.append(Cell(method=run.method, cls=cls, status=status, error=err, error_estimate=est,
                         tolerance=tol, reference=ref.label if ref else "none", reason=reason,
                         unique="yes" if unique else "no", seconds=run.seconds,
                         cpu_seconds=run.cpu_seconds, **coords))
        if cls != "correct":
            log(f"  {run.method:<12} {where(mine[-1])}: {cls}: {status} {reason[:110]}")
    auto = _auto_row(model, mine, names)
    rows = mine + ([auto] if auto is not None else [])
    any_correct = any(c.cls == "correct" for c in mine)
    return [dataclasses.replace(c, any_correct=any_correct) for c in rows]


def run_stability(grid: Grid, methods: Sequence[str] | None = None,
                  log: Callable[[str], None] = print) -> list[Cell]:
    """Every cell of ``grid`` for every method (of ``methods``) that can solve it, and auto, in
    this process (:func:`~shearband.bench._stability_run.run_grid` runs them in parallel)."""
    names = list(METHODS) if methods is None else list(methods)
    return [c for coords, model in cell_models(grid) for c in solve_cell(coords, model, names, log)]


def _auto_row(model: Model, rows: Sequence[Cell], names: Sequence[str]) -> Cell | None:
    """auto's row: the first row of the fallback chain not retried, else its last (see module
    doc). None unless every method of the chain the map runs at the default rtol is in ``names``
    (a partial map cannot say what auto does)."""
    try:
        chain = [name for name, _ in fallback_chain(model) if knob_for(name).stability_rtol is None]
    except ValueError:
        return None
    by_method = {c.method: c for c in rows}
    if not chain or any(m not in names for m in chain):
        return None
    run = [by_method[m] for m in chain]
    retry = {s.name for s in RETRY} | {"exception"}
    pick = next((c for c in run if c.status not in retry), run[-1])
    ran = run[: run.index(pick) + 1]
    tried = ", ".join(c.method for c in ran)
    return dataclasses.replace(pick, method=AUTO_ROW, reason=f"[{tried}] {pick.reason}".rstrip(),
                               seconds=sum(c.seconds for c in ran), cpu_seconds=sum(c.cpu_seconds for c in ran))


def where(c: Cell) -> str:
    """The cell's coordinates, one line."""
    rate = "" if c.family == "prescribed" else f" rate_scale={c.rate_scale:g} smoothing={c.smoothing:g}"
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
    index: Mapping = {(c.family, c.dimension, c.kernel, c.rate_scale, c.smoothing, c.p0, c.delta_phi): c.cls
                      for c in cells}
    keys = dict.fromkeys((c.family, c.dimension, c.kernel, c.rate_scale, c.smoothing) for c in cells)
    for family, D, kernel, rate, smooth in keys:
        title = f"{family}, D={D:g}, {kernel}" + (
            "" if family == "prescribed" else f", rate={rate:g}, smoothing={smooth:g}")
        classes = [[index.get((family, D, kernel, rate, smooth, p0, d), "unchecked") for d in grid.delta_phi]
                   for p0 in grid.p0]
        out[title] = ([f"{p:g}" for p in grid.p0], [f"{d:g}" for d in grid.delta_phi], classes)
    return out


def summary_markdown(cells: Sequence[Cell]) -> str:
    """Counts per method and class with the method's summed wall time, the coverage table, then
    every cell that is not correct, with its reason."""
    methods = list(dict.fromkeys(c.method for c in cells))
    classes = ("correct", "reported failure", "silently wrong", "unchecked")
    lines = ["| method | cells | " + " | ".join(classes) + " | wall (s) | CPU (s) |",
             "|" + " --- |" * (len(classes) + 4)]
    for m in methods:
        mine = [c for c in cells if c.method == m]
        wall = sum(c.seconds for c in mine if math.isfinite(c.seconds))
        cpu = sum(c.cpu_seconds for c in mine if math.isfinite(c.cpu_seconds))
        lines.append(f"| {m} | {len(mine)} | " + " | ".join(str(sum(c.cls == k for c in mine)) for k in classes)
                     + f" | {wall:.0f} | {cpu:.0f} |")
    lines += ["", "Times: the methods' own solves, summed over the cells (references and checks apart); "
              "auto's are those of the methods its chain ran, already counted in their rows.",
              "", coverage_markdown(cells)]
    odd = [c for c in cells if c.cls != "correct"]
    if odd:
        lines += ["", "Cells that are not `correct`:", ""]
        lines += [f"- `{c.method}` {where(c)}: **{c.cls}** ({c.status}) {c.reason}" for c in odd]
    return "\n".join(lines) + "\n"


def cell_id(c: Cell) -> tuple:
    """The coordinates of ``c``'s cell, a dict key (NaN, the prescribed cells' rate_scale and
    smoothing, as None: NaN != NaN)."""
    return (c.family, c.dimension, c.kernel, c.p0, c.delta_phi,
            *(None if math.isnan(v) else v for v in (c.rate_scale, c.smoothing)))


def _cells(cells: Sequence[Cell]) -> dict[tuple, list[Cell]]:
    out: dict[tuple, list[Cell]] = {}
    for c in cells:
        out.setdefault(cell_id(c), []).append(c)
    return out


def coverage(cells: Sequence[Cell], method: str, dimensions: Iterable[float]) -> tuple[int, int]:
    """(correct, total) of ``method`` over the unique coupled cells of the given dimensions
    (cells it cannot run count as not correct)."""
    dims = set(dimensions)
    total = correct = 0
    for key, rows in _cells(cells).items():
        if key[0] != "coupled" or key[1] not in dims or rows[0].unique != "yes":
            continue
        total += 1
        correct += any(c.method == method and c.cls == "correct" for c in rows)
    return correct, total


def coverage_markdown(cells: Sequence[Cell]) -> str:
    """The coverage table: unique coupled cells solved correctly by spectral, by auto, by any
    method, per D family (D in {2, 3} together and apart, D = 1.5); then the non-unique cells
    reported ``non_unique`` by every method that runs them, and the silently wrong rows."""
    groups = (("D in {2, 3}", (2.0, 3.0)), ("D = 2", (2.0,)), ("D = 3", (3.0,)), ("D = 1.5", (1.5,)))
    lines = ["| coupled cells | unique | non-unique | spectral correct | auto correct | any method correct |",
             "| --- | --- | --- | --- | --- | --- |"]
    per_cell = _cells(cells)
    for label, dims in groups:
        keyed = [rows for key, rows in per_cell.items() if key[0] == "coupled" and key[1] in dims]
        unique = [rows for rows in keyed if rows[0].unique == "yes"]
        if not keyed:
            continue
        n = len(unique)

        def pct(k: int, n: int = n) -> str:
            return f"{k}/{n} ({100.0 * k / n:.1f} %)" if n else "-"

        spectral, _ = coverage(cells, "spectral", dims)
        auto, _ = coverage(cells, AUTO_ROW, dims)
        anyone = sum(rows[0].any_correct for rows in unique)
        lines.append(f"| {label} | {n} | {len(keyed) - n} | {pct(spectral)} | {pct(auto)} | {pct(anyone)} |")
    flagged = [rows for rows in per_cell.values() if rows[0].unique == "no"]
    every = sum(all(c.status == "non_unique" for c in rows) for rows in flagged)
    wrong = [c for c in cells if c.cls == "silently wrong"]
    wrong_cells = len({cell_id(c) for c in wrong})
    lines.append("")
    lines.append(f"Non-unique cells reported `non_unique` by every method that runs them: {every}/{len(flagged)}.")
    lines.append(f"Silently wrong: {len(wrong)} rows on {wrong_cells} cells.")
    return "\n".join(lines)
