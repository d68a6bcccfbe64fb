"""Single-solve time of ``quadrature`` before and after the batched refactor, in one run.

"Before" is src/shearband/solvers/_quadrature.py at commit b793e04 (read with ``git show`` and
imported beside the current package); "after" is the working tree. Scene:
cases/dilatancy_exponential_3d.toml, rtol = 1e-12, two output radii. Prints min and median over
interleaved repeats after a warm-up, and the largest difference of A, r_half and V between the
two. Usage: python benchmarks/quadrature_refactor.py  (from a git checkout, PYTHONPATH=src)
"""

from __future__ import annotations

import importlib.util
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import shearband
from shearband.solvers import OutputGrid, Quadrature

ROOT = Path(__file__).resolve().parents[1]
BEFORE = "b793e04"


def load_before():
    text = subprocess.run(["git", "-C", str(ROOT), "show",
                           f"{BEFORE}:src/shearband/solvers/_quadrature.py"],
                          capture_output=True, text=True, check=True).stdout
    text = text.replace("from .._result", "from shearband._result")
    text = text.replace("from ..model", "from shearband.model")
    text = text.replace("from ._", "from shearband.solvers._")
    path = Path(tempfile.mkdtemp()) / "quadrature_before.py"
    path.write_text(text)
    spec = importlib.util.spec_from_file_location("quadrature_before", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module  # dataclasses looks the module up while building the class
    spec.loader.exec_module(module)
    return module.Quadrature


def main() -> None:
    case = shearband.load_case(ROOT / "cases" / "dilatancy_exponential_3d.toml")
    grid = OutputGrid(r=(0.0, 1.0))
    solvers = {f"before ({BEFORE})": load_before()(rtol=1e-12), "after": Quadrature(rtol=1e-12)}
    times: dict[str, list[float]] = {k: [] for k in solvers}
    for s in solvers.values():
        for _ in range(50):
            s.solve(case.model, grid)
    for _ in range(30):
        for name, s in solvers.items():
            t = time.perf_counter()
            for _ in range(20):
                s.solve(case.model, grid)
            times[name].append((time.perf_counter() - t) / 20)
    r = np.linspace(0.0, 40.0, 81)
    a, b = (s.solve(case.model, OutputGrid(r=tuple(r))) for s in solvers.values())
    print(f"{'quadrature single solve':<22}{'min us':>10}{'median us':>12}")
    for name, ts in times.items():
        print(f"{name:<22}{min(ts) * 1e6:>10.0f}{np.median(ts) * 1e6:>12.0f}")
    print(f"|dA/A| = {abs(a.A / b.A - 1):.1e}, |d r_half| = {abs(a.r_half - b.r_half):.1e}, "
          f"max |dV| = {np.max(np.abs(a.V - b.V)):.1e}, error estimates "
          f"{a.error_estimate:.1e} / {b.error_estimate:.1e}, nodes {a.stats.nodes} / "
          f"{b.stats.nodes}")


if __name__ == "__main__":
    main()
