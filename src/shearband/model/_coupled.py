"""The local steady state of the coupled density (flat kernel, no smoothing).

With the flat kernel the rate is local and with smoothing = 0 the density is phi = phi_ss(P)
pointwise, so for a given A the packing fraction at each r solves one scalar equation

    phi = phi_ss(P),   P = A r^(D-2) exp(r^(D-1) ln p0(phi))                      (r in d_g)

h(phi) = phi - phi_ss(P(phi)) is negative at phi_inf - delta_phi and positive at phi_inf (phi_ss
lies between the two), so the root is bracketed; it is unique when phi_ss(P(phi)) has slope < 1
(no bistable branch), which :func:`local_slope` lets a caller check. :func:`local_root_count`
counts the roots themselves (where the slope exceeds 1 the equation may have three).
"""

from __future__ import annotations

import numpy as np

from ._density import CoupledDensity
from ._model import Model

__all__ = ["LOG_RATE_SPAN", "LOG_RATE_STEP", "local_phi", "local_root_count", "local_slope"]

#: The root count samples x = ln P on ln rate_scale +- LOG_RATE_SPAN (beyond it phi_ss is within
#: e^-40 delta_phi of its end values, so G below has slope 1 and no root can hide there) ...
LOG_RATE_SPAN = 40.0
#: ... at this spacing: the features of G have the width ~1 of the logistic phi_ss(e^x).
LOG_RATE_STEP = 0.05
#: Rows of G per block of its product term (about 50 kB of temporary at the full window).
ROW_BLOCK = 32


def _rate(model: Model, r: np.ndarray, A: float, phi: np.ndarray) -> np.ndarray:
    D = model.dimension
    return A * r ** (D - 2.0) * np.exp(r ** (D - 1.0) * model.p0.log_p0(phi))


def local_phi(model: Model, r: np.ndarray, A: float) -> np.ndarray:
    """phi(r) solving phi = phi_ss(A r^(D-2) exp(r^(D-1) ln p0(phi))) at each r (numpy).

    Chandrupatla's bracketed root finder (SciPy ``elementwise.find_root``) on the bracket
    [phi_inf - delta_phi, phi_inf]; at r = 0 the wall limit (phi_inf for D > 2, where P(0) = 0,
    phi_inf - delta_phi for D < 2, where P(0) is infinite).
    """
    from scipy.optimize import elementwise

    density = model.density
    if not isinstance(density, CoupledDensity):
        raise TypeError(f"local_phi needs the coupled density, not {density.name!r}")
    r = np.asarray(r, dtype=float)
    hi, lo = density.phi_inf, density.phi_inf - density.delta_phi
    out = np.full(r.shape, hi)
    if density.delta_phi == 0.0:
        return out
    inside = r > 0.0 if model.dimension != 2.0 else np.ones(r.shape, dtype=bool)
    if model.dimension < 2.0:
        out[~inside] = lo

    def h(phi: np.ndarray, rr: np.ndarray) -> np.ndarray:
        return phi - density.phi_ss(_rate(model, rr, A, phi))

    ri = r[inside]
    res = elementwise.find_root(h, (np.full(ri.shape, lo), np.full(ri.shape, hi)), args=(ri,),
                                tolerances={"xatol": 1e-16, "xrtol": 4e-16})
    x = np.where(res.success, res.x, np.nan)
    out[inside] = x
    return out


def local_slope(model: Model, r: np.ndarray, A: float, phi: np.ndarray) -> np.ndarray:
    """d phi_ss(P(phi)) / d phi at the given (r, phi): below 1 everywhere means a unique root.

    d/dphi phi_ss(P) = phi_ss'(P) P r^(D-1) d ln p0/dphi, by central differences in phi (the laws
    are smooth; this is a diagnostic, not part of the solution).
    """
    density = model.density
    assert isinstance(density, CoupledDensity)
    r, phi = np.asarray(r, dtype=float), np.asarray(phi, dtype=float)
    h = 1e-7 * max(density.delta_phi, 1e-12)
    out = np.zeros(r.shape)
    # At the wall phi is fixed by the limit P(0) = 0 or infinite (D != 2): slope 0 there.
    inside = r > 0.0 if model.dimension != 2.0 else np.ones(r.shape, dtype=bool)
    ri, pi = r[inside], phi[inside]
    up = density.phi_ss(_rate(model, ri, A, pi + h))
    down = density.phi_ss(_rate(model, ri, A, pi - h))
    out[inside] = (up - down) / (2.0 * h)
    return out


