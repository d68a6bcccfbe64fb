"""``shearband bench``: work-precision charts and the summary table for a set of scenes."""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from ..io import write_bytes, write_text
from ..solvers import METHODS
from ._baselines import BASELINES
from ._charts import work_precision_png
from ._scenes import SCENES, cases_dir
from ._work_precision import (
    METHOD_BUDGET_S,
    Point,
    compile_table,
    points_csv,
    run_scene,
    solver_class,
    summary_markdown,
)

__all__ = ["TOTAL_BUDGET_S", "BenchResult", "run_bench"]

#: The whole default command must finish within 15 minutes on 2 cores: the sweeps share this
#: (the references, charts and a slow last point take the rest).
TOTAL_BUDGET_S = 600.0


@dataclass(frozen=True)
class BenchResult:
    points: dict[str, list[Point]]
    notes: dict[str, str]
    """Scenes not run, and why."""
    summary: str
    seconds: float
    files: list[Path]


def run_bench(scenes: Sequence[str], outdir: Path, methods: Sequence[str] | None = None,
              directory: Path | None = None, log: Callable[[str], None] = print) -> BenchResult:
    """Run the scenes (names of :data:`SCENES`), write OUT/work_precision.csv, one PNG per scene
    and OUT/summary.md; return everything. Names must be valid (the CLI checks them)."""
    started = time.perf_counter()
    directory = cases_dir() if directory is None else directory
    by_scene: dict[str, list[Point]] = {}
    notes: dict[str, str] = {}
    chosen = [*METHODS, *BASELINES] if methods is None else list(methods)
    runs = {}
    for name in scenes:
        scene = SCENES[name]
        case = scene.load(directory)
        if case is None:
            notes[name] = f"case file {os.path.relpath(directory / scene.case)} does not exist yet"
            continue
        able = [m for m in chosen if solver_class(m).unsupported(case.model) is None]
        if not able:
            notes[name] = f"no registered method solves it yet ({', '.join(chosen)} cannot)"
            continue
        runs[name] = (case, len(able))
    pairs_left = sum(n for _, n in runs.values())
    for name in scenes:
        log(f"scene {name}: {SCENES[name].title}")
        if name in notes:
            log(f"  NOTE: skipped: {notes[name]}")
            continue
        case, n_able = runs[name]
        # Share what is left of the total budget among the (scene, method) pairs still to run.
        left = TOTAL_BUDGET_S - (time.perf_counter() - started)
        budget = max(min(METHOD_BUDGET_S, left / max(pairs_left, 1)), 1.0)
        by_scene[name] = run_scene(name, case, chosen, log=log, budget_s=budget)
        pairs_left -= n_able
    summary = summary_markdown({n: by_scene.get(n, []) for n in scenes}, notes)
    all_points = [p for pts in by_scene.values() for p in pts]
    seconds = time.perf_counter() - started
    text = (f"# Work-precision summary\n\nFastest successful run whose error (the larger of "
            f"|A/A_ref - 1| and max |V - V_ref| on 100 points) is at or below each threshold, "
            f"warm time (minimum over repeats).\n\n{summary}\n"
            f"One-off compile/first-call overhead (first call minus warm call of the first run on a "
            f"scene, largest over scenes): "
            f"{compile_table(all_points)}.\n\nTotal benchmark time: {seconds:.0f} s.\n")
    outdir = Path(outdir)
    files = [outdir / "work_precision.csv", outdir / "summary.md"]
    write_text(files[0], points_csv(all_points))
    for name, pts in by_scene.items():
        path = outdir / f"{name}.png"
        write_bytes(path, work_precision_png(f"{name}: {SCENES[name].title}", pts))
        files.append(path)
    write_text(files[1], text)
    return BenchResult(points=by_scene, notes=notes, summary=summary, seconds=seconds, files=files)
