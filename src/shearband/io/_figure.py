"""Rendering a matplotlib figure to PNG bytes (so that the file can be written atomically)."""

from __future__ import annotations

import io
from typing import Any


def png_bytes(fig: Any, dpi: int = 110) -> bytes:
    """The figure as PNG bytes; the figure is closed."""
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    plt.close(fig)
    return buf.getvalue()
