"""SIGINT and SIGTERM: exit 130 / 143, no traceback, no segfault, no output, on the JAX path
(diffrax, jitted: spectral's Newton core is numpy now and solves the case in ~1 ms) and on the
numpy path (quadrature), for every command.

Before the fix, 14 SIGINTs to ``shearband solve dilatancy_coupled_smoothed_3d.toml`` at 0.8-3.5 s
gave 5 clean exits, 5 swallowed interrupts (``Exception ignored in: _xla_gc_callback``, then exit 0
with outputs) and 4 segfaults. The delays count from the moment the command's process reports
that ``shearband.cli`` has loaded (its handlers go in on the first line of ``main``), so that a
loaded machine, where the imports take seconds instead of 0.3 s, cannot move a signal into the
imports (a guessed start-up time did: a KeyboardInterrupt in an import, exit -2). A process
that had already ended when the signal was due would make the run meaningless, so it is an error.
"""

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


#: What the command's process runs: ``python -m shearband`` with a line on stderr once
#: ``shearband.cli`` is imported, just before ``main`` installs the handlers.
READY = "shearband-test: imported\n"
LAUNCH = (f"import sys; import shearband.cli as cli; sys.stderr.write({READY!r}); "
          "sys.stderr.flush(); sys.exit(cli.main())")
#: How long a stopped command may take to exit (s). Not a timing check: the diffrax solve stops
#: at its next safe point, and on a loaded 2-core machine a compile or a level takes minutes.
EXIT_WAIT_S = 900


def interrupt(args, delay, out, signum=signal.SIGINT):
    """Run ``shearband ARGS -o OUT``, send ``signum`` ``delay`` s after its imports; (exit code,
    stderr)."""
    with subprocess.Popen([sys.executable, "-c", LAUNCH, *args, "-o", str(out)],
                          stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                          env={**os.environ, "PYTHONPATH": _src()}) as proc:
        first = proc.stderr.readline()
        assert first == READY, f"the command did not start: {first}{proc.stderr.read()}"
        time.sleep(delay)
        early = proc.poll() is not None
        proc.send_signal(signum)
        try:
            _, err = proc.communicate(timeout=EXIT_WAIT_S)
        except subprocess.TimeoutExpired:
            proc.kill()
            _, err = proc.communicate()
            pytest.fail(f"still running {EXIT_WAIT_S} s after the signal at {delay:.2f} s: {err}")
    assert not early, f"finished before the signal at {delay:.2f} s: {err}"
    return proc.returncode, err


def assert_clean(code, err, out, delay, expected=130):
    assert code == expected, f"delay {delay:.2f} s: exit {code}: {err}"
    for bad in ("Traceback", "Exception ignored", "Fatal Python error"):
        assert bad not in err, f"delay {delay:.2f} s: {err}"
    assert "interrupted" in err.strip().splitlines()[-1]
    assert not out.exists(), f"delay {delay:.2f} s: {sorted(os.listdir(out))}"


def delays(n, hi, seed, args=None, tmp_path=None):
    """n seeded delays in [0.1, hi] s after the imports; with ``args``, at most 0.6 x the time
    the command takes without a signal on this machine now. A signal after the work (converge
    on JAX_CASE ends 2.3 s after its imports at load 5) lands in the interpreter's shutdown,
    which ends the process by SIGINT (exit -2) with every output written."""
    if args is not None:
        hi = min(hi, 0.6 * uninterrupted(args, tmp_path / "uninterrupted"))
    rng = random.Random(seed)
    return [rng.uniform(0.1, hi) for _ in range(n)]


def uninterrupted(args, out):
    """Seconds from the imports to the exit of ``shearband ARGS -o OUT`` run to its end."""
    with subprocess.Popen([sys.executable, "-c", LAUNCH, *args, "-o", str(out)],
                          stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
                          env={**os.environ, "PYTHONPATH": _src()}) as proc:
        assert proc.stderr.readline() == READY
        start = time.perf_counter()
        _, err = proc.communicate(timeout=EXIT_WAIT_S)
    assert proc.returncode == 0, err
    return time.perf_counter() - start


def sigint_solves(tmp_path, numpy_case, path, n, hi, seed):
    """SIGINT ``shearband solve`` on the JAX or the numpy path at n seeded delays (the JAX
    solve takes 15 s or more, so only the numpy one is timed first)."""
    args = JAX_SOLVE if path == "jax" else ["solve", numpy_case]
    timed = None if path == "jax" else args
    for k, d in enumerate(delays(n, hi, seed, timed, tmp_path)):
        out = tmp_path / f"out{k}"
        assert_clean(*interrupt(args, d, out), out, d)


@pytest.mark.parametrize("path", ["jax", "numpy"])
def test_sigint_short(tmp_path, numpy_case, path):
    sigint_solves(tmp_path, numpy_case, path, 2, 2.0, 14)


def test_sigterm_exits_143(tmp_path, numpy_case):
    out, d = tmp_path / "out", delays(1, 1.5, 15)[0]
    assert_clean(*interrupt(["solve", numpy_case], d, out, signal.SIGTERM), out, d, 143)


@pytest.mark.slow
@pytest.mark.parametrize("path", ["jax", "numpy"])
def test_sigint_at_20_random_delays(tmp_path, numpy_case, path):
    sigint_solves(tmp_path, numpy_case, path, 20, 2.5, 20261215)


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
    for k, d in enumerate(delays(3, 2.5, len(args[0]), args, tmp_path)):
        out = tmp_path / f"out{k}"
        assert_clean(*interrupt(args, d, out), out, d)


@pytest.mark.slow
def test_fit_on_the_jax_jacobian(tmp_path):
    import numpy as np

    r = np.linspace(0.5, 20.0, 30)
    data = tmp_path / "m.csv"
    data.write_text("r,V\n" + "".join(f"{x},{np.exp(-x * x / 90.0)}\n" for x in r))
    case = os.path.join(CASES, "dilatancy_exponential_3d.toml")
    args = ["fit", case, "--data", str(data), "--free", "p0.p0_ref,density.delta_phi"]
    for k, d in enumerate(delays(3, 2.5, 7, args, tmp_path)):
        out = tmp_path / f"out{k}"
        assert_clean(*interrupt(args, d, out), out, d)
