"""The signal flag: a signal only records, check() raises, Exception handlers let it through."""

import os
import signal

import pytest

from shearband import _interrupt
from shearband._interrupt import Interrupted, check, handling_signals, pending


@pytest.mark.parametrize("signum, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_signal_sets_the_flag_and_check_raises(signum, code):
    before = signal.getsignal(signum)
    with handling_signals():
        check()  # nothing pending: a no-op
        os.kill(os.getpid(), signum)  # delivered at the next bytecode: recorded, not raised
        assert pending()
        with pytest.raises(Interrupted) as info:
            check()
        assert info.value.exit_code == code and info.value.signum == signum
    assert signal.getsignal(signum) is before and not pending()


def test_interrupted_passes_except_exception():
    """Code that turns failures into statuses (``except Exception``) must not swallow it."""
    with pytest.raises(Interrupted):
        try:
            raise Interrupted(signal.SIGINT)
        except Exception:
            pytest.fail("an interrupt was caught as a failure")


def test_a_second_signal_raises_at_once():
    with handling_signals(), pytest.raises(Interrupted):
        os.kill(os.getpid(), signal.SIGINT)
        os.kill(os.getpid(), signal.SIGINT)
        for _ in range(1000):  # the handler runs between bytecodes
            pass
    assert _interrupt._received is None


def test_immediate_raises_at_once_and_keeps_the_flag():
    with handling_signals():
        with pytest.raises(Interrupted), _interrupt.immediate():
            os.kill(os.getpid(), signal.SIGINT)
            for _ in range(1000):
                pass
            pytest.fail("the signal did not raise inside immediate()")
        assert pending()  # a raise swallowed by a callback would still be seen by check()
        with pytest.raises(Interrupted), _interrupt.immediate():  # pending on entry
            pytest.fail("entered with a signal pending")


def test_immediate_never_raises_inside_jax_code():
    """A signal landing in a JAX frame (``_xla_gc_callback`` runs in any allocation) only sets
    the flag there: raising inside it was swallowed ("Exception ignored") or crashed XLA."""
    namespace = {"os": os, "signal": signal}
    code = compile("def _xla_gc_callback():\n"
                   "    os.kill(os.getpid(), signal.SIGINT)\n"
                   "    for _ in range(1000):\n"
                   "        pass\n", os.path.join("site-packages", "jax", "_src", "lib.py"), "exec")
    exec(code, namespace)
    with handling_signals(), _interrupt.immediate():
        namespace["_xla_gc_callback"]()  # returns normally: nothing raised inside it
        assert pending()
        with pytest.raises(Interrupted):
            check()


def test_no_signal_raises_inside_an_import(tmp_path, monkeypatch):
    """A signal landing while a module is imported only sets the flag, the second one too.
    Raised inside an extension module's init (matplotlib's ft2font runs Python code there) it
    failed the init and aborted the interpreter at exit (exit -6 in CI, test_sigterm_exits_143)."""
    (tmp_path / "_sb_signal_during_import.py").write_text(
        "import os, signal\n"
        "os.kill(os.getpid(), signal.SIGTERM)\n"
        "os.kill(os.getpid(), signal.SIGTERM)\n"
        "for _ in range(1000):\n"
        "    pass\n"
        "FINISHED = True\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    with handling_signals(), _interrupt.immediate():
        import _sb_signal_during_import

        assert _sb_signal_during_import.FINISHED and pending()
        with pytest.raises(Interrupted) as info:
            check()
        assert info.value.exit_code == 143


def test_the_command_installs_its_handlers_before_the_heavy_imports():
    """``shearband.cli`` (and the package it sits in) imports no numpy, so the ``shearband``
    command's handlers go in within milliseconds of start-up. The package imported numpy and the
    case parser eagerly (0.2 s idle, 0.6 s loaded): a Ctrl-C in that time was a
    KeyboardInterrupt traceback, 14 of 14 at delays 0.02-0.6 s, exit -2 or 1. Measured on this
    repository: 9 of 20 delays in 0.005-0.8 s still land in the interpreter's own start-up
    (under 0.1 s, before any shearband code runs), where Python's default handler acts."""
    import subprocess
    import sys

    code = ("import sys, shearband.cli, shearband\n"
            "heavy = sorted(m for m in ('numpy', 'scipy', 'shearband._case', 'shearband._api')"
            " if m in sys.modules)\n"
            "assert not heavy, heavy\n"
            "assert shearband.solve.__module__ == 'shearband._api' and 'numpy' in sys.modules\n"
            "assert shearband.errors.CaseFileError is shearband.CaseFileError\n"
            "assert {'solve', 'load_case', 'METHODS'} <= set(dir(shearband))\n")
    env = {**os.environ, "PYTHONPATH": os.path.dirname(os.path.dirname(_interrupt.__file__))}
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert done.returncode == 0, done.stderr
