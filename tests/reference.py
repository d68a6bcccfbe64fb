"""Independent high-precision references (mpmath) for the rate integral with the flat kernel.

    A = 1 / Integral_0^inf r^(D-2) exp(r^(D-1) ln p0(phi(r))) dr,   V(r) = A Integral_r^inf (...)

computed with mpmath's tanh-sinh quadrature at 30 significant digits, with the model's formulas
re-typed here in mpmath (not imported from shearband), so a bug in the package cannot cancel.
"""

import mpmath as mp

mp.mp.dps = 30


def free_volume_log_p0(phi, p0_ref, phi_ref, phi_max):
    b = -mp.log(p0_ref) * (phi_max - phi_ref) / phi_ref
    return -b * phi / (phi_max - phi)


def exponential_phi(r, phi_inf, delta_phi, length):
    return phi_inf - delta_phi * mp.exp(-r / length)


def gaussian_phi(r, phi_inf, delta_phi, length):
    return phi_inf - delta_phi * mp.exp(-(r**2) / (2 * length**2))


def flat_reference(D, log_p0_of_r, radii):
    """(A, [V(r) for r in radii]) for the flat kernel: ln Pi = r^(D-1) ln p0(phi(r))."""
    D = mp.mpf(D)

    def K(r):
        if r == 0:
            return mp.mpf(0) if D > 2 else (mp.mpf(1) if D == 2 else mp.inf)
        return r ** (D - 2) * mp.exp(r ** (D - 1) * log_p0_of_r(r))

    # Split at a few band widths so tanh-sinh sees the smooth pieces.
    pts = [mp.mpf(0), mp.mpf(2), mp.mpf(8), mp.mpf(20), mp.mpf(60), mp.inf]
    total = mp.quad(K, pts)
    values = []
    for r in radii:
        r = mp.mpf(r)
        tail_pts = [r] + [p for p in pts if p > r]
        values.append(mp.quad(K, tail_pts) / total)
    return 1 / total, values
