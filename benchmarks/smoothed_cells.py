"""spectral and picard on the smoothed flat-kernel coupled cells of the extended stability grid.

    PYTHONPATH=src python benchmarks/smoothed_cells.py [--jobs 2] [--refs refs.json] [--out rows.jsonl]

Cells (``bench._stability.FULL``'s smoothed coupled cells at D in {2, 3}): free-volume law with
p0 at phi_ref = phi_inf = 0.60, phi_max = 0.64, flat kernel, p0 in {0.3, 0.99}, delta_phi in
{0, 0.01, 0.05, 0.08}, rate_scale in {1e-3, 1e-2, 0.1, 1}, smoothing in {0.5, 2}: 128 cells.
Each method at its default options (rtol = 1e-10, atol = 0), classified as the stability map
does (``bench._stability.classify``: correct when the error is at most max(100 x estimate,
tolerance)) against the Green's-function reference (``bench._green``: the integral equation on
graded Gauss panels, self-estimate at most 1e-13) where it applies (delta_phi > 0), else
scipy_bvp at rtol = 1e-12, or at 1e-11 where 1e-12 runs out of mesh nodes (an independent
collocation on its own adaptive mesh); no reference where none succeeds.
Error = max(|A / A_ref - 1|, max |V - V_ref|) on 100 radii from the wall to V_ref = 1e-10.
References take ~1 minute on two workers; ``--refs`` keeps them in a JSON file between runs.
Prints one line per cell and the counts per method, with the final node counts.
"""

from __future__ import annotations

import argparse
import collections
import itertools
import json
import math
import os
from concurrent.futures import ProcessPoolExecutor

import numpy as np

CELLS = list(itertools.product((2.0, 3.0), (0.5, 2.0), (0.3, 0.99), (0.0, 0.01, 0.05, 0.08),
                               (0.001, 0.01, 0.1, 1.0)))
METHODS_RUN = ("spectral", "picard")
REF_TOLERANCES = (1e-12, 1e-11)
TOL = 1e-10


def _key(cell) -> str:
    D, smoothing, p0, delta_phi, rate_scale = cell
    return f"D={D:g} smoothing={smoothing:g} p0={p0:g} delta_phi={delta_phi:g} rate_scale={rate_scale:g}"


def _model(cell):
    from shearband.model import CoupledDensity, FreeVolumeP0, Model

    D, smoothing, p0, delta_phi, rate_scale = cell
    law = FreeVolumeP0(p0_ref=p0, phi_ref=0.60, phi_max=0.64)
    return Model(D, "flat", law, CoupledDensity(0.60, delta_phi, rate_scale, smoothing))


def _reference(cell) -> dict | None:
    from shearband.bench._reference import green_reference
    from shearband.numerics._output import band_radius
    from shearband.solvers import METHODS, OutputGrid

    model = _model(cell)
    green = green_reference(model)
    if green is not None:
        return {"rtol": "green", "A": green.A, "r": green.r.tolist(), "V": green.V.tolist()}
    for rtol in REF_TOLERANCES:
        sol = METHODS["scipy_bvp"](rtol=rtol, atol=0.0).solve(model, OutputGrid(r=(0.0,)))
        if sol.success:
            r_end = band_radius(sol.velocity, 1e-10, sol.r_1e if math.isfinite(sol.r_1e) else 1.0)
            r = np.linspace(0.0, r_end, 100)
            return {"rtol": rtol, "A": sol.A, "r": r.tolist(), "V": sol.velocity(r).tolist()}
    return None


def _run(args):
    cell, ref = args
    from shearband.bench._stability import classify
    from shearband.numerics._threads import blas_limited
    from shearband.solvers import METHODS, OutputGrid

    if ref is None:
        ref = blas_limited(_reference, cell)
    model, rows = _model(cell), {}
    for name in METHODS_RUN:
        sol = blas_limited(METHODS[name]().solve, model, OutputGrid(r=(0.0,)))
        error = math.nan
        if ref is not None:
            V = sol.velocity(np.array(ref["r"]))
            error = max(abs(sol.A / ref["A"] - 1.0), float(np.max(np.abs(V - np.array(ref["V"])))))
        rows[name] = {"status": sol.status.name, "error": error, "estimate": sol.error_estimate,
                      "nodes": sol.stats.nodes,
                      "class": classify(sol.success, error, sol.error_estimate, TOL)}
    return cell, ref, rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--refs", help="JSON file of references, read and updated")
    parser.add_argument("--out", help="JSON lines of every row")
    args = parser.parse_args()
    refs = {}
    if args.refs and os.path.exists(args.refs):
        with open(args.refs) as f:
            refs = json.load(f)
    counts = {name: collections.Counter() for name in METHODS_RUN}
    nodes = {name: collections.Counter() for name in METHODS_RUN}
    lines = []
    with ProcessPoolExecutor(args.jobs) as pool:
        for cell, ref, rows in pool.map(_run, [(c, refs.get(_key(c))) for c in CELLS]):
            refs[_key(cell)] = ref
            lines.append(json.dumps({"cell": _key(cell), "reference": ref and ref["rtol"], **rows}))
            print(_key(cell), " | ".join(
                f"{name}: {row['class']} {row['status']} n={row['nodes']} error={row['error']:.1e} "
                f"estimate={row['estimate']:.1e}" for name, row in rows.items()), flush=True)
            for name, row in rows.items():
                counts[name][row["class"]] += 1
                nodes[name][row["nodes"]] += 1
    if args.refs:
        with open(args.refs, "w") as f:
            json.dump(refs, f)
    if args.out:
        with open(args.out, "w") as f:
            f.write("\n".join(lines) + "\n")
    print(f"\n{len(CELLS)} cells, {sum(r is None for r in refs.values())} without a reference")
    for name in METHODS_RUN:
        print(f"{name}: {dict(counts[name])}; final nodes {dict(sorted(nodes[name].items()))}")


if __name__ == "__main__":
    main()
