"""Running a sweep: plan batches, solve each batch group-wise, write it into its region.

A batch is one rectangular block of the sweep (one Zarr chunk). Inside a batch, points that
share a solver (method, tolerances, options) and a stack key (D, kernel, law and density types)
are solved by ``solver.solve_batch`` calls on even pieces of at most :data:`SOLVE_BATCH` points:
vectorized numpy for ``quadrature``, whatever each method provides otherwise (the default loops
over ``solve``). The engine does not care which method solves a point. Batches are computed
in-process on worker processes (one per available core, for sweeps of at least
:data:`PROCESS_MIN_POINTS` points: the Python between a batch's numpy calls holds the GIL, so
threads of one process scale poorly), on threads of this process (small sweeps, where the
processes' start-up does not pay), or on a Dask cluster; either way the main process writes
them, one at a time, through one writer (:class:`~shearband.study._store.RegionWriter`: zarr's
asynchronous API on a loop and thread of its own), while the next batches are solved. The
batches and their pieces depend only on the sweep file, so every path gives the same numbers,
bit for bit.
"""

from __future__ import annotations

import contextlib
import functools
import itertools
import math
import os
import shutil
import signal
import sys
import time
from collections import deque
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ThreadPoolExecutor, wait
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .._interrupt import check as check_interrupt
from .._interrupt import pending as interrupt_pending
from .._result import Attempt, Solution, Stats, Status
from ..errors import WorkerError
from ..model import Model
from ..numerics._batch import STATUSES, SolutionBatch, status_code
from ..numerics._stack import ModelStack, take
from ..numerics._threads import blas_limited
from ..solvers import RETRY, OutputGrid, make_solver, solve_auto
from ._spec import Sweep, iter_regions
from ._store import (
    FLOAT_VARS,
    RegionWriter,
    check_netcdf_target,
    consolidate,
    create_store,
    export_netcdf,
    open_store,
)

__all__ = ["Job", "SweepReport", "available_cores", "choose_workers", "plan_jobs", "run_job",
           "run_sweep"]

_FAILED = status_code(Status.solver_failed)
_RETRY_CODES = np.array([status_code(s) for s in RETRY], dtype=np.int8)


@dataclass(frozen=True)
class Job:
    """One batch: its region and its groups (solver key, models, positions in the batch)."""

    region: tuple[slice, ...]
    size: int
    groups: tuple[tuple[tuple[Any, ...], Sequence[Model], np.ndarray, bool], ...]
    """(solver key, models, positions, auto): ``auto`` groups retry their failed points."""
    r: np.ndarray


@dataclass(frozen=True)
class SweepReport:
    """What a run did: points in the sweep, already done before, computed now, failed (any
    status but success and non_unique) and non-unique (several steady states: an answer)."""

    total: int
    already_done: int
    computed: int
    batches: int
    failed: int
    wall_time_s: float
    non_unique: int = 0


def plan_jobs(sweep: Sweep, done: np.ndarray | None = None) -> list[Job]:
    """The batches still to compute (all of them when ``done`` is None).

    Each group of a batch is built directly as one stacked model from the sweep's plan: no
    per-point object, and a stack pickles as a few arrays (cheap to ship to a Dask worker).
    """
    plan = sweep.plan
    index = np.arange(sweep.size).reshape(sweep.shape)
    jobs = []
    for region in iter_regions(sweep.shape, sweep.batch_size):
        if done is not None and np.all(done[region]):
            continue
        flat = index[region].ravel()
        of = plan.group_of[region].ravel()
        packed = []
        for g in _in_order(of):
            pos = np.flatnonzero(of == g)
            packed.append((plan.groups[g].solver, plan.stack(g, flat[pos]), pos,
                           plan.groups[g].auto))
        jobs.append(Job(region=region, size=len(flat), groups=tuple(packed), r=sweep.r))
    return jobs


def _in_order(values: np.ndarray) -> list[int]:
    """The distinct values, in order of first occurrence."""
    distinct, first = np.unique(values, return_index=True)
    return [int(v) for v in distinct[np.argsort(first)]]


