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


def test_non_unique_points_are_counted_apart_from_failures(write_sweep, tmp_path, capsys):
    """D = 3, flat, p0 = 0.3, delta_phi = 0.05, rate_scale = 0.01: three local roots near
    r = 2.8 (tests/numerics/test_uniqueness.py); delta_phi = 0.01 is unique. A non-unique point is
    an answer: counted as such, not as a failure, and recorded in the status variable."""
    from shearband.cli import main

    path = write_sweep("""
        [axes]
        "p0.p0_ref" = [0.3]
        "density.rate_scale" = [0.01]
        "density.delta_phi" = [0.01, 0.05]
        [sweep]
        r = { linspace = [0.0, 10.0, 11] }
        """, base="dilatancy_coupled_3d.toml")
    report = run_sweep(load_sweep(path), tmp_path / "o.zarr", progress=False)
    assert (report.failed, report.non_unique) == (0, 1)
    with xr.open_zarr(tmp_path / "o.zarr", consolidated=False) as ds:
        names = ds["status"].attrs["flag_meanings"].split()
        assert [names[int(s) + 1] for s in ds["status"].values.ravel()] == ["success", "non_unique"]
    assert main(["sweep", str(path), "-o", str(tmp_path / "cli.zarr"), "--no-progress"]) == 1
    out, err = capsys.readouterr()
    assert "0 failed, 1 non-unique" in out and "no unique steady state" in err
