"""Requests too big or out of range fail before any work with one line (exit 2), nothing written;
the limits can be raised where the request is legitimate."""

import os
import re
import subprocess
import sys
import tracemalloc
import warnings

import numpy as np
import pytest

from shearband import load_case, solve
from shearband.cli import main
from shearband.forces import estimate_simulation, layers, simulate
from transient_scene import TRANSIENT as TRANSIENT_SCENE

CASES = os.path.join(os.path.dirname(__file__), os.pardir, os.pardir, "cases")
UNIFORM_2D = os.path.join(CASES, "uniform_2d.toml")


def one_line(capsys, command):
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"shearband {command}: error: "), err
    return err[0]


def test_forces_with_a_huge_dimension(tmp_path, capsys):
    """D = 1e6 gave a ZeroDivisionError: F = r^(D-1) overflows float64 beyond r = 1."""
    with open(os.path.join(CASES, "uniform_3d.toml")) as fh:
        text = re.sub(r"(?m)^dimension = .*$", "dimension = 1e6", fh.read())
    case = tmp_path / "d.toml"
    case.write_text(text)
    out = tmp_path / "out"
    with np.errstate(over="ignore", invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # the closed form's r^(D-1) overflows
        assert main(["forces", str(case), "-o", str(out)]) == 2
    line = one_line(capsys, "forces")
    assert "model.dimension = 1e+06" in line and "10^176091" in line and not out.exists()


def test_forces_just_below_the_float64_limit_works(tmp_path):
    """The bound is the force, not the dimension: D = 100 at p0 = 0.99 is fine (F_max ~ 1e31)."""
    with open(os.path.join(CASES, "uniform_3d.toml")) as fh:
        text = re.sub(r"(?m)^dimension = .*$", "dimension = 100", fh.read())
    case = tmp_path / "d.toml"
    case.write_text(text)
    with np.errstate(over="ignore", invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore")  # overflow of r^(D-1) far out, and quad's accuracy notes
        assert main(["forces", str(case), "-o", str(tmp_path / "out")]) == 0


SMALL = TRANSIENT_SCENE + "t_end = {t_end}\nn_snapshots = 11\ncells = 64\n"


def test_relax_with_t_end_1e12(tmp_path, capsys):
    """An AttributeError from inside py-pde: now refused up front, with the count of relaxation
    times in the message."""
    case = tmp_path / "t.toml"
    case.write_text(SMALL.format(t_end="1e12"))
    out = tmp_path / "out"
    assert main(["relax", str(case), "-o", str(out)]) == 2
    line = one_line(capsys, "relax")
    assert "transient.t_end = 1e+12: 1e+11 relaxation times" in line and "at most 1e+06" in line
    assert not out.exists()


def test_relax_records_every_snapshot_up_to_t_end(tmp_path):
    """py-pde reached t_end = 2e4 without recording it: relax said success with 10 of the 11
    snapshots. The last snapshot is the final state, steady: d phi/dt at round-off."""
    from shearband._transient import relax

    case = tmp_path / "t.toml"
    case.write_text(SMALL.format(t_end="2e4"))
    result = relax(load_case(case))
    assert result.success
    np.testing.assert_array_equal(result.t, np.linspace(0.0, 2e4, 11))
    assert result.residual < 1e-12


def _uniform_2d_events_per_tau0():
    """sum_i 2 nu_i over the layers of uniform_2d (p0 = 0.7): P_i = A p0^r_i, nu = P/(1+P)."""
    A = -np.log(0.7)
    r = np.arange(int(np.ceil(np.log(1e-12) / np.log(0.7)))) + 0.5
    P = A * 0.7**r
    return float(np.sum(2 * P / (1 + P)))


# --dt 1e-9: Welch segments of 2^38 samples (200 tau0 / dt, up to a power of two), 64 B each.
# --duration 1e12: 2e13 samples at 1e-7 s and 1e12 * sum 2 nu switch events at 1e-6 s.
@pytest.mark.parametrize("args, words", [
    (["--duration", "1000", "--dt", "1e-9"], f"need about {2**38 * 64 / 2**30:.3g} GiB of memory"),
    (["--duration", "1e12"],
     f"take about {(2e13 * 1e-7 + 1e12 * _uniform_2d_events_per_tau0() * 1e-6) / 3600:.3g} h"),
])
def test_simulate_refuses_a_run_over_its_limits(tmp_path, capsys, args, words):
    """--dt 1e-9 tried to allocate 1 TiB; --duration 1e12 started with an ETA of 288 h."""
    out = tmp_path / "out"
    assert main(["simulate", UNIFORM_2D, *args, "--no-progress", "-o", str(out)]) == 2
    line = one_line(capsys, "simulate")
    assert words in line and "raise --max-" in line and not out.exists()


@pytest.mark.parametrize("dt, fix", [("1e-9", f"a duration of at least {2**38 * 1e-9:g} tau0"),
                                     ("30", "a duration of at least 240 tau0")])
def test_simulate_names_the_default_segment_when_it_does_not_fit(tmp_path, capsys, dt, fix):
    """--duration 100 --dt 1e-9 said 'nperseg = 274877906944: ... use a smaller nperseg' to a
    user who set no nperseg: the default segment (2^38 samples, the power of two above
    200 tau0 / dt) is longer than the run, so a longer run (or an explicit --nperseg) helps."""
    out = tmp_path / "out"
    assert main(["simulate", UNIFORM_2D, "--duration", "100", "--dt", dt, "--no-progress",
                 "-o", str(out)]) == 2
    line = one_line(capsys, "simulate")
    assert "the default Welch segment" in line and f"use {fix}, or an explicit nperseg" in line
    assert not out.exists()


def test_simulate_refuses_layers_beyond_the_band_before_allocating(tmp_path, capsys):
    """--layers 1e9 allocated 1e9 radii and rates (8 GB each) and was OOM-killed (exit 137)
    before the check that every layer slips. The outermost layer is checked first, and the
    default count (out to V = p0^r = 1e-12 in uniform 2-D: 78 layers at p0 = 0.7) is the
    suggestion; the traced peak stays far below the 8 GB of the radii alone."""
    out = tmp_path / "out"
    tracemalloc.start()
    try:
        code = main(["simulate", UNIFORM_2D, "--duration", "100", "--layers", "1000000000",
                     "--no-progress", "-o", str(out)])
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert code == 2 and peak < 1e9, peak
    line = one_line(capsys, "simulate")
    default = int(np.ceil(np.log(1e-12) / np.log(0.7)))
    assert "--layers 1000000000: the outermost layer, r = 1e+09, has P = 0" in line
    assert f"e.g. the default {default} (out to V = 1e-12)" in line and not out.exists()


def test_simulate_limits_can_be_raised(tmp_path, capsys):
    out = tmp_path / "out"
    args = ["simulate", UNIFORM_2D, "--duration", "2000", "--nperseg", "512", "--no-progress",
            "-o", str(out)]
    assert main([*args, "--max-hours", "1e-9"]) == 2
    assert "over --max-hours 1e-09" in one_line(capsys, "simulate")
    assert main([*args, "--max-hours", "1"]) == 0 and (out / "signal.npz").exists()


def test_simulation_memory_estimate_bounds_the_measured_peak():
    """The estimate, chunk (64 B + 48 B dt sum 2 nu_i), against the tracemalloc peak of numpy's
    allocations: at least the peak, and within a factor of 3 of it."""
    case = load_case(UNIFORM_2D)
    lay = layers(solve(case), case.model.dimension)
    for dt, chunk in [(0.05, 1 << 20), (0.5, 1 << 18)]:
        cost = estimate_simulation(lay, 2 * chunk * dt, dt, "exponential", 4096, chunk)
        tracemalloc.start()
        simulate(lay, 2 * chunk * dt, dt=dt, nperseg=4096, chunk=chunk)
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        assert cost.n_samples == 2 * chunk
        assert peak <= cost.memory_bytes <= 3 * peak, (dt, peak, cost.memory_bytes)


def test_fit_with_a_velocity_of_1e308(tmp_path):
    """V = 1e308 overflowed the cost (and matplotlib): a DataFileError naming file, column, row."""
    data = tmp_path / "m.csv"
    data.write_text("r,V\n0.5,0.99\n2.5,1e308\n5.0,0.5\n")
    out = tmp_path / "out"
    proc = subprocess.run([sys.executable, "-m", "shearband", "fit",
                           os.path.join(CASES, "dilatancy_exponential_3d.toml"), "--data",
                           str(data), "--free", "p0.p0_ref", "-o", str(out)],
                          capture_output=True, text=True)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip() == (f"shearband fit: error: {data}: column V at r = 2.5: 1e+308: "
                                   "expected a velocity in wall speeds, |V| <= 1000 (the model "
                                   "gives 0 <= V <= 1)")
    assert not out.exists()
