"""Non-unique steady states of the coupled density: the check every coupled method runs.

Flat kernel, smoothing = 0: for the solution's A, phi(r) solves phi = phi_ss(A K(r, phi)) at each
r, and where that scalar equation has several roots (loop gain d phi_ss / d phi > 1: looser
packing, more slip, faster shear, looser still) a profile may jump between its branches: the
steady state is not unique (MODEL.md, numerical notes). The roots are counted by
:func:`~shearband.model._coupled.local_root_count` on a fine r grid and at the method's own radii.
If the self-consistent A has several roots somewhere, switching the branch on a small r interval
changes A only slightly and the roots persist, so another solution exists: ``Status.non_unique``,
whatever the method itself concluded (it is an answer, not a failure, and neither ``success`` nor
``max_refinements``).

A run that did not converge knows its A only roughly; :func:`bracketed_non_unique` instead counts
the roots for every A of a bracket that holds the A of every steady state (:func:`steady_A_bracket`,
monotone bounds), so it needs no accuracy of the run's A at all.

Nonlocal kernels (hemisphere, uniform) with smoothing = 0 are not flagged, on purpose: w(s) has no
atom at s = 1, so K(r) depends on phi over [0, r) only, and for a given A the equation
phi(r) = phi_ss(A K[phi](r)) is a Volterra equation of the second kind, marched from the wall to a
unique profile. Their loop gain acts through the one scalar A = 1 / Integral K; a fold there is a
fold of the whole solution branch in a parameter, which a single solve cannot see. smoothing > 0
selects one solution (a front of width ~ smoothing) for any kernel: not flagged either.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .._result import Solution, Stats, Status
from ..model import CoupledDensity, Model
from ..model._coupled import local_root_count
from ._output import OutputGrid, finish
from ._radial import TRUNCATION, max_log_p0

__all__ = ["BRACKET_RADII", "PILOT_NODES", "ROOT_GRID", "UNCONVERGED_ACCURACY", "Pilot", "applies",
           "bracketed_non_unique", "check_unique", "early_non_unique", "multiple_root_radii",
           "non_unique_note", "pilot_solution", "steady_A_bracket"]

#: Radii of the root count: r = R u^2 on this many u in (0, 1] (clustered at the wall, where
#: the layer of width rate_scale / A sits), R the truncation bound of every coupled method.
ROOT_GRID = 257
#: The relative accuracy assumed for the A of a run that did not converge and has no finite
#: error estimate (an unconverged A is still close: the methods' A agree to ~0.5% on such cells).
UNCONVERGED_ACCURACY = 1e-2
#: Fixed-point sweeps phi <- phi_ss(P(phi)) of the bounds of :func:`steady_A_bracket` (each
#: sweep tightens them; any number gives valid bounds).
BOUND_SWEEPS = 150
#: Gauss-Legendre nodes per panel of its rule in u = r^(D-1), and its uniform panels per band
#: width 1 / -ln p0_max (beyond 2^-40 band widths of geometric panels at the wall).
BOUND_NODES, BOUND_PANELS = 8, 8
#: Radii r = R u^2 (u uniform, R the truncation bound) of :func:`bracketed_non_unique`'s count,
#: beside the caller's: a window of three roots 0.06 grains wide at r = 16.3 (D = 2, flat,
#: p0 = 0.7, delta_phi = 0.08, rate_scale = 0.01) falls between the 257 of ``ROOT_GRID``.
BRACKET_RADII = 8192
#: Chebyshev nodes of :func:`pilot_A` (its A is good to ~1e-3 on the layered cells: enough).
PILOT_NODES = 65


def applies(model: Model) -> bool:
    """Whether the local root count decides uniqueness: flat kernel, smoothing 0, delta_phi > 0."""
    density = model.density
    return (isinstance(density, CoupledDensity) and model.kernel == "flat"
            and density.smoothing == 0.0 and density.delta_phi != 0.0)


def multiple_root_radii(model: Model, A: float, accuracy: float,
                        r_extra: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(r, root counts) on the check's radii: ``ROOT_GRID`` points and ``r_extra`` (sorted).

    ``accuracy`` bounds the relative error of A (so of ln A, the shift of G): an extremum of G
    within it of zero is a tangency, not counted. ``r_extra``: further radii (the method's nodes).
    """
    R = (TRUNCATION / -max_log_p0(model)) ** (1.0 / (model.dimension - 1.0))
    r = R * np.linspace(0.0, 1.0, ROOT_GRID)[1:] ** 2
    if r_extra is not None:
        extra = np.asarray(r_extra, dtype=float)
        r = np.unique(np.concatenate([r, extra[(extra > 0.0) & np.isfinite(extra)]]))
    return r, local_root_count(model, r, A, accuracy)


