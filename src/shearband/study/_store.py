"""The sweep store: one Zarr (format 2) group, created whole, filled region by region.

Creation is atomic: the store is laid out under a temporary name beside ``OUT`` and renamed
onto it when complete, so ``OUT`` is either absent or whole. Its metadata is consolidated at
creation and after every run that writes to it, so ``xr.open_zarr(OUT)`` opens it directly.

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
import os
import shutil
from pathlib import Path
from typing import Any

import numpy as np

from .._text import read_text
from ..errors import DataFileError
from ..io._atomic import creation_error
from ..numerics._batch import STATUSES
from ..solvers import METHODS
from ._spec import Sweep, chunk_shape

__all__ = ["FLOAT_VARS", "RegionWriter", "check_netcdf_target", "consolidate", "create_store",
           "export_netcdf", "open_store"]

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
    """Create the store at ``path`` with the full shape: values NaN, codes -1, done False.

    It is laid out under ``.NAME.creating`` beside ``path`` (a leftover of a killed creation is
    replaced) and renamed onto ``path`` once whole. A failure to write is a DataFileError.
    """
    tmp = path.with_name(f".{path.name}.creating")
    try:
        shutil.rmtree(tmp, ignore_errors=True)
        _lay_out(tmp, sweep)
        consolidate(tmp)
        os.rename(tmp, path)
    except OSError as exc:
        shutil.rmtree(tmp, ignore_errors=True)
        raise DataFileError(f"{path}: cannot create the sweep store ({exc.strerror or exc})"
                            ) from None


def _lay_out(path: Path, sweep: Sweep) -> None:
    """The group, its coordinates and its (empty) variables, through zarr alone.

    The coordinates are what ``xarray.Dataset.to_zarr`` writes for them (one chunk each,
    zarr's default compressor, NaN the fill value of a float, none of the others,
    ``_ARRAY_DIMENSIONS`` their own name; ``tests/study/test_store.py`` checks it against
    xarray), without importing xarray: its import (pandas, and dask.array, which it loads to
    check for duck arrays) cost 0.5 s of the command's 1.1 s start-up.
    """
    import zarr

    from .. import __version__

    dims = list(sweep.axes)
    shape = sweep.shape
    chunks = chunk_shape(shape, sweep.batch_size)
    group = zarr.open_group(path, mode="w-", zarr_format=2)
    group.attrs.update(
        title=f"shearband sweep {Path(sweep.source).name}",
        base_case=sweep.base_text,
        sweep_file=read_text(sweep.source, "sweep file")
        if Path(sweep.source).is_file() else "",
        sweep_hash=sweep.spec_hash(),
        axes=json.dumps(list(sweep.axes)),
        shearband_version=__version__,
    )
    coords = {key: np.asarray(values) for key, values in sweep.axes.items()}
    coords["r"] = np.asarray(sweep.r)
    coord_attrs = {"r": {"long_name": "distance from the moving wall", "units": "grain diameters"}}
    for name, values in coords.items():
        array = group.create_array(
            name, shape=values.shape, chunks=values.shape, dtype=values.dtype,
            fill_value=np.nan if values.dtype.kind == "f" else None,
            attributes={**coord_attrs.get(name, {}), "_ARRAY_DIMENSIONS": [name]})
        array[...] = values
    names = _method_names()
    attrs: dict[str, dict[str, Any]] = {
        name: {"long_name": long_name, "units": units}
        for name, (long_name, units) in UNITS.items()}
    attrs["status"] = dict(
        flag_values=[-1, *range(len(STATUSES))],
        flag_meanings=" ".join(["not_computed", *(s.name for s in STATUSES)]),
        legend=json.dumps({"-1": "not computed yet",
                           **{str(i): f"{s.name}: {s.value}" for i, s in enumerate(STATUSES)}}),
    )
    attrs["method"] = dict(flag_values=[-1, *range(len(names))],
                           flag_meanings=" ".join(["none", *names]))
    attrs["nodes"] = dict(long_name="radial nodes (or grid points) the method used")
    attrs["done"] = dict(long_name="the point is finished (written after its values)")
    nr = len(sweep.r)
    for name in FLOAT_VARS:
        group.create_array(name, shape=shape, chunks=chunks, dtype="float64", fill_value=np.nan,
                           attributes={"_ARRAY_DIMENSIONS": dims, **attrs[name]})
    for name in PROFILE_VARS:
        group.create_array(name, shape=(*shape, nr), chunks=(*chunks, nr), dtype="float64",
                           fill_value=np.nan,
                           attributes={"_ARRAY_DIMENSIONS": [*dims, "r"], **attrs[name]})
    # The codes and the done mask get no fill value (xarray would mask it as missing): they
    # are written whole at creation, -1 and False.
    for name, (dtype, value) in {**{n: (d, -1) for n, d in CODE_VARS.items()},
                                 "done": (np.bool_, False)}.items():
        array = group.create_array(name, shape=shape, chunks=chunks, dtype=dtype,
                                   fill_value=None,
                                   attributes={"_ARRAY_DIMENSIONS": dims, **attrs[name]})
        array[...] = np.full(shape, value, dtype=dtype)


def consolidate(path: Path) -> None:
    """Write the consolidated metadata xarray looks for first."""
    import zarr

    zarr.consolidate_metadata(str(path), zarr_format=2)


def open_store(path: Path, sweep: Sweep) -> np.ndarray | None:
    """Check that the store at ``path`` holds ``sweep``; return its done mask, or None when it
    is an unfinished creation of this same sweep (no point done: :func:`run_sweep` lays it out
    again)."""
    import zarr

    try:  # the metadata on disk, not a consolidated copy of it that may be stale
        group = zarr.open_group(path, mode="r", zarr_format=2, use_consolidated=False)
        stored = group.attrs.get("sweep_hash")
    except Exception as exc:  # any unreadable store: say so in one line
        raise DataFileError(f"{path}: not a shearband sweep store ({exc})") from None
    expected = sweep.spec_hash()
    if stored is None:
        raise DataFileError(f"{path}: not a shearband sweep store (no sweep_hash attribute)")
    if stored != expected:
        raise DataFileError(
            f"{path}: created from a different sweep (spec hash {str(stored)[:12]} != "
            f"{expected[:12]} for {sweep.source}, which covers the base case, the axes, the r "
            "grid, the batch size and the contents of every table file); refusing to resume: "
            "use a new -o path"
        )
    names = (*FLOAT_VARS, *PROFILE_VARS, *CODE_VARS, "done")
    done: np.ndarray | None = None
    try:  # a variable missing or unreadable: the creation did not finish
        done = np.asarray(group["done"][...], dtype=bool)
        complete = all(group[name].shape[:len(sweep.shape)] == sweep.shape for name in names)
    except Exception:
        complete = False
    if not complete:
        if done is not None and done.any():
            raise DataFileError(f"{path}: damaged sweep store: some variables are missing or "
                                "misshapen while points are marked done; use a new -o path")
        return None
    if done.shape != sweep.shape:
        raise DataFileError(f"{path}: shape {done.shape} != the sweep's {sweep.shape}")
    return done


class RegionWriter:
    """Writes finished batches into their regions through zarr's asynchronous API, the values
    first and ``done`` last (so a killed process never leaves unfinished work marked done).

    The nine value arrays of a batch are written by one ``asyncio.gather`` of their
    ``AsyncArray.setitem`` calls, then ``done``. zarr costs about 1 ms of CPU per chunk through
    its synchronous API, which hands each write to its event-loop thread and back; gathered, the
    writes share those hand-offs and overlap their encoding and file I/O: 3.4 instead of 6.1 us
    of CPU per point at 2048 points per batch, 1.3 instead of 2.2 at 8192 (measured, V and phi
    at 31 radii). The event loop is this writer's own, on a thread of its own (so that a caller
    inside a running loop, a notebook, can use it too). Use it as a context manager.
    """

    def __init__(self, path: Path):
        import asyncio
        from concurrent.futures import ThreadPoolExecutor

        self._thread = ThreadPoolExecutor(1, thread_name_prefix="sweep-write")
        self._runner = asyncio.Runner()
        try:
            self.arrays, self.method_code = self._run(self._open(path))
        except BaseException:
            self.close()
            raise

    def _run(self, coro: Any) -> Any:
        return self._thread.submit(self._runner.run, coro).result()

    @staticmethod
    async def _open(path: Path) -> tuple[dict[str, Any], dict[str, int]]:
        import zarr.api.asynchronous as zarr_async

        group = await zarr_async.open_group(str(path), mode="r+", zarr_format=2)
        arrays = {name: await group.getitem(name)
                  for name in (*FLOAT_VARS, *PROFILE_VARS, *CODE_VARS, "done")}
        # The store's own method legend: a store made by another version may order them
        # differently from METHODS.
        legend = arrays["method"].attrs.get("flag_meanings", "").split()[1:]
        return arrays, {name: i for i, name in enumerate(legend)}

    def close(self) -> None:
        """Close the event loop and its thread."""
        self._thread.submit(self._runner.close).result()
        self._thread.shutdown()

    def __enter__(self) -> RegionWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def write(self, region: tuple[slice, ...], values: dict[str, Any]) -> None:
        """Write the arrays of one batch (:func:`~shearband.study._engine.run_job`)."""
        codes = np.array([self.method_code[m] for m in values["method_names"]], dtype=np.int8)
        self._run(self._write(region, {**values, "method": codes[values["method_index"]]}))

    async def _write(self, region: tuple[slice, ...], values: dict[str, Any]) -> None:
        import asyncio

        await asyncio.gather(*(self.arrays[name].setitem(region, values[name])
                               for name in (*FLOAT_VARS, *PROFILE_VARS, *CODE_VARS)))
        await self.arrays["done"].setitem(region, np.ones(values["A"].shape, dtype=bool))


def check_netcdf_target(target: Path, sweep: Sweep) -> None:
    """Before a sweep runs: ``target`` can be written, and is not a file that would be lost.

    An existing file is replaced only when it is an export of this same sweep (its
    ``sweep_hash`` attribute matches); its directory must exist and be writable. Writability
    is probed by creating and removing a file there, as the export does (``os.access`` says yes
    to root on a read-only or pseudo file system, and the export then failed after the sweep).
    """
    parent = target.parent
    if not parent.is_dir():
        raise DataFileError(f"{target}: --netcdf: the directory {str(parent)!r} does not exist "
                            "or is not writable")
    error = creation_error(parent)
    if error is not None:
        raise DataFileError(f"{target}: --netcdf: the directory {str(parent)!r} does not exist "
                            f"or is not writable ({error.strerror})")
    if target.is_dir():
        raise DataFileError(f"{target}: --netcdf: a directory, expected a netCDF file path")
    if target.exists():
        if _netcdf_hash(target) != sweep.spec_hash():
            raise DataFileError(f"{target}: --netcdf: the file exists and is not an export of "
                                "this sweep; remove it or choose another path")
        if not os.access(target, os.W_OK):
            raise DataFileError(f"{target}: --netcdf: the file is not writable")


def _netcdf_hash(path: Path) -> str | None:
    """The ``sweep_hash`` attribute of a netCDF file, or None if it is not one or has none."""
    import netCDF4

    try:
        with netCDF4.Dataset(path, "r") as nc:
            return str(nc.getncattr("sweep_hash"))
    except (OSError, AttributeError, UnicodeError):
        return None


def export_netcdf(store: Path, target: Path) -> None:
    """Write the store as a netCDF4 file, atomically."""
    import xarray as xr

    from ..io import atomic_path

    with xr.open_zarr(store) as ds, atomic_path(target) as tmp:
        ds.load().to_netcdf(tmp, engine="netcdf4")


def status_names() -> dict[int, str]:
    """Code -> status name, -1 included."""
    return {-1: "not_computed", **{i: s.name for i, s in enumerate(STATUSES)}}
