"""``shearband continue`` outputs: branch.csv, branch.json and branch.png, each written atomically."""

from __future__ import annotations

import csv
import io
from pathlib import Path
from typing import Any

import numpy as np

from .._continuation import Branch
from ._atomic import write_bytes, write_json, write_text
from ._figure import png_bytes

__all__ = ["branch_csv", "branch_summary", "plot_branch", "write_branch"]


def branch_csv(branch: Branch) -> str:
    """value,A,r_half,r_1e,phi_wall,status[,stable]: one row per point, in branch order."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    stable = branch.stable
    writer.writerow(["value", "A", "r_half", "r_1e", "phi_wall", "status", *(["stable"] if stable is not None else [])])
    for i in range(len(branch.value)):
        row = [repr(float(getattr(branch, c)[i])) for c in ("value", "A", "r_half", "r_1e", "phi_wall")]
        row.append(branch.status[i])
        if stable is not None:
            row.append("true" if stable[i] else "false")
        writer.writerow(row)
    return buf.getvalue()


def branch_summary(branch: Branch) -> dict[str, Any]:
    """The case, the key, the folds as {value, A}, the end, the settings and the step statistics."""
    from .. import __version__

    case = branch.case
    return {
        "case": case.source,
        "case_data": case.data,
        "key": branch.key,
        "start": branch.start,
        "to": branch.to,
        "folds": [{"value": f.value, "A": f.A, "located": f.located} for f in branch.folds],
        "end": branch.end.name,
        "success": branch.success,
        "message": branch.message,
        "points": len(branch.value),
        "settings": branch.settings,
        "stats": branch.stats,
        "version": __version__,
    }


def plot_branch(branch: Branch) -> bytes:
    """PNG: A and r_half against the parameter, folds marked, unstable parts dashed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4), layout="constrained")
    stable = branch.stable
    for ax, name, label in ((axes[0], "A", "A / (1/tau0)"), (axes[1], "r_half", "r_half / d_g")):
        y = getattr(branch, name)
        if stable is None:
            ax.plot(branch.value, y, "-o", ms=3, color="C0")
        else:
            # Segments between consecutive points, dashed where either end is unstable.
            for i in range(len(y) - 1):
                both = bool(stable[i] and stable[i + 1])
                ax.plot(branch.value[i:i + 2], y[i:i + 2], "-" if both else "--", color="C0")
            ax.plot(branch.value, y, "o", ms=3, color="C0")
        folds = np.array([s.startswith("fold") for s in branch.status], dtype=bool)
        if folds.any():
            ax.plot(branch.value[folds], y[folds], "x", ms=10, mew=2, color="C3", label="fold")
            ax.legend()
        ax.set(xlabel=branch.key, ylabel=label)
    axes[0].set_title("rate constant A" + (" (dashed: unstable)" if stable is not None else ""))
    axes[1].set_title("band half-width r_half")
    model = branch.case.model
    fig.suptitle(f"{Path(branch.case.source).name}: D = {model.dimension:g}, {model.kernel} kernel, "
                 f"branch in {branch.key} ({branch.end.name})")
    return png_bytes(fig)


def write_branch(branch: Branch, outdir: str | Path) -> list[Path]:
    """Write OUTDIR/branch.csv, branch.json and branch.png atomically; return the paths."""
    outdir = Path(outdir)
    png = plot_branch(branch)  # rendered before the first file is written
    paths = [outdir / "branch.csv", outdir / "branch.json", outdir / "branch.png"]
    write_text(paths[0], branch_csv(branch))
    write_json(paths[1], branch_summary(branch))
    write_bytes(paths[2], png)
    return paths
