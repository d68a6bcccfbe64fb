"""The sweep store's layout: what xarray would write for the coordinates, without xarray."""

import json
import subprocess
import sys

import numpy as np
import xarray as xr

from shearband.study import load_sweep
from shearband.study._store import create_store

MIXED_TYPES = """
    [axes]
    "model.dimension" = [2, 3]
    "model.kernel" = ["flat", "hemisphere"]
    "density.delta_phi" = [0.0, 0.01, 0.03]
    [sweep]
    r = { linspace = [0.0, 30.0, 11] }
    batch_size = 4
    """


def _meta(path, name):
    return {part: json.loads((path / name / part).read_text()) for part in (".zarray", ".zattrs")}


def test_coordinates_and_attributes_are_what_xarray_writes(write_sweep, tmp_path):
    # The reference: xarray's own to_zarr of the same coordinates and attributes.
    sweep = load_sweep(write_sweep(MIXED_TYPES))
    out = tmp_path / "o.zarr"
    create_store(out, sweep)
    attrs = json.loads((out / ".zattrs").read_text())
    ref = xr.Dataset(coords={**{k: np.asarray(v) for k, v in sweep.axes.items()}, "r": sweep.r})
    ref["r"].attrs.update(long_name="distance from the moving wall", units="grain diameters")
    ref.attrs.update(attrs)
    ref.to_zarr(tmp_path / "ref.zarr", mode="w-", consolidated=False, zarr_format=2)
    assert json.loads((tmp_path / "ref.zarr" / ".zattrs").read_text()) == attrs
    assert set(attrs) == {"title", "base_case", "sweep_file", "sweep_hash", "axes",
                          "shearband_version"}
    dtypes = set()
    for name in [*sweep.axes, "r"]:
        assert _meta(out, name) == _meta(tmp_path / "ref.zarr", name), name
        assert (out / name / "0").read_bytes() == (tmp_path / "ref.zarr" / name / "0").read_bytes()
        dtypes.add(_meta(out, name)[".zarray"]["dtype"])
    assert dtypes == {"<i8", "<U10", "<f8"}  # an integer, a string and float axes
    with xr.open_zarr(out) as ds:
        xr.testing.assert_identical(ds.coords.to_dataset(), ref.coords.to_dataset())
        assert int(ds.status.min()) == -1 and not bool(ds.done.any())


def test_a_sweep_on_processes_imports_neither_xarray_nor_dask(write_sweep, tmp_path,
                                                               subprocess_env):
    # xarray (with pandas and dask.array) cost half the command's start-up; a sweep that
    # needs no --netcdf export must not import it.
    path = write_sweep(MIXED_TYPES)
    code = ("import sys; from shearband.study import load_sweep, run_sweep\n"
            "if __name__ == '__main__':\n"
            f"    r = run_sweep(load_sweep({str(path)!r}), {str(tmp_path / 'o.zarr')!r}, "
            "progress=False, processes=2)\n"
            "    assert r.computed == 12, r\n"
            "    print(sorted(m for m in sys.modules if m.split('.')[0] in "
            "('xarray', 'dask', 'pandas')))\n")
    result = subprocess.run([sys.executable, "-c", code], env=subprocess_env,
                            capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "[]"
