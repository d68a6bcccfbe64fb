"""The package's error hierarchy.

Every error shearband raises on purpose derives from :class:`ShearbandError`, so that a caller can
catch all of them at once; each one also derives from the built-in type it refines, so that
``except ValueError`` keeps working for code that does not know this package.

Policy for numerical failure: a solver never raises on it. It returns a
:class:`shearband.Solution` whose ``status`` says what happened. :func:`shearband.solve` turns a
non-success status into :class:`ConvergenceError` when ``throw=True`` (the default).
"""

from __future__ import annotations

import difflib
from collections.abc import Iterable
from typing import Any

__all__ = ["CaseFileError", "ConvergenceError", "DataFileError", "OutputPathError", "ShearbandError",
           "did_you_mean"]


class ShearbandError(Exception):
    """Base class of every error raised by shearband."""


class CaseFileError(ShearbandError, ValueError):
    """A case file (or a value that overrides one) is invalid.

    The message is one line that names the file, the key, the offending value and what was
    expected.
    """

    def __init__(self, message: str, *, file: str | None = None, key: str | None = None):
        self.file = file
        self.key = key
        super().__init__(message)


class DataFileError(ShearbandError, ValueError):
    """A data file (a CSV table, measured data) is invalid: one line naming file, column and row."""


class OutputPathError(ShearbandError, ValueError):
    """An output path cannot be written (empty, an existing file, no permission): one line."""


class WorkerError(ShearbandError, RuntimeError):
    """A worker process of a sweep died (killed, out of memory): one line. The store keeps the
    batches written before it, and ``--resume`` completes it."""


class ConvergenceError(ShearbandError, RuntimeError):
    """A solver did not reach a trustworthy answer. ``solution`` holds what it returned."""

    def __init__(self, solution: Any):
        self.solution = solution
        super().__init__(f"{solution.method}: {solution.status.name}: {solution.message}")


def did_you_mean(word: str, choices: Iterable[str]) -> str:
    """Return ``" (did you mean 'x'?)"`` for the closest of ``choices``, or ``""``."""
    close = difflib.get_close_matches(word, list(choices), n=1, cutoff=0.6)
    return f" (did you mean {close[0]!r}?)" if close else ""
