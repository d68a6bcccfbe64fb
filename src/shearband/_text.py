"""The one reader of input text files: case files, sweep files and CSV tables.

Every input file goes through :func:`read_text`, so that all of them share one set of rules:

- at most :func:`max_input_bytes` bytes are read (default 64 MiB; the environment variable
  ``SHEARBAND_MAX_INPUT_BYTES`` raises or lowers it), so ``/dev/zero`` or a huge file named by
  mistake fails at once instead of filling the memory;
- the bytes must be UTF-8 text; a leading UTF-8 byte-order mark (as some editors write) is dropped;
- every failure is one line naming the file: a :class:`~shearband.errors.CaseFileError` for
  case and sweep files (and the tables they name), a :class:`~shearband.errors.DataFileError`
  for measured data.
"""

from __future__ import annotations

import codecs
import os
import tomllib
from pathlib import Path
from typing import Any

from .errors import CaseFileError, DataFileError

__all__ = ["DEFAULT_MAX_INPUT_BYTES", "load_toml", "max_input_bytes", "read_text"]

DEFAULT_MAX_INPUT_BYTES = 64 * 2**20
ENV_MAX_INPUT_BYTES = "SHEARBAND_MAX_INPUT_BYTES"


def max_input_bytes() -> int:
    """The size cap of an input file in bytes: ``SHEARBAND_MAX_INPUT_BYTES`` or 64 MiB."""
    text = os.environ.get(ENV_MAX_INPUT_BYTES)
    if text is None:
        return DEFAULT_MAX_INPUT_BYTES
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise CaseFileError(f"{ENV_MAX_INPUT_BYTES} = {text!r}: expected a positive integer (bytes)")
    return value


def read_text(path: str | Path, what: str, *, error: type[CaseFileError | DataFileError] = CaseFileError,
              label: str | None = None) -> str:
    """The UTF-8 text of the file at ``path`` (``what`` names it in messages: "case file", ...).

    Reads at most :func:`max_input_bytes` + 1 bytes. Raises ``error`` with a one-line message
    starting with ``label`` (default: the path) when the file cannot be read, is larger than the
    cap, or is not UTF-8 text: ``"FILE: not UTF-8 text (byte 0xff at offset 3)"``, the offset
    counted in bytes from the start of the file.
    """
    label = str(path) if label is None else label
    cap = max_input_bytes()
    try:
        with open(path, "rb") as fh:
            data = fh.read(cap + 1)
    except OSError as exc:
        raise _error(error, f"{label}: cannot read the {what} ({exc.strerror or exc})", label) from None
    if len(data) > cap:
        raise _error(error, f"{label}: larger than {cap} bytes, the size limit of a {what} "
                     f"(set {ENV_MAX_INPUT_BYTES} to raise it)", label)
    skip = len(codecs.BOM_UTF8) if data.startswith(codecs.BOM_UTF8) else 0
    try:
        return data[skip:].decode("utf-8")
    except UnicodeDecodeError as exc:
        offset = skip + exc.start
        raise _error(error, f"{label}: not UTF-8 text (byte 0x{data[offset]:02x} at offset {offset})",
                     label) from None


def load_toml(path: str | Path, what: str) -> tuple[dict[str, Any], str]:
    """The parsed TOML tables of the file at ``path`` and its text (read by :func:`read_text`).

    Any TOML the standard parser refuses is a one-line :class:`CaseFileError`: a syntax error,
    an integer too long to convert (over 4300 digits) or arrays nested past the recursion limit.
    """
    text = read_text(path, what)
    try:
        return tomllib.loads(text), text
    except tomllib.TOMLDecodeError as exc:
        raise CaseFileError(f"{path}: not valid TOML: {exc}", file=str(path)) from None
    except ValueError as exc:  # int("1" * 5000): Python's integer string-conversion limit
        raise CaseFileError(f"{path}: not valid TOML: {exc}".split(";")[0], file=str(path)) from None
    except RecursionError:
        raise CaseFileError(f"{path}: not valid TOML: arrays or tables nested too deeply",
                            file=str(path)) from None


def _error(error: type[CaseFileError | DataFileError], message: str, label: str) -> Exception:
    return error(message, file=label) if error is CaseFileError else error(message)
