"""``shearband sweep SWEEP -o OUT.zarr``: run a parameter sweep into a Zarr store."""

from __future__ import annotations

import argparse
import contextlib
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from ..errors import DataFileError
from ._common import summary


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "sweep",
        help="run a parameter sweep (cases/sweeps/*.toml) into a Zarr store",
        description="Solve every point of a sweep file and store the results as an xarray "
        "Dataset in Zarr: one dimension per axis; A, r_half, r_1e, status, error_estimate, "
        "method, nodes; V and phi on the fixed r grid; a done mask. Written batch by batch, "
        "so an interrupted sweep continues with --resume. Every point is validated before "
        "anything is written. Exit 0 when every point succeeded, 1 when some failed (their "
        "status is recorded), 2 on bad input.",
    )
    p.add_argument("sweep", type=Path, help="the sweep file (TOML)")
    p.add_argument("-o", "--out", required=True, help="the Zarr store to write")
    p.add_argument("--resume", action="store_true",
                   help="continue an existing store made from the same sweep")
    p.add_argument("--netcdf", type=Path, default=None,
                   help="also export the finished dataset to this netCDF file (atomically)")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--scheduler", default=None, metavar="ADDRESS",
                       help="run the batches on an existing dask.distributed scheduler")
    where.add_argument("--workers", type=_positive, default=None, metavar="N",
                       help="start a local Dask cluster of N worker processes")
    where.add_argument("--threads", type=_positive, default=None, metavar="N",
                       help="solve N batches at once on threads of this process")
    where.add_argument("--processes", type=_positive, default=None, metavar="N",
                       help="solve N batches at once on worker processes (default: one worker "
                       "per available core, processes for sweeps of 8192 points or more in "
                       "several batches, threads below)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(run=run)


def _positive(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        n = 0
    if n < 1:
        raise argparse.ArgumentTypeError(f"invalid count {text!r}: expected an integer >= 1")
    return n


#: How long ``--scheduler`` waits for the scheduler to answer (seconds).
CONNECT_TIMEOUT_S = 5.0


@contextlib.contextmanager
def dask_client(scheduler: str | None, workers: int | None) -> Iterator[Any]:
    """A distributed Client for ``scheduler`` or a local cluster of ``workers``; else None.

    A scheduler that cannot be reached within :data:`CONNECT_TIMEOUT_S`, or an address that is
    not one, is a one-line DataFileError (exit 2), raised before any point is solved.
    """
    if scheduler is None and workers is None:
        yield None
        return
    from distributed import Client, LocalCluster

    if scheduler is not None:
        try:
            client = Client(scheduler, timeout=CONNECT_TIMEOUT_S)
        except (ValueError, TypeError, OSError) as exc:  # TimeoutError is an OSError
            reason = " ".join(str(exc).split()) or type(exc).__name__
            raise DataFileError(f"--scheduler {scheduler!r}: cannot connect ({reason}); expected "
                                "the address of a running dask.distributed scheduler, such as "
                                "tcp://127.0.0.1:8786") from None
        with client:
            yield client
        return
    with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                      dashboard_address=None) as cluster, Client(cluster) as client:
        yield client


def run(args: argparse.Namespace) -> int:
    from ..io import check_outdir
    from ..study import load_sweep, run_sweep

    out = check_outdir(args.out, "-o/--out")  # a store is a directory; checked before any work
    sweep = load_sweep(args.sweep)
    with dask_client(args.scheduler, args.workers) as client:
        report = run_sweep(sweep, out, resume=args.resume, client=client, threads=args.threads,
                           processes=args.processes, netcdf=args.netcdf,
                           progress=not args.no_progress)
    status = "incomplete" if report.failed else "non_unique" if report.non_unique else "success"
    summary(args, args.sweep, status,
            f"{report.total} points, {report.already_done} already done, computed "
            f"{report.computed} in {report.batches} batches, {report.failed} failed, "
            f"{report.non_unique} non-unique, {report.wall_time_s:.3g} s", out)
    if report.failed or report.non_unique:
        # Exit 1 as `solve` does: a failure, or points with several steady states (an answer,
        # recorded as such in the status variable; smoothing > 0 selects one).
        if report.failed:
            sys.stderr.write(f"shearband sweep: {report.failed} points did not succeed "
                             "(see the status variable)\n")
        if report.non_unique:
            sys.stderr.write(f"shearband sweep: {report.non_unique} points have no unique steady "
                             "state (status non_unique; smoothing > 0 selects one)\n")
        return 1
    return 0
