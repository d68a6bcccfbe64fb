"""Sweeps on worker processes: the same store as one thread, clean interrupts, the choice."""

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from test_sweep import (
    MIXED,
    SLOW_SWEEP,
    _assert_equal_single_solves,
    _done_count,
    _load,
    assert_identical,
    interrupt_and_resume,
)

from shearband._interrupt import Interrupted, handling_signals
from shearband.study import _engine, load_sweep, run_sweep
from shearband.study._engine import choose_workers


def test_processes_give_the_one_thread_store_bit_for_bit(write_sweep, tmp_path):
    sweep = load_sweep(write_sweep(MIXED))
    one = run_sweep(sweep, tmp_path / "one.zarr", progress=False, threads=1)
    two = run_sweep(sweep, tmp_path / "two.zarr", progress=False, processes=2)
    three = run_sweep(sweep, tmp_path / "three.zarr", progress=False, processes=3)
    assert (one.batches, one.computed, two.computed, three.computed) == (12, 42, 42, 42)
    assert (two.failed, two.already_done) == (0, 0)
    ds = _load(tmp_path / "one.zarr")
    assert_identical(ds, _load(tmp_path / "two.zarr"))
    assert_identical(ds, _load(tmp_path / "three.zarr"))
    _assert_equal_single_solves(sweep, _load(tmp_path / "two.zarr"))


def test_interrupt_on_processes_writes_the_running_batches_and_resumes(write_sweep, tmp_path):
    # SIGINT once the second batch is written: no batch is submitted after it, the ones in
    # flight finish and are written, Interrupted is raised, and --resume completes the store.
    sweep = load_sweep(write_sweep(SLOW_SWEEP, base="dilatancy_gaussian_2d_hemisphere.toml"))
    out = tmp_path / "o.zarr"
    written = []

    def on_batch(n):
        written.append(n)
        if len(written) == 2:
            os.kill(os.getpid(), signal.SIGINT)

    with handling_signals(), pytest.raises(Interrupted):
        run_sweep(sweep, out, progress=False, processes=2, on_batch=on_batch)
    # The batches in flight when the signal came were written, no other: while the store was
    # laid out, the read-ahead; afterwards workers + 1 = 3.
    ahead = _engine._read_ahead(2, _engine.plan_jobs(sweep))
    assert ahead == 6
    assert 2 <= len(written) <= max(ahead, 2 + 3) < sweep.size // 2
    ds = _load(out)
    assert int(ds.done.sum()) == 2 * len(written)
    assert np.all(ds.status.values[~ds.done.values] == -1)
    report = run_sweep(sweep, out, resume=True, progress=False, processes=2)
    assert report.already_done == 2 * len(written)
    assert report.computed == sweep.size - report.already_done
    run_sweep(sweep, tmp_path / "whole.zarr", progress=False, threads=1)
    assert_identical(_load(out), _load(tmp_path / "whole.zarr"))


def _parents() -> dict[int, int]:
    """The parent PID of every process (from /proc)."""
    parents = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat") as f:
                    parents[int(entry)] = int(f.read().rpartition(")")[2].split()[1])
            except (OSError, IndexError, ValueError):
                continue
    return parents


def _grandchildren() -> list[int]:
    """PIDs of this process's grandchildren: the pool's workers, which the forkserver forks."""
    parents = _parents()
    children = {pid for pid, ppid in parents.items() if ppid == os.getpid()}
    return sorted(pid for pid, ppid in parents.items() if ppid in children)


@pytest.mark.skipif(not os.path.isdir("/proc"), reason="finds the workers through /proc")
def test_a_killed_worker_is_a_one_line_error_and_resume_completes(write_sweep, tmp_path, monkeypatch):
    # SIGKILL to a worker once the first batch is written (as the OOM killer would): the sweep
    # stops with WorkerError, the store keeps what was written, --resume completes it, and the
    # command reports it in one line with exit 1.
    from shearband.cli import main
    from shearband.errors import WorkerError

    path = write_sweep(SLOW_SWEEP, base="dilatancy_gaussian_2d_hemisphere.toml")
    sweep = load_sweep(path)
    out = tmp_path / "o.zarr"
    killed = []

    def on_batch(n):
        if not killed:
            workers = _grandchildren()
            assert workers, "no worker process found"
            os.kill(workers[0], signal.SIGKILL)
            killed.append(workers[0])

    with pytest.raises(WorkerError, match="worker process of the sweep died"):
        run_sweep(sweep, out, progress=False, processes=2, on_batch=on_batch)
    done = _done_count(out)
    assert 2 <= done < sweep.size
    report = run_sweep(sweep, out, resume=True, progress=False, processes=2)
    assert (report.already_done, report.failed) == (done, 0)
    run_sweep(sweep, tmp_path / "whole.zarr", progress=False, threads=1)
    assert_identical(_load(out), _load(tmp_path / "whole.zarr"))

    def dies(*args, **kwargs):
        raise WorkerError("a worker process of the sweep died (killed, or out of memory)")

    monkeypatch.setattr("shearband.study.run_sweep", dies)
    assert main(["sweep", str(path), "-o", str(tmp_path / "cli.zarr"), "--no-progress"]) == 1