def non_unique_note(model: Model, A: float, accuracy: float,
                    r_extra: np.ndarray | None = None) -> str | None:
    """Where the local equation has several roots for this A, as a sentence naming the radii
    (None: the local root is unique everywhere, or the check does not apply)."""
    if not (applies(model) and math.isfinite(A) and A > 0.0):
        return None
    r, counts = multiple_root_radii(model, A, accuracy, r_extra)
    several = counts > 1
    if not np.any(several):
        return None
    # Runs of consecutive flagged radii: the intervals of r with several roots.
    edges = np.diff(np.r_[0, several.astype(int), 0])
    starts, ends = r[edges[:-1] == 1], r[np.nonzero(edges[1:] == -1)[0]]
    spans = ", ".join(f"[{a:.4g}, {b:.4g}]" for a, b in zip(starts[:3], ends[:3], strict=True))
    more = f" and {len(starts) - 3} more intervals" if len(starts) > 3 else ""
    return (f"The local equation has {int(counts.max())} roots for r in {spans}{more} grain "
            f"diameters (A = {A:.6g}).")


@dataclass(frozen=True, eq=False)
class Pilot:
    """A rough solution of the flat unsmoothed problem: A, dense V, P, phi and its node radii."""

    A: float
    velocity: Callable[[np.ndarray], np.ndarray]
    rate: Callable[[np.ndarray], np.ndarray]
    phi: Callable[[np.ndarray], np.ndarray]
    r: np.ndarray


def pilot_solution(model: Model) -> Pilot | None:
    """A rough self-consistent solution, for a uniqueness check before a costly solve.

    A = 1 / Integral_0^inf K(r; phi_A) dr with phi_A(r) the bracketed local root at each of
    ``PILOT_NODES`` Chebyshev nodes (``local_phi``; the coupled quadrature of ``spectral``), A by
    Brent's method on the bracket of the uniform values at phi_inf - delta_phi and phi_inf.
    None when the mismatch does not change sign there.
    """
    from scipy.optimize import brentq

    from ..model._coupled import local_phi
    from ._coupled import coupled_grid, coupled_power, dense_profiles, node_rates, truncation

    density = model.density
    assert isinstance(density, CoupledDensity)
    T = truncation(model)
    grid = coupled_grid(PILOT_NODES, 1, model.dimension, "flat", coupled_power(model)[0])
    r = (0.5 * T * (1.0 + grid.x)) ** grid.q

    def mismatch(A: float) -> float:
        phi = local_phi(model, r, A)
        return A / float(node_rates(phi, grid, model.p0, density, T, profile=False).A) - 1.0

    dm1 = model.dimension - 1.0
    ends = [-dm1 * float(model.p0.log_p0(np.float64(phi))) for phi in density.phi_range()]
    lo, hi = 0.99 * min(ends), 1.01 * max(ends)
    f_lo, f_hi = mismatch(lo), mismatch(hi)
    if not (np.isfinite(f_lo) and np.isfinite(f_hi) and f_lo * f_hi <= 0.0):
        return None
    A = float(brentq(mismatch, lo, hi, xtol=1e-6 * hi, rtol=1e-6))
    phi = local_phi(model, r, A)
    rates = node_rates(phi, grid, model.p0, density, T)
    velocity, rate, phi_at = dense_profiles(model, grid, T, phi, A, np.asarray(rates.V),
                                            np.asarray(rates.P))
    return Pilot(A=A, velocity=velocity, rate=rate, phi=phi_at, r=r)


