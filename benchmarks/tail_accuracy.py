"""Relative accuracy of V in the tail, per method: |V/V_exact - 1| where V_exact = 1e-4, 1e-8, 1e-11.

Scene: the uniform 3-D case p0 = 0.9, closed form V = p0^(r^2) (mpmath at 30 digits); the
coupled methods solve it as a coupled density with delta_phi = 0 (uniform p0 again). Every
method at rtol = 1e-10. The table of docs/methods.md, "Relative accuracy in the tail".
Run:  python benchmarks/tail_accuracy.py
"""

from __future__ import annotations

import sys
from pathlib import Path

import mpmath as mp
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

from shearband.model import ConstantP0, CoupledDensity, FreeVolumeP0, Model, UniformDensity
from shearband.solvers import OutputGrid
from shearband.solvers._registry import METHODS

D, P0 = 3.0, 0.9
LEVELS = (1e-4, 1e-8, 1e-11)


def main() -> None:
    mp.mp.dps = 30
    # The radii where V_exact is each level: r = (ln V / ln p0)^(1/(D-1)).
    r = np.array([(np.log(v) / np.log(P0)) ** (1.0 / (D - 1.0)) for v in LEVELS])
    exact = np.array([float(mp.exp(mp.mpf(x) ** (D - 1) * mp.log(P0))) for x in r])
    prescribed = Model(D, "flat", ConstantP0(P0), UniformDensity(0.6))
    coupled = Model(D, "flat", FreeVolumeP0(P0, 0.6, 0.64), CoupledDensity(0.6, 0.0, 0.05))
    print(f"uniform {D:g}-D, p0 = {P0}, rtol = 1e-10: |V/V_exact - 1| at V_exact =")
    print(f"{'method':<11} {'status':<16}" + "".join(f"{v:>10.0e}" for v in LEVELS))
    for name in ("analytic", "quadrature", "scipy_ivp", "diffrax", "spectral", "picard", "scipy_bvp"):
        model = coupled if name in ("spectral", "picard", "scipy_bvp") else prescribed
        sol = METHODS[name](rtol=1e-10).solve(model, OutputGrid(r=tuple(r)))
        rel = np.abs(sol.V / exact - 1.0)
        print(f"{name:<11} {sol.status.name:<16}" + "".join(f"{e:10.1e}" for e in rel))


if __name__ == "__main__":
    main()
