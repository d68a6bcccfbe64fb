"""The store's chunk files: what zarr itself would write, read back by zarr and xarray."""

import numpy as np
import pytest
import zarr

from shearband.study._store import ChunkFiles


@pytest.mark.parametrize("dtype, fill", [("float64", np.nan), ("int8", None), ("int32", None),
                                         ("bool", None)])
def test_chunk_files_read_back_as_zarr_writes_them(tmp_path, rng, dtype, fill):
    # A (5, 7, 3) array in (2, 7, 3) chunks: the last chunk along axis 0 is an edge chunk,
    # and the trailing axis (like r for V and phi) is taken whole.
    shape, chunks = (5, 7, 3), (2, 7, 3)
    values = (rng.normal(size=shape) * 50).astype(dtype)
    group = zarr.open_group(tmp_path / "s.zarr", mode="w", zarr_format=2)
    ours = group.create_array("ours", shape=shape, chunks=chunks, dtype=dtype, fill_value=fill)
    theirs = group.create_array("theirs", shape=shape, chunks=chunks, dtype=dtype,
                                fill_value=fill)
    files = ChunkFiles(tmp_path / "s.zarr", ours)
    for start in (4, 0, 2):  # any order; the edge chunk first
        region = (slice(start, min(start + 2, 5)),)
        files.write(region, values[region])
        theirs[region] = values[region]
    reread = zarr.open_group(tmp_path / "s.zarr", mode="r", zarr_format=2)
    assert np.array_equal(reread["ours"][...], values)
    assert np.array_equal(reread["ours"][...], reread["theirs"][...])
    assert sorted(p.name for p in (tmp_path / "s.zarr" / "ours").iterdir()
                  if not p.name.startswith(".z")) == ["0.0.0", "1.0.0", "2.0.0"]


def test_fill_writes_every_chunk(tmp_path):
    group = zarr.open_group(tmp_path / "s.zarr", mode="w", zarr_format=2)
    array = group.create_array("codes", shape=(3, 5), chunks=(1, 2), dtype="int8",
                               fill_value=None)
    files = ChunkFiles(tmp_path / "s.zarr", array)
    files.fill(files.encode(np.full((1, 2), -1, dtype=np.int8)))
    assert np.array_equal(zarr.open_array(tmp_path / "s.zarr" / "codes", mode="r")[...],
                          np.full((3, 5), -1))
    # No chunk is left out: zarr reads a missing chunk of a fill_value=None array as 0.
    assert len([p for p in (tmp_path / "s.zarr" / "codes").iterdir()
                if not p.name.startswith(".")]) == 9


@pytest.mark.parametrize("region", [(slice(1, 3),), (slice(0, 1),), (slice(4, 6),)])
def test_a_region_that_is_not_one_chunk_is_refused(tmp_path, region):
    group = zarr.open_group(tmp_path / "s.zarr", mode="w", zarr_format=2)
    array = group.create_array("a", shape=(5,), chunks=(2,), dtype="float64",
                               fill_value=np.nan)
    with pytest.raises(ValueError, match="is not one chunk of 2"):
        ChunkFiles(tmp_path / "s.zarr", array).write(region, np.zeros(2))
    assert all(p.name.startswith(".z") for p in (tmp_path / "s.zarr" / "a").iterdir())


def test_arrays_it_cannot_write_are_refused(tmp_path):
    group = zarr.open_group(tmp_path / "s.zarr", mode="w", zarr_format=2)
    array = group.create_array("f", shape=(4,), chunks=(2,), dtype="float64", order="F",
                               fill_value=np.nan)
    with pytest.raises(ValueError, match="expected a Zarr v2 array in C order"):
        ChunkFiles(tmp_path / "s.zarr", array)
