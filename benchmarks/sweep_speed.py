"""Sweep throughput for prescribed-profile scenes: batched vs one call per point, one run.

Scene: cases/dilatancy_exponential_3d.toml (3-D, flat kernel, free-volume law, exponential
dilated layer), points varying p0_ref, delta_phi and length; rtol = 1e-10; V and phi reported
on a fixed grid of R radii. Rows:

- ``solve per point``: ``Quadrature.solve(model, grid)`` once per point (the baseline).
- ``solve_batch``: ``Quadrature.solve_batch`` on the engine's own batches (its stacks), one
  thread: the solver time alone.
- ``sweep engine in-process``: ``run_sweep`` end to end (store creation, chunk writes) on 1
  thread and on one thread per core (the default); ``--workers 2``: on a local Dask cluster of
  2 processes. "beyond start-up" subtracts the store creation; the engine's own overhead is
  the 1-thread engine beyond start-up minus ``solve_batch``.
- validation (``load_sweep``: every point checked) and store creation, per point, apart.
- ``--batches``: the per-point cost of ``solve_batch`` alone and of the engine on every core,
  against the batch size.
- ``shearband sweep`` of ``--cli-points`` points (100 x 100 x 10 for 10^5), timed as a command
  on every core and with ``--threads 1``, and a one-point sweep for the start-up (imports,
  validation, store creation); the rate beyond start-up is points / (difference).
- ``--stages``: where the time of one in-process sweep of ``--cli-points`` points goes: each
  stage's wall time and CPU time (summed over threads), on 1 thread and on every core, and the
  top of a cProfile of the 1-thread run.

Times are the minimum over repeats after a warm-up. The machine may be shared: compare rows of
one run, not runs; the load average is printed. Usage: python benchmarks/sweep_speed.py
[--points N] [--radii R] [--batch B] [--cli-points N] [--batches 512,2048,8192] [--stages]
"""

from __future__ import annotations

import argparse
import cProfile
import io
import os
import pstats
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from shearband.bench._timing import time_call
from shearband.solvers import OutputGrid, Quadrature

ROOT = Path(__file__).resolve().parents[1]
CASE = ROOT / "cases" / "dilatancy_exponential_3d.toml"


def best(fn, repeats=3):
    """The minimum of ``repeats`` timed calls after one untimed call (seconds)."""
    return time_call(fn, repeats=repeats, warmup=0)[1].best


SWEEP = """
base = "{case}"
[axes]
"p0.p0_ref" = {{ linspace = [0.98, 0.995, {a}] }}
"density.delta_phi" = {{ linspace = [0.001, 0.03, {b}] }}
"density.length" = {{ logspace = [-0.3, 1.3, {c}] }}
[sweep]
r = {{ linspace = [0.0, 30.0, {radii}] }}
batch_size = {batch}
"""


def write_sweep(path: Path, a: int, b: int, c: int, radii: int, batch: int) -> Path:
    path.write_text(SWEEP.format(case=CASE, a=a, b=b, c=c, radii=radii, batch=batch))
    return path


def time_cli(sweep_file: Path, out: Path, *flags: str) -> float:
    """Wall time of one ``shearband sweep`` command (a fresh process), seconds."""
    shutil.rmtree(out, ignore_errors=True)
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src")}
    start = time.perf_counter()
    subprocess.run([sys.executable, "-m", "shearband", "sweep", str(sweep_file), "-o", str(out),
                    "--no-progress", *flags], check=True, env=env, stdout=subprocess.DEVNULL)
    return time.perf_counter() - start


