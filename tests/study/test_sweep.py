"""Sweeps: equal to single solves, resumable after SIGKILL, identical on Dask, failures kept."""

import os
import re
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
import zarr

import shearband
from shearband.errors import DataFileError
from shearband.numerics._batch import STATUSES, status_code
from shearband.solvers import Quadrature
from shearband.study import load_sweep, run_sweep

VARIABLES = ("A", "r_half", "r_1e", "error_estimate", "V", "phi", "status", "method", "nodes",
             "done")


def _load(path):
    with xr.open_zarr(path) as ds:
        return ds.load()


def assert_identical(a, b):
    for name in VARIABLES:
        assert np.array_equal(a[name].values, b[name].values, equal_nan=name not in (
            "status", "method", "nodes", "done")), name


def test_few_hundred_points_equal_single_solves(write_sweep, tmp_path):
    path = write_sweep("""
        [axes]
        "p0.p0_ref" = [0.97, 0.98, 0.99, 0.995]
        "density.delta_phi" = { linspace = [0.0, 0.03, 12] }
        "density.length" = [0.5, 1.0, 2.0, 4.0, 8.0, 16.0]
        [sweep]
        r = { linspace = [0.0, 40.0, 41] }
        batch_size = 50
        """)
    sweep = load_sweep(path)
    assert sweep.size == 288
    report = run_sweep(sweep, tmp_path / "o.zarr", progress=False)
    assert (report.computed, report.failed, report.already_done) == (288, 0, 0)
    ds = _load(tmp_path / "o.zarr")
    _assert_equal_single_solves(sweep, ds)
    # Both methods occurred: delta_phi = 0 is the closed form, the rest quadrature.
    names = ds.method.attrs["flag_meanings"].split()
    assert set(np.unique(ds.method.values)) == {names.index("analytic") - 1,
                                                names.index("quadrature") - 1}


def _assert_equal_single_solves(sweep, ds):
    assert bool(ds.done.all())
    names = ds.method.attrs["flag_meanings"].split()
    base = sweep.base
    for idx in np.ndindex(sweep.shape):
        values = {k: v[i] for (k, v), i in zip(sweep.axes.items(), idx, strict=True)}
        sol = shearband.solve(base.with_values(values), throw=False)
        point = ds.isel(dict(zip(sweep.axes, idx, strict=True)))
        assert names[int(point.method) + 1] == sol.method
        assert int(point.status) == status_code(sol.status)
        for name in ("A", "r_half", "r_1e", "error_estimate"):
            assert float(point[name]) == getattr(sol, name), (name, values)
        assert np.array_equal(point.V.values, sol.velocity(sweep.r)), values
        phi = base.with_values(values).model.density.phi(sweep.r)
        assert np.array_equal(point.phi.values, phi), values


def test_mixed_axes_equal_single_solves(write_sweep, tmp_path):
    # Structural axes (profile, kernel) crossed with numeric ones, one batch holding several
    # groups: every point equals its own solve.
    sweep = load_sweep(write_sweep("""
        [axes]
        "density.profile" = ["exponential", "gaussian"]
        "density.delta_phi" = [0.0, 0.02]
        "model.kernel" = ["flat", "hemisphere"]
        "p0.p0_ref" = [0.98, 0.99]
        [sweep]
        r = { linspace = [0.0, 30.0, 13] }
        batch_size = 8
        """))
    assert run_sweep(sweep, tmp_path / "o.zarr", progress=False).failed == 0
    _assert_equal_single_solves(sweep, _load(tmp_path / "o.zarr"))


