"""``shearband bench [SCENES...] -o OUT``: work-precision charts of every method on each scene."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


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
    p.add_argument("-o", "--outdir", type=Path, default=Path("out/bench"), help="output directory")
    p.add_argument("--methods", default=None,
                   help="comma-separated methods to run (default: every registered method)")
    p.add_argument("--cases", type=Path, default=None, help="the cases directory (default: ./cases)")
    p.set_defaults(run=run)


def parse_methods(command: str, text: str | None) -> tuple[list[str] | None, bool]:
    """``--methods a,b`` as a list (None: all), and False after a one-line error on stderr."""
    from ..solvers import METHODS

    if text is None:
        return None, True
    methods = [m.strip() for m in text.split(",") if m.strip()]
    if not methods or any(m not in METHODS for m in methods):
        sys.stderr.write(f"shearband {command}: error: --methods {text!r}: expected names from: "
                         f"{', '.join(METHODS)}\n")
        return None, False
    return methods, True


def run(args: argparse.Namespace) -> int:
    from ..bench import SCENES, run_bench
    from . import EXIT_USAGE

    scenes = list(args.scenes) or list(SCENES)
    bad = [s for s in scenes if s not in SCENES]
    if bad:
        sys.stderr.write(f"shearband bench: error: unknown scene {bad[0]!r}; expected one of: "
                         f"{', '.join(SCENES)}\n")
        return EXIT_USAGE
    methods, ok = parse_methods("bench", args.methods)
    if not ok:
        return EXIT_USAGE
    if args.cases is not None and not args.cases.is_dir():
        sys.stderr.write(f"shearband bench: error: --cases {args.cases}: not a directory\n")
        return EXIT_USAGE
    result = run_bench(scenes, args.outdir, methods, args.cases)
    print()
    print(result.summary)
    print(f"bench: {result.seconds:.0f} s; wrote {len(result.files)} files to {args.outdir}")
    return 0
