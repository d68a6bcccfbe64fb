"""Sweep throughput for prescribed-profile scenes: batched vs one call per point, one run.

Scene: cases/dilatancy_exponential_3d.toml (3-D, flat kernel, free-volume law, exponential
dilated layer), points varying p0_ref, delta_phi and length; rtol = 1e-10; V and phi reported
on a fixed grid of R radii. Rows:

- ``solve per point``: ``Quadrature.solve(model, grid)`` once per point (the baseline).
- ``solve_batch``: ``Quadrature.solve_batch`` on the engine's own pieces of its batches (its
  stacks), one thread: the solver time alone.
- ``sweep engine in-process``: ``run_sweep`` end to end (store creation, chunk writes) on 1
  thread, on one thread per core, on one worker process per core (the default for sweeps of
  ``PROCESS_MIN_POINTS`` points or more; their CPU is the forkserver's children's, read from
  /proc); ``--workers 2``: on a local Dask cluster of 2 processes. "beyond start-up" subtracts
  the store creation; the engine's own overhead is the 1-thread engine beyond start-up minus
  ``solve_batch``.
- validation (``load_sweep``: every point checked), store creation and the chunk writes of a few
  batches solved beforehand (their CPU time includes the writer's threads), per point, apart.
- ``--batches``: the per-point cost of ``solve_batch`` on whole batches (no pieces) and of the
  engine on every core (pieces of at most ``SOLVE_BATCH``), against the batch size.
- ``shearband sweep cases/sweeps/prescribed_3d_1e5.toml`` (``--cli-sweep``: 100 x 100 x 10 =
  10^5 points, the default batch of 8192), timed as a command by default (one worker process
  per core), with ``--threads`` per core and with ``--threads 1``, and a one-point sweep of the
  same base, grid and batch for the start-up (imports, validation, store creation); the rate
  beyond start-up is points / (difference). Beside each, the CPU time of all the command's
  processes (the worker processes and their forkserver included: the command runs under a
  child subreaper) and its CPU per point beyond start-up. ``--baseline SRC`` times the default
  command and the one-point sweep from another source tree too (``src/`` of a checkout of
  main), alternated with this one; ``--cli-only`` runs these rows alone.
- ``--stages``: where the time of one in-process sweep of ``--cli-points`` points goes: each
  stage's wall time and CPU time (summed over threads), on 1 thread and on every core, and the
  top of a cProfile of the 1-thread run.

Times are the minimum over repeats after a warm-up, the rows of a table timed round-robin; CPU
times (this process's threads and its ``shearband`` children) beside the wall times. The machine
may be shared: compare rows of one run, not runs; the load average is printed.

Usage: python benchmarks/sweep_speed.py [--points N] [--radii R] [--batch B] [--repeats K]
[--cli-points N] [--batches 512,2048,8192] [--stages] [--baseline SRC] [--cli-only]
"""

from __future__ import annotations

import argparse
import cProfile
import io
import os
import pstats
import resource
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from shearband.solvers import OutputGrid, Quadrature

ROOT = Path(__file__).resolve().parents[1]
CASE = ROOT / "cases" / "dilatancy_exponential_3d.toml"
CLI_SWEEP = ROOT / "cases" / "sweeps" / "prescribed_3d_1e5.toml"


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


def one_point(sweep_file: Path, path: Path) -> Path:
    """A one-point sweep with the base, r grid and batch size of ``sweep_file`` (its first
    point): the start-up of the command on that sweep."""
    import tomllib

    from shearband.study import load_sweep
    from shearband.study._toml import dumps_toml

    doc = tomllib.loads(sweep_file.read_text())
    if isinstance(doc["base"], str):
        doc["base"] = str((sweep_file.parent / doc["base"]).resolve())
    doc["axes"] = {key: [values[0]] for key, values in load_sweep(sweep_file).axes.items()}
    path.write_text(dumps_toml(doc))
    return path


#: Runs a command as a child subreaper (Linux ``prctl(PR_SET_CHILD_SUBREAPER)``) and prints
#: its wall time and the CPU time of all its descendants: the sweep's worker processes are
#: children of its forkserver, which the command does not wait for, so a plain
#: ``getrusage(RUSAGE_CHILDREN)`` of the caller misses them.
SUBREAPER = """
import ctypes, os, resource, subprocess, sys, time
ctypes.CDLL(None).prctl(36, 1, 0, 0, 0)
start = time.perf_counter()
subprocess.run(sys.argv[1:], check=True, stdout=subprocess.DEVNULL)
wall = time.perf_counter() - start
while True:
    try:
        os.wait()
    except ChildProcessError:
        break
usage = resource.getrusage(resource.RUSAGE_CHILDREN)
print(wall, usage.ru_utime + usage.ru_stime)
"""