def test_batch_of_hemisphere_scenes_equals_single_solves(cases_dir):
    case = shearband.load_case(os.path.join(cases_dir, "dilatancy_gaussian_2d_hemisphere.toml"))
    models = [case.with_values({"density.delta_phi": d, "density.length": L}).model
              for d in (0.005, 0.03) for L in (0.5, 4.0)]
    r = np.linspace(0.0, 20.0, 9)
    solver = Quadrature(rtol=1e-10)
    batch = solver.solve_batch(models, r)
    for i, m in enumerate(models):
        sol = solver.solve(m, shearband.solvers.OutputGrid(r=tuple(r)))
        assert (batch.A[i], batch.r_half[i], batch.r_1e[i]) == (sol.A, sol.r_half, sol.r_1e)
        assert np.array_equal(batch.V[i], sol.V) and batch.nodes[i] == sol.stats.nodes
        assert batch.evaluations[i] == sol.stats.evaluations
    assert len(set(batch.nodes)) > 1  # the scenes stopped at different levels


def test_max_refinements_recorded_not_dropped(tmp_path, cases_dir):
    from shearband.cli import main

    case = Path(cases_dir, "dilatancy_exponential_3d.toml").read_text()
    case = case.replace('method = "auto"', 'method = "quadrature"\noptions = { max_nodes = 65 }')
    (tmp_path / "base.toml").write_text(case)
    path = tmp_path / "s.toml"
    path.write_text('base = "base.toml"\n[axes]\n"solver.rtol" = [1e-3, 1e-14]\n'
                    '"density.length" = [1.0, 3.0]\n[sweep]\nr = [0.0, 5.0, 10.0]\n'
                    'batch_size = 3\n')
    out = tmp_path / "o.zarr"
    assert main(["sweep", str(path), "-o", str(out), "--no-progress"]) == 1
    ds = _load(out)
    assert bool(ds.done.all())
    status = ds.status.values
    assert np.all(status[0] == status_code(shearband.Status.success))
    assert np.all(status[1] == status_code(shearband.Status.max_refinements))
    legend = ds.status.attrs["flag_meanings"].split()
    assert legend[status[1, 0] + 1] == "max_refinements"
    # A failed point keeps what the solver reached, and its error estimate says why.
    assert np.all(np.isfinite(ds.A.values[1])) and np.all(ds.error_estimate.values[1] > 1e-14)


def test_dask_path_is_identical(write_sweep, tmp_path):
    from distributed import Client, LocalCluster

    path = write_sweep("""
        [axes]
        "density.delta_phi" = { linspace = [0.0, 0.03, 6] }
        "density.length" = [1.0, 3.0, 10.0]
        "model.kernel" = ["flat", "hemisphere"]
        [sweep]
        r = { linspace = [0.0, 30.0, 16] }
        batch_size = 5
        """)
    sweep = load_sweep(path)
    run_sweep(sweep, tmp_path / "local.zarr", progress=False)
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                      dashboard_address=None) as cluster, Client(cluster) as client:
        report = run_sweep(sweep, tmp_path / "dask.zarr", client=client, progress=False)
    assert report.computed == sweep.size
    assert_identical(_load(tmp_path / "local.zarr"), _load(tmp_path / "dask.zarr"))
    # Worker processes run BLAS single-threaded (distributed sets OPENBLAS_NUM_THREADS=1);
    # the numbers must not depend on that either.
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=True,
                      dashboard_address=None) as cluster, Client(cluster) as client:
        run_sweep(sweep, tmp_path / "procs.zarr", client=client, progress=False)
    assert_identical(_load(tmp_path / "local.zarr"), _load(tmp_path / "procs.zarr"))


def _done_count(store):
    try:
        return int(np.sum(zarr.open_group(store, mode="r", zarr_format=2)["done"][...]))
    except Exception:  # the store is still being created
        return -1


#: 96 points in batches of 2: long enough to be killed or interrupted halfway.
#: Two kernels (two groups a batch), delta_phi = 0 (the closed form) beside quadrature, an
#: edge batch of 2 points: 42 points in 12 batches.
MIXED = """
    [axes]
    "model.kernel" = ["flat", "hemisphere"]
    "density.delta_phi" = [0.0, 0.01, 0.03]
    "density.length" = { logspace = [-0.3, 1.0, 7] }
    [sweep]
    r = { linspace = [0.0, 30.0, 11] }
    batch_size = 5
    """

