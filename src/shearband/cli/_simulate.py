"""``shearband simulate CASE --duration T``: a stochastic wall-force signal and its statistics."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from ._common import add_case_arguments, solve_or_report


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
    p.add_argument("--progress", action=argparse.BooleanOptionalAction, default=None,
                   help="show a progress bar (default: when stderr is a terminal)")
    p.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from ..forces import check_simulation, layers, simulate
    from ..io import npz_stream, write_simulation

    solved = solve_or_report(args)
    if solved is None:
        return 1
    case, sol = solved
    try:
        lay = layers(sol, case.model.dimension, args.layers)
    except ValueError as exc:  # e.g. a profile that never decays: no finite layer count
        sys.stderr.write(f"shearband simulate: {exc}; nothing written\n")
        return 1
    try:
        n_samples, _, _ = check_simulation(lay, args.duration, args.dt, args.pulses, args.nperseg)
    except ValueError as exc:
        sys.stderr.write(f"shearband simulate: error: {exc}\n")
        return 2
    outdir = args.outdir if args.outdir is not None else Path("out") / args.case.stem / "simulate"
    progress = sys.stderr.isatty() if args.progress is None else args.progress
    options = dict(dt=args.dt, seed=args.seed, pulses=args.pulses, nperseg=args.nperseg,
                   progress=progress)
    if args.no_signal:
        sim = simulate(lay, args.duration, **options)
    else:
        result = {}

        def extras():
            s = result["sim"]
            return {"dt": s.dt, "layer_r": lay.r, "layer_F": lay.F, "layer_P": lay.P,
                    "peak_counts": s.counts, "seed": s.seed}

        with npz_stream(outdir / "signal.npz", "signal", n_samples, extras) as write:
            result["sim"] = sim = simulate(lay, args.duration, sink=write, **options)
    write_simulation(sim, outdir, extra={"case": case.source, "method": sol.method})
    print(f"{args.case}: {lay.n} layers, {sim.n_samples} samples, {sim.n_segments} Welch "
          f"segments; mean {sim.mean_signal:.6g} (expected {sim.expected_mean:.6g} +- "
          f"{sim.mean_se:.2g}); {sim.n_samples * sim.dt / sim.wall_time_s:.3g} tau0/s -> {outdir}")
    return 0
