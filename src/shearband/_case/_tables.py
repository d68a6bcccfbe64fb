"""The CSV tables a case names (``[p0] file`` with ``phi,p0``, ``[density] file`` with ``r,phi``)."""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .._text import read_text
from ._keys import Keys

__all__ = ["check_increasing", "read_table"]


def read_table(keys: Keys, section: str, t: dict[str, Any], columns: tuple[str, str],
               base_dir: Path | None) -> tuple[list[float], list[float]]:
    """The two columns of the CSV file ``t["file"]`` (header ``columns``, >= 2 finite rows).

    A relative path is taken relative to ``base_dir``, and ``t["file"]`` is replaced by the
    resolved path. Lines starting with ``#`` are comments. Any path is accepted, so an error
    message may echo the first line of whatever file it names.
    """
    key = f"{section}.file"
    name = t.get("file")
    if not isinstance(name, str):
        raise keys.bad(key, name, f"the path of a CSV file with columns {','.join(columns)}")
    path = Path(name)
    if not path.is_absolute() and base_dir is not None:
        path = base_dir / path
    t["file"] = str(path)
    text = read_text(path, "CSV table", label=f"{keys.source}: {key}: {name!r}")
    try:
        rows = list(csv.reader(io.StringIO(text, newline="")))
    except csv.Error as exc:
        raise keys.bad(key, name, f"a CSV file ({exc})") from None
    rows = [row for row in rows if row and not row[0].lstrip().startswith("#")]
    header = [c.strip() for c in rows[0]] if rows else []
    if header != list(columns):
        raise keys.bad(key, name, f"a header line '{','.join(columns)}' (found {','.join(header)!r})")
    out: list[list[float]] = [[], []]
    for i, row in enumerate(rows[1:], start=2):
        if len(row) != 2:
            raise keys.bad(key, name, f"2 columns in every row (row {i} has {len(row)})")
        for j, cell in enumerate(row):
            try:
                v = float(cell)
            except ValueError:
                v = math.nan
            if not math.isfinite(v):
                raise keys.bad(key, name, f"finite numbers (row {i}, column {columns[j]}: {cell.strip()!r})")
            out[j].append(v)
    if len(out[0]) < 2:
        raise keys.bad(key, name, "at least 2 data rows")
    return out[0], out[1]


def check_increasing(keys: Keys, key: str, name: str, column: str, values: Sequence[float]) -> None:
    """Refuse a table column that is not strictly increasing, naming the first bad row."""
    d = np.diff(values)
    if np.any(d <= 0.0):
        i = int(np.argmax(d <= 0.0)) + 3
        raise keys.bad(key, name, f"column {column} strictly increasing (row {i}: {values[i - 2]!r})")
