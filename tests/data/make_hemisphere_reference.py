"""Compute mpmath references (25 digits) for the hemisphere kernel; writes hemisphere_reference.json.

Nested adaptive quadrature takes minutes, so the numbers are computed once by this script and
committed as test data (MODEL.md, numerical notes). The model is re-typed here in mpmath:

    <ln p0>(r) = Integral_0^1 w(s) ln p0(phi(s r)) ds,  w = (1 - s^2)^((D-3)/2) / B_D
    K(r) = r^(D-2) exp(r^(D-1) <ln p0>(r)),  A = 1 / Integral_0^inf K,  V(r) = A Integral_r^inf K

With s = sin(theta) the weight becomes cos(theta)^(D-2) / B_D on [0, pi/2]: smooth for D = 2, 3.

Run:  python tests/data/make_hemisphere_reference.py
"""

import json
import sys
from pathlib import Path

import mpmath as mp

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from reference import exponential_phi, free_volume_log_p0, gaussian_phi

mp.mp.dps = 25
RADII = [0.5, 2.0, 5.0, 9.0, 15.0]

SCENES = {
    "exponential_3d_hemisphere": dict(
        D=3, law=(0.99, 0.6, 0.64), density=("exponential", 0.6, 0.02, 3.0), breaks=[0, 4, 10, 20, 40, 80]
    ),
    "gaussian_2d_hemisphere": dict(
        D=2, law=(0.7, 0.8, 0.84), density=("gaussian", 0.8, 0.03, 2.0), breaks=[0, 2, 6, 15, 40, 120]
    ),
}


def scene_reference(D, law, density, breaks):
    kind, phi_inf, dphi, length = density
    profile = exponential_phi if kind == "exponential" else gaussian_phi
    D = mp.mpf(D)
    B = mp.sqrt(mp.pi) * mp.gamma((D - 1) / 2) / (2 * mp.gamma(D / 2))

    def mean_log_p0(r):
        def f(theta):
            phi = profile(r * mp.sin(theta), phi_inf, dphi, length)
            return mp.cos(theta) ** (D - 2) * free_volume_log_p0(phi, *law)

        return mp.quad(f, [0, mp.pi / 2]) / B

    def K(r):
        if r == 0:
            return mp.mpf(1) if D == 2 else mp.mpf(0)
        return r ** (D - 2) * mp.exp(r ** (D - 1) * mean_log_p0(r))

    pts = [mp.mpf(b) for b in breaks]
    total = mp.quad(K, pts)
    V = []
    for r in RADII:
        tail = [mp.mpf(r)] + [p for p in pts if p > r]
        V.append(mp.quad(K, tail) / total)
    return {"A": mp.nstr(1 / total, 22), "r": RADII, "V": [mp.nstr(v, 22) for v in V]}


def main():
    out = {name: {**spec, **scene_reference(**spec)} for name, spec in SCENES.items()}
    target = Path(__file__).with_name("hemisphere_reference.json")
    target.write_text(json.dumps(out, indent=2) + "\n")
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
