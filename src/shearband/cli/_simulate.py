"""``shearband simulate CASE --duration T``: a stochastic wall-force signal and its statistics."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from ._common import add_case_arguments, check_forces, error_line, outdir, solve_or_report, summary

#: Default limits of a run, raised with --max-memory and --max-hours.
MAX_MEMORY_GIB, MAX_HOURS = 4.0, 1.0


def _number(kind: str, test, expected: str):
    def parse(text: str):
        message = f"invalid value {text!r}: expected {expected}"
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(message) from None
        if not (math.isfinite(value) and test(value)):
            raise argparse.ArgumentTypeError(message)
        return value

    return parse


def add_parser(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "simulate",
        help="simulate the wall-force signal (one telegraph process per grain layer)",
        description="Solve a case and simulate its wall force: each grain layer r_i = i + 1/2 an "
        "independent two-state process, on (force F_i = r_i^(D-1)) for a mean time tau0 = 1, "
        "off for a mean time 1/P(r_i), exact event times, sampled as bin averages every dt. "
        "Writes OUTDIR/signal.npz (signal, dt, layer r, F, P, peak counts), "
        "OUTDIR/sim_spectrum.csv (omega,Q_sim,Q_theory,...; the paper's normalisation), "
        "OUTDIR/peaks.csv, OUTDIR/simulation.json and OUTDIR/simulation.png, each atomically. "
        "Exit code 0 on success, 1 when the profile did not converge, 2 on bad input "
        "(nothing written in either case).",
    )
    add_case_arguments(p, "out/<case name>/simulate")
    p.add_argument("--duration", required=True,
                   type=_number(float, lambda v: v > 0.0, "a duration > 0 (tau0)"),
                   help="simulated time (tau0)")
    p.add_argument("--seed", type=_number(int, lambda v: v >= 0, "an integer >= 0"), default=0,
                   help="random seed (default 0): the same seed gives the same signal")
    p.add_argument("--dt", type=_number(float, lambda v: v > 0.0, "a sample interval > 0 (tau0)"),
                   default=0.05, help="sample interval (tau0, default 0.05)")
    p.add_argument("--pulses", choices=("exponential", "fixed"), default="exponential",
                   help="on-time law: exponential with mean tau0 (telegraph, default) or "
                   "exactly tau0")
    p.add_argument("--layers", type=_number(int, lambda v: v >= 1, "an integer >= 1"),
                   default=None, help="number of layers (default: up to where V(r) = 1e-12)")
    p.add_argument("--nperseg", type=_number(int, lambda v: v >= 8, "an integer >= 8"),
                   default=None, help="Welch segment length in samples (default: ~200 tau0)")
    p.add_argument("--no-signal", action="store_true", help="do not write signal.npz")
    p.add_argument("--max-memory", type=_number(float, lambda v: v > 0.0, "a size > 0 (GiB)"),
                   default=MAX_MEMORY_GIB, metavar="GIB",
                   help=f"refuse a run whose estimated working memory exceeds this (GiB, "
                   f"default {MAX_MEMORY_GIB:g})")
    p.add_argument("--max-hours", type=_number(float, lambda v: v > 0.0, "a time > 0 (hours)"),
                   default=MAX_HOURS, metavar="H",
                   help=f"refuse a run whose estimated time exceeds this (hours, default "
                   f"{MAX_HOURS:g})")
    p.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                   help="show a progress bar (default: when stderr is a terminal)")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from ..forces import estimate_simulation, layers, simulate
    from ..io import npz_stream, output_set, write_simulation

    out = outdir(args, Path("out") / args.case.stem / "simulate")
    solved = solve_or_report(args)
    if solved is None:
        return 1
    case, sol = solved
    check_forces(case, sol, args.layers)
    too_many = _outside_the_band(sol, args.layers)
    if too_many:
        sys.stderr.write(error_line(f"shearband simulate: error: {too_many}; nothing written"))
        return 2
    try:
        lay = layers(sol, case.model.dimension, args.layers)
    except ValueError as exc:  # e.g. a profile that never decays: no finite layer count
        sys.stderr.write(error_line(f"shearband simulate: {exc}; nothing written"))
        summary(args, args.case, "no_statistics", f"{sol.method}; nothing written", None)
        return 1
    try:
        cost = estimate_simulation(lay, args.duration, args.dt, args.pulses, args.nperseg)
    except ValueError as exc:
        sys.stderr.write(error_line(f"shearband simulate: error: {exc}"))
        return 2
    refused = _refusal(args, cost, out)
    if refused:
        sys.stderr.write(error_line(f"shearband simulate: error: {refused}; nothing written"))
        return 2
    progress = sys.stderr.isatty() if args.progress is None else args.progress
    options = dict(dt=args.dt, seed=args.seed, pulses=args.pulses, nperseg=args.nperseg,
                   progress=progress)
    # OUTDIR appears only with the finished files: an interrupt leaves nothing behind.
    with output_set(out) as files:
        if args.no_signal:
            sim = simulate(lay, args.duration, **options)
        else:
            result = {}

            def extras():
                s = result["sim"]
                return {"dt": s.dt, "layer_r": lay.r, "layer_F": lay.F, "layer_P": lay.P,
                        "peak_counts": s.counts, "seed": s.seed}

            with npz_stream(files.path("signal.npz"), "signal", cost.n_samples, extras) as write:
                result["sim"] = sim = simulate(lay, args.duration, sink=write, **options)
        write_simulation(sim, files, extra={"case": case.source, "method": sol.method})
    summary(args, args.case, "success",
            f"{lay.n} layers, {sim.n_samples} samples, {sim.n_segments} Welch segments; mean "
            f"{sim.mean_signal:.6g} (expected {sim.expected_mean:.6g} +- {sim.mean_se:.2g}); "
            f"{sim.n_samples * sim.dt / sim.wall_time_s:.3g} tau0/s", out)
    return 0


def _outside_the_band(sol, n: int | None) -> str | None:
    """Why ``--layers n`` reaches beyond the band (None: it does not), checked on the outermost
    layer alone: every layer needs P_i > 0, and --layers 1e9 allocated its radii and rates
    (gigabytes) before that check, until the OOM killer ended it."""
    if n is None:
        return None
    import numpy as np

    from ..forces import LAYER_TAIL
    from ..forces._pdf import force_radius

    r = n - 0.5
    P = float(sol.rate(np.array([r]))[0])
    if P > 0.0 and math.isfinite(P):
        return None
    return (f"--layers {n}: the outermost layer, r = {r:g}, has P = {P:g} (the band ends long "
            f"before): expected a layer count whose layers all slip, e.g. the default "
            f"{math.ceil(force_radius(sol, LAYER_TAIL))} (out to V = {LAYER_TAIL:g})")


def _refusal(args: argparse.Namespace, cost, out: Path) -> str | None:
    """Why the estimated run exceeds a limit (None: it does not), with the estimate."""
    import shutil

    sizes = (f"duration {args.duration:g} / dt {args.dt:g} = {cost.n_samples:.3g} samples, "
             f"{cost.events:.3g} switch events")
    memory = cost.memory_bytes / 2**30
    if memory > args.max_memory:
        return (f"{sizes} need about {memory:.3g} GiB of memory (a chunk of samples), over "
                f"--max-memory {args.max_memory:g}: use a larger --dt or a smaller --nperseg, "
                f"or raise --max-memory")
    hours = cost.seconds / 3600.0
    if hours > args.max_hours:
        return (f"{sizes} take about {hours:.3g} h, over --max-hours {args.max_hours:g}: use a "
                f"shorter --duration or a larger --dt, or raise --max-hours")
    if not args.no_signal:
        place = out
        while not place.exists():
            place = place.parent
        free = shutil.disk_usage(place).free
        if cost.signal_bytes > free:
            return (f"{sizes}: signal.npz would take {cost.signal_bytes / 2**30:.3g} GiB, "
                    f"{free / 2**30:.3g} GiB free in {place}: use --no-signal or a larger --dt")
    return None
