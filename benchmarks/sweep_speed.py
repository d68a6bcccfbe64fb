"""Sweep throughput for prescribed-profile scenes: batched vs one call per point, one run.

Scene: cases/dilatancy_exponential_3d.toml (3-D, flat kernel, free-volume law, exponential
dilated layer), points varying p0_ref, delta_phi and length; rtol = 1e-10; V and phi reported
on a fixed grid of R radii. Rows:

- ``solve per point``: ``Quadrature.solve(model, grid)`` once per point (the baseline).
- ``solve_batch``: ``Quadrature.solve_batch`` on the engine's own batches (its stacks): the
  solver time alone.
- ``sweep engine in-process`` / ``--workers 2``: ``run_sweep`` end to end (store creation,
  region writes), in-process and on a local Dask cluster of 2 processes; and the same beyond
  start-up (store creation subtracted), which is the split engine overhead vs solver time.
- validation (``load_sweep``: every point checked) and store creation, per point, apart.
- ``shearband sweep`` of ``--cli-points`` points (100 x 100 x 10), timed as a command, and a
  one-point sweep for the start-up (imports, validation, store creation); the rate beyond
  start-up is points / (difference).

Times are the minimum over repeats after a warm-up. The machine may be shared: compare rows of
one run, not runs. Usage: python benchmarks/sweep_speed.py [--points N] [--radii R]
[--batch B] [--cli-points N]
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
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


def time_cli(sweep_file: Path, out: Path) -> float:
    """Wall time of one ``shearband sweep`` command (a fresh process), seconds."""
    shutil.rmtree(out, ignore_errors=True)
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src")}
    start = time.perf_counter()
    subprocess.run([sys.executable, "-m", "shearband", "sweep", str(sweep_file), "-o", str(out),
                    "--no-progress"], check=True, env=env, stdout=subprocess.DEVNULL)
    return time.perf_counter() - start


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=32768)
    ap.add_argument("--radii", type=int, default=31)
    ap.add_argument("--batch", type=int, default=2048)
    ap.add_argument("--cli-points", type=int, default=100_000)
    args = ap.parse_args()

    from shearband.study import load_sweep, run_sweep
    from shearband.study._engine import _solve_group, plan_jobs
    from shearband.study._store import create_store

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

    def batches():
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

    def engine(client=None):
        shutil.rmtree(tmp / "o.zarr", ignore_errors=True)
        return run_sweep(sweep, tmp / "o.zarr", client=client, progress=False)

    t_engine = best(engine, repeats=2) / n
    from distributed import Client, LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=None) as cluster, Client(cluster) as client:
        t_dask = best(lambda: engine(client), repeats=2) / n

    a = b = round(np.sqrt(args.cli_points / 10))
    big = write_sweep(tmp / "big.toml", a, b, args.cli_points // (a * b), args.radii, args.batch)
    one = write_sweep(tmp / "one.toml", 1, 1, 1, args.radii, args.batch)
    n_cli = a * b * (args.cli_points // (a * b))
    t_one = min(time_cli(one, tmp / "one.zarr") for _ in range(2))
    t_big = min(time_cli(big, tmp / "big.zarr") for _ in range(2))
    shutil.rmtree(tmp, ignore_errors=True)

    print(f"{n} prescribed-profile points ({CASE.name}, rtol 1e-10), V and phi at {args.radii} "
          f"radii, batch {args.batch}, {os.cpu_count()} cores")
    print(f"{'path':<44}{'us/solve':>10}{'solves/s':>12}{'speed-up':>10}")
    rows = [("solve per point (baseline)", t_single),
            ("solve_batch on the engine's batches", t_batch),
            ("sweep engine in-process", t_engine),
            ("  beyond start-up (creation subtracted)", t_engine - t_create),
            ("sweep engine --workers 2", t_dask),
            ("  beyond start-up (creation subtracted)", t_dask - t_create)]
    for name, t in rows:
        print(f"{name:<44}{t * 1e6:>10.2f}{1.0 / t:>12.0f}{t_single / t:>9.1f}x")
    print(f"engine overhead in-process beyond start-up: {(t_engine - t_create - t_batch) * 1e6:.2f}"
          f" us/point ({(t_engine - t_create - t_batch) / t_batch:+.0%} of the solver time)")
    print(f"start-up, per point: validation (load_sweep) {t_load * 1e6 / n:.2f} us, "
          f"store creation {t_create * 1e6:.2f} us")
    print(f"shearband sweep of {n_cli} points: {t_big:.2f} s; of 1 point (start-up): {t_one:.2f} s;"
          f" beyond start-up {n_cli / (t_big - t_one):.0f} solves/s")
    print(f"batched vs single solves: max |dV|, |dA/A| = {agree:.1e}")


if __name__ == "__main__":
    main()
