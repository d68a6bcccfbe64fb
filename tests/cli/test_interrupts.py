"""SIGINT and SIGTERM: exit 130 / 143, no traceback, no segfault, no output, on the JAX path
(diffrax, jitted: spectral's Newton core is numpy now and solves the case in ~1 ms) and on the
numpy path (quadrature), for every command.

Before the fix, 14 SIGINTs to ``shearband solve dilatancy_coupled_smoothed_3d.toml`` at 0.8-3.5 s
gave 5 clean exits, 5 swallowed interrupts (``Exception ignored in: _xla_gc_callback``, then exit 0
with outputs) and 4 segfaults. The delays are drawn after the imports (the handler is installed
when ``shearband.cli`` has loaded, about 0.5 s) and before the command could finish; a process
that had already ended when the signal was due would make the run meaningless, so it is an error.
"""

import functools
import os
import random
import re
import signal
import subprocess
import sys
import time

import pytest

CASES = os.path.join(os.path.dirname(__file__), os.pardir, os.pardir, "cases")
JAX_CASE = os.path.join(CASES, "dilatancy_coupled_smoothed_3d.toml")
#: ``solve`` on a JAX path: diffrax compiles and integrates this case for ~15 s. (At the default
#: rtol the shooting now refuses it at once: exp(R/smoothing) = e^21.8 amplifies round-off of
#: phi(0) past 1e3 x the tolerance.)
JAX_SOLVE = ["solve", JAX_CASE, "--method", "diffrax", "--rtol", "1e-4"]


def _src():
    import shearband

    return os.path.dirname(os.path.dirname(shearband.__file__))


@pytest.fixture
def numpy_case(tmp_path):
    """The prescribed-density case on 300000 output points: seconds of numpy work and output."""
    with open(os.path.join(CASES, "dilatancy_exponential_3d.toml")) as fh:
        text = fh.read()
    path = tmp_path / "big.toml"
    path.write_text(re.sub(r"(?m)^n_points = .*$", "n_points = 300000", text))
    return str(path)


def interrupt(args, delay, out, signum=signal.SIGINT):
    """Run ``shearband ARGS -o OUT``, send ``signum`` after ``delay`` s; (exit code, stderr)."""
    with subprocess.Popen([sys.executable, "-m", "shearband", *args, "-o", str(out)],
                          stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                          env={**os.environ, "PYTHONPATH": _src()}) as proc:
        time.sleep(delay)
        early = proc.poll() is not None
        proc.send_signal(signum)
        _, err = proc.communicate(timeout=120)
    assert not early, f"finished before the signal at {delay:.2f} s: {err}"
    return proc.returncode, err


def assert_clean(code, err, out, delay, expected=130):
    assert code == expected, f"delay {delay:.2f} s: exit {code}: {err}"
    for bad in ("Traceback", "Exception ignored", "Fatal Python error"):
        assert bad not in err, f"delay {delay:.2f} s: {err}"
    assert "interrupted" in err.strip().splitlines()[-1]
    assert not out.exists(), f"delay {delay:.2f} s: {sorted(os.listdir(out))}"


@functools.cache
def startup() -> float:
    """Seconds to import ``shearband.cli`` on this (shared, loaded) machine: before that the
    handlers are not installed and a signal gets Python's default behaviour."""
    t = time.perf_counter()
    subprocess.run([sys.executable, "-c", "import shearband.cli"], check=True,
                   env={**os.environ, "PYTHONPATH": _src()})
    return time.perf_counter() - t


def delays(n, hi, seed):
    rng = random.Random(seed)
    lo = max(0.8, 1.5 * startup())
    return [rng.uniform(lo, max(hi, lo + 1.0)) for _ in range(n)]


def sigint_solves(tmp_path, numpy_case, path, n, hi, seed):
    """SIGINT ``shearband solve`` on the JAX or the numpy path at n seeded delays."""
    args = JAX_SOLVE if path == "jax" else ["solve", numpy_case]
    for k, d in enumerate(delays(n, hi, seed)):
        out = tmp_path / f"out{k}"
        assert_clean(*interrupt(args, d, out), out, d)


@pytest.mark.parametrize("path", ["jax", "numpy"])
def test_sigint_short(tmp_path, numpy_case, path):
    sigint_solves(tmp_path, numpy_case, path, 2, 2.5, 14)


def test_sigterm_exits_143(tmp_path, numpy_case):
    out, d = tmp_path / "out", delays(1, 2.0, 15)[0]
    assert_clean(*interrupt(["solve", numpy_case], d, out, signal.SIGTERM), out, d, 143)


@pytest.mark.slow
@pytest.mark.parametrize("path", ["jax", "numpy"])
def test_sigint_at_20_random_delays(tmp_path, numpy_case, path):
    sigint_solves(tmp_path, numpy_case, path, 20, 3.0, 20261215)


@pytest.mark.slow
@pytest.mark.parametrize("args", [
    ["relax", os.path.join(CASES, "transient_3d.toml")],
    ["forces", JAX_CASE],
    ["simulate", JAX_CASE, "--duration", "20000"],
    ["converge", JAX_CASE],
    ["bench", "coupled_3d_smoothed"],
    ["stability", "--reduced"],
], ids=lambda a: a[0])
def test_every_command(tmp_path, args):
    for k, d in enumerate(delays(3, 3.0, len(args[0]))):
        out = tmp_path / f"out{k}"
        assert_clean(*interrupt(args, d, out), out, d)


@pytest.mark.slow
def test_fit_on_the_jax_jacobian(tmp_path):
    import numpy as np

    r = np.linspace(0.5, 20.0, 30)
    data = tmp_path / "m.csv"
    data.write_text("r,V\n" + "".join(f"{x},{np.exp(-x * x / 90.0)}\n" for x in r))
    case = os.path.join(CASES, "dilatancy_exponential_3d.toml")
    for k, d in enumerate(delays(3, 3.0, 7)):
        out = tmp_path / f"out{k}"
        assert_clean(*interrupt(["fit", case, "--data", str(data), "--free",
                                 "p0.p0_ref,density.delta_phi"], d, out), out, d)
