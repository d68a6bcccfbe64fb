"""``shearband relax``: relax.nc and relax.png, bad input writes nothing, the numpy path stays
free of the heavy stacks."""

import os
import subprocess
import sys

import numpy as np
import pytest

from shearband import __version__
from shearband.cli import main
from transient_scene import TRANSIENT as TRANSIENT_SCENE

CASES = os.path.join(os.path.dirname(__file__), os.pardir, os.pardir, "cases")

SMALL = TRANSIENT_SCENE + "t_end = 100.0\nsnapshots = [0.0, 10.0, 100.0]\ncells = 64\n"


def test_relax_writes_netcdf_and_png(tmp_path, capsys):
    import xarray as xr

    case = tmp_path / "small.toml"
    case.write_text(SMALL)
    out = tmp_path / "out"
    assert main(["relax", str(case), "-o", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["relax.nc", "relax.png"]
    with xr.open_dataset(out / "relax.nc") as ds:
        assert ds["phi"].dims == ("t", "r") and ds["V"].dims == ("t", "r")
        assert ds["r_half"].dims == ("t",)
        assert ds.sizes == {"t": 3, "r": 65}
        np.testing.assert_allclose(ds["t"].values, [0.0, 10.0, 100.0])
        assert ds.attrs["case"] == str(case) and ds.attrs["version"] == __version__
        assert ds.attrs["status"] == "success"
        assert np.all(ds["phi"].values <= 0.6 + 1e-12)
    assert (out / "relax.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "success" in capsys.readouterr().out


@pytest.mark.parametrize(("edit", "text"), [
    (lambda s: s.replace("[transient]", "[transient]\ntend = 3.0"), "did you mean 't_end'?"),
    (lambda s: s[: s.index("[transient]")], "missing table [transient]"),
    (lambda s: s.replace("cells = 64", "cells = 6"), "transient.cells: 6"),
])
def test_bad_input_exits_2_with_one_line_and_writes_nothing(tmp_path, capsys, edit, text):
    case = tmp_path / "bad.toml"
    case.write_text(edit(SMALL))
    out = tmp_path / "out"
    assert main(["relax", str(case), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and text in err
    assert not out.exists()


def test_numpy_path_does_not_import_the_heavy_stacks(tmp_path):
    code = (
        "import sys\n"
        "from shearband.cli import main\n"
        f"assert main(['solve', {os.path.join(CASES, 'uniform_3d.toml')!r}, '-o', "
        f"{str(tmp_path)!r}]) == 0\n"
        "heavy = [m for m in ('jax', 'diffrax', 'pde', 'xarray', 'dask') if m in sys.modules]\n"
        "assert not heavy, heavy\n"
    )
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    subprocess.run([sys.executable, "-c", code], check=True, env=env, capture_output=True)