def early_non_unique(method: str, model: Model, grid: OutputGrid, started: float,
                     r_scale: float) -> Solution | None:
    """A ``non_unique`` solution from the pilot when its A shows several local roots, else None.

    For the methods whose own run would be long on such a case (``scipy_bvp`` refines its mesh at
    a jump between branches to max_mesh: 230 s on the issue's 3-D cell delta_phi = 0.03,
    rate_scale = 0.01; ``pypde`` relaxes a front for tens of seconds): they call this first. The
    pilot's A was off by 3e-3 on that cell (65 nodes against 257), so any crossing at it counts (margin:
    round-off only): near a tangency this errs on the side of ``non_unique``, where a miss would
    cost minutes. The profile reported is the pilot's; its error estimate is not known (inf).
    """
    if not applies(model):
        return None
    pilot = pilot_solution(model)
    why = None if pilot is None else non_unique_note(model, pilot.A, 0.0, pilot.r)
    if pilot is None or why is None:
        return None
    return finish(
        method=method, grid=grid, velocity=pilot.velocity, rate=pilot.rate, phi=pilot.phi,
        log_p0=model.p0.log_p0, A=pilot.A, r_scale=r_scale, status=Status.non_unique,
        error_estimate=math.inf, started=started,
        message=(f"{Status.non_unique.value} {why} (checked at the A of a {PILOT_NODES}-node "
                 f"pilot before running {method}; the profile is the pilot's)"),
        stats=Stats(evaluations=PILOT_NODES, nodes=PILOT_NODES))


def check_unique(solution: Solution, model: Model, r_extra: np.ndarray | None = None,
                 bracket: bool = False) -> Solution:
    """``solution`` with status ``non_unique`` if the local equation has several roots at its A.

    A is taken to be known to the solution's error estimate (a bound on its relative error, for
    a success at most atol + rtol), or to ``UNCONVERGED_ACCURACY`` when that is not finite. A run
    that ended without a finite A (a diverged iteration) is checked at the pilot's A instead.
    ``r_extra``: the method's own radii, checked besides the fixed grid. ``bracket``: a failed run
    still not shown non-unique is checked again at every A of :func:`steady_A_bracket`
    (:func:`bracketed_non_unique`, ~0.15 s CPU): its A is taken to be known only to
    ``UNCONVERGED_ACCURACY``, and a window of several roots can vanish within that margin.
    """
    if not applies(model):
        return solution
    A, est, at = solution.A, solution.error_estimate, ""
    if not (math.isfinite(A) and A > 0.0):
        pilot = pilot_solution(model)
        A, est, at = (math.nan if pilot is None else pilot.A), math.inf, " (at a pilot's A)"
    accuracy = est if math.isfinite(est) else UNCONVERGED_ACCURACY
    note = non_unique_note(model, A, accuracy, r_extra)
    if note is None and bracket and not solution.success:
        note, at = bracketed_non_unique(model, r_extra), ""
    if note is None:
        return solution
    was = (f" ({solution.method} converged on one of the profiles)" if solution.success else
           f" ({solution.method} ended {solution.status.name}{at}: {solution.message})")
    return dataclasses.replace(solution, status=Status.non_unique,
                               message=f"{Status.non_unique.value} {note}{was}")


def _bound_rule(model: Model, halved: bool) -> tuple[np.ndarray, np.ndarray]:
    """Composite Gauss-Legendre nodes and weights in u = r^(D-1) on [0, U], U = TRUNCATION /
    -ln p0_max (Pi < e^-40 beyond, whatever phi), graded geometrically toward u = 0;
    ``halved``: every panel halved (the rule's error check)."""
    from scipy.special import roots_legendre

    u_band = 1.0 / -max_log_p0(model)
    edges = np.concatenate([[0.0], u_band * 2.0 ** np.arange(-40.0, 0.0),
                            np.linspace(u_band, TRUNCATION * u_band,
                                        int(TRUNCATION * BOUND_PANELS) + 1)])
    if halved:
        edges = np.union1d(edges, 0.5 * (edges[1:] + edges[:-1]))
    x, w = roots_legendre(BOUND_NODES)
    half = 0.5 * np.diff(edges)[:, None]
    return (edges[:-1, None] + half * (1.0 + x)).ravel(), (half * w).ravel()


def _bound_integral(model: Model, u: np.ndarray, w: np.ndarray, A: float, start: float) -> float:
    """Integral_0^U Pi du / (D-1) = Integral K dr with phi after ``BOUND_SWEEPS`` sweeps of
    phi <- phi_ss(A u^((D-2)/(D-1)) exp(u ln p0(phi))) from phi = ``start`` at every u."""
    density = model.density
    assert isinstance(density, CoupledDensity)
    D = model.dimension
    pre = A * u ** ((D - 2.0) / (D - 1.0))
    phi = np.full(u.shape, start)
    for _ in range(BOUND_SWEEPS):
        phi = density.phi_ss(pre * np.exp(u * model.p0.log_p0(phi)))
    return float(w @ np.exp(u * model.p0.log_p0(phi))) / (D - 1.0)


