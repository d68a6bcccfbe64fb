"""``shearband bench [SCENES...] -o OUT``: work-precision charts of every method on each scene."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ._common import add_outdir_argument, error_line, outdir, summary


def add_parser(sub: argparse._SubParsersAction) -> None:
    from ..bench import SCENES

    p = sub.add_parser(
        "bench",
        help="work-precision charts: every method that solves a scene, swept, timed, measured",
        description="Sweep every registered method that can solve each scene over its tolerance "
        "(atol = 1e-3 rtol) or resolution; measure |A/A_ref - 1| and max |V - V_ref| on 100 "
        "points against the closed form or an independent reference; time the warm solve "
        "(minimum over repeats; compile time separate). Writes OUT/work_precision.csv, "
        "OUT/<scene>.png and OUT/summary.md. Scenes: " + ", ".join(SCENES) + " (default: all).",
    )
    p.add_argument("scenes", nargs="*", metavar="SCENE", help="scene names (default: all)")
    add_outdir_argument(p, "out/bench")
    p.add_argument("--methods", default=None,
                   help="comma-separated methods to run (default: every registered method)")
    p.add_argument("--cases", type=Path, default=None,
                   help="the cases directory (default: ./cases, else the source tree's cases/)")
    p.set_defaults(run=run)


def parse_methods(command: str, text: str | None) -> tuple[list[str] | None, bool]:
    """``--methods a,b`` as a list (None: all), and False after a one-line error on stderr."""
    from ..solvers import METHODS

    if text is None:
        return None, True
    methods = [m.strip() for m in text.split(",") if m.strip()]
    if not methods or any(m not in METHODS for m in methods):
        sys.stderr.write(error_line(f"shearband {command}: error: --methods {text!r}: expected names from: "
                         f"{', '.join(METHODS)}"))
        return None, False
    return methods, True


def run(args: argparse.Namespace) -> int:
    from ..bench import SCENES, cases_dir, run_bench
    from . import EXIT_USAGE

    scenes = list(args.scenes) or list(SCENES)
    bad = [s for s in scenes if s not in SCENES]
    if bad:
        sys.stderr.write(error_line(f"shearband bench: error: unknown scene {bad[0]!r}; expected one of: "
                         f"{', '.join(SCENES)}"))
        return EXIT_USAGE
    methods, ok = parse_methods("bench", args.methods)
    if not ok:
        return EXIT_USAGE
    if args.cases is not None and not args.cases.is_dir():
        sys.stderr.write(error_line(f"shearband bench: error: --cases {args.cases}: not a directory"))
        return EXIT_USAGE
    out = outdir(args, "out/bench")
    # A scene whose case file is missing is skipped with a note, but a run that would skip every
    # scene (outside the source tree, say) benchmarks nothing: an input error.
    directory = cases_dir() if args.cases is None else args.cases
    missing = [s for s in scenes if not (directory / SCENES[s].case).is_file()]
    if len(missing) == len(scenes):
        sys.stderr.write(error_line(f"shearband bench: error: --cases {directory}: no case file "
                         f"{SCENES[missing[0]].case!r} (scene {missing[0]!r}"
                         f"{f' and {len(missing) - 1} more' if len(missing) > 1 else ''}): expected "
                         "the cases/ directory of the source tree; run from there or pass --cases"))
        return EXIT_USAGE
    result = run_bench(scenes, out, methods, directory)
    print()
    print(result.summary)
    runs = sum(len(p) for p in result.points.values())
    summary(args, ", ".join(scenes), "success",
            f"{runs} runs on {len(result.points)} scenes ({len(result.notes)} skipped), "
            f"{result.seconds:.0f} s, {len(result.files)} files", out)
    return 0
