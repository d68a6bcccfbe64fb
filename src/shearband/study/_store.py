"""The sweep store: one Zarr (format 2) group, created whole, filled region by region.

Layout (xarray reads it with ``xr.open_zarr``): one dimension per axis, named by its dotted key,
with the axis values as coordinate, plus ``r`` for the profiles.

- ``A``, ``r_half``, ``r_1e``, ``error_estimate`` (float64), ``V``, ``phi`` (float64, with ``r``):
  NaN until computed (the Zarr fill value; unwritten chunks take no space).
- ``status`` (int8): a code of :data:`~shearband.numerics._batch.STATUSES`, -1 = not computed;
  the CF attributes ``flag_values``/``flag_meanings`` and ``legend`` give names and messages.
- ``method`` (int8): index into the attribute ``flag_meanings`` (the method names), -1 = none.
- ``nodes`` (int32): the resolution the method used (radial nodes), -1 = none.
- ``done`` (bool): the point is finished. It is written after the point's values, so a process
  killed between two writes never leaves unfinished work marked done.

Attributes: ``base_case`` (TOML text), ``sweep_file``, ``sweep_hash``, ``axes`` (the dotted keys,
in order), ``shearband_version``. Each batch is one chunk, so a region write rewrites whole
chunks (the local store replaces a chunk file atomically).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import DataFileError
from ..numerics._batch import STATUSES
from ..solvers import METHODS
from ._spec import Sweep, chunk_shape

__all__ = ["FLOAT_VARS", "RegionWriter", "create_store", "export_netcdf", "open_store"]

FLOAT_VARS = ("A", "r_half", "r_1e", "error_estimate")
PROFILE_VARS = ("V", "phi")
CODE_VARS = {"status": np.int8, "method": np.int8, "nodes": np.int32}
UNITS = {
    "A": ("rate constant A = 1 / Integral K dr", "1"),
    "r_half": ("radius where V = 1/2", "grain diameters"),
    "r_1e": ("radius where V = 1/e", "grain diameters"),
    "error_estimate": ("the method's error estimate of V and A", "1"),
    "V": ("velocity", "wall speed V0"),
    "phi": ("packing fraction", "1"),
}


def _method_names() -> list[str]:
    return list(METHODS)


def create_store(path: Path, sweep: Sweep) -> None:
    """Create the store at ``path`` with the full shape: values NaN, codes -1, done False."""
    import dask.array as da
    import xarray as xr

    from .. import __version__

    dims = tuple(sweep.axes)
    shape = sweep.shape
    chunks = chunk_shape(shape, sweep.batch_size)
    nr = len(sweep.r)
    variables: dict[str, Any] = {}
    for name in FLOAT_VARS:
        variables[name] = (dims, da.full(shape, np.nan, chunks=chunks))
    for name in PROFILE_VARS:
        variables[name] = ((*dims, "r"), da.full((*shape, nr), np.nan, chunks=(*chunks, nr)))
    for name, dtype in CODE_VARS.items():
        variables[name] = (dims, da.full(shape, -1, dtype=dtype, chunks=chunks))
    variables["done"] = (dims, da.zeros(shape, dtype=bool, chunks=chunks))
    coords = {key: np.asarray(values) for key, values in sweep.axes.items()}
    coords["r"] = sweep.r
    ds = xr.Dataset(variables, coords=coords)
    for name, (long_name, units) in UNITS.items():
        ds[name].attrs.update(long_name=long_name, units=units)
    ds["r"].attrs.update(long_name="distance from the moving wall", units="grain diameters")
    ds["status"].attrs.update(
        flag_values=[-1, *range(len(STATUSES))],
        flag_meanings=" ".join(["not_computed", *(s.name for s in STATUSES)]),
        legend=json.dumps({"-1": "not computed yet",
                           **{str(i): f"{s.name}: {s.value}" for i, s in enumerate(STATUSES)}}),
    )
    names = _method_names()
    ds["method"].attrs.update(flag_values=[-1, *range(len(names))],
                              flag_meanings=" ".join(["none", *names]))
    ds["nodes"].attrs.update(long_name="radial nodes (or grid points) the method used")
    ds["done"].attrs.update(long_name="the point is finished (written after its values)")
    ds.attrs.update(
        title=f"shearband sweep {Path(sweep.source).name}",
        base_case=sweep.base_text,
        sweep_file=Path(sweep.source).read_text(encoding="utf-8")
        if Path(sweep.source).is_file() else "",
        sweep_hash=sweep.spec_hash(),
        axes=json.dumps(list(sweep.axes)),
        shearband_version=__version__,
    )
    # Only metadata and the small code arrays are written now: the dask arrays stay lazy.
    ds.to_zarr(path, mode="w-", compute=False, consolidated=False, zarr_format=2)
    # compute=False skips every variable; the codes and the done mask must exist on disk
    # (their fill value is not -1/False), so they are written whole here.
    import zarr

    group = zarr.open_group(path, mode="r+", zarr_format=2)
    for name, dtype in CODE_VARS.items():
        group[name][...] = np.full(shape, -1, dtype=dtype)
    group["done"][...] = np.zeros(shape, dtype=bool)


def open_store(path: Path, sweep: Sweep) -> np.ndarray:
    """Check that the store at ``path`` holds ``sweep``; return its done mask."""
    import zarr

    try:
        group = zarr.open_group(path, mode="r", zarr_format=2)
        stored = group.attrs.get("sweep_hash")
        done = np.asarray(group["done"][...], dtype=bool)
    except Exception as exc:  # any unreadable store: say so in one line
        raise DataFileError(f"{path}: not a shearband sweep store ({exc})") from None
    expected = sweep.spec_hash()
    if stored != expected:
        raise DataFileError(
            f"{path}: created from a different sweep (spec hash {str(stored)[:12]} != "
            f"{expected[:12]} for {sweep.source}); refusing to resume: use a new -o path"
        )
    if done.shape != sweep.shape:
        raise DataFileError(f"{path}: shape {done.shape} != the sweep's {sweep.shape}")
    return done


class RegionWriter:
    """Writes finished batches into their regions: the values concurrently (one thread per
    variable: each write is mostly waiting on zarr's event loop), then, once they are all on
    disk, ``done``. :meth:`submit` does it in the background, one batch after the other. Use as
    a context manager (it owns the threads)."""

    def __init__(self, path: Path):
        from concurrent.futures import ThreadPoolExecutor

        import zarr

        self.group = zarr.open_group(path, mode="r+", zarr_format=2)
        self.method_code = {name: i for i, name in enumerate(self.group["method"].attrs.get(
            "flag_meanings", "").split()[1:])}
        self.arrays = {name: self.group[name] for name in
                       (*FLOAT_VARS, *PROFILE_VARS, *CODE_VARS, "done")}
        self.pool = ThreadPoolExecutor(len(self.arrays) - 1, thread_name_prefix="sweep-write")
        self.sequencer = ThreadPoolExecutor(1, thread_name_prefix="sweep-batch")

    def __enter__(self) -> RegionWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.sequencer.shutdown(wait=True)
        self.pool.shutdown(wait=True)

    def submit(self, region: tuple[slice, ...], values: dict[str, np.ndarray]) -> Any:
        """:meth:`write` in the background, batches in order; returns its future."""
        return self.sequencer.submit(self.write, region, values)

    def write(self, region: tuple[slice, ...], values: dict[str, np.ndarray]) -> None:
        methods = values["method_names"]
        codes = np.array([self.method_code[m] for m in methods], dtype=np.int8)
        values = {**values, "method": codes[values["method_index"]]}
        futures = [self.pool.submit(self.arrays[name].__setitem__, region, values[name])
                   for name in (*FLOAT_VARS, *PROFILE_VARS, *CODE_VARS)]
        for future in futures:
            future.result()  # re-raises a failed write before done is touched
        self.arrays["done"][region] = np.ones(values["A"].shape, dtype=bool)


def export_netcdf(store: Path, target: Path) -> None:
    """Write the store as a netCDF4 file, atomically."""
    import xarray as xr

    from ..io import atomic_path

    with xr.open_zarr(store, consolidated=False) as ds, atomic_path(target) as tmp:
        ds.load().to_netcdf(tmp, engine="netcdf4")


def status_names() -> dict[int, str]:
    """Code -> status name, -1 included."""
    return {-1: "not_computed", **{i: s.name for i, s in enumerate(STATUSES)}}
