"""``shearband forces`` and ``shearband simulate``: files, contents, and bad input (exit 2)."""

import json
import os
from pathlib import Path

import numpy as np
import pytest
from _cases import CASES

from shearband.cli import main


def test_forces_writes_its_four_files(tmp_path, capsys):
    out = tmp_path / "f"
    assert main(["forces", os.path.join(CASES, "dilatancy_exponential_3d.toml"), "-o",
                 str(out)]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["forces.csv", "forces.json", "forces.png",
                                                     "spectrum.csv"]
    info = json.loads((out / "forces.json").read_text())
    for key in ("F0", "Q0", "c_inf", "omega_c", "max_rel_departure", "kl_divergence", "method"):
        assert key in info
    assert info["method"] == "quadrature"
    F, rho = np.loadtxt(out / "forces.csv", delimiter=",", skiprows=1, unpack=True)
    assert (out / "forces.csv").read_text().splitlines()[0] == "F,rho"
    assert (out / "spectrum.csv").read_text().splitlines()[0] == "omega,Q"
    assert abs(np.trapezoid(F * rho, F) / info["F0"] - 1.0) < 1e-4  # 2000-point trapezoid
    assert "F0 =" in capsys.readouterr().out


def test_simulate_writes_outputs_and_is_reproducible(tmp_path):
    case = os.path.join(CASES, "uniform_2d.toml")
    args = ["simulate", case, "--duration", "500", "--seed", "4", "--nperseg", "512",
            "--no-progress"]
    assert main([*args, "-o", str(tmp_path / "a")]) == 0
    assert main([*args, "-o", str(tmp_path / "b")]) == 0
    names = sorted(p.name for p in (tmp_path / "a").iterdir())
    assert names == ["peaks.csv", "signal.npz", "sim_spectrum.csv", "simulation.json",
                     "simulation.png"]
    # Closed here: an NpzFile left to the garbage collector raised a ResourceWarning (an error
    # under filterwarnings) in whichever later test the collection happened to run.
    with np.load(tmp_path / "a" / "signal.npz") as a, np.load(tmp_path / "b" / "signal.npz") as b:
        signal_a, counts_a = a["signal"], a["peak_counts"]
        signal_b, counts_b = b["signal"], b["peak_counts"]
    assert signal_a.shape == (10000,)
    np.testing.assert_array_equal(signal_a, signal_b)
    np.testing.assert_array_equal(counts_a, counts_b)
    header = (tmp_path / "a" / "sim_spectrum.csv").read_text().splitlines()[0]
    assert header.startswith("omega,Q_sim,Q_theory")
    info = json.loads((tmp_path / "a" / "simulation.json").read_text())
    assert info["layers"] == 78 and info["n_segments"] == 19
    assert abs(info["mean_signal"] - float(np.mean(signal_a))) < 1e-12


@pytest.mark.parametrize("bad", [
    ["--duration", "-1"],
    ["--duration", "nan"],
    ["--duration", "abc"],
    ["--duration", "100", "--seed", "-3"],
    ["--duration", "100", "--dt", "0"],
    ["--duration", "10"],  # shorter than one Welch segment
    ["--duration", "100", "--layers", "0"],
    ["--duration", "100", "--pulses", "square"],
])
def test_simulate_bad_input_exits_2_and_writes_nothing(tmp_path, capsys, bad):
    out = tmp_path / "out"
    with pytest.raises(SystemExit) as info:
        code = main(["simulate", os.path.join(CASES, "uniform_2d.toml"), *bad, "-o", str(out)])
        raise SystemExit(code)
    assert info.value.code == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "error" in err
    assert not out.exists()


def test_forces_bad_case_exits_2(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text('[model]\ndimension = 3\nkernel = "flat"\n[p0]\nlaw = "constant"\nvalue = 2\n')
    assert main(["forces", str(bad), "-o", str(tmp_path / "o")]) == 2
    assert not (tmp_path / "o").exists()
    assert capsys.readouterr().err.count("\n") == 1


@pytest.mark.parametrize("command", [["forces"], ["simulate", "--duration", "1000"]])
def test_unconverged_profile_exits_1_and_writes_nothing(tmp_path, capsys, command):
    # The 2-D dilatancy case capped at 17 quadrature nodes cannot reach rtol = 1e-14.
    text = Path(CASES, "dilatancy_gaussian_2d_hemisphere.toml").read_text()
    text = text.replace('method = "auto"\nrtol = 1e-10',
                        'method = "quadrature"\nrtol = 1e-14\noptions = { max_nodes = 17 }')
    case = tmp_path / "capped.toml"
    case.write_text(text)
    out = tmp_path / "out"
    assert main([command[0], str(case), *command[1:], "-o", str(out)]) == 1
    err = capsys.readouterr().err
    assert "did not converge (max_refinements)" in err and err.count("\n") == 1
    assert not out.exists()
