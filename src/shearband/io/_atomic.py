"""Atomic file writes: write a temporary file beside the target, then rename it into place.

A reader never sees a half-written file, and an interrupted run leaves the previous file intact.
Temporary files are named ``.<target name>.shearband-<pid>-<random>.tmp``: they are removed on
any exit the process survives, and one left by a killed process (SIGKILL, a power cut) is removed
by the next write into the same directory. :func:`output_set` writes a command's files together:
all of them appear, or none, and a directory it had to create is removed again on failure.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import re
import signal
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from .. import _interrupt
from ..errors import OutputPathError

__all__ = ["OutputSet", "atomic_path", "check_outdir", "creation_error", "output_set", "remove_stale",
           "write_bytes", "write_json", "write_text"]

_STALE = re.compile(r"^\..+\.shearband-(\d+)-[^.]+\.tmp$")


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's live process
        return True
    return True


def remove_stale(directory: str | Path) -> list[Path]:
    """Remove the temporary files of dead shearband processes from ``directory``; return them."""
    removed = []
    try:
        names = os.listdir(directory)
    except (FileNotFoundError, NotADirectoryError):
        return removed
    for name in names:
        match = _STALE.match(name)
        if match and int(match.group(1)) != os.getpid() and not _alive(int(match.group(1))):
            path = Path(directory) / name
            path.unlink(missing_ok=True)
            removed.append(path)
    return removed


def _temporary(target: Path) -> Path:
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.shearband-{os.getpid()}-", suffix=".tmp",
                               dir=target.parent)
    os.close(fd)
    return Path(tmp)


def _check_targets(targets: list[Path]) -> None:
    """OutputPathError if an output would replace a directory (os.replace refuses it: that
    was an IsADirectoryError traceback after the work, exit 1); checked for the whole set
    before the first rename, so that nothing is published."""
    for target in targets:
        if target.is_dir():
            raise OutputPathError(f"{target}: a directory is where this output file goes; "
                                  "expected a file or nothing there (move it, or use another -o)")


def _publish(tmp: Path, target: Path) -> None:
    # mkstemp makes the file private (0600); give it the mode a plain open() would.
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)
    os.replace(tmp, target)


@contextlib.contextmanager
def atomic_path(target: str | Path) -> Iterator[Path]:
    """Yield a temporary path beside ``target``; on success rename it onto ``target``.

    On an exception (or a pending interrupt, see :mod:`shearband._interrupt`) the temporary file
    is removed and ``target`` is left untouched.
    """
    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    remove_stale(target.parent)
    tmp_path = _temporary(target)
    try:
        yield tmp_path
        _interrupt.check()
        _check_targets([target])
        _publish(tmp_path, target)
    finally:
        tmp_path.unlink(missing_ok=True)


def check_outdir(path: str | Path, option: str = "-o/--outdir") -> Path:
    """``path`` as an output directory, or OutputPathError before any work starts.

    Refused: an empty path, an existing path that is not a directory, and a place where no file
    can be created (the nearest existing ancestor is probed by creating and removing a file,
    which also holds for root and for read-only file systems).
    """
    text = os.fspath(path)
    if not text.strip():
        raise OutputPathError(f"{option} {text!r}: expected a directory path, got an empty one")
    out = Path(text)
    if out.exists() and not out.is_dir():
        raise OutputPathError(f"{option} {text!r}: exists and is not a directory")
    ancestor = out
    while not ancestor.exists():
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        raise OutputPathError(f"{option} {text!r}: {str(ancestor)!r} is a file, not a directory")
    error = creation_error(ancestor)
    if error is not None:
        raise OutputPathError(f"{option} {text!r}: cannot create files in {str(ancestor)!r} "
                              f"({error.strerror}): expected a writable directory")
    return out


def creation_error(directory: Path) -> OSError | None:
    """Why no file can be created in ``directory`` (None: one can), probed by creating and
    removing one: ``os.access`` says yes to root on read-only and pseudo file systems."""
    try:
        fd, probe = tempfile.mkstemp(prefix=".shearband-probe-", dir=directory)
    except OSError as exc:
        return exc
    os.close(fd)
    os.unlink(probe)
    return None


class OutputSet:
    """The files of one command, staged as temporaries in ``outdir`` (see :func:`output_set`)."""

    def __init__(self, outdir: Path):
        self.outdir = outdir
        self.staged: dict[str, Path] = {}
        self.created: list[Path] = []

    def path(self, name: str) -> Path:
        """A temporary path that becomes ``outdir/name`` when the set is committed."""
        if not self.staged:
            missing = []
            d = self.outdir
            while not d.exists():
                missing.append(d)
                d = d.parent
            self.outdir.mkdir(parents=True, exist_ok=True)
            self.created = missing
            remove_stale(self.outdir)
        self.staged[name] = tmp = _temporary(self.outdir / name)
        return tmp

    def text(self, name: str, text: str) -> None:
        self.path(name).write_text(text, encoding="utf-8")

    def bytes(self, name: str, data: bytes) -> None:
        self.path(name).write_bytes(data)

    def json(self, name: str, data: dict[str, Any]) -> None:
        self.text(name, _json_text(data))


@contextlib.contextmanager
def output_set(outdir: str | Path | OutputSet) -> Iterator[OutputSet]:
    """Stage a command's output files; publish them together when the block ends normally.

    Given an OutputSet (the writer of one part of a command's files), the block stages into it.

    Files are written as temporaries inside ``outdir`` (created only when the first file is
    staged). At the end of the block a pending interrupt is raised first; then every file is
    renamed into place (a signal arriving then only sets the flag, so the renames finish). On an
    exception or an interrupt the temporaries are removed, and so are the directories the set
    created, if they are still empty: nothing of the run remains.
    """
    if isinstance(outdir, OutputSet):  # staged into an enclosing set, which commits
        yield outdir
        return
    out = OutputSet(Path(outdir))
    try:
        yield out
        _interrupt.check()
        _check_targets([out.outdir / name for name in out.staged])
        held = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
        try:
            for name, tmp in out.staged.items():
                _publish(tmp, out.outdir / name)
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, held)
    finally:
        for tmp in out.staged.values():
            tmp.unlink(missing_ok=True)
        if any(out.outdir.joinpath(n).exists() for n in out.staged):
            out.created = []
        for d in out.created:
            with contextlib.suppress(OSError):
                d.rmdir()


def write_text(target: str | Path, text: str) -> None:
    """Write ``text`` to ``target`` atomically (UTF-8)."""
    with atomic_path(target) as tmp:
        tmp.write_text(text, encoding="utf-8")


def write_bytes(target: str | Path, data: bytes) -> None:
    """Write ``data`` to ``target`` atomically."""
    with atomic_path(target) as tmp:
        tmp.write_bytes(data)


def _jsonable(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None if math.isnan(value) else ("inf" if value > 0 else "-inf")
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if hasattr(value, "item"):  # numpy scalars
        return _jsonable(value.item())
    return value


def _json_text(data: dict[str, Any]) -> str:
    return json.dumps(_jsonable(data), indent=2, allow_nan=False) + "\n"


def write_json(target: str | Path, data: dict[str, Any]) -> None:
    """Write ``data`` as indented JSON atomically; NaN becomes null, infinities strings."""
    write_text(target, _json_text(data))