SLOW_SWEEP = """
    [axes]
    "density.delta_phi" = { linspace = [0.002, 0.03, 12] }
    "density.length" = { linspace = [0.5, 4.0, 8] }
    [sweep]
    r = { linspace = [0.0, 20.0, 11] }
    batch_size = 2
    """


def test_sigkill_then_resume_is_complete_and_identical(write_sweep, tmp_path, subprocess_env):
    path = write_sweep(SLOW_SWEEP, base="dilatancy_gaussian_2d_hemisphere.toml")
    sweep = load_sweep(path)
    out = tmp_path / "killed.zarr"
    cmd = [sys.executable, "-m", "shearband", "sweep", str(path), "-o", str(out), "--no-progress"]
    proc = subprocess.Popen(cmd, env=subprocess_env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 60.0
    killed_at = 0
    while time.monotonic() < deadline and proc.poll() is None:
        if _done_count(out) >= 6:  # three batches are finished: kill it mid-run
            proc.send_signal(signal.SIGKILL)
            break
        time.sleep(0.005)
    proc.wait()
    assert proc.returncode == -signal.SIGKILL, "the sweep finished before it could be killed"
    killed_at = _done_count(out)
    assert 6 <= killed_at < sweep.size

    # Resuming without --resume is refused; with it, only the unfinished batches are computed.
    result = subprocess.run(cmd, env=subprocess_env, capture_output=True, text=True)
    assert result.returncode == 2 and "--resume" in result.stderr
    result = subprocess.run([*cmd, "--resume"], env=subprocess_env, capture_output=True,
                            text=True)
    assert result.returncode == 0, result.stderr
    computed = int(re.search(r"computed (\d+)", result.stdout).group(1))
    assert computed == sweep.size - killed_at
    assert f"{killed_at} already done" in result.stdout

    run_sweep(sweep, tmp_path / "whole.zarr", progress=False)
    assert_identical(_load(out), _load(tmp_path / "whole.zarr"))

    # A second resume has nothing left to do.
    again = run_sweep(sweep, out, resume=True, progress=False)
    assert (again.computed, again.already_done) == (0, sweep.size)


def test_resume_refuses_a_different_sweep(write_sweep, tmp_path):
    first = load_sweep(write_sweep('[axes]\n"density.length" = [1.0, 2.0]\n[sweep]\n'
                                   'r = [0.0, 1.0]\n'))
    run_sweep(first, tmp_path / "o.zarr", progress=False)
    other = load_sweep(write_sweep('[axes]\n"density.length" = [1.0, 2.5]\n[sweep]\n'
                                   'r = [0.0, 1.0]\n', name="t.toml"))
    with pytest.raises(DataFileError, match="different sweep"):
        run_sweep(other, tmp_path / "o.zarr", resume=True, progress=False)


def test_cli_netcdf_export_and_attributes(write_sweep, tmp_path):
    from shearband.cli import main

    path = write_sweep('[axes]\n"density.length" = [1.0, 2.0]\n"model.kernel" = ["flat", '
                       '"uniform"]\n[sweep]\nr = [0.0, 4.0, 8.0]\n')
    out, nc = tmp_path / "o.zarr", tmp_path / "o.nc"
    assert main(["sweep", str(path), "-o", str(out), "--netcdf", str(nc), "--no-progress"]) == 0
    with xr.open_dataset(nc) as ds:
        assert ds.sizes == {"density.length": 2, "model.kernel": 2, "r": 3}
        assert list(ds["model.kernel"].values) == ["flat", "uniform"]
        assert ds.attrs["shearband_version"] == shearband.__version__
        assert "free_volume" in ds.attrs["base_case"]
        assert ds.attrs["sweep_hash"] == load_sweep(path).spec_hash()
        assert np.all(ds.V.values[..., 0] == 1.0) or np.allclose(ds.V.values[..., 0], 1.0,
                                                                  rtol=0, atol=1e-15)
        assert STATUSES[int(ds.status.values.ravel()[0])] is shearband.Status.success


def test_cli_scheduler_address(write_sweep, tmp_path):
    from distributed import LocalCluster

    from shearband.cli import main

    path = write_sweep('[axes]\n"density.length" = [1.0, 2.0, 4.0]\n"density.delta_phi" = '
                       '[0.01, 0.02]\n[sweep]\nr = [0.0, 4.0, 8.0]\nbatch_size = 2\n')
    run_sweep(load_sweep(path), tmp_path / "local.zarr", progress=False)
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False,
                      dashboard_address=None) as cluster:
        code = main(["sweep", str(path), "-o", str(tmp_path / "remote.zarr"), "--no-progress",
                     "--scheduler", cluster.scheduler_address])
    assert code == 0
    assert_identical(_load(tmp_path / "local.zarr"), _load(tmp_path / "remote.zarr"))