def cli_side(n_points: int) -> tuple[int, int, int]:
    """The axes of the command-line sweep: a x a x c points, about n_points (100 x 100 x 10)."""
    a = round(np.sqrt(n_points / 10))
    return a, a, max(1, n_points // (a * a))


#: The stages of :class:`Stages` (the engine function wrapped -> its label).
STAGES = {"create_store": "store creation", "plan_jobs": "planning (stacks per batch)",
          "_solve_group": "solve_batch", "write": "chunk writes (main thread)",
          "consolidate": "consolidation"}


class Stages:
    """Wall and CPU time (``time.thread_time``) per engine stage, each summed over its calls
    (on several threads, solve_batch's wall time is summed over the threads), taken by
    wrapping the engine's functions for the duration of a ``with`` block."""

    def __init__(self):
        from shearband.study import _engine

        self.targets = [(_engine, name) for name in ("create_store", "plan_jobs",
                                                       "_solve_group", "run_job", "consolidate")]
        self.targets.append((_engine.RegionWriter, "write"))
        self.times: dict[str, list[tuple[float, float]]] = {}
        self.lock = threading.Lock()

    def __enter__(self):
        self.saved = [(owner, name, getattr(owner, name)) for owner, name in self.targets]
        for owner, name, fn in self.saved:
            setattr(owner, name, self.timed(name, fn))
        return self

    def __exit__(self, *exc):
        for owner, name, fn in self.saved:
            setattr(owner, name, fn)

    def timed(self, name, fn):
        def call(*args, **kwargs):
            t0, c0 = time.perf_counter(), time.thread_time()
            try:
                return fn(*args, **kwargs)
            finally:
                with self.lock:
                    self.times.setdefault(name, []).append(
                        (time.perf_counter() - t0, time.thread_time() - c0))
        return call

    def total(self, name: str) -> tuple[float, float]:
        rows = self.times.get(name, [])
        return sum(w for w, _ in rows), sum(c for _, c in rows)

    def table(self, wall: float, cpu: float, n: int) -> list[str]:
        rows = [(label, *self.total(name)) for name, label in STAGES.items()]
        job_w, job_c = self.total("run_job")
        solve_w, solve_c = self.total("_solve_group")
        rows.insert(3, ("rest of each batch (assembly, fallback)", job_w - solve_w,
                        job_c - solve_c))
        lines = [f"  {'stage':<42}{'wall us/pt':>11}{'CPU us/pt':>11}"]
        lines += [f"  {label:<42}{w / n * 1e6:>11.2f}{c / n * 1e6:>11.2f}" for label, w, c in rows]
        lines.append(f"  {'whole run_sweep (wall; CPU of all threads)':<42}{wall / n * 1e6:>11.2f}"
                     f"{cpu / n * 1e6:>11.2f}")
        return lines


def stages(tmp: Path, args) -> None:
    """Where the time of one in-process sweep of ``--cli-points`` points goes."""
    from shearband.study import available_cores, load_sweep, run_sweep

    a, b, c = cli_side(args.cli_points)
    sweep_file = write_sweep(tmp / "stages.toml", a, b, c, args.radii, args.batch)
    t0 = time.perf_counter()
    sweep = load_sweep(sweep_file)
    t_load = time.perf_counter() - t0
    n = sweep.size
    warm = load_sweep(write_sweep(tmp / "warm.toml", 8, 8, 8, args.radii, args.batch))
    print(f"where the time of an in-process sweep of {n} points goes (batch {args.batch}, "
          f"{args.radii} radii; load average {os.getloadavg()[0]:.1f}): validation "
          f"(load_sweep) {t_load / n * 1e6:.2f} us/pt")
    for threads in (1, available_cores()):
        shutil.rmtree(tmp / "warm.zarr", ignore_errors=True)
        run_sweep(warm, tmp / "warm.zarr", progress=False, threads=threads)
        shutil.rmtree(tmp / "st.zarr", ignore_errors=True)
        with Stages() as st:
            t0, c0 = time.perf_counter(), time.process_time()
            run_sweep(sweep, tmp / "st.zarr", progress=False, threads=threads)
            wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        print(f" {threads} thread(s): {wall:.2f} s, {n / wall:.0f} solves/s; CPU {cpu:.2f} s")
        for line in st.table(wall, cpu, n):
            print(line)
    shutil.rmtree(tmp / "st.zarr", ignore_errors=True)
    prof = cProfile.Profile()
    prof.enable()
    run_sweep(sweep, tmp / "st.zarr", progress=False, threads=1)
    prof.disable()
    text = io.StringIO()
    pstats.Stats(prof, stream=text).sort_stats("tottime").print_stats(15)
    print(" cProfile of the 1-thread run, by own time:")
    print("\n".join(line for line in text.getvalue().splitlines() if line.strip())[:4000])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=32768)
    ap.add_argument("--radii", type=int, default=31)
    ap.add_argument("--batch", type=int, default=2048)
    ap.add_argument("--cli-points", type=int, default=100_000)
    ap.add_argument("--batches", default="512,1024,2048,4096,8192",
                    help="batch sizes of the per-point cost table ('' for none)")
    ap.add_argument("--stages", action="store_true",
                    help="also the stage breakdown and profile of a --cli-points sweep")
    args = ap.parse_args()

    from shearband.study import available_cores, load_sweep, run_sweep
    from shearband.study._engine import _solve_group, plan_jobs
    from shearband.study._store import create_store

    cores = available_cores()
    load_before = os.getloadavg()[0]
    tmp = Path(tempfile.mkdtemp())
    n_side = round(args.points ** (1 / 3))
    sweep_file = write_sweep(tmp / "bench.toml", n_side, n_side, n_side, args.radii, args.batch)
    t_load = best(lambda: load_sweep(sweep_file))
    sweep = load_sweep(sweep_file)
    n = sweep.size
    jobs = plan_jobs(sweep)
    r = sweep.r
    grid = OutputGrid(r=tuple(r))
    solver = Quadrature(rtol=1e-10)

    # The per-point loop is slow: time a subset of the points.
    sub = [sweep.model(idx) for idx in list(np.ndindex(sweep.shape))[: max(256, n // 32)]]
    t_single = best(lambda: [solver.solve(m, grid) for m in sub], repeats=2) / len(sub)

    def batches(jobs=jobs):
        return [_solve_group(key, models, r) for job in jobs for key, models, *_ in job.groups]

    t_batch = best(batches) / n
    first = jobs[0].groups[0][1]
    batch = solver.solve_batch(first, r)
    singles = [solver.solve(m, grid) for m in first]
    agree = max(float(np.max(np.abs(batch.V - np.array([s.V for s in singles])))),
                float(np.max(np.abs(batch.A / np.array([s.A for s in singles]) - 1.0))))

    def create():
        shutil.rmtree(tmp / "c.zarr", ignore_errors=True)
        create_store(tmp / "c.zarr", sweep)

    t_create = best(create) / n

    def engine(sweep=sweep, **kw):
        shutil.rmtree(tmp / "o.zarr", ignore_errors=True)
        return run_sweep(sweep, tmp / "o.zarr", progress=False, **kw)

    t_engine1 = best(lambda: engine(threads=1), repeats=2) / n
    t_engine = best(engine, repeats=2) / n
    from distributed import Client, LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=None) as cluster, Client(cluster) as client:
        t_dask = best(lambda: engine(client=client), repeats=2) / n

    by_size = []
    for size in [int(s) for s in args.batches.split(",") if s]:
        sized = load_sweep(write_sweep(tmp / f"b{size}.toml", n_side, n_side, n_side,
                                       args.radii, size))
        sized_jobs = plan_jobs(sized)
        by_size.append((size, best(lambda j=sized_jobs: batches(j)) / n,
                        best(lambda s=sized: engine(s), repeats=2) / n))

    a, b, c = cli_side(args.cli_points)
    big = write_sweep(tmp / "big.toml", a, b, c, args.radii, args.batch)
    one = write_sweep(tmp / "one.toml", 1, 1, 1, args.radii, args.batch)
    n_cli = a * b * c
    t_one = min(time_cli(one, tmp / "one.zarr") for _ in range(2))
    t_big = min(time_cli(big, tmp / "big.zarr") for _ in range(2))
    t_big1 = min(time_cli(big, tmp / "big.zarr", "--threads", "1") for _ in range(2))

    print(f"{n} prescribed-profile points ({CASE.name}, rtol 1e-10), V and phi at {args.radii} "
          f"radii, batch {args.batch}, {cores} cores; load average {load_before:.1f} before, "
          f"{os.getloadavg()[0]:.1f} after")
    print(f"{'path':<46}{'us/solve':>10}{'solves/s':>12}{'speed-up':>10}")
    rows = [("solve per point (baseline)", t_single),
            ("solve_batch on the engine's batches", t_batch),
            ("sweep engine in-process, 1 thread", t_engine1),
            ("  beyond start-up (creation subtracted)", t_engine1 - t_create),
            (f"sweep engine in-process, {cores} threads (default)", t_engine),
            ("  beyond start-up (creation subtracted)", t_engine - t_create),
            ("sweep engine --workers 2 (Dask processes)", t_dask),
            ("  beyond start-up (creation subtracted)", t_dask - t_create)]
    for name, t in rows:
        print(f"{name:<46}{t * 1e6:>10.2f}{1.0 / t:>12.0f}{t_single / t:>9.1f}x")
    overhead = t_engine1 - t_create - t_batch
    print(f"engine overhead on 1 thread beyond start-up: {overhead * 1e6:.2f} us/point "
          f"({overhead / t_batch:+.0%} of the solver time); {cores} threads vs 1: "
          f"{t_engine1 / t_engine:.2f}x")
    print(f"start-up, per point: validation (load_sweep) {t_load * 1e6 / n:.2f} us, "
          f"store creation {t_create * 1e6:.2f} us")
    if by_size:
        print(f"{'batch size':>10}{'solve_batch us/pt':>19}{f'engine, {cores} threads':>20}")
        for size, tb, te in by_size:
            print(f"{size:>10}{tb * 1e6:>19.2f}{te * 1e6:>20.2f}")
    print(f"shearband sweep of {n_cli} points: {t_big:.2f} s ({cores} threads), {t_big1:.2f} s "
          f"(--threads 1); of 1 point (start-up): {t_one:.2f} s; beyond start-up "
          f"{n_cli / (t_big - t_one):.0f} solves/s ({n_cli / (t_big1 - t_one):.0f} on 1 thread)")
    print(f"batched vs single solves: max |dV|, |dA/A| = {agree:.1e}")
    if args.stages:
        stages(tmp, args)
    shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
