"""Clean interrupts: SIGINT and SIGTERM set a flag that the long loops check at safe points.

Python's default SIGINT handler raises KeyboardInterrupt wherever the main thread is, including
inside the callbacks XLA runs (``_xla_gc_callback``): there the exception is swallowed and the run
goes on, or it leaves XLA in a state that segfaults at exit. :func:`handling_signals` (the
``shearband`` command runs inside it) replaces the handlers by one that only records the signal;
:func:`check` raises :class:`Interrupted` at the places where stopping is safe: between solver
levels, at the end of every solve, between simulation chunks and batches, and before any output
file is renamed into place. Inside :func:`immediate` (rendering and writing outputs: numpy and
matplotlib work) a signal raises at once unless it lands in JAX code (its gc callback fires in
any allocation once jax is imported) or in an import, and a second signal raises at once anywhere
but in an import (for a user who cannot wait). An exception raised while an extension module
initialises (matplotlib's ``ft2font`` runs Python code from its init) fails that init and aborts
the interpreter at exit (``Fatal Python error: PyThreadState_Get``); the pending signal is raised
at the next :func:`check` instead.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator
from pathlib import Path
from types import FrameType

__all__ = ["Interrupted", "check", "handling_signals", "immediate", "pending"]

_SIGNALS = (signal.SIGINT, signal.SIGTERM)
_JAX_PARTS = {"jax", "jaxlib"}
_received: int | None = None
_immediate = False


class Interrupted(BaseException):
    """The run was stopped by a signal. A BaseException, like KeyboardInterrupt, so that the
    ``except Exception`` of code that reports failures as statuses lets it through.

    ``exit_code`` is the shell's convention: 128 + the signal number (130 SIGINT, 143 SIGTERM).
    """

    def __init__(self, signum: int):
        self.signum = signum
        self.exit_code = 128 + signum
        super().__init__(f"interrupted by {signal.Signals(signum).name}")


def _in_jax(frame: FrameType | None) -> bool:
    """Whether the interrupted code runs inside JAX (e.g. its gc callback, which can fire in
    any allocation once jax is imported): raising there is what went wrong before."""
    while frame is not None:
        if _JAX_PARTS & set(Path(frame.f_code.co_filename).parts):
            return True
        frame = frame.f_back
    return False


def _importing(frame: FrameType | None) -> bool:
    """Whether the interrupted code runs under an import (importlib's frames are on the stack,
    also above an extension module's init function)."""
    while frame is not None:
        if frame.f_code.co_filename.startswith("<frozen importlib"):
            return True
        frame = frame.f_back
    return False


def _record(signum: int, frame: FrameType | None) -> None:
    global _received
    first = _received is None
    if first:
        _received = signum
    # The flag stays set even if no raise happens here; the next check() raises.
    if _importing(frame):
        return
    if (_immediate and not _in_jax(frame)) or not first:
        raise Interrupted(_received)


def pending() -> bool:
    """Whether a signal has arrived since :func:`handling_signals` started."""
    return _received is not None


def check() -> None:
    """Raise :class:`Interrupted` if a signal has arrived (a no-op otherwise)."""
    if _received is not None:
        raise Interrupted(_received)


@contextlib.contextmanager
def immediate() -> Iterator[None]:
    """A block where a signal raises :class:`Interrupted` at once (a pending one on entry).

    For long stretches of plain Python, numpy or matplotlib work (charts, CSV text, files)
    that have no safe point of their own, so that Ctrl-C does not wait for them.
    """
    global _immediate
    check()
    outer, _immediate = _immediate, True
    try:
        yield
    finally:
        _immediate = outer


@contextlib.contextmanager
def handling_signals(restore: bool = True) -> Iterator[None]:
    """Record SIGINT and SIGTERM instead of the default handlers, for the duration of the block.

    ``restore=False`` (the ``shearband`` process itself) keeps recording after the block, so
    that a signal during the interpreter's exit cannot raise into it either. Outside the main
    thread (where Python cannot install handlers) the block runs unchanged.
    """
    global _received
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    _received = None
    previous = {s: signal.signal(s, _record) for s in _SIGNALS}
    try:
        yield
    finally:
        if restore:
            for s, handler in previous.items():
                signal.signal(s, handler)
            _received = None
