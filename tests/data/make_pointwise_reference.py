"""Compute mpmath references (30 digits) for coupled flat-kernel cells; writes pointwise_reference.json.

Independent of ``shearband``: the model is re-typed here in mpmath (the free-volume law of
``tests/reference.py``, phi_ss of MODEL.md). Flat kernel, smoothing 0: for a given A,

    phi(u) = phi_ss(P),  P = A u^((D-2)/(D-1)) exp(u ln p0(phi)),  u = r^(D-1) = N_g   (root)
    A Integral_0^inf exp(u ln p0(phi(u))) du / (D-1) = 1                              (secant on A)
    V(r) = A Integral_u(r)^inf exp(u ln p0(phi(u))) du / (D-1)

The root by mpmath's Anderson-Bjorck bracketed solver on [phi_inf - delta_phi, phi_inf], the
integrals by tanh-sinh split at ``breaks`` (u; around the front of phi), A by the secant method
from the uniform value at phi_inf. It takes about a minute per cell, so the numbers are committed
as test data (MODEL.md, numerical notes).

Run:  python tests/data/make_pointwise_reference.py
"""

import json
import sys
from pathlib import Path

import mpmath as mp

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from reference import free_volume_log_p0

mp.mp.dps = 30

CELLS = {
    # The stability map's D = 1.5 cell no registered method could check: near a fold of the local
    # equation the slope of phi(u) falls from 1.05 to 0.83 over u in [5.553, 5.5537], so the
    # breaks are 0.0025 apart around it (tanh-sinh on [5.5, 6] alone was off by 1e-7 there).
    "d1.5_p0.3_dphi0.05_rate1e-3": dict(
        D=1.5, law=(0.3, 0.6, 0.64), phi_inf=0.6, delta_phi=0.05, rate_scale=1e-3,
        breaks=[0, 1, 3, 4.5, 5, 5.5, *(5.54 + 0.0025 * k for k in range(13)), 5.6, 6, 6.5, 8, 12, 20,
                40, 100], radii=[1, 9, 25, 36, 100]),
    # The 3-D scene (p0 = 0.946 at phi = 0.62): a wall layer r ~ rate_scale / A ~ 0.17
    # grains, and phi back to phi_inf where P ~ rate_scale, u in [100, 300] (tanh-sinh on that
    # interval alone estimated 1e-14: the breaks are 20 apart there).
    "d3_p0.946_dphi0.02_rate1e-2": dict(
        D=3, law=(0.946, 0.62, 0.64), phi_inf=0.62, delta_phi=0.02, rate_scale=1e-2,
        breaks=[0, 1e-4, 1e-3, 1e-2, 0.03, 0.1, 0.3, 1, 3, 10, 30, *range(100, 320, 20), 1000],
        radii=[0.1, 0.5, 2, 5, 10]),
}


def cell_reference(D, law, phi_inf, delta_phi, rate_scale, breaks, radii):
    D, phi_inf, delta_phi, rate_scale = (mp.mpf(x) for x in (D, phi_inf, delta_phi, rate_scale))
    law = tuple(mp.mpf(x) for x in law)
    lo, hi = phi_inf - delta_phi, phi_inf

    def log_p0(phi):
        return free_volume_log_p0(phi, *law)

    def phi_ss(rate):
        return phi_inf - delta_phi * rate / (rate + rate_scale)

    def integrand(u, A):
        if u == 0:
            return mp.mpf(1)
        pre = A * u ** ((D - 2) / (D - 1))

        def h(phi):
            return phi - phi_ss(pre * mp.exp(u * log_p0(phi)))

        if h(lo) >= 0:
            return mp.exp(u * log_p0(lo))
        if h(hi) <= 0:
            return mp.exp(u * log_p0(hi))
        phi = mp.findroot(h, (lo, hi), solver="anderson")
        return mp.exp(u * log_p0(phi))

    pts = [mp.mpf(b) for b in breaks] + [mp.inf]

    errors = []

    def integral(A, start=0):
        start = mp.mpf(start)
        tail = [start] + [p for p in pts if p > start]
        value, error = mp.quad(lambda u: integrand(u, A), tail, error=True)
        errors.append(error / value)
        return value / (D - 1)

    def mismatch(A):
        f = A * integral(A) - 1
        print(f"  A = {mp.nstr(A, 20)}: A Integral K - 1 = {mp.nstr(f, 5)}", flush=True)
        return f

    A0 = -(D - 1) * log_p0(hi)
    A = mp.findroot(mismatch, (A0, A0 * mp.mpf("1.01")), solver="secant", tol=mp.mpf(10) ** -50)
    V = [A * integral(A, mp.mpf(r) ** (D - 1)) for r in radii]
    # tanh-sinh's own error estimate, relative, the largest of the last integrals (A's and V's).
    quad_error = max(errors[-len(radii) - 1:])
    return {"A": mp.nstr(A, 25), "V": [mp.nstr(v, 25) for v in V], "quad_error": mp.nstr(quad_error, 3)}


def main():
    out = {}
    for name, spec in CELLS.items():
        print(name, flush=True)
        out[name] = {**spec, **cell_reference(**spec)}
    target = Path(__file__).with_name("pointwise_reference.json")
    target.write_text(json.dumps(out, indent=2) + "\n")
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
