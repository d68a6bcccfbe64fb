"""Sweep throughput for prescribed-profile scenes: batched vs one call per point, one run.

Scene: cases/dilatancy_exponential_3d.toml (3-D, flat kernel, free-volume law, exponential
dilated layer), points varying p0_ref, delta_phi and length; rtol = 1e-10; V and phi reported
on a fixed grid of R radii. Rows:

- ``solve per point``: ``Quadrature.solve(model, grid)`` once per point (the baseline).
- ``solve_batch``: ``Quadrature.solve_batch(models, r)`` on batches of B points.
- ``sweep in-process`` / ``sweep --workers 2``: the whole engine (validation of every point,
  Zarr store, region writes), end to end, in-process and on a local Dask cluster of 2 processes.

Times are the minimum over repeats after a warm-up. Usage: python benchmarks/sweep_speed.py
[--points N] [--radii R] [--batch B]
"""

from __future__ import annotations

import argparse
import os
import shutil
import tempfile
import textwrap
import time
from pathlib import Path

import numpy as np

import shearband
from shearband.bench._timing import time_call
from shearband.solvers import OutputGrid, Quadrature

ROOT = Path(__file__).resolve().parents[1]
CASE = ROOT / "cases" / "dilatancy_exponential_3d.toml"


def best(fn, repeats=3):
    """The minimum of ``repeats`` timed calls after one untimed call (seconds)."""
    return time_call(fn, repeats=repeats, warmup=0)[1].best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=4096)
    ap.add_argument("--radii", type=int, default=31)
    ap.add_argument("--batch", type=int, default=1024)
    args = ap.parse_args()

    case = shearband.load_case(CASE)
    n_side = round(args.points ** (1 / 3))
    p0 = np.linspace(0.98, 0.995, n_side)
    dphi = np.linspace(0.001, 0.03, n_side)
    length = np.geomspace(0.5, 20.0, n_side)
    models = [case.with_values({"p0.p0_ref": a, "density.delta_phi": b, "density.length": c}).model
              for a in p0 for b in dphi for c in length]
    n = len(models)
    r = np.linspace(0.0, 30.0, args.radii)
    grid = OutputGrid(r=tuple(r))
    solver = Quadrature(rtol=1e-10)

    sub = models[: max(256, n // 16)]  # the per-point loop is slow: time a subset
    t_single = best(lambda: [solver.solve(m, grid) for m in sub], repeats=2) / len(sub)
    t_batch = best(lambda: [solver.solve_batch(models[i:i + args.batch], r)
                            for i in range(0, n, args.batch)]) / n
    batch = solver.solve_batch(models[: len(sub)], r)
    singles = [solver.solve(m, grid) for m in sub]
    agree = max(float(np.max(np.abs(batch.V - np.array([s.V for s in singles])))),
                float(np.max(np.abs(batch.A / np.array([s.A for s in singles]) - 1.0))))

    tmp = Path(tempfile.mkdtemp())
    sweep_file = tmp / "bench.toml"
    sweep_file.write_text(textwrap.dedent(f"""
        base = "{CASE}"
        [axes]
        "p0.p0_ref" = {{ linspace = [0.98, 0.995, {n_side}] }}
        "density.delta_phi" = {{ linspace = [0.001, 0.03, {n_side}] }}
        "density.length" = {list(map(float, length))}
        [sweep]
        r = {{ linspace = [0.0, 30.0, {args.radii}] }}
        batch_size = {args.batch}
        """))
    from shearband.study import load_sweep, run_sweep

    t_load = time.perf_counter()
    sweep = load_sweep(sweep_file)
    t_load = time.perf_counter() - t_load

    def engine(client=None):
        shutil.rmtree(tmp / "o.zarr", ignore_errors=True)
        return run_sweep(sweep, tmp / "o.zarr", client=client, progress=False)

    t_engine = best(engine, repeats=2) / n
    from distributed import Client, LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=None) as cluster, Client(cluster) as client:
        t_dask = best(lambda: engine(client), repeats=2) / n
    shutil.rmtree(tmp, ignore_errors=True)

    print(f"{n} prescribed-profile points ({CASE.name}, rtol 1e-10), V and phi at {args.radii} "
          f"radii, batch {args.batch}, {os.cpu_count()} cores")
    print(f"{'path':<34}{'us/solve':>10}{'solves/s':>12}{'speed-up':>10}")
    rows = [("solve per point (baseline)", t_single), ("solve_batch (in-process)", t_batch),
            ("sweep engine in-process", t_engine), ("sweep engine --workers 2", t_dask)]
    for name, t in rows:
        print(f"{name:<34}{t * 1e6:>10.1f}{1.0 / t:>12.0f}{t_single / t:>9.1f}x")
    print(f"validating {n} points (load_sweep, once): {t_load * 1e6 / n:.1f} us/point "
          "(included in neither engine row)")
    print(f"batched vs single solves: max |dV|, |dA/A| = {agree:.1e}")


if __name__ == "__main__":
    main()
