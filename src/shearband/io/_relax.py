"""``shearband relax`` outputs: relax.nc (xarray / netCDF) and relax.png."""

from __future__ import annotations

import io
import json
from pathlib import Path
from typing import Any

import numpy as np

from .._case import Case
from .._interrupt import immediate
from .._transient import Transient
from ._atomic import output_set

__all__ = ["relax_dataset", "write_relax"]


def relax_dataset(result: Transient, case: Case) -> Any:
    """The transient as an xarray Dataset: phi, V over (t, r); A, r_half over t; attrs."""
    import xarray as xr

    from .. import __version__

    settings = case.transient
    attrs = {
        "case": case.source,
        "case_data": json.dumps(case.data, sort_keys=True, default=str),
        "version": __version__,
        "method": result.method,
        "status": result.status.name,
        "message": result.message,
        "residual": result.residual,
        "wall_time_s": result.stats.wall_time_s,
    }
    if settings is not None:
        attrs.update(relaxation_time=settings.relaxation_time, cells=settings.cells)
    return xr.Dataset(
        {
            "phi": (("t", "r"), result.phi, {"long_name": "packing fraction"}),
            "V": (("t", "r"), result.V, {"long_name": "velocity", "units": "V0"}),
            "A": ("t", result.A, {"long_name": "rate constant A", "units": "1/tau0"}),
            "r_half": ("t", result.r_half, {"long_name": "radius where V = 1/2", "units": "d_g"}),
        },
        coords={
            "t": ("t", result.t, {"long_name": "time since shearing started", "units": "tau0"}),
            "r": ("r", result.r, {"long_name": "distance from the wall", "units": "d_g"}),
        },
        attrs=attrs,
    )


def write_relax(result: Transient, case: Case, outdir: str | Path) -> list[Path]:
    """Write OUTDIR/relax.nc and OUTDIR/relax.png, each atomically; return the paths."""
    outdir = Path(outdir)
    with immediate():
        ds = relax_dataset(result, case)
        png = plot_relax(result, case)  # rendered before the first file is written
        paths = [outdir / "relax.nc", outdir / "relax.png"]
        with output_set(outdir) as out:
            ds.to_netcdf(out.path("relax.nc"), engine="netcdf4")
            out.bytes("relax.png", png)
    return paths


def plot_relax(result: Transient, case: Case) -> bytes:
    """PNG: snapshots of phi(r) and V(r), and r_half(t)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax_phi, ax_v, ax_r) = plt.subplots(1, 3, figsize=(13, 4), layout="constrained")
    n = len(result.t)
    # Snapshots evenly spaced in the band's progress r_half(t), where the changes are.
    progress = result.r_half - result.r_half[0] if n else np.zeros(0)
    span = progress[-1] if n and progress[-1] != 0.0 else 1.0
    picks = sorted({int(np.argmin(np.abs(progress / span - f)))
                    for f in (0.0, 0.25, 0.5, 0.75, 0.95, 1.0)} | ({n - 1} if n else set()))
    cmap = plt.get_cmap("viridis")
    r_max = float(np.nanmax(result.r_half)) * 3.0 if n else 1.0
    inside = result.r <= r_max
    for j, k in enumerate(picks):
        color = cmap(j / max(len(picks) - 1, 1))
        label = f"t = {result.t[k]:.3g}"
        ax_phi.plot(result.r[inside], result.phi[k, inside], color=color, label=label)
        ax_v.plot(result.r[inside], result.V[k, inside], color=color, label=label)
    ax_phi.set(xlabel="r / d_g", ylabel="phi", title="packing fraction")
    ax_v.set(xlabel="r / d_g", ylabel="V / V0", title="velocity")
    ax_v.legend(fontsize=8, title="tau0")
    ax_r.plot(result.t, result.r_half, "o-", ms=3)
    ax_r.set(xlabel="t / tau0", ylabel="r_half / d_g", title="band half-width r_half(t)")
    model = case.model
    fig.suptitle(f"{Path(case.source).name}: D = {model.dimension:g}, {model.kernel} kernel, "
                 f"transient dilatancy ({result.status.name})")
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110)
    plt.close(fig)
    return buf.getvalue()
