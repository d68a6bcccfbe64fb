"""Running the stability grid in worker processes, resumably, with a per-cell progress log.

:func:`run_grid` solves each cell (:func:`~shearband.bench._stability.solve_cell`) in ``jobs``
spawned worker processes, the costliest cells first (smoothed, then nonlocal coupled, then the
rest), and returns the rows in grid order whatever the order they finished in. Every finished
cell is appended at once to a results file (JSON lines) keyed on the cell's coordinates, the
methods run and a hash of the package's source: a run interrupted at any point keeps its
finished cells, the next run with the same file solves only the others, and a result of other
source code (any edit under ``src/shearband``) or other methods is never reused. The workers share
a persistent JAX compilation cache next to the results file, so a resumed run, and the second
worker, do not pay the JIT compiles again.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import json
import multiprocessing
import os
import time
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from pathlib import Path

from ..solvers import METHODS
from ._stability import Cell, Grid, cell_models, solve_cell, where

__all__ = ["CELL_KEYS", "cell_costs", "cell_key", "load_results", "parse_only", "run_grid",
           "source_hash", "tree_hash"]

#: The coordinates a ``--only`` filter may name (:func:`parse_only`), and their types.
CELL_KEYS = {"family": str, "kernel": str, "dimension": float, "p0": float, "delta_phi": float,
             "rate_scale": float, "smoothing": float}


@functools.cache
def source_hash() -> str:
    """The hash of the package's source (:func:`tree_hash` of ``src/shearband``), taken once per
    process: the code that runs is the code that was imported."""
    return tree_hash(Path(__file__).resolve().parents[1])


def tree_hash(root: Path) -> str:
    """SHA-256 (16 hex digits) of every ``.py`` file under ``root``, relative paths included."""
    h = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        h.update(path.relative_to(root).as_posix().encode() + b"\0" + path.read_bytes() + b"\0")
    return h.hexdigest()[:16]


def cell_key(coords: Mapping, names: Sequence[str]) -> str:
    """The results-file key of one cell: its coordinates, the methods and the source hash."""
    parts = [f"{k}={coords[k]!r}" for k in sorted(coords)]
    return ";".join([*parts, "methods=" + ",".join(names), "source=" + source_hash()])


def load_results(path: Path) -> dict[str, list[Cell]]:
    """The finished cells of a results file by key (a missing file: none; a line cut short by
    an interrupted write is ignored, the cell is solved again)."""
    out: dict[str, list[Cell]] = {}
    try:
        text = Path(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        return out
    for line in text.splitlines():
        try:
            entry = json.loads(line)
        except json.JSONDecodeError:
            continue
        out[entry["key"]] = [Cell(**row) for row in entry["rows"]]
    return out


def cell_costs(path: Path, grid: Grid, methods: Sequence[str] | None = None) -> tuple[float, float]:
    """(wall s, CPU s) summed over the cells of ``grid`` stored in ``path`` for the current source
    and ``methods``, references and checks included: what a run from scratch costs."""
    names = list(METHODS) if methods is None else list(methods)
    keys = {cell_key(coords, names) for coords, _ in _models(grid)}
    wall = cpu = 0.0
    for line in Path(path).read_text(encoding="utf-8").splitlines():
        try:
            entry = json.loads(line)
        except json.JSONDecodeError:
            continue
        if entry["key"] in keys:
            wall, cpu = wall + entry["seconds"], cpu + entry["cpu_seconds"]
            keys.discard(entry["key"])
    return wall, cpu


def parse_only(specs: Sequence[str]) -> Callable[[Mapping], bool]:
    """The cell filter of ``--only`` specs: a cell is kept when it matches any spec, and it
    matches a spec ``key=value,key=value,...`` when every named coordinate equals its value
    (keys: :data:`CELL_KEYS`; the prescribed cells have no rate_scale or smoothing, so a spec
    naming either matches coupled cells only). Raises ValueError naming the bad spec."""
    filters = []
    for spec in specs:
        wanted = {}
        for part in spec.split(","):
            key, sep, value = part.partition("=")
            key, value = key.strip(), value.strip()
            if not sep or key not in CELL_KEYS or not value:
                raise ValueError(f"--only {spec!r}: {part!r} is not key=value with a key of "
                                 f"{', '.join(CELL_KEYS)}")
            try:
                wanted[key] = CELL_KEYS[key](value)
            except ValueError:
                raise ValueError(f"--only {spec!r}: {key} = {value!r}: expected a number") from None
        filters.append(wanted)

    def keep(coords: Mapping) -> bool:
        return any(all(coords[k] == v for k, v in wanted.items()) for wanted in filters)

    return keep


def _cost_rank(coords: Mapping) -> int:
    """0 for the costliest cells (smoothed coupled), 1 for nonlocal coupled, 2 for the rest."""
    if coords["family"] != "coupled":
        return 2
    return 0 if coords["smoothing"] > 0.0 else (1 if coords["kernel"] != "flat" else 2)


def _init_worker(cache_dir: str | None) -> None:
    if cache_dir is not None:
        # Read by JAX when it is first imported (never here: the numpy-only methods stay so).
        os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", cache_dir)
        os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0.5")


@functools.cache
def _models(grid: Grid) -> list:
    return cell_models(grid)


def _solve_index(grid: Grid, index: int, names: Sequence[str]) -> tuple[int, list[Cell], float, float]:
    """(index, rows, wall s, CPU s) of one cell, references included."""
    t0, c0 = time.perf_counter(), time.process_time()
    coords, model = _models(grid)[index]
    rows = solve_cell(coords, model, names, log=lambda _: None)
    return index, rows, time.perf_counter() - t0, time.process_time() - c0


def progress_lines(rows: Sequence[Cell], seconds: float, cpu: float, done: int, total: int,
                   elapsed: float) -> str:
    """One line for the cell (wall and CPU time, references included), one per method: class,
    status, error, estimate, wall and CPU time."""
    head = (f"[{done}/{total} {elapsed:.0f} s] {where(rows[0])} unique={rows[0].unique} "
            f"any_correct={rows[0].any_correct} {seconds:.1f} s (CPU {cpu:.1f} s)\n")
    body = "".join(f"    {r.method:<11} {r.cls:<16} {r.status:<16} error={r.error:.2e} "
                   f"estimate={r.error_estimate:.2e} {r.seconds:.2f} s (CPU {r.cpu_seconds:.2f} s)"
                   f"{'' if r.cls == 'correct' else ' | ' + r.reason[:200]}\n" for r in rows)
    return head + body


def run_grid(grid: Grid, methods: Sequence[str] | None = None, jobs: int = 2,
             results: Path | None = None, progress: Path | None = None,
             log: Callable[[str], None] = print,
             only: Callable[[Mapping], bool] | None = None) -> list[Cell]:
    """Every cell of ``grid`` (see :func:`~shearband.bench._stability.run_stability`), ``jobs``
    cells at a time in spawned processes, reusing the finished cells of ``results`` (a JSON-lines
    file, appended per cell) and appending per-cell lines to ``progress``; with ``only`` (a
    :func:`parse_only` filter), the cells it keeps."""
    names = list(METHODS) if methods is None else list(methods)
    cells = [(i, coords) for i, (coords, model) in enumerate(_models(grid))
             if (only is None or only(coords)) and any(METHODS[m].unsupported(model) is None for m in names)]
    done = load_results(results) if results is not None else {}
    keys = {i: cell_key(coords, names) for i, coords in cells}
    by_index = {i: done[keys[i]] for i, _ in cells if keys[i] in done}
    rank = {i: _cost_rank(coords) for i, coords in cells}
    todo = sorted((i for i, _ in cells if i not in by_index), key=lambda i: (rank[i], i))
    log(f"stability grid: {len(cells)} cells, {len(by_index)} reused from {results}, {len(todo)} to run "
        f"in {jobs} processes (source {source_hash()})")
    started = time.perf_counter()
    cache = None if results is None else str(Path(results).with_name("jax_cache"))
    with contextlib.ExitStack() as stack:
        sink = None if results is None else stack.enter_context(open(results, "a", encoding="utf-8"))
        prog = None if progress is None else stack.enter_context(open(progress, "a", encoding="utf-8"))
        if prog is not None:
            prog.write(f"# {time.strftime('%Y-%m-%d %H:%M:%S')} {len(todo)} cells to run, {jobs} processes, "
                       f"source {source_hash()}\n")
            prog.flush()
        for n, (index, rows, seconds, cpu) in enumerate(_execute(grid, todo, names, jobs, cache), 1):
            by_index[index] = rows
            if sink is not None:
                sink.write(json.dumps({"key": keys[index], "seconds": seconds, "cpu_seconds": cpu,
                                       "rows": [_row_dict(r) for r in rows]}) + "\n")
                sink.flush()
            if prog is not None:
                prog.write(progress_lines(rows, seconds, cpu, n, len(todo), time.perf_counter() - started))
                prog.flush()
            for r in rows:
                if r.cls != "correct":
                    log(f"  {r.method:<12} {where(r)}: {r.cls}: {r.status} {r.reason[:110]}")
    return [c for i, _ in cells for c in by_index[i]]


def _execute(grid: Grid, todo: Sequence[int], names: Sequence[str], jobs: int,
             cache: str | None):
    """Yield (index, rows, wall s, CPU s) per cell as the cells finish."""
    if jobs <= 1:
        _init_worker(cache)
        for index in todo:
            yield _solve_index(grid, index, names)
        return
    context = multiprocessing.get_context("spawn")  # JAX's threads do not survive a fork
    with ProcessPoolExecutor(jobs, mp_context=context, initializer=_init_worker,
                             initargs=(cache,)) as pool:
        pending = {pool.submit(_solve_index, grid, index, names) for index in todo}
        try:
            while pending:
                finished, pending = wait(pending, return_when=FIRST_COMPLETED)
                for future in finished:
                    yield future.result()
        finally:
            for future in pending:
                future.cancel()


def _row_dict(c: Cell) -> dict:
    return {f: getattr(c, f) for f in Cell.__dataclass_fields__}