def time_cli(sweep_file: Path, out: Path, *flags: str, src: Path = ROOT / "src"
             ) -> tuple[float, float]:
    """(wall, CPU) seconds of one ``shearband sweep`` command (a fresh process) run from the
    source tree ``src``; the CPU is that of the command and of every process below it (its
    workers included) on Linux, else the main process's alone."""
    shutil.rmtree(out, ignore_errors=True)
    env = {**os.environ, "PYTHONPATH": str(src)}
    cmd = [sys.executable, "-m", "shearband", "sweep", str(sweep_file), "-o", str(out),
           "--no-progress", *flags]
    if sys.platform == "linux":
        text = subprocess.run([sys.executable, "-c", SUBREAPER, *cmd], check=True, env=env,
                              capture_output=True, text=True).stdout
        wall, cpu = (float(x) for x in text.split())
        return wall, cpu
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    subprocess.run(cmd, check=True, env=env, stdout=subprocess.DEVNULL)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return (time.perf_counter() - start, after.ru_utime + after.ru_stime - before.ru_utime
            - before.ru_stime)


def measure_cli(calls: dict[Any, Any], repeats: int) -> dict[Any, tuple[float, float]]:
    """(min wall, min CPU) of each ``time_cli`` call over ``repeats`` rounds, round-robin."""
    times: dict[Any, list[tuple[float, float]]] = {name: [] for name in calls}
    for _ in range(repeats):
        for name, fn in calls.items():
            times[name].append(fn())
    return {name: (min(w for w, _ in t), min(c for _, c in t)) for name, t in times.items()}


