"""Pieces the subcommands share: the case and output arguments, the summary line."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

#: The characters ``str.splitlines`` breaks at, each written as its escape in an error line: a
#: file name or a value that holds one must not split the one-line message.
_LINE_BREAKS = str.maketrans({c: repr(c)[1:-1] for c in "\n\r\x0b\x0c\x1c\x1d\x1e\x85\u2028\u2029"})


def error_line(text: str) -> str:
    """``text`` as one line (line breaks escaped), ended by a newline, for stderr."""
    return text.translate(_LINE_BREAKS) + "\n"


def add_outdir_argument(p: argparse.ArgumentParser, default_out: str, required: bool = False) -> None:
    """``-o/--outdir``, kept as the text given (``-o ""`` must stay empty to be refused)."""
    p.add_argument("-o", "--outdir", default=None, required=required,
                   help="output directory" + ("" if required else f" (default: {default_out})"))


def add_case_arguments(p: argparse.ArgumentParser, default_out: str) -> None:
    """The positional case file, ``-o/--outdir`` and ``--method``."""
    p.add_argument("case", type=Path, help="the case file (TOML)")
    add_outdir_argument(p, default_out)
    p.add_argument("--method", default=None, help="override [solver] method (default: the case's)")


def outdir(args: argparse.Namespace, default: str | Path) -> Path:
    """The output directory of ``args`` (``default`` without ``-o``), checked before any work:
    an empty path, an existing file or a place where no file can be created is an
    OutputPathError (exit 2, nothing done)."""
    from ..io import check_outdir

    return check_outdir(default if args.outdir is None else args.outdir)


def summary(args: argparse.Namespace, subject: Any, status: str, details: str,
            target: Path | None) -> None:
    """Print the command's one summary line, the last line of its stdout:

        shearband COMMAND: SUBJECT: STATUS; DETAILS -> TARGET

    (``-> TARGET`` only when something was written). Explanations of a failure go to stderr.
    """
    arrow = f" -> {target}" if target is not None else ""
    print(f"shearband {args.command}: {subject}: {status}; {details}{arrow}")


def check_forces(case: Any, sol: Any, n_layers: int | None = None) -> None:
    """CaseFileError (exit 2) when the case's wall forces r^(D-1) do not fit in float64."""
    from ..errors import CaseFileError
    from ..forces import check_force_range

    try:
        check_force_range(sol, case.model.dimension, n_layers)
    except ValueError as exc:
        if "model.dimension" not in str(exc):  # a profile that never decays: the caller's call
            return
        raise CaseFileError(f"{case.source}: {exc}", file=case.source,
                            key="model.dimension") from None


def solve_or_report(args: argparse.Namespace) -> tuple[Any, Any] | None:
    """(case, solution) of ``args.case``; None (after a one-line message) if it did not converge.

    Statistics of an unconverged profile would be wrong with no sign of it, so the callers write
    nothing and exit 1 then. Bad case files raise CaseFileError (exit 2 in ``main``).
    """
    from .. import load_case, solve

    case = load_case(args.case)
    sol = solve(case, method=args.method, throw=False)
    if not sol.success:
        sys.stderr.write(error_line(f"shearband {args.command}: {sol.method} did not converge "
                         f"({sol.status.name}): {sol.message}; nothing written"))
        summary(args, args.case, sol.status.name, f"{sol.method}; nothing written", None)
        return None
    return case, sol