def test_progress_bar_on_stderr(write_sweep, tmp_path, capsys):
    from shearband.cli import main

    path = write_sweep('[axes]\n"density.length" = [1.0, 2.0, 3.0]\n[sweep]\nr = [0.0, 1.0]\n'
                       'batch_size = 1\n')
    assert main(["sweep", str(path), "-o", str(tmp_path / "o.zarr")]) == 0
    captured = capsys.readouterr()
    assert "3/3" in captured.err and "pt/s" in captured.err and "<" in captured.err  # rate, ETA
    assert "computed 3 in 3 batches" in captured.out


def _small(write_sweep, name="s.toml"):
    return write_sweep('[axes]\n"density.length" = [1.0, 2.0, 3.0]\n[sweep]\nr = [0.0, 1.0]\n'
                       'batch_size = 1\n', name=name)


def _open_strictly(store):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with xr.open_zarr(store) as ds:
            return ds.load()


def test_store_opens_without_warning_after_a_run_and_a_resume(write_sweep, tmp_path):
    sweep = load_sweep(_small(write_sweep))
    out = tmp_path / "o.zarr"
    run_sweep(sweep, out, progress=False)
    assert bool(_open_strictly(out).done.all())
    # A store without consolidated metadata (an older one) gets it from the next resume.
    (out / ".zmetadata").unlink()
    again = run_sweep(sweep, out, resume=True, progress=False)
    assert again.computed == 0
    assert_identical(_open_strictly(out), _load(out))


def test_resume_refuses_an_edited_table(tmp_path, cases_dir):
    table = tmp_path / "t.csv"
    table.write_text("phi,p0\n0.5,0.999\n0.6,0.99\n0.64,0.9\n")
    case = Path(cases_dir, "dilatancy_exponential_3d.toml").read_text()
    start, end = case.index("[p0]"), case.index("[density]")
    (tmp_path / "base.toml").write_text(case[:start] + '[p0]\nlaw = "table"\nfile = "t.csv"\n\n'
                                        + case[end:])
    path = tmp_path / "s.toml"
    path.write_text('base = "base.toml"\n[axes]\n"density.length" = [1.0, 2.0]\n[sweep]\n'
                    'r = [0.0, 3.0]\nbatch_size = 1\n')
    run_sweep(load_sweep(path), tmp_path / "o.zarr", progress=False)
    table.write_text("phi,p0\n0.5,0.999\n0.6,0.95\n0.64,0.9\n")  # the path is unchanged
    with pytest.raises(DataFileError, match=r"different sweep .* contents of every table file"):
        run_sweep(load_sweep(path), tmp_path / "o.zarr", resume=True, progress=False)


def test_interrupted_creation_leaves_no_store(write_sweep, tmp_path, monkeypatch):
    sweep = load_sweep(_small(write_sweep))
    out = tmp_path / "o.zarr"

    def interrupted(self, selection, value):
        raise KeyboardInterrupt

    with monkeypatch.context() as patch:
        patch.setattr(zarr.Array, "__setitem__", interrupted)
        with pytest.raises(KeyboardInterrupt):
            run_sweep(sweep, out, progress=False)
    assert not out.exists()
    report = run_sweep(sweep, out, progress=False)  # a fresh run: no "already exists"
    assert report.computed == sweep.size
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".o.zarr")] == []


