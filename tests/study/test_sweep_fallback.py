"""Sweeps retry a failed ``auto`` point along the fallback chain, as ``shearband solve`` does
(issue 10, item 4). The scene is the issue's 3-D flat unsmoothed cell (tests/solvers/test_auto.py):
with ``spectral`` capped at 33 nodes it ends in max_refinements there and ``scipy_bvp`` succeeds."""

import pytest
import xarray as xr
from tests.solvers.test_auto import scene, spectral_capped  # noqa: F401 (a fixture)

from shearband import solve
from shearband.study import load_sweep, run_sweep


@pytest.mark.usefixtures("spectral_capped")
def test_sweep_points_fall_back_like_solve(write_sweep, tmp_path):
    path = write_sweep("""
        [axes]
        "p0.p0_ref" = [0.946]
        "p0.phi_ref" = [0.62]
        "density.phi_inf" = [0.62]
        "density.rate_scale" = [0.01]
        "density.delta_phi" = [0.01, 0.02]
        [sweep]
        r = { linspace = [0.0, 30.0, 31] }
        batch_size = 2
        """, base="dilatancy_coupled_3d.toml")
    report = run_sweep(load_sweep(path), tmp_path / "o.zarr", progress=False)
    assert report.failed == 0
    with xr.open_zarr(tmp_path / "o.zarr", consolidated=False) as ds:
        ds = ds.load()
    names = ds["method"].attrs["flag_meanings"].split()
    assert [names[int(m) + 1] for m in ds["method"].values.ravel()] == ["scipy_bvp", "scipy_bvp"]
    assert "non_unique" in ds["status"].attrs["flag_meanings"].split()
    single = solve(scene(**{"density.delta_phi": 0.02}), throw=False)
    assert single.method == "scipy_bvp"
    assert float(ds["A"].values.ravel()[1]) == single.A
