"""Sweep files: the contract form, strict validation before anything runs."""

import numpy as np
import pytest

from shearband.errors import CaseFileError
from shearband.study import load_sweep
from shearband.study._spec import chunk_shape, iter_regions


def test_contract_form(write_sweep):
    sweep = load_sweep(write_sweep("""
        [axes]
        "density.delta_phi" = { linspace = [0.0, 0.02, 5] }
        "density.length" = [1.0, 3.0, 10.0]
        "model.kernel" = ["flat", "hemisphere"]
        "p0.p0_ref" = { logspace = [-2, -1, 2] }
        """))
    assert list(sweep.axes) == ["density.delta_phi", "density.length", "model.kernel",
                                "p0.p0_ref"]
    assert sweep.axes["density.delta_phi"] == list(np.linspace(0.0, 0.02, 5))
    assert sweep.axes["p0.p0_ref"] == [0.01, 0.1]
    assert sweep.shape == (5, 3, 2, 2) and sweep.methods.shape == (5, 3, 2, 2)
    # The default r grid is the base case's output grid (r_max = 30, 301 points).
    assert np.array_equal(sweep.r, np.linspace(0.0, 30.0, 301))
    # C order: the last axis varies fastest.
    assert sweep.model((0, 0, 0, 1)).p0.p0_ref == 0.1
    assert sweep.model((0, 0, 1, 0)).kernel == "hemisphere"
    assert np.all(sweep.methods[0] == "analytic")  # delta_phi = 0 is a uniform packing
    assert np.all(sweep.methods[1:] == "quadrature")


def test_inline_base_and_nested_axes(tmp_path):
    path = tmp_path / "inline.toml"
    path.write_text("""
[base.model]
dimension = 2
[base.p0]
law = "constant"
value = 0.7
[base.output]
r_max = 10.0
[axes]
p0 = { value = [0.5, 0.7] }
[sweep]
r = [0.0, 1.0, 2.0]
batch_size = 1
""")
    sweep = load_sweep(path)
    assert sweep.axes == {"p0.value": [0.5, 0.7]}
    assert sweep.batch_size == 1 and list(sweep.r) == [0.0, 1.0, 2.0]
    assert 'law = "constant"' in sweep.base_text.replace('"law"', "law")


@pytest.mark.parametrize(
    ("body", "key", "fragment"),
    [
        ('[axes]\n"density.delta_phi" = [0.01, 0.7]\n', "density.delta_phi", "0.7"),
        ('[axes]\n"density.lenght" = [1.0]\n', "density.lenght", "length"),
        ('[axes]\n"model.kernel" = ["flat", "hemisfere"]\n', "model.kernel", "hemisfere"),
        ('[axes]\n"density.length" = { linspace = [1.0, 2.0] }\n', "density.length", "linspace"),
        ('[axes]\n"density.length" = { linspace = [1.0, 2.0, 0] }\n', "density.length", "n >= 1"),
        ('[axes]\n"density.length" = []\n', "density.length", "non-empty"),
        ('[axes]\n"density.delta_phi" = {}\n', "density.delta_phi", "{}: expected a list"),
        ('[axes]\n"density.length" = [1.0]\n[sweep]\nmax_points = 0\n', "sweep.max_points",
         ">= 1"),
        ('[axes]\n"density.length" = [1.0, 1.0]\n', "density.length", "distinct"),
        ('[axes]\n"density.length" = [1.0, "a"]\n', "density.length", "one type"),
        ('[axes]\n"output.r_max" = [1.0]\n', "output.r_max", "[sweep] r"),
        ('[axes]\nlength = [1.0]\n', "length", "dotted"),
        ('[axes]\n"density.length" = [1.0]\n[sweep]\nbatch = 3\n', "sweep.batch", "batch_size"),
        ('[axes]\n"density.length" = [1.0]\n[sweep]\nbatch_size = 0\n', "sweep.batch_size", ">= 1"),
        ('[axes]\n"density.length" = [1.0]\n[sweep]\nr = [2.0, 1.0]\n', "sweep.r", "increasing"),
        ('[axis]\n"density.length" = [1.0]\n', "axis", "axes"),
        ('', "axes", "missing"),
    ],
)
def test_invalid_sweeps_name_file_key_value(write_sweep, body, key, fragment):
    path = write_sweep(body)
    with pytest.raises(CaseFileError) as info:
        load_sweep(path)
    message = str(info.value)
    assert "\n" not in message
    assert str(path) in message and key in message and fragment in message


def test_bad_point_fails_before_anything_is_written(write_sweep, tmp_path):
    from shearband.cli import main

    path = write_sweep('[axes]\n"density.delta_phi" = [0.01, 0.02, 0.61]\n')
    out = tmp_path / "out.zarr"
    assert main(["sweep", str(path), "-o", str(out), "--no-progress"]) == 2
    assert not out.exists()


def test_missing_base(tmp_path):
    path = tmp_path / "s.toml"
    path.write_text('base = "nope.toml"\n[axes]\n"density.length" = [1.0]\n')
    with pytest.raises(CaseFileError, match=r"s\.toml: base: 'nope\.toml': expected an existing"):
        load_sweep(path)


@pytest.mark.parametrize("shape", [(7,), (3, 5), (2, 3, 4), (5, 1, 9)])
@pytest.mark.parametrize("batch", [1, 4, 6, 100])
def test_regions_tile_the_sweep_once(shape, batch):
    seen = np.zeros(shape, dtype=int)
    chunks = chunk_shape(shape, batch)
    for region in iter_regions(shape, batch):
        block = seen[region]
        assert block.size <= batch
        assert all(s.start % c == 0 for s, c in zip(region, chunks, strict=True))
        seen[region] += 1
    assert np.all(seen == 1)


@pytest.mark.parametrize(("body", "count"), [
    ('"density.length" = { linspace = [1.0, 2.0, 10000000] }\n', "10,000,000 points"),
    ('"density.length" = { linspace = [1.0, 2.0, 2000] }\n'
     '"density.delta_phi" = { linspace = [0.0, 0.01, 1000] }\n', "2,000,000 points"),
])
def test_sizes_refused_before_the_axes_are_built(write_sweep, body, count):
    with pytest.raises(CaseFileError) as info:
        load_sweep(write_sweep("[axes]\n" + body))
    message = str(info.value)
    assert count in message and "GB" in message and "max_points = 1,000,000" in message
    assert "\n" not in message


def test_max_points_raises_the_limit(write_sweep):
    body = '[axes]\n"density.length" = [1.0, 2.0]\n"density.delta_phi" = [0.0, 0.01]\n'
    with pytest.raises(CaseFileError, match=r"4 points: .*max_points = 3: raise max_points"):
        load_sweep(write_sweep(body + "[sweep]\nmax_points = 3\n"))
    sweep = load_sweep(write_sweep(body + "[sweep]\nmax_points = 4\n"))
    assert sweep.size == 4
    # The limit is no part of the results: it leaves the spec hash alone.
    assert sweep.spec_hash() == load_sweep(write_sweep(body, name="t.toml")).spec_hash()