def steady_A_bracket(model: Model) -> tuple[float, float] | None:
    """[A_lo, A_hi] holding the A of every steady state of a flat unsmoothed model, whatever
    root of the local equation the profile takes at each r (None where the bound does not apply).

    g(phi) = phi_ss(A r^(D-2) exp(r^(D-1) ln p0(phi))) increases with phi and decreases with A
    where delta_phi > 0 and ln p0 decreases with phi (every root is a fixed point of g). So the
    sweeps phi_k+1 = g(phi_k) from phi_inf - delta_phi rise toward the loosest root and stay below
    it, those from phi_inf fall toward the tightest and stay above it, after any number of sweeps:
    with K decreasing in phi, I_up(A) >= Integral K dr >= I_low(A) for every choice of roots, and
    A I_up(A), A I_low(A) increase with A. A steady state has A Integral K dr = 1, hence
    A_lo <= A <= A_hi with A_lo I_up(A_lo) = 1 and A_hi I_low(A_hi) = 1 (Brent). The integrals use
    a composite rule in u = r^(D-1) (:func:`_bound_rule`); each end is moved out by the change of
    its value when every panel is halved (beside the rule's own result) and by 1e-12 of it.
    """
    from scipy.optimize import brentq

    density = model.density
    if not (applies(model) and density.delta_phi > 0.0):
        return None
    lo, hi = density.phi_range()
    if not np.all(np.diff(model.p0.log_p0(np.linspace(lo, hi, 257))) < 0.0):
        return None
    dm1 = model.dimension - 1.0
    ends = [-dm1 * float(model.p0.log_p0(np.float64(p))) for p in (lo, hi)]
    a, b = 0.99 * min(ends), 1.01 * max(ends)
    out = []
    for start in (lo, hi):
        roots = []
        for halved in (False, True):
            u, w = _bound_rule(model, halved)

            def mismatch(A: float, u: np.ndarray = u, w: np.ndarray = w, start: float = start) -> float:
                return A * _bound_integral(model, u, w, A, start) - 1.0

            if not mismatch(a) <= 0.0 <= mismatch(b):
                return None
            roots.append(brentq(mismatch, a, b, xtol=1e-14 * b, rtol=1e-13))
        # The rule's change, plus Brent's rtol and the round-off of the sums (1e-12 relative).
        slack = abs(roots[1] - roots[0]) + 1e-12 * max(roots)
        out.append(min(roots) - slack if start == lo else max(roots) + slack)
    return out[0], out[1]


def bracketed_non_unique(model: Model, r_extra: np.ndarray | None = None) -> str | None:
    """Where the local equation has several roots for every A of :func:`steady_A_bracket`, as
    :func:`non_unique_note`'s sentence (None: not shown, or the check does not apply).

    For a method whose A is not converged: with A in [A_lo, A_hi], the root count at
    A_c = sqrt(A_lo A_hi) with the margin ln(A_hi / A_lo) / 2 (G shifts by ln A) finds several
    roots only where they exist for every A of the bracket, so for every steady state: never on
    a unique one. Radii: ``BRACKET_RADII`` beside ``ROOT_GRID`` and ``r_extra``.
    """
    bracket = steady_A_bracket(model)
    if bracket is None:
        return None
    A_lo, A_hi = bracket
    R = (TRUNCATION / -max_log_p0(model)) ** (1.0 / (model.dimension - 1.0))
    dense = R * np.linspace(0.0, 1.0, BRACKET_RADII + 1)[1:] ** 2
    extra = dense if r_extra is None else np.concatenate([dense, np.asarray(r_extra, dtype=float)])
    note = non_unique_note(model, math.sqrt(A_lo * A_hi), 0.5 * math.log(A_hi / A_lo), extra)
    # note ends "(A = ...)."; the bracket goes inside its parenthesis.
    return None if note is None else (
        f"{note[:-2]}; so for every A in [{A_lo:.6g}, {A_hi:.6g}], which holds the A of every "
        "steady state).")