def _make_solver(key: tuple[Any, ...]) -> Any:
    name, rtol, atol, options = key
    return make_solver(name, {"rtol": rtol, "atol": atol, **dict(options)})


#: The solver of a group's key, made once: ``make_solver`` checks the options against the
#: method's type hints, about 0.5 ms, which was 0.5 us per point at two pieces per batch.
#: Solvers are frozen, so the threads share them.
_cached_solver = functools.lru_cache(maxsize=64)(_make_solver)


def _solve_group(key: tuple[Any, ...], models: Sequence[Model], r: np.ndarray) -> SolutionBatch:
    name = key[0]
    try:
        solver = _cached_solver(key)
    except TypeError:  # an option value that cannot be hashed (a list): make it each time
        solver = _make_solver(key)
    try:
        return solver.solve_batch(models, r)
    except Exception:
        # A bug or an unforeseen failure in a batched path must not lose the other points:
        # solve them one by one, and record the ones that still raise as solver_failed.
        return SolutionBatch.from_solutions(name, r, [_solve_one(solver, m, r) for m in models])


def _solve_one(solver: Any, model: Model, r: np.ndarray) -> Solution:
    try:
        return solver.solve(model, OutputGrid(r=tuple(float(x) for x in r)))
    except Exception as exc:
        nan = np.full(len(r), np.nan)
        return Solution(r=r, V=nan, P=nan, phi=nan, p0=nan, A=np.nan, r_half=np.nan,
                        r_1e=np.nan, method=solver.name, status=Status.solver_failed,
                        message=f"{type(exc).__name__}: {exc}", error_estimate=np.inf,
                        stats=Stats())


#: The most points one ``solve_batch`` call gets: a batch (a Zarr chunk, ``batch_size`` points)
#: is solved in even pieces of at most this many. The quadrature's large temporaries are
#: computed in cache-sized blocks whatever the piece (``_gauss_blocks``, ``_radii_blocks``), so
#: a larger piece only saves Python per point: measured at 31 output radii, 1 thread, 30.6 us of
#: CPU per point at 1024 and 29.4 at 2048 (31.2 at 4096), and the GIL held 33 % of the time at
#: 1024 against 21 % at 2048 (py-spy ``--gil``), which is what the solver threads contend for.
SOLVE_BATCH = 2048


