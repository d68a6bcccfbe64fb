"""The ``shearband`` command's entry point (also ``python -m shearband``).

The command line is imported and its parser built inside :func:`main`, so that a package missing from the
environment (an install with ``--no-deps``, a broken environment) is one line and exit 2
rather than a traceback, numpy included.
"""

import sys

from ._missing import missing_package


def main() -> int:
    """Run ``shearband`` with ``sys.argv``; return its exit code."""
    try:
        from .cli import main as run

        return run()  # building the parser imports the subcommands (and numpy) too
    except ImportError as exc:
        message = missing_package(exc)
        if message is None:
            raise
        sys.stderr.write(f"shearband: error: {message}\n")
        return 2


if __name__ == "__main__":
    sys.exit(main())
