"""Work-precision diagrams of every registered method, and (with --docs) the stability map.

The outside comparison is the SciML / diffrax style work-precision diagram: each method swept over
its tolerance (atol = 1e-3 rtol) or resolution (``shearband/bench/_knobs.py``), error against the
closed form or an independent tanh-sinh reference (or another method at rtol = 1e-15 for coupled
scenes), warm time = minimum over repeats after a warm-up, compile time separate.

Run:
    python benchmarks/work_precision.py [SCENES...] [-o OUT]     # = shearband bench
    python benchmarks/work_precision.py --docs                   # regenerate docs/ figures+tables

``--docs`` runs every scene and the full stability grid, writes the PNGs to docs/figures/bench and
docs/figures/stability, and replaces the generated blocks of docs/benchmarks.md and
docs/stability.md (between ``<!-- generated:start -->`` and ``<!-- generated:end -->``);
``--docs --bench-only`` or ``--docs --stability-only`` regenerates one of the two.

The stability grid runs in ``--jobs`` worker processes (default 2) and is resumable: each
finished cell is appended to ``--results`` (default out/stability/cells.jsonl), keyed on the cell,
the methods and a hash of src/shearband, so running the same command again after an interrupt
solves only the cells left, and an edit of the source invalidates every stored cell. Per-cell
progress (each method's status, error, estimate and time) goes to ``--progress`` (default
out/stability/progress.log). ``--only key=value,...`` (repeatable: a cell runs when it matches any)
restricts the grid to some cells, e.g. ``--only family=prescribed --only
family=coupled,kernel=flat,smoothing=0``; such a partial run leaves docs/ alone and writes its
counts, coverage and failing cells to stability.md, stability.csv and the charts beside the
results file (``only/``).
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from shearband.bench import SCENES, run_bench  # noqa: E402
from shearband.bench._stability import FULL, cell_id, cell_models  # noqa: E402
from shearband.bench._stability_io import write_stability  # noqa: E402
from shearband.bench._stability_run import cell_costs, parse_only, run_grid, source_hash  # noqa: E402
from shearband.io import write_text  # noqa: E402

BLOCK = re.compile(r"(<!-- generated:start -->\n).*?(<!-- generated:end -->)", re.S)


def replace_block(path: Path, body: str) -> None:
    text = path.read_text(encoding="utf-8")
    if not BLOCK.search(text):
        raise SystemExit(f"{path}: no <!-- generated:start --> ... <!-- generated:end --> block")
    write_text(path, BLOCK.sub(lambda m: m.group(1) + body + m.group(2), text))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenes", nargs="*", help=f"scenes (default all): {', '.join(SCENES)}")
    ap.add_argument("-o", "--outdir", type=Path, default=ROOT / "out" / "bench")
    ap.add_argument("--docs", action="store_true", help="regenerate the figures and tables in docs/")
    ap.add_argument("--stability-only", action="store_true",
                    help="with --docs: regenerate only docs/stability.md and its figures")
    ap.add_argument("--bench-only", action="store_true",
                    help="with --docs: regenerate only docs/benchmarks.md and its figures "
                    "(the full stability grid: see docs/stability.md, Budget)")
    ap.add_argument("--jobs", type=int, default=2, help="worker processes of the stability grid (default 2)")
    ap.add_argument("--results", type=Path, default=ROOT / "out" / "stability" / "cells.jsonl",
                    help="the stability grid's per-cell results file, reused where the source is unchanged")
    ap.add_argument("--progress", type=Path, default=ROOT / "out" / "stability" / "progress.log",
                    help="the stability grid's per-cell progress log (appended)")
    ap.add_argument("--only", action="append", default=None, metavar="KEY=VALUE,...",
                    help="with --docs --stability-only: run only the cells matching any of these specs "
                    "(keys: family, kernel, dimension, p0, delta_phi, rate_scale, smoothing); docs/ is "
                    "left alone, the summary goes beside --results")
    args = ap.parse_args()
    if args.jobs < 1:
        ap.error(f"--jobs {args.jobs}: expected an integer >= 1")
    only = None
    if args.only is not None:
        if not (args.docs and args.stability_only):
            ap.error("--only: expected with --docs --stability-only")
        try:
            only = parse_only(args.only)
            every = [coords for coords, _ in cell_models(FULL)]
            for spec in args.only:
                if not any(map(parse_only([spec]), every)):
                    raise ValueError(f"--only {spec!r}: matches no cell of the grid")
        except ValueError as exc:
            ap.error(str(exc))
    os.chdir(ROOT)  # paths in the generated text are relative to the repository root
    scenes = args.scenes or list(SCENES)
    if args.docs:
        scenes = list(SCENES)
        args.outdir = ROOT / "docs" / "figures" / "bench"
    started = time.perf_counter()
    if not (args.docs and args.stability_only):
        bench_docs(scenes, args)
    if not args.docs or args.bench_only:
        return
    t0 = time.perf_counter()
    args.results.parent.mkdir(parents=True, exist_ok=True)
    args.progress.parent.mkdir(parents=True, exist_ok=True)
    cells = run_grid(FULL, jobs=args.jobs, results=args.results, progress=args.progress, only=only)
    if only is not None:
        summary = write_stability(cells, FULL, args.results.parent / "only")
        print(summary)
        print(f"{len(cells)} rows of {len({cell_id(c) for c in cells})} cells in "
              f"{time.perf_counter() - t0:.0f} s; written to {args.results.parent / 'only'}")
        return
    stab_dir = ROOT / "docs" / "figures" / "stability"
    summary = write_stability(cells, FULL, stab_dir)
    (stab_dir / "stability.md").unlink()
    stab_seconds = time.perf_counter() - t0
    methods = dict.fromkeys(c.method for c in cells)
    figures = "".join(f"![{m}](figures/stability/stability_{m}.png)\n\n" for m in methods)
    wall, cpu = cell_costs(args.results, FULL)
    n_cells = len({cell_id(c) for c in cells})
    replace_block(ROOT / "docs" / "stability.md",
                  f"{n_cells} cells, {len(cells)} rows (auto's included); source {source_hash()} "
                  f"(commit {_commit()}). This run: {stab_seconds:.0f} s in {args.jobs} processes; "
                  f"every cell from scratch, summed: {wall:.0f} s wall, {cpu:.0f} s CPU (references "
                  f"included; a shared machine).\n\n{summary}\n{figures}")
    print(summary)
    print(f"docs regenerated in {time.perf_counter() - started:.0f} s (stability {stab_seconds:.0f} s)")


def _commit() -> str:
    """The checked-out commit, with "+ local changes" when the tree differs from it."""
    def git(*cmd: str) -> str:
        return subprocess.run(["git", *cmd], cwd=ROOT, capture_output=True, text=True, check=False).stdout.strip()

    head = git("rev-parse", "--short=9", "HEAD") or "unknown"
    return head + (" + local changes" if git("status", "--porcelain", "--", "src") else "")


def bench_docs(scenes: list[str], args: argparse.Namespace) -> None:
    """Run the work-precision sweeps; with --docs, replace the generated block of benchmarks.md."""
    result = run_bench(scenes, args.outdir, directory=ROOT / "cases")
    print("\n" + result.summary)
    print(f"bench: {result.seconds:.0f} s")
    if not args.docs:
        return
    (args.outdir / "work_precision.csv").unlink(missing_ok=True)  # data, not documentation
    summary_md = (args.outdir / "summary.md").read_text(encoding="utf-8")
    (args.outdir / "summary.md").unlink()
    figures = "".join(f"![{n}](figures/bench/{n}.png)\n\n" for n in result.points)
    notes = "".join(f"- `{n}`: not run: {why}.\n" for n, why in result.notes.items())
    replace_block(ROOT / "docs" / "benchmarks.md",
                  summary_md.split("\n", 2)[2] + ("\n" + notes if notes else "") + "\n" + figures)


if __name__ == "__main__":
    main()