def _pieces(models: Sequence[Model], pos: np.ndarray
            ) -> Iterator[tuple[Sequence[Model], np.ndarray]]:
    """``models`` (and their positions) in even pieces of at most :data:`SOLVE_BATCH`."""
    count = -(-len(pos) // SOLVE_BATCH)
    if count <= 1:
        yield models, pos
        return
    for lo, hi in itertools.pairwise(len(pos) * i // count for i in range(count + 1)):
        if isinstance(models, ModelStack):
            part: Sequence[Model] = ModelStack(stacked=take(models.stacked, slice(lo, hi)),
                                               phi_ranges=models.phi_ranges[lo:hi])
        else:
            part = models[lo:hi]
        yield part, pos[lo:hi]


def _as_slice(pos: np.ndarray) -> slice | np.ndarray:
    """Increasing positions as a slice when they are a run (a copy, not a scatter), else as is."""
    if len(pos) and pos[-1] - pos[0] + 1 == len(pos):
        return slice(int(pos[0]), int(pos[-1]) + 1)
    return pos


#: The arrays of a batch's result, per point: name -> (dtype, one value per radius, initial
#: value). ``method_index`` points into the batch's ``method_names``.
RESULT_ARRAYS: dict[str, tuple[type, bool, float]] = {
    **{name: (np.float64, False, np.nan) for name in FLOAT_VARS},
    "V": (np.float64, True, np.nan), "phi": (np.float64, True, np.nan),
    "status": (np.int8, False, _FAILED), "nodes": (np.int32, False, -1),
    "method_index": (np.int64, False, 0)}


def run_job(job: Job, out: dict[str, np.ndarray] | None = None) -> dict[str, Any]:
    """Solve one batch; return its arrays shaped like its region (a pure function). The caller
    limits BLAS to one thread (:func:`~shearband.numerics._threads.blas_limited`).

    ``out`` (name -> flat array of ``job.size`` points, as in :data:`RESULT_ARRAYS`) receives
    the values, and the arrays returned are views of it; by default they are new arrays.
    """
    n, nr = job.size, len(job.r)
    if out is None:
        out = {name: np.empty((n, nr) if radial else n, dtype=dtype)
               for name, (dtype, radial, _) in RESULT_ARRAYS.items()}
    for name, (_, _, initial) in RESULT_ARRAYS.items():
        out[name][...] = initial
    names: list[str] = []
    _solve_pieces(_job_pieces(job), job.r, out, names)
    return _shaped(job, out, names)


#: One ``solve_batch`` call of a batch: (solver key, models, positions in the batch, auto).
Piece = tuple[tuple[Any, ...], Sequence[Model], np.ndarray, bool]


def _job_pieces(job: Job) -> list[Piece]:
    """The ``solve_batch`` calls of a batch, in order: its groups in even pieces of at most
    :data:`SOLVE_BATCH` points (they depend only on the batch: every path makes the same)."""
    return [(key, models, pos, auto) for key, group, group_pos, auto in job.groups
            for models, pos in _pieces(group, group_pos)]


def _solve_pieces(pieces: Sequence[Piece], r: np.ndarray, out: dict[str, np.ndarray],
                  names: list[str]) -> None:
    """Solve ``pieces`` into ``out`` at their positions; ``out["method_index"]`` points into
    ``names``, which gets each method name the first time it answers."""
    for key, models, pos, auto in pieces:
        batch = _solve_group(key, models, r)
        if batch.method not in names:
            names.append(batch.method)
        at = _as_slice(pos)
        for name in FLOAT_VARS:
            out[name][at] = getattr(batch, name)
        out["V"][at], out["phi"][at] = batch.V, batch.phi
        out["status"][at] = batch.status
        out["nodes"][at] = batch.nodes
        out["method_index"][at] = names.index(batch.method)
        if auto:
            _fall_back(key, models, pos, batch, r, out, names)


def _shaped(job: Job, out: dict[str, np.ndarray], names: list[str]) -> dict[str, Any]:
    """The flat arrays of a batch shaped like its region, with its method names."""
    shape = tuple(s.stop - s.start for s in job.region)
    result: dict[str, Any] = {k: v.reshape(shape + v.shape[1:]) for k, v in out.items()}
    result["method_names"] = names
    return result


def _fall_back(key: tuple[Any, ...], models: Sequence[Model], pos: np.ndarray,
               batch: SolutionBatch, r: np.ndarray, out: dict[str, Any], names: list[str]) -> None:
    """``auto`` points whose batched first method failed: the rest of the fallback chain.

    One point at a time (failures are few), each through :func:`solve_auto` with the batch's
    attempt first, so a sweep gives what ``shearband solve`` gives; the point's values, status
    and method are replaced by the chain's answer.
    """
    name, rtol, atol, _ = key
    failed = np.flatnonzero(np.isin(batch.status, _RETRY_CODES))
    if not len(failed):
        return
    grid = OutputGrid(r=tuple(float(x) for x in r))
    for j in failed:
        first = Attempt(name, STATUSES[int(batch.status[j])], math.nan,
                        float(batch.error_estimate[j]))
        try:
            sol = solve_auto(models[int(j)], grid, rtol=rtol, atol=atol, skip=1, prior=(first,))
        except Exception:  # a method that raises keeps the batch's values (solver_failed stays)
            continue
        if sol is None:
            continue
        one = SolutionBatch.from_solutions(sol.method, r, [sol])
        p = pos[j]
        for var in FLOAT_VARS:
            out[var][p] = getattr(one, var)[0]
        out["V"][p], out["phi"][p] = one.V[0], one.phi[0]
        out["status"][p], out["nodes"][p] = one.status[0], one.nodes[0]
        if sol.method not in names:
            names.append(sol.method)
        out["method_index"][p] = names.index(sol.method)


def _in_threads(jobs: Sequence[Job], threads: int) -> Iterator[tuple[Job, dict[str, Any]]]:
    """The batches solved by ``threads`` threads of this process, yielded in order.

    A batch of thousands of points is mostly large numpy operations, which release the GIL
    (py-spy: the quadrature's batch of 2048 holds it 15 % of its time), so threads use the
    cores without the copies and start-up of processes. At most ``threads + 1`` batches are
    in flight. After a signal no batch starts, the running ones finish and are yielded (they
    are written: a resume need not redo them), then :class:`Interrupted` is raised; an
    exception in the consumer cancels the batches not started and waits for the running ones.
    """
    if threads == 1:
        for job in jobs:
            check_interrupt()
            yield job, run_job(job)
        return
    with ThreadPoolExecutor(threads, thread_name_prefix="sweep-solve") as pool:
        queue: deque[tuple[Job, Future[dict[str, Any]]]] = deque()
        todo = iter(jobs)

        def submit() -> None:
            job = next(todo, None)
            if job is not None:
                queue.append((job, pool.submit(run_job, job)))

        try:
            for _ in range(threads + 1):
                submit()
            while queue:
                if interrupt_pending():
                    for _, future in queue:
                        future.cancel()
                    while queue and not queue[0][1].cancelled():
                        job, future = queue.popleft()
                        yield job, future.result()
                    check_interrupt()
                job, future = queue.popleft()
                values = future.result()
                submit()
                yield job, values
        finally:
            for _, future in queue:
                future.cancel()


#: The fewest points to compute for which the in-process default is worker processes rather
#: than threads (with at least two batches). Processes run the batches' Python on every core at
#: once, where threads share the GIL (1.1x over one thread on 2 cores), but cost about 0.1 s
#: of CPU to start (measured: the fork of two workers from the forkserver, their pool's
#: threads, the result slots, the first batch's caches); at ~20 us a quadrature point that is
#: repaid from about 10^4 points on 2 cores.
PROCESS_MIN_POINTS = 8192

#: How often (seconds) the main thread looks at the signal flag while it waits for a batch.
_POLL_S = 0.05


def _start_processes() -> Any:
    """The start method of the worker processes, its server started now.

    ``forkserver``: each worker is forked from a server process that has imported this module
    (the numpy path, no jax, no xarray) once, so a worker starts in milliseconds with nothing
    inherited from this process's threads (the writer's, a notebook's, JAX's), which ``fork``
    would copy in whatever state they were. The server is started before the store is laid out,
    so its imports run on another core meanwhile, and with SIGINT and SIGTERM blocked, a mask
    it and its workers inherit: a signal to the process group (Ctrl-C, ``kill -- -PGID``) is
    the main process's to handle, and the server, whose death would break every worker's pipe,
    ignores it. Where there is no forkserver, ``spawn``.
    """
    import multiprocessing
    from multiprocessing import forkserver, resource_tracker

    if "forkserver" not in multiprocessing.get_all_start_methods():
        return multiprocessing.get_context("spawn")
    context = multiprocessing.get_context("forkserver")
    context.set_forkserver_preload([__name__])
    # The server starts the resource tracker first if it is not running, and that unblocks
    # SIGINT and SIGTERM once it has started it: start it before the mask is set.
    resource_tracker.ensure_running()
    blocked = signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
    try:
        forkserver.ensure_running()
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, blocked)
    return context


#: The most bytes of result slots :func:`_in_processes` fills while the store is laid out
#: (the batches are solved meanwhile, their results wait in the slots): 14 batches of 8192
#: points at 31 radii, 3 at 161 (:func:`_read_ahead`).
READ_AHEAD_BYTES = 64 * 2**20

#: How often a worker checks that the main process is still alive, in seconds.
_PARENT_POLL_S = 0.5


def _init_worker(parent: int) -> None:
    """In a worker: SIGINT and SIGTERM are the main process's to handle (a Ctrl-C reaches the
    whole process group); the worker finishes its batch, and the main process stops the pool.
    (Also for workers of a server started before :func:`_start_processes`, without the mask.)

    A worker that ignores SIGTERM would outlive a main process killed by SIGKILL or the OOM
    killer, waiting on its call queue forever (it holds the queue's write end itself), and keep
    the forkserver alive with it: a daemon thread ends it once ``parent`` is gone."""
    import threading

    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, signal.SIG_IGN)

    def watch() -> None:
        while True:
            time.sleep(_PARENT_POLL_S)
            try:
                os.kill(parent, 0)
            except ProcessLookupError:
                os._exit(1)
            except PermissionError:  # the pid now belongs to another user's process
                os._exit(1)

    threading.Thread(target=watch, name="sweep-parent-watch", daemon=True).start()


