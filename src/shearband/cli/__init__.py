"""The ``shearband`` command. Each subcommand is a module with ``add_parser`` and ``run``."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from ..errors import CaseFileError, DataFileError
from . import _bench, _continue, _converge, _fit, _forces, _relax, _simulate, _solve, _stability, _sweep

#: The subcommands, in the order ``--help`` lists them.
COMMANDS = [_solve, _relax, _continue, _forces, _simulate, _sweep, _fit, _converge, _bench, _stability]

EXIT_OK, EXIT_FAILED, EXIT_USAGE = 0, 1, 2


class _Parser(argparse.ArgumentParser):
    """argparse with a one-line error (no usage dump) and exit code 2."""

    def error(self, message: str):  # type: ignore[override]
        sys.stderr.write(f"{self.prog}: error: {message} (see {self.prog} --help)\n")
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
    """Run the command line; return the exit code (0 ok, 1 numerical failure, 2 bad input)."""
    args = build_parser().parse_args(argv)
    try:
        return int(args.run(args))
    except (CaseFileError, DataFileError) as exc:
        sys.stderr.write(f"shearband {args.command}: error: {exc}\n")
        return EXIT_USAGE
    except ModuleNotFoundError as exc:
        # A package of the base install is missing (an install with --no-deps, or a broken
        # environment). A module of shearband itself missing is a bug: let it show.
        if exc.name is None or exc.name.partition(".")[0] == "shearband":
            raise
        package = exc.name.partition(".")[0]
        sys.stderr.write(f"shearband {args.command}: error: the package {package!r} is not installed; "
                         f"it is part of shearband's base install: run `pip install shearband` "
                         f"(or `pip install .` in the source tree) again\n")
        return EXIT_USAGE
    except KeyboardInterrupt:
        sys.stderr.write(f"shearband {args.command}: interrupted\n")
        return 130
