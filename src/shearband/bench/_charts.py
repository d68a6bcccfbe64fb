"""Charts of the benchmark stage, rendered to PNG bytes (matplotlib, Agg)."""

from __future__ import annotations

import io
import math
from collections.abc import Sequence

import numpy as np

__all__ = ["ERROR_FLOOR", "convergence_png", "stability_png", "work_precision_png"]

#: Errors below this (exact zeros included) are drawn at it: a log axis has no zero.
ERROR_FLOOR = 1e-17


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    _pyplot().close(fig)
    return buf.getvalue()


def work_precision_png(title: str, points: Sequence) -> bytes:
    """Log error (x) against log warm time (y), one line per method; A and V in two panels.

    A failed run (exception or non-success status) is a red x on the top edge at its error
    (at the right edge when it has none); points on the Pareto front are ringed.
    """
    plt = _pyplot()
    from matplotlib.transforms import blended_transform_factory

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.6), sharey=True, layout="constrained")
    methods = list(dict.fromkeys(p.method for p in points if p.ran))
    colors = {m: f"C{i}" for i, m in enumerate(methods)}
    for ax, attr, label in ((axes[0], "error_A", "|A / A_ref - 1|"),
                            (axes[1], "error_V", "max |V - V_ref| on 100 points")):
        for m in methods:
            ok = sorted((p for p in points if p.method == m and p.success), key=lambda p: p.value)
            if ok:
                x = [max(getattr(p, attr), ERROR_FLOOR) for p in ok]
                y = [p.time_s for p in ok]
                ax.loglog(x, y, "o-", color=colors[m], label=m, ms=4)
                front = [(xi, yi) for xi, yi, p in zip(x, y, ok, strict=True) if p.on_front]
                if front:
                    ax.loglog(*zip(*front, strict=True), "o", mfc="none", mec="k", ms=8)
        ax.set_xlabel(label)
        ax.grid(True, which="major", alpha=0.3)
        ax.invert_xaxis()  # more accurate to the right, as in SciML's diagrams
        failed = [p for p in points if p.ran and not p.success]
        if failed:
            lo, hi = ax.get_xlim()
            edge = min(lo, hi)
            trans = blended_transform_factory(ax.transData, ax.transAxes)
            for p in failed:
                e = getattr(p, attr)
                x = max(e, ERROR_FLOOR) if math.isfinite(e) else max(lo, hi)
                x = min(max(x, edge), max(lo, hi))
                ax.plot([x], [0.97], "x", color="red", ms=9, mew=2, transform=trans, clip_on=False)
                ax.annotate(p.method, (x, 0.97), xycoords=trans, xytext=(3, -10),
                            textcoords="offset points", fontsize=6, color="red")
            ax.plot([], [], "x", color="red", mew=2, label="failed run")
    axes[0].set_ylabel("warm time per solve (s)")
    axes[1].legend(fontsize=8, loc="lower left")
    fig.suptitle(title)
    return _png(fig)


def convergence_png(title: str, x: np.ndarray, changes: np.ndarray, estimates: np.ndarray,
                    xlabel: str, logx: bool) -> bytes:
    """Max change of V against the finest run, and the error estimate, along the refinement."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.5, 4.2), layout="constrained")
    plot = ax.loglog if logx else ax.semilogy
    plot(x[:-1], np.maximum(changes[:-1], ERROR_FLOOR), "o-", label="max |V - V_finest|")
    est = np.where(np.isfinite(estimates), estimates, np.nan)
    plot(x, np.maximum(est, ERROR_FLOOR), "s--", label="error estimate")
    ax.set_xlabel(xlabel)
    ax.set_ylabel("wall speeds / relative")
    ax.grid(True, alpha=0.3)
    ax.legend()
    ax.set_title(title, fontsize=9)
    return _png(fig)


#: Cell classes of the stability map and their colours.
CLASS_COLORS = {"correct": "#2ca02c", "reported failure": "#ff9f1c", "silently wrong": "#d62728",
                "unchecked": "#9e9e9e"}


def stability_png(method: str, panels: dict[str, tuple[list[str], list[str], list[list[str]]]]) -> bytes:
    """One image per panel (a D and kernel, maybe a rate_scale): rows p0, columns delta_phi,
    colour = cell class. ``panels`` maps a title to (row labels, column labels, classes)."""
    plt = _pyplot()
    from matplotlib.colors import ListedColormap
    from matplotlib.patches import Patch

    names = list(CLASS_COLORS)
    cmap = ListedColormap([CLASS_COLORS[n] for n in names])
    n = len(panels)
    cols = min(n, 3)
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(3.4 * cols, 2.8 * rows + 0.6), squeeze=False,
                             layout="constrained")
    for ax in axes.flat[n:]:
        ax.set_visible(False)
    for ax, (title, (rlab, clab, classes)) in zip(axes.flat, panels.items(), strict=False):
        codes = np.array([[names.index(c) for c in row] for row in classes])
        ax.imshow(codes, cmap=cmap, vmin=-0.5, vmax=len(names) - 0.5, aspect="auto")
        ax.set_xticks(range(len(clab)), clab, fontsize=7)
        ax.set_yticks(range(len(rlab)), rlab, fontsize=7)
        ax.set_xlabel("delta_phi", fontsize=7)
        ax.set_ylabel("p0", fontsize=7)
        ax.set_title(title, fontsize=8)
    fig.legend(handles=[Patch(color=CLASS_COLORS[c], label=c) for c in names], loc="outside lower center",
               ncols=len(names), fontsize=8)
    fig.suptitle(f"stability map: {method}")
    return _png(fig)