def _slot_layout(capacity: int, nr: int) -> tuple[dict[str, tuple[type, tuple[int, ...], int]],
                                                  int]:
    """Where each of :data:`RESULT_ARRAYS` lies in a slot of ``capacity`` points: name ->
    (dtype, shape, byte offset), and the slot's size in bytes (each array 64-byte aligned)."""
    layout, offset = {}, 0
    for name, (dtype, radial, _) in RESULT_ARRAYS.items():
        shape = (capacity, nr) if radial else (capacity,)
        layout[name] = (dtype, shape, offset)
        offset += -(-math.prod(shape) * np.dtype(dtype).itemsize // 64) * 64
    return layout, offset


@functools.lru_cache(maxsize=64)
def _slot_arrays(path: str, capacity: int, nr: int) -> dict[str, np.ndarray]:
    """The arrays of the slot file ``path``, mapped into memory (once per process and slot:
    a run has up to ``3 * workers + 1`` slots, :func:`_read_ahead`)."""
    layout, size = _slot_layout(capacity, nr)
    mapped = np.memmap(path, dtype=np.uint8, mode="r+", shape=(size,))
    return {name: np.ndarray(shape, dtype=dtype, buffer=mapped, offset=offset)
            for name, (dtype, shape, offset) in layout.items()}


class _Slots:
    """Result buffers the worker processes write into and the main process writes to the
    store from: files mapped into memory by both, in ``/dev/shm`` when it has room (else the
    temporary directory), so a batch's results cross no pipe. Pickled through one, a batch of
    8192 points at 31 radii (4.3 MB) cost 0.9-1.6 us of CPU per point to pickle in the worker,
    and the main process's CPU fell from 3.8 to 3.1 us per point with the slots. Use as a
    context manager: the files are removed at the end."""

    def __init__(self, count: int, capacity: int, nr: int):
        import tempfile

        self.capacity, self.nr = capacity, nr
        size = _slot_layout(capacity, nr)[1]
        where = None
        if os.path.isdir("/dev/shm"):
            free = os.statvfs("/dev/shm")
            if free.f_bavail * free.f_frsize > 2 * count * size:
                where = "/dev/shm"
        self._dir = tempfile.TemporaryDirectory(prefix="shearband-sweep-", dir=where)
        self.free = []
        for i in range(count):
            path = os.path.join(self._dir.name, f"slot{i}")
            with open(path, "wb") as fh:
                # Reserve the space now: a sparse file on a full tmpfs would be a SIGBUS later.
                if hasattr(os, "posix_fallocate"):
                    os.posix_fallocate(fh.fileno(), 0, size)
                else:
                    fh.truncate(size)
            self.free.append(path)

    def __enter__(self) -> _Slots:
        return self

    def __exit__(self, *exc: object) -> None:
        self._dir.cleanup()

    def values(self, path: str, job: Job, names: list[str]) -> dict[str, Any]:
        """The batch ``job`` in slot ``path``, as :func:`run_job` returns it (views)."""
        arrays = _slot_arrays(path, self.capacity, self.nr)
        return _shaped(job, {name: a[:job.size] for name, a in arrays.items()}, names)


def _tasks(job: Job) -> list[tuple[Piece, ...]]:
    """A batch's pieces (:func:`_job_pieces`) packed in order into tasks of at most
    :data:`SOLVE_BATCH` points (a piece alone when larger): the unit a worker process gets.
    The 10^5-point sweep's batches of 8000 are 4 tasks of 2000, so the two workers end within
    a task of each other instead of half a batch (50 ms of a core at 20 us a point)."""
    tasks: list[tuple[Piece, ...]] = []
    current: list[Piece] = []
    size = 0
    for piece in _job_pieces(job):
        if current and size + len(piece[2]) > SOLVE_BATCH:
            tasks.append(tuple(current))
            current, size = [], 0
        current.append(piece)
        size += len(piece[2])
    if current:
        tasks.append(tuple(current))
    return tasks


def _run_in_worker(pieces: tuple[Piece, ...], r: np.ndarray, path: str, capacity: int
                   ) -> list[str]:
    """A task in a worker process, with one BLAS thread: its pieces solved into their
    positions of the slot ``path`` (the other tasks of the batch fill the rest); returns the
    task's method names, which its ``method_index`` values point into."""
    arrays = _slot_arrays(path, capacity, len(r))
    for _, _, pos, _ in pieces:
        at = _as_slice(pos)
        for name, (_, _, initial) in RESULT_ARRAYS.items():
            arrays[name][at] = initial
    names: list[str] = []
    blas_limited(_solve_pieces, pieces, r, arrays, names)
    return names


def _read_ahead(workers: int, jobs: Sequence[Job]) -> int:
    """How many batches :func:`_in_processes` keeps in flight while the store is laid out: at
    least ``workers + 1`` (as afterwards), up to ``3 * workers`` (the layout takes 0.1-0.3 s, a
    batch of 8192 quadrature points 0.1-0.2 s on a worker) when their results fit in
    :data:`READ_AHEAD_BYTES` of slots, and never more than the batches."""
    capacity = max(job.size for job in jobs)
    size = _slot_layout(capacity, len(jobs[0].r))[1]
    return min(len(jobs), max(workers + 1, min(3 * workers, READ_AHEAD_BYTES // size)))


def _in_processes(jobs: Sequence[Job], workers: int, context: Any,
                  prepare: Callable[[], None] | None = None
                  ) -> Iterator[tuple[Job, dict[str, Any]]]:
    """The batches solved by ``workers`` processes, yielded as they finish.

    A worker gets a task (:func:`_tasks`: a batch's pieces, at most :data:`SOLVE_BATCH`
    points), not a whole batch, so the workers end together. ``prepare`` (the store's
    creation) runs on a thread of its own while the pool starts and the first tasks are
    submitted: the layout's imports and writes overlap the forkserver's start-up and the first
    solves instead of preceding them. Until it has returned, every task of :func:`_read_ahead`
    batches is submitted, their results waiting in slots; from then on ``workers + 1`` batches'
    worth of tasks are in flight, the next submitted before a finished batch is yielded, so the
    workers keep busy while the main thread writes. Each batch has a slot of :class:`_Slots` of
    its own, which its tasks fill at their positions, and which is reused only once the
    consumer is done with it.
    After a signal no batch is started; the tasks of those started are all solved and the
    batches yielded (they are written: a resume need not redo them), then
    :class:`Interrupted` is raised. An exception in the consumer or in ``prepare`` cancels the
    tasks not started and waits for the rest.
    """
    from concurrent.futures import ProcessPoolExecutor
    from concurrent.futures.process import BrokenProcessPool

    with ThreadPoolExecutor(1, thread_name_prefix="sweep-layout") as side:
        layout = side.submit(prepare) if prepare is not None else None
        if not jobs:
            if layout is not None:
                layout.result()
            return
        capacity, r = max(job.size for job in jobs), jobs[0].r
        ahead = _read_ahead(workers, jobs)
        queue = deque((i, task) for i, job in enumerate(jobs) for task in _tasks(job))
        tasks_left = [0] * len(jobs)
        for i, _ in queue:
            tasks_left[i] += 1
        # In flight afterwards: workers + 1 batches' worth of tasks, so that a main process
        # that a loaded machine leaves waiting for a core does not leave the workers idle.
        depth = (workers + 1) * max(tasks_left)
        with _Slots(ahead + 1, capacity, len(r)) as slots, \
                ProcessPoolExecutor(workers, mp_context=context, initializer=_init_worker,
                                    initargs=(os.getpid(),)) as pool:
            running: dict[Future[list[str]], tuple[int, tuple[Piece, ...]]] = {}
            slot_of: dict[int, str] = {}
            names_of: dict[int, list[str]] = {}

            def fill(tasks: float, batches: int) -> None:
                """Submit tasks while fewer than ``tasks`` are in flight; a new batch only
                while fewer than ``batches`` have a slot, a slot is free, and no signal came."""
                while queue and len(running) < tasks:
                    i, task = queue[0]
                    if i not in slot_of:
                        if interrupt_pending() or len(slot_of) >= batches or not slots.free:
                            return
                        slot_of[i], names_of[i] = slots.free.pop(), []
                    queue.popleft()
                    running[pool.submit(_run_in_worker, task, r, slot_of[i], capacity)] = (i, task)

            def finished(future: Future[list[str]]) -> Iterator[tuple[Job, dict[str, Any]]]:
                i, task = running.pop(future)
                _merge_names(slots, slot_of[i], task, future.result(), names_of[i])
                tasks_left[i] -= 1
                fill(depth, ahead + 1)
                if not tasks_left[i]:
                    path = slot_of.pop(i)
                    yield jobs[i], slots.values(path, jobs[i], names_of.pop(i))
                    slots.free.append(path)

            try:
                fill(math.inf, ahead)
                if layout is not None:
                    layout.result()
                while running:
                    ready, _ = wait(running, timeout=_POLL_S, return_when=FIRST_COMPLETED)
                    for future in ready:
                        yield from finished(future)
                if queue:  # a signal stopped the batches not started
                    check_interrupt()
            except BrokenProcessPool as exc:
                # The pool stops its other workers with SIGTERM, which they block (signals are
                # the parent's to handle), and then waits for them: kill them, or the wait
                # never ends.
                for process in list((getattr(pool, "_processes", None) or {}).values()):
                    process.kill()
                raise WorkerError("a worker process of the sweep died (killed, or out of "
                                  "memory); the store keeps its finished batches (continue "
                                  "with --resume)") from exc
            finally:
                for future in running:
                    future.cancel()


def _merge_names(slots: _Slots, path: str, task: tuple[Piece, ...], names: list[str],
                 batch: list[str]) -> None:
    """A finished task's method names into its batch's (``batch``, in order of first answer):
    its ``method_index`` values in the slot, which point into ``names``, are renumbered."""
    lookup = []
    for name in names:
        if name not in batch:
            batch.append(name)
        lookup.append(batch.index(name))
    if lookup == list(range(len(lookup))):
        return
    index = _slot_arrays(path, slots.capacity, slots.nr)["method_index"]
    table = np.array(lookup, dtype=index.dtype)
    for _, _, pos, _ in task:
        at = _as_slice(pos)
        index[at] = table[index[at]]


def _on_dask(jobs: list[Job], client: Any) -> Iterator[tuple[Job, dict[str, Any]]]:
    from distributed import as_completed

    # Small dense linear algebra on one BLAS thread (in-process, run_sweep holds the limit).
    futures = {client.submit(blas_limited, run_job, job, pure=False): job for job in jobs}
    for future in as_completed(futures):
        job = futures.pop(future)
        yield job, future.result()
        future.release()


def available_cores() -> int:
    """The cores this process may run on (its CPU affinity where the OS has one)."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


def choose_workers(points: int, batches: int, *, threads: int | None = None,
                   processes: int | None = None, cores: int | None = None) -> tuple[str, int]:
    """How an in-process sweep of ``points`` points in ``batches`` batches runs: ("processes",
    n) or ("threads", n), never more workers than batches.

    An explicit ``threads`` or ``processes`` count is kept; by default, one worker per core
    (``cores``, default :func:`available_cores`), processes when there are at least two cores
    and :data:`PROCESS_MIN_POINTS` points to compute, threads otherwise.
    """
    for name, count in (("threads", threads), ("processes", processes)):
        if count is not None and (isinstance(count, bool) or not isinstance(count, int)
                                  or count < 1):
            raise ValueError(f"run_sweep: {name} = {count!r}: expected an integer >= 1 or None")
    if threads is not None and processes is not None:
        raise ValueError(f"run_sweep: threads = {threads!r} and processes = {processes!r}: "
                         "expected at most one of them")
    most = max(batches, 1)
    if threads is not None:
        return "threads", min(threads, most)
    if processes is not None:
        return "processes", min(processes, most)
    cores = available_cores() if cores is None else cores
    if cores > 1 and points >= PROCESS_MIN_POINTS and batches > 1:
        return "processes", min(cores, most)
    return "threads", min(cores, most)


def run_sweep(
    sweep: Sweep,
    out: str | Path,
    *,
    resume: bool = False,
    client: Any = None,
    threads: int | None = None,
    processes: int | None = None,
    netcdf: str | Path | None = None,
    progress: bool = True,
    on_batch: Callable[[int], None] | None = None,
) -> SweepReport:
    """Run ``sweep`` into the Zarr store ``out`` and return what was done.

    ``resume=True`` continues an existing store made from the same sweep (its hash is checked)
    and computes only the batches not marked done; without it ``out`` must not exist.
    ``client`` is a ``distributed.Client``; without one the batches run in-process, on
    ``threads`` threads or ``processes`` worker processes (at most one of them; by default
    :func:`choose_workers` decides). ``netcdf`` exports the finished store atomically.
    ``on_batch`` is called with the number of points of each written batch.
    """
    from ..errors import DataFileError

    start = time.perf_counter()
    out = Path(out)
    choose_workers(0, 0, threads=threads, processes=processes, cores=1)  # the counts' checks
    if netcdf is not None:
        check_netcdf_target(Path(netcdf), sweep)
    done = None
    if out.exists():
        if not resume:
            raise DataFileError(f"{out}: already exists; use --resume to continue it, "
                                "or a new -o path")
        done = open_store(out, sweep)
        if done is None:  # an unfinished creation of this sweep, with nothing done: redo it
            shutil.rmtree(out)
    fresh = done is None
    if done is None:
        done = np.zeros(sweep.shape, dtype=bool)
    already = int(done.sum())
    jobs = plan_jobs(sweep, done)
    kind, workers = choose_workers(sweep.size - already, len(jobs), threads=threads,
                                   processes=processes)
    context = _start_processes() if client is None and kind == "processes" else None
    # On processes the store is laid out while the first batches are solved (_in_processes).
    prepare = functools.partial(create_store, out, sweep) if fresh else None
    if prepare is not None and context is None:
        prepare()
    computed = failed = non_unique = 0

    def run(results: Iterator[tuple[Job, dict[str, Any]]]) -> None:
        nonlocal computed, failed, non_unique
        with contextlib.ExitStack() as stack:
            bar = None
            if progress:  # tqdm only then: its import took 0.06 s (a loaded machine)
                from tqdm import tqdm

                bar = stack.enter_context(tqdm(total=sweep.size, initial=already, unit="pt",
                                               file=sys.stderr, desc=Path(sweep.source).stem,
                                               dynamic_ncols=True))
            writer = None
            # The main thread writes each batch while the workers go on; the writer opens the
            # store at the first one (on processes it is laid out until then).
            for job, values in results:
                if writer is None:
                    writer = stack.enter_context(RegionWriter(out))
                writer.write(job.region, values)
                computed += job.size
                several = int(np.sum(values["status"] == status_code(Status.non_unique)))
                non_unique += several
                failed += int(np.sum(values["status"] != status_code(Status.success))) - several
                if bar is not None:
                    bar.update(job.size)
                if on_batch is not None:
                    on_batch(job.size)

    if client is not None:
        run(_on_dask(jobs, client))
    elif context is not None:
        run(_in_processes(jobs, workers, context, prepare))
    else:
        # One BLAS thread (small dense linear algebra) for the whole run, set once: the
        # limit is process-wide, so limits set and restored per batch on several threads
        # would race.
        blas_limited(run, _in_threads(jobs, workers))
    consolidate(out)
    if netcdf is not None:
        export_netcdf(out, Path(netcdf))
    return SweepReport(total=sweep.size, already_done=already, computed=computed,
                       batches=len(jobs), failed=failed, non_unique=non_unique,
                       wall_time_s=time.perf_counter() - start)
