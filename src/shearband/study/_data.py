"""Measured velocity profiles: CSV with columns ``r,V`` or ``r,V,sigma``.

r in grain diameters (>= 0, strictly increasing), V in wall speeds (any finite number: noisy V
slightly outside [0, 1] is data), sigma the standard deviation of V (> 0). Lines starting
with ``#`` are comments. Every problem is a one-line :class:`~shearband.errors.DataFileError`
naming the file, the row (1-based, as an editor shows it) and the column.
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .._case._sections import MAX_RADIUS
from .._text import read_text
from ..errors import DataFileError

__all__ = ["Measured", "load_measured"]

HEADERS = (["r", "V"], ["r", "V", "sigma"])


@dataclass(frozen=True)
class Measured:
    """A measured profile: r (d_g), V (V0) and sigma (V0) or None when not given."""

    source: str
    r: np.ndarray
    V: np.ndarray
    sigma: np.ndarray | None


def load_measured(path: str | Path) -> Measured:
    """Read and validate the measured profile at ``path``."""
    path = Path(path)
    text = read_text(path, "data file", error=DataFileError)
    try:
        lines = list(enumerate(csv.reader(io.StringIO(text, newline="")), start=1))
    except csv.Error as exc:
        raise DataFileError(f"{path}: not a CSV file ({exc})") from None
    lines = [(i, row) for i, row in lines if row and not row[0].lstrip().startswith("#")]
    if not lines:
        raise DataFileError(f"{path}: empty; expected a header line 'r,V' or 'r,V,sigma'")
    line0, header = lines[0]
    header = [c.strip() for c in header]
    if header not in HEADERS:
        raise DataFileError(f"{path}: row {line0}: header {','.join(header)!r}: expected "
                            "'r,V' or 'r,V,sigma'")
    table = []
    for i, row in lines[1:]:
        if len(row) != len(header):
            raise DataFileError(f"{path}: row {i}: {len(row)} columns, expected {len(header)} "
                                f"({','.join(header)})")
        values = []
        for column, cell in zip(header, row, strict=True):
            try:
                v = float(cell)
            except ValueError:
                v = math.nan
            if not math.isfinite(v):
                raise DataFileError(f"{path}: row {i}, column {column}: {cell.strip()!r}: "
                                    "expected a finite number")
            values.append(v)
        r, _, *sigma = values
        if not 0.0 <= r <= MAX_RADIUS:  # as [output] r: beyond it the fit warned and went on
            raise DataFileError(f"{path}: row {i}, column r: {r!r}: expected 0 <= r <= "
                                f"{MAX_RADIUS:g} (grain diameters from the wall)")
        if table and r <= table[-1][1][0]:
            raise DataFileError(f"{path}: row {i}, column r: {r!r}: expected r strictly "
                                f"increasing (row {table[-1][0]} has r = {table[-1][1][0]!r})")
        if sigma and sigma[0] <= 0.0:
            raise DataFileError(f"{path}: row {i}, column sigma: {sigma[0]!r}: expected "
                                "sigma > 0")
        table.append((i, values))
    if not table:
        raise DataFileError(f"{path}: no data rows after the header")
    data = np.array([v for _, v in table])
    return Measured(source=str(path), r=data[:, 0], V=data[:, 1],
                    sigma=data[:, 2] if data.shape[1] == 3 else None)