def _descendants(root: int) -> set[int]:
    """PIDs of every process below ``root`` (from /proc)."""
    parents = _parents()
    found, frontier = set(), {root}
    while frontier:
        frontier = {pid for pid, ppid in parents.items() if ppid in frontier} - found
        found |= frontier
    return found


def _alive(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rpartition(")")[2].split()[0] != "Z"
    except OSError:
        return False


@pytest.mark.skipif(not os.path.isdir("/proc"), reason="finds the workers through /proc")
def test_workers_end_when_the_main_process_is_killed(write_sweep, tmp_path, subprocess_env):
    # The workers ignore SIGTERM (signals are the main process's); after a SIGKILL of the main
    # process (or the OOM killer) they must still end, and the forkserver with them.
    path = write_sweep(SLOW_SWEEP, base="dilatancy_gaussian_2d_hemisphere.toml")
    out = tmp_path / "o.zarr"
    cmd = [sys.executable, "-m", "shearband", "sweep", str(path), "-o", str(out),
           "--no-progress", "--processes", "2"]
    proc = subprocess.Popen(cmd, env=subprocess_env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.monotonic() + 60.0
    while time.monotonic() < deadline and proc.poll() is None and _done_count(out) < 2:
        time.sleep(0.005)
    below = _descendants(proc.pid)
    assert proc.poll() is None and len(below) >= 3, "the sweep ended before its workers were seen"
    proc.kill()
    proc.wait(timeout=30)
    deadline = time.monotonic() + 30.0
    while time.monotonic() < deadline and any(_alive(pid) for pid in below):
        time.sleep(0.05)
    left = [pid for pid in below if _alive(pid)]
    for pid in left:
        os.kill(pid, signal.SIGKILL)
    assert not left, f"{len(left)} of the sweep's {len(below)} processes outlived it"


@pytest.mark.parametrize(("signum", "code"), [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_cli_signal_to_the_process_group_on_processes(write_sweep, tmp_path, subprocess_env,
                                                      signum, code):
    # A Ctrl-C reaches every process of the group, the workers too: they ignore it and finish
    # their batch, the command writes it and exits 128 + signal with no traceback; --resume
    # completes the store.
    path = write_sweep(SLOW_SWEEP, base="dilatancy_gaussian_2d_hemisphere.toml")
    interrupt_and_resume(path, tmp_path, subprocess_env, ["--processes", "2"],
                         lambda proc: os.killpg(proc.pid, signum), code, new_session=True)


@pytest.mark.parametrize(("points", "batches", "kw", "expected"), [
    (10**5, 13, {}, ("processes", 2)),                 # large: processes, one per core
    (8192, 2, {}, ("processes", 2)),                   # the threshold itself
    (8191, 2, {}, ("threads", 2)),                     # below it: threads
    (10**5, 1, {}, ("threads", 1)),                    # one batch: nothing to share
    (10**5, 13, {"cores": 1}, ("threads", 1)),         # one core
    (50, 5, {"processes": 3}, ("processes", 3)),       # asked for: kept, even when small
    (50, 2, {"processes": 3}, ("processes", 2)),       # but never more than the batches
    (10**5, 13, {"threads": 4}, ("threads", 4)),
    (0, 0, {}, ("threads", 1)),                        # nothing to compute
])
def test_choose_workers(points, batches, kw, expected):
    assert choose_workers(points, batches, **{"cores": 2, **kw}) == expected


@pytest.mark.parametrize("kw", [{"processes": 0}, {"processes": 1.5}, {"processes": True},
                                {"threads": -1}])
def test_bad_worker_count_is_refused_before_any_work(write_sweep, tmp_path, kw):
    (name, value), = kw.items()
    with pytest.raises(ValueError, match=rf"{name} = {value!r}: expected an integer >= 1"):
        run_sweep(load_sweep(write_sweep(MIXED)), tmp_path / "o.zarr", progress=False, **kw)
    assert not (tmp_path / "o.zarr").exists()


def test_threads_and_processes_together_are_refused(write_sweep, tmp_path):
    with pytest.raises(ValueError, match="threads = 2 and processes = 2: expected at most one"):
        run_sweep(load_sweep(write_sweep(MIXED)), tmp_path / "o.zarr", progress=False,
                  threads=2, processes=2)
    assert not (tmp_path / "o.zarr").exists()


def test_slots_fall_back_to_the_temporary_directory_when_dev_shm_is_full(monkeypatch):
    import tempfile

    class Full:
        f_bavail, f_frsize = 1, 4096

    monkeypatch.setattr(_engine.os, "statvfs", lambda path: Full)
    with _engine._Slots(3, 100, 7) as slots:
        assert len(slots.free) == 3
        for path in slots.free:
            assert os.path.dirname(os.path.dirname(path)) == tempfile.gettempdir()
            assert os.path.getsize(path) == _engine._slot_layout(100, 7)[1]
        where = os.path.dirname(slots.free[0])
    assert not os.path.exists(where)


def test_tasks_of_one_batch_on_several_workers_give_the_one_thread_store(write_sweep, tmp_path,
                                                                          monkeypatch):
    # Pieces of 2 points: each batch of 6 (two methods, 3 points each) is 4 tasks, spread over
    # the workers and finishing in any order; their method names are merged into the batch's.
    # The pieces are made in the main process, so the one-thread run makes the same ones.
    monkeypatch.setattr(_engine, "SOLVE_BATCH", 2)
    sweep = load_sweep(write_sweep("""
        [axes]
        "density.length" = [0.7, 1.3, 2.0, 3.0]
        "density.delta_phi" = [0.004, 0.01, 0.02]
        "solver.rtol" = [1e-6]
        "solver.method" = ["quadrature", "scipy_ivp"]
        [sweep]
        r = { linspace = [0.0, 20.0, 9] }
        batch_size = 6
        """))
    jobs = _engine.plan_jobs(sweep)
    assert [len(_engine._tasks(job)) for job in jobs] == [4] * 4
    one = run_sweep(sweep, tmp_path / "one.zarr", progress=False, threads=1)
    two = run_sweep(sweep, tmp_path / "two.zarr", progress=False, processes=2)
    assert (one.computed, two.computed, two.failed) == (24, 24, 0)
    ds = _load(tmp_path / "two.zarr")
    assert_identical(_load(tmp_path / "one.zarr"), ds)
    names = ds.method.attrs["flag_meanings"].split()[1:]
    assert sorted({names[int(c)] for c in np.unique(ds.method.values)}) == ["quadrature",
                                                                           "scipy_ivp"]
    assert np.all(ds.method.values[..., 0] != ds.method.values[..., 1])


@pytest.mark.skipif(not os.path.isdir("/proc"), reason="finds the workers through /proc")
def test_a_failed_layout_on_processes_is_the_error_and_leaves_nothing(write_sweep, tmp_path,
                                                                       monkeypatch):
    # The store is laid out on a thread while the workers already solve: its failure is the
    # sweep's error (exit 2 from the command), nothing is written, and the pool ends with it.
    from shearband.errors import DataFileError

    sweep = load_sweep(write_sweep(SLOW_SWEEP, base="dilatancy_gaussian_2d_hemisphere.toml"))
    calls = []

    def fails(path, sweep):
        calls.append(len(_grandchildren()))
        time.sleep(0.5)  # the workers start meanwhile
        raise DataFileError(f"{path}: cannot create the sweep store (No space left on device)")

    monkeypatch.setattr(_engine, "create_store", fails)
    out = tmp_path / "o.zarr"
    with pytest.raises(DataFileError, match="No space left on device"):
        run_sweep(sweep, out, progress=False, processes=2)
    assert calls and not out.exists() and list(tmp_path.glob("*.zarr")) == []
    deadline = time.monotonic() + 10.0
    while time.monotonic() < deadline and _grandchildren():
        time.sleep(0.05)
    assert _grandchildren() == []
