"""The ``shearband`` command. Each subcommand is a module with ``add_parser`` and ``run``."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from .._interrupt import Interrupted, handling_signals
from .._interrupt import check as check_interrupt
from .._missing import missing_package
from ..errors import CaseFileError, DataFileError, OutputPathError, WorkerError
from . import _bench, _continue, _converge, _fit, _forces, _relax, _simulate, _solve, _stability, _sweep
from ._common import error_line

#: The subcommands, in the order ``--help`` lists them.
COMMANDS = [_solve, _relax, _continue, _forces, _simulate, _sweep, _fit, _converge, _bench, _stability]

EXIT_OK, EXIT_FAILED, EXIT_USAGE, EXIT_INTERRUPTED = 0, 1, 2, 130

class _Parser(argparse.ArgumentParser):
    """argparse with a one-line error (no usage dump) and exit code 2."""

    def error(self, message: str):  # type: ignore[override]
        sys.stderr.write(error_line(f"{self.prog}: error: {message} (see {self.prog} --help)"))
        sys.exit(EXIT_USAGE)


def build_parser() -> argparse.ArgumentParser:
    from .. import __version__

    parser = _Parser(
        prog="shearband",
        description="Velocity profiles and wall forces of dense granular shear flows "
        "(the self-similar fracture model of Debregeas & Josserand, with dilatancy).",
    )
    parser.add_argument("--version", action="version", version=f"shearband {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND",
                                parser_class=_Parser)
    for module in COMMANDS:
        module.add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; return the exit code (0 ok, 1 numerical failure, 2 bad input,
    130 / 143 interrupted by SIGINT / SIGTERM).

    SIGINT and SIGTERM only set a flag while a command runs (:mod:`shearband._interrupt`); the
    command stops at its next safe point, removes its temporary files and writes nothing.
    """
    # The handlers go in first: building the parser imports the subcommands (a second or so).
    with handling_signals(restore=argv is not None):
        try:
            args = build_parser().parse_args(argv)
            check_interrupt()
        except Interrupted as exc:
            sys.stderr.write(error_line(f"shearband: {exc}; nothing written"))
            return exc.exit_code
        return _run(args)


def _run(args: argparse.Namespace) -> int:
    try:
        return int(args.run(args))
    except Interrupted as exc:
        kept = ("; the store keeps its finished batches (continue with --resume)"
                if args.command == "sweep" else "; nothing written")
        sys.stderr.write(error_line(f"shearband {args.command}: {exc}{kept}"))
        return exc.exit_code
    except KeyboardInterrupt:
        sys.stderr.write(f"shearband {args.command}: interrupted; no output file half-written\n")
        return EXIT_INTERRUPTED
    except (CaseFileError, DataFileError, OutputPathError) as exc:
        sys.stderr.write(error_line(f"shearband {args.command}: error: {exc}"))
        return EXIT_USAGE
    except WorkerError as exc:
        sys.stderr.write(error_line(f"shearband {args.command}: error: {exc}"))
        return EXIT_FAILED
    except ImportError as exc:
        # A package of the base install is missing or broken (an install with --no-deps, a
        # broken environment). A module of shearband itself failing is a bug: let it show.
        message = missing_package(exc)
        if message is None:
            raise
        sys.stderr.write(error_line(f"shearband {args.command}: error: {message}"))
        return EXIT_USAGE