def test_resume_repairs_a_partial_store(write_sweep, tmp_path):
    import shutil

    from shearband.cli import main

    path = _small(write_sweep)
    sweep = load_sweep(path)
    whole, out = tmp_path / "whole.zarr", tmp_path / "o.zarr"
    run_sweep(sweep, whole, progress=False)
    # What an interrupted creation by an older version left: part of the variables, no point
    # done, no consolidated metadata.
    shutil.copytree(whole, out)
    for name in ("A", "done", "phi", ".zmetadata"):
        shutil.rmtree(out / name) if (out / name).is_dir() else (out / name).unlink()
    assert main(["sweep", str(path), "-o", str(out), "--no-progress"]) == 2
    assert main(["sweep", str(path), "-o", str(out), "--resume", "--no-progress"]) == 0
    assert_identical(_open_strictly(out), _load(whole))


def test_resume_refuses_a_damaged_store_with_points_done(write_sweep, tmp_path, capsys):
    import shutil

    from shearband.cli import main

    path = _small(write_sweep)
    out = tmp_path / "o.zarr"
    run_sweep(load_sweep(path), out, progress=False)
    shutil.rmtree(out / "V")
    assert main(["sweep", str(path), "-o", str(out), "--resume", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "damaged sweep store" in err and err.count("\n") == 1


def test_netcdf_target_checked_before_the_sweep_runs(write_sweep, tmp_path, capsys):
    from shearband.cli import main

    path = _small(write_sweep)
    out = tmp_path / "o.zarr"
    cmd = ["sweep", str(path), "-o", str(out), "--no-progress", "--netcdf"]
    (tmp_path / "a_file").write_text("")
    assert main([*cmd, ""]) == 2  # Path("") is ".": it was called a directory
    assert "--netcdf '': expected a file path, got an empty one" in capsys.readouterr().err
    assert main([*cmd, str(tmp_path / "a_file" / "o.nc")]) == 2  # no such directory
    assert "not writable" in capsys.readouterr().err and not out.exists()
    unrelated = tmp_path / "keep.nc"
    unrelated.write_text("precious")
    assert main([*cmd, str(unrelated)]) == 2
    assert "not an export of this sweep" in capsys.readouterr().err and not out.exists()
    assert unrelated.read_text() == "precious"
    # An export of the same sweep is replaced (exported again after a resume).
    nc = tmp_path / "o.nc"
    assert main([*cmd, str(nc)]) == 0
    assert main([*cmd, str(nc), "--resume"]) == 0
    with xr.open_dataset(nc) as ds:
        assert ds.attrs["sweep_hash"] == load_sweep(path).spec_hash()


def test_netcdf_directory_that_refuses_files_is_checked_before_the_sweep(write_sweep, tmp_path,
                                                                        capsys, monkeypatch):
    """A directory where os.access says yes but no file can be created (root on /sys or on a
    read-only mount): the export used to fail after the whole sweep, exit 1 with a traceback."""
    import tempfile

    from shearband.cli import main

    nc_dir = tmp_path / "nc"
    nc_dir.mkdir()
    real = tempfile.mkstemp

    def refused(*args, **kwargs):
        if Path(kwargs.get("dir", "")) == nc_dir:
            raise PermissionError(13, "Permission denied")
        return real(*args, **kwargs)

    monkeypatch.setattr(tempfile, "mkstemp", refused)
    out = tmp_path / "o.zarr"
    assert main(["sweep", str(_small(write_sweep)), "-o", str(out), "--no-progress",
                 "--netcdf", str(nc_dir / "o.nc")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "not writable (Permission denied)" in err, err
    assert not out.exists() and os.listdir(nc_dir) == []


@pytest.mark.parametrize("address", ["garbage", "tcp://127.0.0.1:1"])
def test_unusable_scheduler_is_a_one_line_error(write_sweep, tmp_path, capsys, monkeypatch,
                                                address):
    from shearband.cli import _sweep, main

    monkeypatch.setattr(_sweep, "CONNECT_TIMEOUT_S", 0.5)
    out = tmp_path / "o.zarr"
    code = main(["sweep", str(_small(write_sweep)), "-o", str(out), "--no-progress",
                 "--scheduler", address])
    err = capsys.readouterr().err
    assert code == 2 and f"--scheduler {address!r}: cannot connect" in err
    assert err.count("\n") == 1 and "Traceback" not in err and not out.exists()


def test_threads_give_the_one_thread_store_bit_for_bit(write_sweep, tmp_path, monkeypatch):
    # Many batches of uneven groups (two methods, two kernels, an edge chunk), solved 1 and 3
    # at a time, and in pieces of at most 2 points: the stores are identical, and equal one
    # solve per point.
    from shearband.study import _engine

    sweep = load_sweep(write_sweep(MIXED))
    one = run_sweep(sweep, tmp_path / "one.zarr", progress=False, threads=1)
    three = run_sweep(sweep, tmp_path / "three.zarr", progress=False, threads=3)
    assert (one.batches, one.computed, three.computed) == (12, 42, 42)
    assert_identical(_load(tmp_path / "one.zarr"), _load(tmp_path / "three.zarr"))
    calls = []
    solve_group = _engine._solve_group
    monkeypatch.setattr(_engine, "SOLVE_BATCH", 2)
    monkeypatch.setattr(_engine, "_solve_group", lambda *a: calls.append(len(a[1])) or
                        solve_group(*a))
    run_sweep(sweep, tmp_path / "pieces.zarr", progress=False, threads=3)
    # A batch of 5 points goes in pieces of 1, 2 and 2, the edge batch of 2 whole.
    assert sorted(set(calls)) == [1, 2] and sum(calls) == 42
    assert_identical(_load(tmp_path / "one.zarr"), _load(tmp_path / "pieces.zarr"))
    _assert_equal_single_solves(sweep, _load(tmp_path / "pieces.zarr"))


def test_sweep_runs_inside_a_running_event_loop(write_sweep, tmp_path):
    # The store is written through zarr's asynchronous API on the writer's own loop and
    # thread, so a caller that is itself inside an event loop (a notebook cell) can run a sweep;
    # the store equals one solve per point.
    import asyncio

    sweep = load_sweep(write_sweep("""
        [axes]
        "density.delta_phi" = [0.01, 0.03]
        "density.length" = [0.5, 2.0, 8.0]
        [sweep]
        r = { linspace = [0.0, 30.0, 7] }
        batch_size = 4
        """))

    async def cell():
        return run_sweep(sweep, tmp_path / "o.zarr", progress=False)

    report = asyncio.run(cell())
    assert (report.computed, report.batches, report.failed) == (6, 2, 0)
    ds = _load(tmp_path / "o.zarr")
    assert bool(ds.done.all())
    _assert_equal_single_solves(sweep, ds)


@pytest.mark.parametrize("threads", [0, -1, 1.5, True])
def test_bad_thread_count_is_refused_before_any_work(write_sweep, tmp_path, threads):
    with pytest.raises(ValueError, match=rf"threads = {threads!r}: expected an integer >= 1"):
        run_sweep(load_sweep(_small(write_sweep)), tmp_path / "o.zarr", progress=False,
                  threads=threads)
    assert not (tmp_path / "o.zarr").exists()


def test_cli_threads_flag(write_sweep, tmp_path, capsys):
    from shearband.cli import main

    path = _small(write_sweep)
    assert main(["sweep", str(path), "-o", str(tmp_path / "a.zarr"), "--no-progress",
                 "--threads", "2"]) == 0
    run_sweep(load_sweep(path), tmp_path / "b.zarr", progress=False, threads=1)
    assert_identical(_load(tmp_path / "a.zarr"), _load(tmp_path / "b.zarr"))
    capsys.readouterr()
    for flags in (["--threads", "0"], ["--threads", "2", "--workers", "2"]):
        with pytest.raises(SystemExit) as exc:
            main(["sweep", str(path), "-o", str(tmp_path / "c.zarr"), "--no-progress", *flags])
        assert exc.value.code == 2
        err = capsys.readouterr().err
        assert "Traceback" not in err and ("invalid count '0'" in err or "not allowed" in err)
    assert not (tmp_path / "c.zarr").exists()


def test_interrupt_on_threads_stops_cleanly_and_resumes(write_sweep, tmp_path, monkeypatch):
    # SIGINT while the third batch is being solved: it finishes and is written, no batch
    # starts after the signal, every point marked done holds its values, and --resume
    # completes the same store.
    import threading

    from shearband._interrupt import Interrupted, handling_signals
    from shearband.study import _engine

    sweep = load_sweep(write_sweep("""
        [axes]
        "density.delta_phi" = { linspace = [0.002, 0.03, 10] }
        "density.length" = { linspace = [0.5, 4.0, 6] }
        [sweep]
        r = { linspace = [0.0, 20.0, 7] }
        batch_size = 3
        """))
    out = tmp_path / "o.zarr"
    third = _engine.plan_jobs(sweep)[2].region
    started = []
    run_job = _engine.run_job

    def signalling(job):
        started.append(job.region)
        if job.region == third:
            os.kill(os.getpid(), signal.SIGINT)
            assert threading.current_thread() is not threading.main_thread()
        return run_job(job)

    with monkeypatch.context() as patch, handling_signals(), pytest.raises(Interrupted):
        patch.setattr(_engine, "run_job", signalling)
        run_sweep(sweep, out, progress=False, threads=2)
    with xr.open_zarr(out) as ds:
        done = ds.done.values
        status = ds.status.values
    assert np.all(done[third])
    assert int(done.sum()) == 3 * len(started) and len(started) <= 5  # 3 in flight at most
    assert np.all(status[done] == status_code(shearband.Status.success))
    assert np.all(status[~done] == -1)
    report = run_sweep(sweep, out, resume=True, progress=False)
    assert report.computed == sweep.size - int(done.sum())
    run_sweep(sweep, tmp_path / "whole.zarr", progress=False, threads=1)
    assert_identical(_load(out), _load(tmp_path / "whole.zarr"))


def interrupt_and_resume(path, tmp_path, env, extra_args, send, code, new_session=False):
    """Run ``shearband sweep path`` (plus ``extra_args``) as a command, call ``send(proc)`` once 4
    points are done, and check: exit ``code`` with no traceback and an "interrupted" last line,
    4 <= points done < 96, and ``--resume`` finishing a store identical to one uninterrupted run."""
    out = tmp_path / "o.zarr"
    cmd = [sys.executable, "-m", "shearband", "sweep", str(path), "-o", str(out), "--no-progress",
           *extra_args]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            text=True, start_new_session=new_session)
    deadline = time.monotonic() + 60.0
    while time.monotonic() < deadline and proc.poll() is None and _done_count(out) < 4:
        time.sleep(0.005)
    assert proc.poll() is None, "the sweep finished before it could be interrupted"
    send(proc)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == code, err
    assert "Traceback" not in err and "interrupted" in err.strip().splitlines()[-1]
    done = _done_count(out)
    assert 4 <= done < 96
    result = subprocess.run([*cmd, "--resume"], env=env, capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert f"{done} already done" in result.stdout
    run_sweep(load_sweep(path), tmp_path / "whole.zarr", progress=False, threads=1)
    assert_identical(_load(out), _load(tmp_path / "whole.zarr"))


def test_cli_sigint_exits_130_and_resumes(write_sweep, tmp_path, subprocess_env):
    # The command on its default threads: SIGINT once batches are done exits 130 with no
    # traceback, the store keeps what was written, and --resume completes it.
    path = write_sweep(SLOW_SWEEP, base="dilatancy_gaussian_2d_hemisphere.toml")
    interrupt_and_resume(path, tmp_path, subprocess_env, [],
                         lambda proc: proc.send_signal(signal.SIGINT), 130)
