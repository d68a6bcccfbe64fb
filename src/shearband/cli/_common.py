"""Pieces the subcommands that start from a solved profile share."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any


def add_case_arguments(p: argparse.ArgumentParser, default_out: str) -> None:
    """The positional case file, ``-o/--outdir`` and ``--method``."""
    p.add_argument("case", type=Path, help="the case file (TOML)")
    p.add_argument("-o", "--outdir", type=Path, default=None,
                   help=f"output directory (default: {default_out})")
    p.add_argument("--method", default=None, help="override [solver] method (default: the case's)")


def solve_or_report(args: argparse.Namespace) -> tuple[Any, Any] | None:
    """(case, solution) of ``args.case``; None (after a one-line message) if it did not converge.

    Statistics of an unconverged profile would be wrong with no sign of it, so the callers write
    nothing and exit 1 then. Bad case files raise CaseFileError (exit 2 in ``main``).
    """
    from .. import load_case, solve

    case = load_case(args.case)
    sol = solve(case, method=args.method, throw=False)
    if not sol.success:
        sys.stderr.write(f"shearband {args.command}: {sol.method} did not converge "
                         f"({sol.status.name}): {sol.message}; nothing written\n")
        return None
    return case, sol
