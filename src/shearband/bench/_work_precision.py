"""Work-precision runs: every method that can solve a scene, swept, timed and measured.

For each scene and each registered method (and outside baseline, :mod:`._baselines`) with
``unsupported(model) is None`` the sweep of
:mod:`._knobs` is run; each point records the two errors against the scene's reference
(:mod:`._reference`), the warm time (:mod:`._timing`), the one-off compile time and the
machine-independent cost (``stats.evaluations``, ``stats.nodes``). A run that raises or ends
with a non-success status is kept as a failed point.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import math
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass

import numpy as np

from .._case import Case
from ..solvers import METHODS, OutputGrid, make_solver
from ._baselines import BASELINES
from ._knobs import knob_for
from ._reference import Reference, reference_for
from ._timing import time_call

__all__ = ["THRESHOLDS", "Point", "pareto", "points_csv", "run_scene", "summary_markdown"]

#: The accuracies of the summary table.
THRESHOLDS = (1e-6, 1e-10, 1e-13)
#: The outside baseline every summary cell quotes a ratio against, when it ran (scipy's solve_bvp).
BASELINE = "scipy_bvp"
#: A method's sweep on one scene stops (remaining points recorded as skipped) past this time.
METHOD_BUDGET_S = 90.0


@dataclass(frozen=True)
class Point:
    """One run of one method at one setting on one scene."""

    scene: str
    method: str
    sweep: str
    setting: str
    value: float
    status: str
    success: bool
    error_A: float
    error_V: float
    error_estimate: float
    time_s: float
    first_s: float
    compile_s: float
    repeats: int
    evaluations: int
    nodes: int
    iterations: int
    reference: str
    message: str
    on_front: bool = False

    @property
    def error(self) -> float:
        """The larger of the two error metrics."""
        return max(self.error_A, self.error_V)

    @property
    def ran(self) -> bool:
        return self.status != "skipped"


_PRIMED: set[str] = set()


def solver_class(method: str):
    """The class of a registered method or of an outside baseline (:data:`BASELINES`)."""
    return METHODS[method] if method in METHODS else BASELINES[method]


def _make(method: str, options):
    return make_solver(method, options) if method in METHODS else BASELINES[method](**options)


def prime(method: str) -> None:
    """One untimed loose solve of ``method`` on a scene no benchmark uses (D = 2.5, uniform
    kernel), so that the first timed call does not pay the process's one-off imports; a JIT
    method keyed on D and the kernel still compiles (and is measured) on each real scene."""
    from ..model import CoupledDensity, ExponentialDensity, FreeVolumeP0, Model

    if method in _PRIMED:
        return
    _PRIMED.add(method)
    law = FreeVolumeP0(p0_ref=0.9, phi_ref=0.6, phi_max=0.64)
    for density in (ExponentialDensity(0.6, 0.01, 2.0), CoupledDensity(0.6, 0.01, 0.1, 0.0)):
        model = Model(2.5, "uniform", law, density)
        if solver_class(method).unsupported(model) is None:
            try:
                _make(method, {"rtol": 1e-3, "atol": 1e-6}).solve(model, OutputGrid(r=(0.0, 1.0)))
            except Exception:  # priming is best effort; the timed runs record real failures
                pass


def _run_point(scene: str, method: str, sweep: str, setting, case: Case, ref: Reference) -> Point:
    grid = OutputGrid(r=tuple(ref.r))
    common = dict(scene=scene, method=method, sweep=sweep, setting=setting.label,
                  value=setting.value, reference=ref.label)
    started = time.perf_counter()
    try:
        solver = _make(method, dict(setting.options))
        sol, timing = time_call(lambda: solver.solve(case.model, grid))
    except Exception as exc:  # a crash is a failed point on the chart, not an abort
        elapsed = time.perf_counter() - started
        return Point(**common, status="exception", success=False, error_A=math.nan,
                     error_V=math.nan, error_estimate=math.nan, time_s=elapsed, first_s=elapsed,
                     compile_s=0.0, repeats=0, evaluations=0, nodes=0, iterations=0,
                     message=f"{type(exc).__name__}: {exc}")
    err_A, err_V = ref.errors(sol.A, sol.V)
    return Point(**common, status=sol.status.name, success=sol.success, error_A=err_A,
                 error_V=err_V, error_estimate=sol.error_estimate, time_s=timing.best,
                 first_s=timing.first, compile_s=timing.compile, repeats=timing.repeats,
                 evaluations=sol.stats.evaluations, nodes=sol.stats.nodes,
                 iterations=sol.stats.iterations, message="" if sol.success else sol.message)


def run_scene(scene: str, case: Case, methods: Iterable[str] | None = None,
              log: Callable[[str], None] = print, budget_s: float = METHOD_BUDGET_S) -> list[Point]:
    """All sweep points of every method (of ``methods``, default all registered methods and
    baselines) that solves ``case``.

    A method's sweep runs loosest/coarsest first; once it has spent ``budget_s`` seconds the
    remaining (tighter) points are recorded as skipped.
    """
    names = [*METHODS, *BASELINES] if methods is None else list(methods)
    shared: Reference | None = None
    points: list[Point] = []
    for method in names:
        why = solver_class(method).unsupported(case.model)
        if why is not None:
            log(f"  {method}: skipped ({why})")
            continue
        # A method is never measured against itself.
        if shared is None or shared.method == method:
            ref = reference_for(case.model, method)
            if ref is None:
                log(f"  {method}: no independent reference for this scene; not measured")
                continue
            if ref.method != method and (shared is None or ref.method is None):
                shared = ref
        else:
            ref = shared
        prime(method)
        knob = knob_for(method)
        settings = knob.bench_settings()
        sweep = "exact" if knob.bench == "none" else knob.bench
        spent = 0.0
        for setting in settings:
            if spent > budget_s:
                points.append(_skipped(scene, method, sweep, setting, ref, spent, budget_s))
                continue
            t0 = time.perf_counter()
            p = _run_point(scene, method, sweep, setting, case, ref)
            spent += time.perf_counter() - t0
            points.append(p)
            log(f"  {method:<12} {p.setting:<14} {p.status:<16} err_A {p.error_A:9.2e}  "
                f"err_V {p.error_V:9.2e}  {p.time_s * 1e3:10.3f} ms  (compile {p.compile_s * 1e3:.3g} ms)")
    return pareto(points)


def _skipped(scene, method, sweep, setting, ref, spent, budget_s) -> Point:
    return Point(scene=scene, method=method, sweep=sweep, setting=setting.label,
                 value=setting.value, status="skipped", success=False, error_A=math.nan,
                 error_V=math.nan, error_estimate=math.nan, time_s=math.nan, first_s=math.nan,
                 compile_s=math.nan, repeats=0, evaluations=0, nodes=0, iterations=0,
                 reference=ref.label,
                 message=f"not run: the method's sweep passed its {budget_s:.0f} s budget ({spent:.0f} s)")


def pareto(points: list[Point]) -> list[Point]:
    """Mark the successful points no other successful point beats in both error and time."""
    ok = [p for p in points if p.success]
    out = []
    for p in points:
        front = p.success and not any(
            (q.error <= p.error and q.time_s < p.time_s) or (q.error < p.error and q.time_s <= p.time_s)
            for q in ok)
        out.append(dataclasses.replace(p, on_front=front))
    return out


FIELDS = [f.name for f in dataclasses.fields(Point)]


def points_csv(points: list[Point]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow([*FIELDS[:8], "error", *FIELDS[8:]])
    for p in points:
        row = dataclasses.astuple(p)
        w.writerow([csv_cell(v) for v in (*row[:8], p.error, *row[8:])])
    return buf.getvalue()


def csv_cell(v) -> str:
    """A CSV cell: floats (numpy ones too) round-trip exactly, NaN and infinities spelled out."""
    if isinstance(v, float | np.floating):
        v = float(v)
        return repr(v) if math.isfinite(v) else str(v)
    return str(v)


def fastest(points: list[Point], threshold: float) -> list[Point]:
    """The fastest successful point with error <= threshold, then the fastest of every other
    method that reaches it, fastest first."""
    ok = sorted((p for p in points if p.success and p.error <= threshold), key=lambda p: p.time_s)
    return list({p.method: p for p in reversed(ok)}.values())[::-1]


def _ms(t: float) -> str:
    return f"{t * 1e3:.3g} ms" if t >= 1e-3 else f"{t * 1e6:.3g} us"


def summary_markdown(by_scene: dict[str, list[Point]], notes: dict[str, str]) -> str:
    """The summary table: per scene, the fastest method to reach each threshold (and the ratio
    to the fastest other method), plus the methods that never reach the Pareto front."""
    head = "| scene | " + " | ".join(f"error <= {t:.0e}" for t in THRESHOLDS) + " | not on the Pareto front |"
    lines = [head, "|" + " --- |" * (len(THRESHOLDS) + 2)]
    for scene, points in by_scene.items():
        if scene in notes:
            lines.append(f"| {scene} | " + " | ".join("skipped" for _ in THRESHOLDS) + f" | {notes[scene]} |")
            continue
        cells = []
        for t in THRESHOLDS:
            ranked = fastest(points, t)
            if not ranked:
                cells.append("none reached")
                continue
            best = ranked[0]
            text = f"{best.method} {_ms(best.time_s)} ({best.setting})"
            # The ratio to the runner-up, and to the baseline method when it is not the runner-up.
            for other in [p for i, p in enumerate(ranked[1:]) if i == 0 or p.method == BASELINE]:
                text += f"; {other.time_s / best.time_s:.3g}x faster than {other.method}"
            cells.append(text)
        ran = sorted({p.method for p in points if p.ran})
        off = [m for m in ran if not any(p.on_front for p in points if p.method == m)]
        lines.append(f"| {scene} | " + " | ".join(cells) + f" | {', '.join(off) or '-'} |")
    return "\n".join(lines) + "\n"


def compile_table(points: list[Point]) -> str:
    """Per method, the one-off cost of its first run on each scene (first call minus warm
    call), the largest over scenes. JIT methods compile there; later points of a sweep reuse the
    cache, and a spike on one of them is the shared machine, not a compile."""
    by: dict[str, float] = {}
    seen: set[tuple[str, str]] = set()
    for p in points:
        if p.ran and math.isfinite(p.compile_s) and (p.scene, p.method) not in seen:
            seen.add((p.scene, p.method))
            by[p.method] = max(by.get(p.method, 0.0), p.compile_s)
    return ", ".join(f"{m} {_ms(t)}" for m, t in sorted(by.items())) or "-"