def local_root_count(model: Model, r: np.ndarray, A: float, margin: float) -> np.ndarray:
    """The number of roots of the local equation phi = phi_ss(A K(r, phi)) at each r > 0.

    Counted in x = ln P, where the equation reads (flat kernel, r in d_g, P in 1/tau0)

        G(x) = x - ln A - (D-2) ln r - r^(D-1) L(x) = 0,   L(x) = ln p0(phi_ss(e^x)),

    one root per root phi = phi_ss(e^x) (the map phi -> ln P is monotone). L does not depend
    on r, so one evaluation of the law on the x samples serves every r. Outside ln rate_scale
    +- LOG_RATE_SPAN, L is constant to e^-40 and G has slope 1, so at most one root lies there
    and G's signs at -inf and +inf are -1 and +1. G' = 1 - r^(D-1) L'(x) is the loop gain's
    complement: where r^(D-1) max L' < 1, G is increasing and the root unique (no sampling
    needed). Elsewhere G is sampled every LOG_RATE_STEP and every discrete local extremum is
    refined (SciPy ``elementwise.find_minimum``), so that a narrow dip between two samples is not
    missed. A sample counts as positive (negative) when G > margin (G < -margin); the roots are
    the sign alternations of that sequence between -1 at -inf and +1 at +inf (1, 3, ...). An
    extremum within ``margin`` of zero is a tangency at the accuracy G is known (``margin``: the
    caller's bound on |d ln A| plus round-off): the boundary between one and three roots, not
    counted, so neither a touching branch is mis-flagged nor a crossing beyond the margin missed.
    """
    from scipy.optimize import elementwise

    density = model.density
    if not isinstance(density, CoupledDensity):
        raise TypeError(f"local_root_count needs the coupled density, not {density.name!r}")
    r = np.asarray(r, dtype=float)
    if np.any(r <= 0.0):
        raise ValueError("local_root_count needs r > 0 (the wall value is fixed by its limit)")
    D = model.dimension
    x = float(np.log(density.rate_scale)) + np.arange(
        -LOG_RATE_SPAN, LOG_RATE_SPAN + 0.5 * LOG_RATE_STEP, LOG_RATE_STEP)

    def law(xx: np.ndarray) -> np.ndarray:
        return model.p0.log_p0(density.phi_ss(np.exp(xx)))

    L = law(x)
    slope = np.gradient(L, LOG_RATE_STEP)
    counts = np.ones(r.shape, dtype=int)
    # Loop gain r^(D-1) L' < 1 at every x: G is monotone (a factor 2 covers the sampling of L').
    rows = np.nonzero(2.0 * float(np.max(slope)) * r ** (D - 1.0) >= 1.0)[0]
    if rows.size == 0:
        return counts
    shift = np.log(A) + (D - 2.0) * np.log(r[rows])
    ng = r[rows] ** (D - 1.0)
    # Where even the largest r^(D-1) has gain below 1/2, G increases on every row: only the
    # window where some row may turn back needs samples (plus one on each side). G's sign
    # pattern outside it is -1 ... then +1 (at most one crossing), as the ends below assume.
    cols = np.nonzero(2.0 * float(np.max(ng)) * slope >= 1.0)[0]
    window = slice(max(int(cols[0]) - 1, 0), min(int(cols[-1]) + 2, x.size))
    x, L = x[window], L[window]
    # G = x - shift - ng L, with the product formed a block of rows at a time: a second array
    # of G's size costs more in page faults than the arithmetic.
    G = np.empty((rows.size, x.size))
    G[:] = x
    G -= shift[:, None]
    for start in range(0, rows.size, ROW_BLOCK):
        block = slice(start, start + ROW_BLOCK)
        G[block] -= ng[block, None] * L
    # Discrete extrema: a minimum above -margin or a maximum below +margin could hide a pair of
    # roots between samples. The sampled extremum is within |G''| h^2 / 8 of the true one
    # (twice that bound used); those that close are refined to the true extremum value.
    inner = G[:, 1:-1]
    curv = float(np.max(np.abs(np.diff(L, 2)))) / LOG_RATE_STEP**2
    near = margin + 0.25 * ng[:, None] * curv * LOG_RATE_STEP**2
    # Every such extremum lies within ``near`` (>= margin) of zero: the tests run on those few.
    ci, cj = np.nonzero((inner < near) & (inner > -near))
    at, left, right, near_c = G[ci, cj + 1], G[ci, cj], G[ci, cj + 2], near[ci, 0]
    low = (at <= left) & (at <= right) & (at > -margin) & (at < near_c)
    high = (at >= left) & (at >= right) & (at < margin) & (at > -near_c)
    for mask, sign in ((low, 1.0), (high, -1.0)):
        i, j = ci[mask], cj[mask]
        if i.size == 0:
            continue

        def f(xx, s, n, sg=sign):
            return sg * (xx - s - n * law(xx))

        res = elementwise.find_minimum(f, (x[j], x[j + 1], x[j + 2]), args=(shift[i], ng[i]))
        best = np.minimum(np.where(np.isfinite(res.f_x), res.f_x, np.inf), sign * inner[i, j])
        G[i, j + 1] = sign * best
    # Round-off of G: 64 eps times its largest term on the row.
    tiny = margin + 64.0 * np.finfo(float).eps * (
        np.abs(shift) + ng * float(np.max(np.abs(L))) + float(np.max(np.abs(x))))[:, None]
    signs = np.empty((rows.size, x.size + 2), dtype=np.int8)
    signs[:, 0], signs[:, -1] = -1, 1
    np.subtract(G > tiny, G < -tiny, out=signs[:, 1:-1], dtype=np.int8)
    # The changes between consecutive nonzero signs of each row (a zero, within the margin,
    # carries the last sign), summed per row over the nonzero signs of all rows in sequence:
    # each row's segment also holds the change from its last sign (+1) to the next row's
    # first (-1), the last row's excepted.
    nonzero = signs != 0
    flat = signs[nonzero]
    lengths = np.count_nonzero(nonzero, axis=1)
    changes = np.add.reduceat((flat[1:] != flat[:-1]).view(np.int8), np.cumsum(lengths) - lengths,
                              dtype=np.intp)
    changes[:-1] -= 1
    counts[rows] = changes
    return counts
