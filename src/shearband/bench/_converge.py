"""``shearband converge``: refine one method on one case and judge the sequence.

The method is the one ``solve`` runs (``auto`` resolved as there, a transient scene included).
Its resolution (or, without one, its tolerance) is refined in the steps of its :mod:`._knobs`
entry, continued up to the resolution ``solve`` reaches and one step beyond (:func:`ladder`),
with the case's tolerances and options. Each run is compared with the finest: max |V - V_finest| on 100 points
from the wall to where V_finest = 1e-10, and |A/A_finest - 1|. The local order between
consecutive runs is

- ``log(c_k / c_k+1) / log(h_k / h_k+1)`` for a resolution with an algebraic order (h the step),
- digits gained per added node ``log10(c_k / c_k+1) / (n_k+1 - n_k)`` for a spectral method,
- ``log(c_k / c_k+1) / log(tol_k / tol_k+1)`` for a tolerance (1 when the error tracks rtol),

with c the change against the finest run. The sequence is called not converging when the finest
run fails, a run is not finite, or a change grows (by more than 2x) above the round-off floor.
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from .._case import Case
from .._result import Solution, Status
from ..errors import CaseFileError
from ..numerics._levels import SIZES
from ..numerics._output import band_radius
from ..solvers import AUTO, METHODS, OutputGrid, make_solver, select_method
from ._knobs import Setting, knob_for
from ._work_precision import csv_cell

__all__ = ["ROUNDOFF", "Convergence", "converge", "ladder", "resolve_method", "solve_options"]

#: Changes below this (wall speeds, relative for A) are round-off, not a trend.
ROUNDOFF = 1e-13
N_POINTS = 100


@dataclass(frozen=True)
class Row:
    setting: str
    value: float
    status: str
    A: float
    r_half: float
    change_A: float
    change_V: float
    error_estimate: float
    nodes: int
    evaluations: int
    order: float


@dataclass(frozen=True)
class Convergence:
    method: str
    kind: str
    """``resolution``, ``tolerance`` or ``exact``."""
    rate_name: str
    rows: list[Row]
    converging: bool
    verdict: str

    def table(self) -> str:
        head = (f"{'setting':<14} {'status':<16} {'A':>20} {'r_half':>18} {'dA (rel)':>10} "
                f"{'max dV':>10} {'estimate':>10} {'nodes':>6} {self.rate_name:>10}")
        lines = [head]
        for r in self.rows:
            lines.append(f"{r.setting:<14} {r.status:<16} {r.A:20.15g} {r.r_half:18.13g} "
                         f"{r.change_A:10.2e} {r.change_V:10.2e} {r.error_estimate:10.2e} "
                         f"{r.nodes:6d} {r.order:10.3g}")
        return "\n".join(lines)

    def csv(self) -> str:
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(["setting", "value", "status", "A", "r_half", "change_A", "change_V",
                    "error_estimate", "nodes", "evaluations", self.rate_name.replace(" ", "_")])
        for r in self.rows:
            w.writerow([csv_cell(v) for v in (r.setting, r.value, r.status, r.A, r.r_half, r.change_A,
                                              r.change_V, r.error_estimate, r.nodes, r.evaluations, r.order)])
        return buf.getvalue()


def resolve_method(case: Case, method: str | None) -> str:
    """The method to refine: ``method``, else the case's (``auto`` resolved). Bad names and
    methods that cannot solve the case are :class:`CaseFileError`."""
    name = case.solver.method if method is None else method
    if name == AUTO:
        try:
            name, _ = select_method(case.model, transient=case.transient is not None)
        except ValueError as exc:
            raise CaseFileError(f"{case.source}: method 'auto': {exc}", key="solver.method") from None
    if name not in METHODS:
        raise CaseFileError(f"method {name!r}: expected one of: {', '.join(METHODS)}", key="method")
    why = METHODS[name].unsupported(case.model)
    if why is not None:
        raise CaseFileError(f"{case.source}: method {name!r} cannot solve this case: {why}", key="method")
    return name


def solve_options(case: Case, method: str) -> dict[str, Any]:
    """The options ``solve`` would give ``method`` on ``case``: the case's rtol and atol, and its
    ``[solver] options`` when they are meant for this method."""
    options = {"rtol": case.solver.rtol, "atol": case.solver.atol}
    if case.solver.method == method:
        options.update(case.solver.options)
    return options


def _finer(levels: list[int]) -> int:
    """The next resolution after ``levels``, in the method's own sequence: the adaptive node
    counts (``SIZES``) of the collocation methods, n -> 2n - 1 for 2^m + 1 nodes, else 2n."""
    n = levels[-1]
    if all(v in SIZES for v in levels) and n < SIZES[-1]:
        return next(v for v in SIZES if v > n)
    if all(v > 1 and (v - 1) & (v - 2) == 0 for v in levels):
        return 2 * n - 1
    return 2 * n


def ladder(case: Case, method: str) -> tuple[str, list[Setting]]:
    """What :func:`converge` runs: (kind, settings), over the range of resolutions ``solve`` uses.

    For a resolution, the adaptive solve (the one ``solve`` runs) is done first; the ladder is the
    method's refinement levels, continued in its own sequence up to the resolution that solve
    reached and one step beyond it (within the method's cap, ``max_<resolution>``), every run
    with ``solve``'s tolerances and options (:func:`solve_options`). The finest run is then at
    least as fine as what ``solve`` returns, and the table shows solve's error against it.
    """
    knob = knob_for(method)
    if knob.bench == "none":
        return "exact", knob.bench_settings()
    kind, settings = knob.refinement()
    if kind != "resolution":
        return kind, settings
    options = solve_options(case, method)
    name = knob.resolution
    adaptive = {k: v for k, v in options.items() if k not in (name, *knob.tied)}
    solver = make_solver(method, adaptive)
    cap = int(getattr(solver, f"max_{name}", max(knob.levels)))
    used = solver.solve(case.model, OutputGrid(r=(0.0,))).stats.nodes
    levels = [n for n in knob.levels if n <= cap]
    while levels[-1] <= used and _finer(levels) <= cap:
        levels.append(_finer(levels))
    return kind, [Setting({**adaptive, **dict.fromkeys((name, *knob.tied), n)}, float(n),
                          f"{name}={n}") for n in levels]


def converge(case: Case, method: str) -> tuple[Convergence, list[Solution]]:
    """Run the refinement sequence of ``method`` on ``case`` (see the module docstring)."""
    knob = knob_for(method)
    kind, settings = ladder(case, method)
    sols = []
    for s in settings:
        try:
            sols.append(make_solver(method, dict(s.options)).solve(case.model, OutputGrid(r=(0.0,))))
        except Exception as exc:  # reported as a row, and the verdict says so
            sols.append(exc)
    finest = sols[-1]
    if isinstance(finest, Exception) or not math.isfinite(finest.A):
        rows = [_row(s, sol, None, None, math.nan) for s, sol in zip(settings, sols, strict=True)]
        why = finest if isinstance(finest, Exception) else finest.message
        return Convergence(method, kind, _rate_name(kind, method), rows, False,
                           f"NOT CONVERGING: the finest run ({settings[-1].label}) gave no result: {why}"), sols
    r_end = band_radius(finest.velocity, 1e-10, finest.r_1e if math.isfinite(finest.r_1e) else 1.0)
    r = np.linspace(0.0, r_end if math.isfinite(r_end) else 10.0 * finest.r_1e, N_POINTS)
    V_f = finest.velocity(r)
    changes = []
    for sol in sols:
        if isinstance(sol, Exception) or not math.isfinite(sol.A):
            changes.append((math.nan, math.nan))
            continue
        V = sol.velocity(r)
        dV = float(np.max(np.abs(V - V_f))) if np.all(np.isfinite(V)) else math.nan
        changes.append((abs(sol.A / finest.A - 1.0), dV))
    c = np.array([max(a, v) for a, v in changes])
    orders = _orders(kind, method, knob, settings, c)
    rows = [_row(s, sol, ch, finest, o) for s, sol, ch, o in zip(settings, sols, changes, orders, strict=True)]
    return Convergence(method, kind, _rate_name(kind, method), rows, *_verdict(kind, settings, sols, c)), sols


def _rate_name(kind: str, method: str) -> str:
    if kind == "resolution" and METHODS[method].order == "spectral":
        return "digits/node"
    return "rate" if kind == "tolerance" else "order"


def _orders(kind, method, knob, settings, c) -> list[float]:
    out = [math.nan] * len(settings)
    x = np.array([s.value for s in settings])
    for k in range(len(settings) - 2):
        a, b = c[k], c[k + 1]
        if not (a > ROUNDOFF and b > ROUNDOFF and np.isfinite(a) and np.isfinite(b)):
            continue
        if kind == "resolution" and METHODS[method].order == "spectral":
            out[k] = math.log10(a / b) / (x[k + 1] - x[k])
        elif kind == "resolution":
            step = knob.step or (lambda n: 1.0 / n)
            out[k] = math.log(a / b) / math.log(step(int(x[k])) / step(int(x[k + 1])))
        elif kind == "tolerance":
            out[k] = math.log(a / b) / math.log(x[k] / x[k + 1])
    return out


def _verdict(kind, settings, sols, c) -> tuple[bool, str]:
    if kind == "exact":
        return True, "exact (closed form): nothing to refine"
    bad = [s.label for s, sol in zip(settings, sols, strict=True)
           if isinstance(sol, Exception) or not math.isfinite(sol.A)]
    if bad:
        return False, f"NOT CONVERGING: no finite result at {', '.join(bad)}"
    finest = sols[-1]
    # At a resolution the ladder fixes, max_refinements only says the method's own estimate
    # missed the tolerance there (pypde has none from a single grid): the ladder measures it.
    fixed = kind == "resolution" and finest.status is Status.max_refinements
    if not (finest.success or fixed):
        return False, (f"NOT CONVERGING: the finest run ({settings[-1].label}) ended with "
                       f"{finest.status.name}: {finest.message}")
    cs = c[:-1]
    for k in range(len(cs) - 1):
        if cs[k + 1] > max(2.0 * cs[k], ROUNDOFF):
            return False, (f"NOT CONVERGING: the change against the finest run grows from "
                           f"{cs[k]:.2e} ({settings[k].label}) to {cs[k + 1]:.2e} ({settings[k + 1].label})")
    if len(cs) >= 2 and cs[0] > ROUNDOFF and cs[-1] >= cs[0]:
        return False, f"NOT CONVERGING: the change against the finest run does not decrease ({cs[0]:.2e} throughout)"
    last = cs[-1] if len(cs) else 0.0
    own = (f"the finest reports an error estimate of {finest.error_estimate:.2e}"
           if math.isfinite(finest.error_estimate) else "the finest has no estimate of its own")
    return True, (f"converging: the second-finest run ({settings[-2].label}) differs from the finest "
                  f"by {last:.2e}; {own}")


def _row(setting, sol, change, finest, order) -> Row:
    if isinstance(sol, Exception):
        return Row(setting.label, setting.value, f"exception: {type(sol).__name__}", math.nan, math.nan,
                   math.nan, math.nan, math.nan, 0, 0, order)
    dA, dV = change if change is not None else (math.nan, math.nan)
    return Row(setting.label, setting.value, sol.status.name, sol.A, sol.r_half, dA, dV,
               sol.error_estimate, sol.stats.nodes, sol.stats.evaluations, order)
