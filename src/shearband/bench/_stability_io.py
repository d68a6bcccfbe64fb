"""Writing the stability map: OUT/stability.csv, one PNG per method, OUT/stability.md."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from ..io import write_bytes, write_text
from ._charts import stability_png
from ._stability import Cell, Grid, cells_csv, panels, summary_markdown

__all__ = ["write_stability"]


def write_stability(cells: Sequence[Cell], grid: Grid, outdir: Path) -> str:
    """Render everything, then write it; return the markdown summary."""
    outdir = Path(outdir)
    summary = summary_markdown(cells)
    pngs = {m: stability_png(m, panels([c for c in cells if c.method == m], grid))
            for m in dict.fromkeys(c.method for c in cells)}
    write_text(outdir / "stability.csv", cells_csv(cells))
    for m, png in pngs.items():
        write_bytes(outdir / f"stability_{m}.png", png)
    write_text(outdir / "stability.md", "# Stability map\n\n" + summary)
    return summary