def cli_rows(args, tmp: Path, cores: int) -> None:
    """``shearband sweep`` of ``--cli-sweep`` and of its one-point start-up, as commands; with
    ``--baseline SRC`` the default command from that source tree too, alternated with these."""
    from shearband.study import load_sweep
    from shearband.study._engine import choose_workers

    big = args.cli_sweep.resolve()
    one = one_point(big, tmp / "one.toml")
    loaded = load_sweep(big)
    n_cli = loaded.size
    trees = {"this tree": ROOT / "src"}
    if args.baseline is not None:
        trees = {"baseline": args.baseline.resolve(), **trees}
    calls: dict[tuple[str, str], Any] = {}
    for label, src in trees.items():
        calls[label, "one"] = lambda src=src: time_cli(one, tmp / "one.zarr", src=src)
        calls[label, "big"] = lambda src=src: time_cli(big, tmp / "big.zarr", src=src)
        if args.baseline is None:
            calls[label, "bigt"] = lambda src=src: time_cli(big, tmp / "big.zarr", "--threads",
                                                            str(cores), src=src)
            calls[label, "big1"] = lambda src=src: time_cli(big, tmp / "big.zarr", "--threads",
                                                            "1", src=src)
    load = os.getloadavg()[0]
    rounds = max(2, args.repeats)
    cli = measure_cli(calls, rounds)
    kind = choose_workers(n_cli, -(-n_cli // loaded.batch_size))[0]
    print(f"shearband sweep {big.name} ({n_cli} points) and its one-point start-up as "
          f"commands, min of {rounds} alternated runs (load average {load:.1f} before, "
          f"{os.getloadavg()[0]:.1f} after); CPU of all the command's processes, workers "
          "included")
    if args.baseline is not None:
        print(f"baseline: {trees['baseline']}")
    print(f"{'tree':<11}{'run':<28}{'wall s':>8}{'CPU s':>8}{'solves/s beyond start-up':>26}"
          f"{'CPU us/pt beyond':>18}")
    for label in trees:
        w1, c1 = cli[label, "one"]
        print(f"{label:<11}{'1 point (start-up)':<28}{w1:>8.2f}{c1:>8.2f}")
        for key, run in (("big", f"{n_cli} points ({cores} {kind})"),
                         ("bigt", f"{n_cli} points, --threads {cores}"),
                         ("big1", f"{n_cli} points, --threads 1")):
            if (label, key) in cli:
                w, c = cli[label, key]
                print(f"{label:<11}{run:<28}{w:>8.2f}{c:>8.2f}{n_cli / (w - w1):>26.0f}"
                      f"{(c - c1) / n_cli * 1e6:>18.2f}")


def cli_side(n_points: int) -> tuple[int, int, int]:
    """The axes of the command-line sweep: a x a x c points, about n_points (100 x 100 x 10)."""
    a = round(np.sqrt(n_points / 10))
    return a, a, max(1, n_points // (a * a))


#: The stages of :class:`Stages` (the engine function wrapped -> its label).
STAGES = {"create_store": "store creation", "plan_jobs": "planning (stacks per batch)",
          "_solve_group": "solve_batch", "write": "chunk writes (waited for by the main thread)",
          "consolidate": "consolidation"}


def run_queue_seconds() -> float:
    """Seconds the calling thread has waited for a core (runnable, not running): Linux's
    /proc/self/task/TID/schedstat; 0 where there is none."""
    try:
        with open(f"/proc/self/task/{threading.get_native_id()}/schedstat") as fh:
            return int(fh.read().split()[1]) * 1e-9
    except OSError:
        return 0.0


class Stages:
    """Per engine stage, summed over its calls: wall time, CPU time (``time.thread_time``),
    time spent waiting for a core (the run queue: other processes on a shared machine) and the
    rest, time blocked (the GIL, I/O). Taken by wrapping the engine's functions for the
    duration of a ``with`` block; on several threads, solve_batch's times are summed over the
    threads."""

    def __init__(self):
        from shearband.study import _engine

        self.targets = [(_engine, name) for name in ("create_store", "plan_jobs",
                                                       "_solve_group", "run_job", "consolidate")]
        self.targets.append((_engine.RegionWriter, "write"))
        self.times: dict[str, list[tuple[float, float, float]]] = {}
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
            t0, c0, q0 = time.perf_counter(), time.thread_time(), run_queue_seconds()
            try:
                return fn(*args, **kwargs)
            finally:
                row = (time.perf_counter() - t0, time.thread_time() - c0,
                       run_queue_seconds() - q0)
                with self.lock:
                    self.times.setdefault(name, []).append(row)
        return call

    def total(self, name: str) -> np.ndarray:
        """(wall, CPU, run-queue wait) seconds of ``name``, summed over its calls."""
        return np.sum(self.times.get(name, [(0.0, 0.0, 0.0)]), axis=0)

    def table(self, wall: float, cpu: float, n: int, threads: int) -> list[str]:
        rows = [(label, self.total(name)) for name, label in STAGES.items()]
        rows.insert(3, ("rest of each batch (assembly, fallback)",
                        self.total("run_job") - self.total("_solve_group")))
        head = "".join(f"{h:>11}" for h in ("wall", "CPU", "run queue", "blocked"))
        lines = [f"  {'stage (us per point)':<42}{head}"]
        for label, (w, c, q) in rows:
            cells = "".join(f"{x / n * 1e6:>11.2f}" for x in (w, c, q, w - c - q))
            lines.append(f"  {label:<42}{cells}")
        lines.append(f"  {'whole run_sweep (CPU of all threads)':<42}{wall / n * 1e6:>11.2f}"
                     f"{cpu / n * 1e6:>11.2f}")
        # Without other processes: the batches' time less their run-queue wait, spread over
        # the threads, plus the main thread's stages before and after them.
        w_job, _, q_job = self.total("run_job")
        serial = sum(self.total(k)[0] - self.total(k)[2]
                     for k in ("create_store", "plan_jobs", "consolidate"))
        free = serial + (w_job - q_job) / threads
        lines.append(f"  without the run-queue waits (free cores), about {free / n * 1e6:.2f} us "
                     f"per point: {n / free:.0f} solves/s")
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
        for line in st.table(wall, cpu, n, threads):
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


def measure(calls: dict[str, Any], repeats: int, children: bool = False
            ) -> dict[str, tuple[float, float]]:
    """(min wall, min CPU) seconds of each call, after one untimed call each, the calls taken
    round-robin so that a change of the machine's load hits every row alike. CPU is this
    process's (all its threads), or with ``children`` its finished children's only (the
    ``shearband`` commands, which this process only waits for)."""
    for fn in calls.values():
        fn()
    times: dict[str, list[tuple[float, float]]] = {name: [] for name in calls}
    for _ in range(repeats):
        for name, fn in calls.items():
            c0, t0 = cpu_seconds(children), time.perf_counter()
            fn()
            times[name].append((time.perf_counter() - t0, cpu_seconds(children) - c0))
    return {name: (min(w for w, _ in t), min(c for _, c in t)) for name, t in times.items()}


def cpu_seconds(children: bool) -> float:
    if not children:
        return time.process_time() + forkserver_cpu()
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def forkserver_cpu() -> float:
    """CPU seconds of this process's forkserver and its finished children (the sweep's worker
    processes, reaped by it): /proc/PID/stat utime, stime, cutime, cstime; 0 without one."""
    from multiprocessing import forkserver

    pid = forkserver._forkserver._forkserver_pid
    if pid is None:
        return 0.0
    try:
        with open(f"/proc/{pid}/stat") as fh:
            fields = fh.read().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return sum(int(x) for x in fields[11:15]) / os.sysconf("SC_CLK_TCK")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--points", type=int, default=32768)
    ap.add_argument("--radii", type=int, default=31)
    ap.add_argument("--batch", type=int, default=8192)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--cli-points", type=int, default=100_000,
                    help="points of the --stages sweep (100 x 100 x 10 for 10^5)")
    ap.add_argument("--cli-sweep", type=Path, default=CLI_SWEEP,
                    help="the sweep file the command is timed on")
    ap.add_argument("--batches", default="512,1024,2048,4096,8192",
                    help="batch sizes of the per-point cost table ('' for none)")
    ap.add_argument("--stages", action="store_true",
                    help="also the stage breakdown and profile of a --cli-points sweep")
    ap.add_argument("--baseline", type=Path, default=None, metavar="SRC",
                    help="also time the command from this source tree (another checkout's "
                    "src/), alternated with this one")
    ap.add_argument("--cli-only", action="store_true",
                    help="only the command-line rows (no in-process rows)")
    args = ap.parse_args()
    if args.cli_only:
        from shearband.study import available_cores

        tmp = Path(tempfile.mkdtemp())
        cli_rows(args, tmp, available_cores())
        shutil.rmtree(tmp, ignore_errors=True)
        return

    from distributed import Client, LocalCluster

    from shearband.study import available_cores, load_sweep, run_sweep
    from shearband.study._engine import _pieces, _solve_group, choose_workers, plan_jobs, run_job
    from shearband.study._store import RegionWriter, create_store

    cores = available_cores()
    load_before = os.getloadavg()[0]
    tmp = Path(tempfile.mkdtemp())
    n_side = round(args.points ** (1 / 3))
    sweep_file = write_sweep(tmp / "bench.toml", n_side, n_side, n_side, args.radii, args.batch)
    sweep = load_sweep(sweep_file)
    n = sweep.size
    jobs = plan_jobs(sweep)
    r = sweep.r
    grid = OutputGrid(r=tuple(r))
    solver = Quadrature(rtol=1e-10)

    # The per-point loop is slow: time a subset of the points.
    sub = [sweep.model(idx) for idx in list(np.ndindex(sweep.shape))[: max(256, n // 32)]]

    def pieces(jobs=jobs):  # what the engine hands solve_batch
        return [_solve_group(key, models, r) for job in jobs for key, group, pos, _ in job.groups
                for models, _ in _pieces(group, pos)]

    def whole(jobs):  # one solve_batch per group of a batch, however large
        return [_solve_group(key, models, r) for job in jobs for key, models, *_ in job.groups]

    def create():
        shutil.rmtree(tmp / "c.zarr", ignore_errors=True)
        create_store(tmp / "c.zarr", sweep)

    written = jobs[:4]  # the writer alone, on batches solved beforehand, into the created store
    values = [run_job(job) for job in written]
    n_written = sum(job.size for job in written)

    def writes():
        with RegionWriter(tmp / "c.zarr") as writer:
            for job, v in zip(written, values, strict=True):
                writer.write(job.region, v)

    def engine(sweep=sweep, **kw):
        shutil.rmtree(tmp / "o.zarr", ignore_errors=True)
        return run_sweep(sweep, tmp / "o.zarr", progress=False, **kw)

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                      dashboard_address=None) as cluster, Client(cluster) as client:
        t = measure({"load": lambda: load_sweep(sweep_file),
                     "single": lambda: [solver.solve(m, grid) for m in sub],
                     "pieces": pieces, "create": create, "writes": writes,
                     "engine1": lambda: engine(threads=1),
                     "threads": lambda: engine(threads=cores),
                     "processes": lambda: engine(processes=cores), "engine": engine,
                     "dask": lambda: engine(client=client)}, args.repeats)
    t["single"] = tuple(x * n / len(sub) for x in t["single"])
    t["writes"] = tuple(x * n / n_written for x in t["writes"])
    per = {k: (w / n, c / n) for k, (w, c) in t.items()}

    first = jobs[0].groups[0][1]
    batch = solver.solve_batch(first, r)
    singles = [solver.solve(m, grid) for m in first]
    agree = max(float(np.max(np.abs(batch.V - np.array([s.V for s in singles])))),
                float(np.max(np.abs(batch.A / np.array([s.A for s in singles]) - 1.0))))

    by_size = []
    for size in [int(s) for s in args.batches.split(",") if s]:
        sized = load_sweep(write_sweep(tmp / f"b{size}.toml", n_side, n_side, n_side,
                                       args.radii, size))
        sized_jobs = plan_jobs(sized)
        ts = measure({"whole": lambda j=sized_jobs: whole(j),
                      "engine": lambda s=sized: engine(s)}, args.repeats)
        by_size.append((size, ts["whole"], ts["engine"]))

    default = choose_workers(n, len(jobs))
    print(f"{n} prescribed-profile points ({CASE.name}, rtol 1e-10), V and phi at {args.radii} "
          f"radii, batch {args.batch}, {cores} cores; load average {load_before:.1f} before, "
          f"{os.getloadavg()[0]:.1f} after (a shared machine: wall times of one run compare, "
          "CPU times are the steadier)")
    print(f"{'path':<46}{'us/solve':>10}{'solves/s':>10}{'speed-up':>10}{'CPU us':>9}")
    rows = [("solve per point (baseline)", "single", None),
            ("solve_batch on the engine's pieces, 1 thread", "pieces", None),
            ("sweep engine in-process, 1 thread", "engine1", None),
            ("  beyond start-up (creation subtracted)", "engine1", "create"),
            (f"sweep engine in-process, {cores} threads", "threads", None),
            ("  beyond start-up (creation subtracted)", "threads", "create"),
            (f"sweep engine in-process, {cores} processes", "processes", None),
            ("  beyond start-up (creation subtracted)", "processes", "create"),
            (f"sweep engine in-process, default ({default[0]})", "engine", None),
            ("  beyond start-up (creation subtracted)", "engine", "create"),
            ("sweep engine --workers 2 (Dask processes)", "dask", None),
            ("  beyond start-up (creation subtracted)", "dask", "create")]
    base = per["single"][0]
    for name, key, minus in rows:
        w, cpu = per[key]
        if minus is not None:
            w, cpu = w - per[minus][0], cpu - per[minus][1]
        shown = "n/a" if key == "dask" else f"{cpu * 1e6:.2f}"  # the workers' CPU is not ours
        print(f"{name:<46}{w * 1e6:>10.2f}{1.0 / w:>10.0f}{base / w:>9.1f}x{shown:>9}")
    overhead = [per["engine1"][i] - per["create"][i] - per["pieces"][i] for i in (0, 1)]
    print(f"engine overhead on 1 thread beyond start-up: {overhead[0] * 1e6:.2f} us/point wall, "
          f"{overhead[1] * 1e6:.2f} us CPU ({overhead[1] / per['pieces'][1]:+.0%} of the solver's "
          f"CPU); {cores} threads vs 1 thread: {per['engine1'][0] / per['threads'][0]:.2f}x wall, "
          f"{cores} processes vs 1 thread: {per['engine1'][0] / per['processes'][0]:.2f}x wall")
    print(f"start-up, per point: validation (load_sweep) {per['load'][0] * 1e6:.2f} us, "
          f"store creation {per['create'][0] * 1e6:.2f} us; the chunk writes alone (the "
          f"writer's threads included) {per['writes'][0] * 1e6:.2f} us wall, "
          f"{per['writes'][1] * 1e6:.2f} us CPU per point")
    if by_size:
        print(f"{'batch size':>10}{'solve_batch, whole: us/pt, CPU':>32}"
              f"{f'engine, {cores} threads: us/pt, CPU':>36}")
        for size, (w1, c1), (w2, c2) in by_size:
            print(f"{size:>10}{w1 / n * 1e6:>22.2f}{c1 / n * 1e6:>10.2f}"
                  f"{w2 / n * 1e6:>26.2f}{c2 / n * 1e6:>10.2f}")
    print(f"batched vs single solves: max |dV|, |dA/A| = {agree:.1e}")
    cli_rows(args, tmp, cores)
    if args.stages:
        stages(tmp, args)
    shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
