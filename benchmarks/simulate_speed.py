"""Throughput of ``shearband simulate``: simulated tau0 per second of wall time.

Scene: cases/uniform_3d.toml (p0 = 0.99, D = 3). Layers r_i = i + 1/2 up to where the fractures
beyond carry V(r) <= 1e-12: 53 layers. Sample interval dt = 0.05 tau0, Welch segments of 4096
samples, chunks of 2^20 samples. Baseline in the same run: a plain Python loop over events
(one exponential draw and one bin update per switch), the thing the vectorized simulator avoids;
it runs a shorter duration and its throughput is scaled per tau0. Timings: min and median of
``--repeats`` runs after one warm-up run.

    PYTHONPATH=src python benchmarks/simulate_speed.py [--duration 2e6] [--repeats 3]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

import shearband as sb
from shearband.forces import layers, simulate

ROOT = Path(__file__).resolve().parents[1]


def loop_per_event(lay, duration: float, dt: float, seed: int) -> np.ndarray:
    """Reference: the bin-averaged telegraph sum with a Python loop over every switching event."""
    rng = np.random.default_rng(seed)
    n = int(duration / dt)
    y = np.zeros(n)
    for F, P in zip(lay.F, lay.P, strict=True):
        on = rng.random() < P / (1.0 + P)
        t = 0.0
        while t < duration:
            d = rng.standard_exponential() * (1.0 if on else 1.0 / P)
            if on:  # spread F over the bins the on-interval [t, t + d) covers
                a, b = t, min(t + d, duration)
                k = int(a / dt)
                while k < n and k * dt < b:
                    lo, hi = max(a, k * dt), min(b, (k + 1) * dt)
                    y[k] += F * (hi - lo) / dt
                    k += 1
            t += d
            on = not on
    return y


def timed(fn, repeats: int) -> tuple[float, float]:
    fn()  # warm-up
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times), float(np.median(times))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=2e6, help="tau0 per timed run")
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()

    case = sb.load_case(ROOT / "cases" / "uniform_3d.toml")
    sol = sb.solve(case)
    lay = layers(sol, case.model.dimension)
    dt = 0.05
    print(f"uniform_3d: {lay.n} layers (V(r_N) <= 1e-12), dt = {dt}, "
          f"{lay.nu.sum():.3f} pulses per tau0")
    rows = []
    base_T = min(2e4, args.duration)
    t_min, t_med = timed(lambda: loop_per_event(lay, base_T, dt, 1), args.repeats)
    rows.append(("python loop per event (baseline)", base_T, t_min, t_med))
    for pulses in ("exponential", "fixed"):
        t_min, t_med = timed(lambda p=pulses: simulate(lay, args.duration, dt=dt, seed=1,
                                                       pulses=p), args.repeats)
        rows.append((f"simulate, {pulses} pulses", args.duration, t_min, t_med))
    t_min, t_med = timed(lambda: simulate(lay, args.duration, dt=0.2, seed=1), args.repeats)
    rows.append(("simulate, exponential, dt = 0.2", args.duration, t_min, t_med))

    base = rows[0][1] / rows[0][2]
    print(f"{'run':36s} {'tau0':>10s} {'min s':>8s} {'median s':>9s} {'tau0/s (min)':>13s} "
          f"{'vs baseline':>11s}")
    for name, T, t_min, t_med in rows:
        rate = T / t_min
        print(f"{name:36s} {T:10.3g} {t_min:8.3f} {t_med:9.3f} {rate:13.3g} {rate / base:10.1f}x")


if __name__ == "__main__":
    main()
