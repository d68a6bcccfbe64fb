"""An independent reference for smoothed flat-kernel coupled cells: the Green's-function form.

The smoothed coupled density (MODEL.md, flat kernel, integer D in {2, 3}; r in grain diameters,
P in 1/tau0) written for u = phi - phi_inf as an integral equation instead of a differential one:

    u - smoothing^2 u'' = f,   u'(0) = 0,  u(inf) = 0,   f(r) = phi_ss(P(r)) - phi_inf  (<= 0)
    u(r) = Integral_0^inf G(r, r') f(r') dr',
    G(r, r') = (exp(-|r - r'| / smoothing) + exp(-(r + r') / smoothing)) / (2 smoothing)

(the free-space kernel of 1 - smoothing^2 d^2/dr^2 and its image in the wall, which makes
u'(0) = 0), with P = A K, K = r^(D-2) exp(r^(D-1) ln p0(phi_inf + u)), A = 1 / Integral K dr and
V(r) = A Integral_r^inf K dr'. There is no differentiation matrix: applying G rounds like a sum
of positive terms, so the round-off that limits the collocation solvers' smoothing rows (entries
O(n^4), more on a clustered map) is absent.

Discretisation (shares only the model's formulas with the solvers: not their coordinate,
nodes, map, operators or estimate): composite Gauss-Legendre panels of ``PANEL_NODES`` on
[0, R], R = 1.25 T (T the coupled truncation, ln Pi(T) <= -40), graded geometrically toward
the wall from an eighth of the wall layer rate_scale / A (where phi_ss(P), P ~ A r, has its
pole at r = -rate_scale / A: every panel then sees the pole at least 1.5 panel widths away),
uniform beyond, at most ``smoothing`` and an eighth of the band scale (-1 / ln p0)^(1/(D-1))
wide. G is applied in O(n) by exponential sweeps: on each panel the local cumulative integral
of the panel's interpolant of exp(+-(r' - end) / smoothing) f, across panels a factor
exp(-width / smoothing). Newton's method on u = G f(u) with the Jacobian applied matrix-free
(GMRES). The reference is solved on the panels and again with every panel halved, and the
difference is its error estimate (reported in the label): halving repeats until that is at most
``TARGET`` or ``MAX_HALVINGS`` times.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from ..model import CoupledDensity, Model

__all__ = ["SmoothedSolution", "smoothed_reference_solution", "supports"]

#: Gauss-Legendre nodes per panel.
PANEL_NODES = 24
#: The reference's own error estimate (A relative, V absolute) it refines to.
TARGET = 1e-14
MAX_HALVINGS = 3
#: The most panel nodes of a solve (GMRES keeps 200 vectors of this length): a 2-D band of
#: ~4000 grains at p0 = 0.99 with smoothing 0.5 needs 190,000 on the first panels, 1.5 million
#: after three halvings (2.3 GB); such cells get no Green's-function reference.
MAX_NODES = 100_000
#: Newton on u = G f(u): steps, and the step size that ends it.
NEWTON_STEPS = 40
STEP_TOL = 1e-15
#: Picard steps u <- G f(u) before Newton on the first panels.
PICARD_STEPS = 5
#: Halvings of a Newton step that does not reduce the residual.
LINE_SEARCH = 30
#: Central-difference step of d ln p0 / d phi (Jacobian only).
DIFF_PHI = 1e-6


def supports(model: Model) -> bool:
    """Flat kernel, coupled density with smoothing > 0 and delta_phi > 0, D in {2, 3}."""
    density = model.density
    return (model.kernel == "flat" and isinstance(density, CoupledDensity)
            and density.smoothing > 0.0 and density.delta_phi > 0.0
            and model.dimension in (2.0, 3.0))


@functools.lru_cache(maxsize=8)
def _panel_rule(m: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(y, w, C) on [-1, 1]: Gauss-Legendre nodes and weights, and C with (C g)_k the integral
    from -1 to y_k of the degree m - 1 interpolant of g at the nodes."""
    from numpy.polynomial import legendre as L

    y, w = L.leggauss(m)
    V = L.legvander(y, m - 1)
    anti = np.stack([L.legval(y, L.legint(np.eye(m)[k], lbnd=-1.0)) for k in range(m)], axis=1)
    C = np.linalg.solve(V.T, anti.T).T
    return y, w, C


class _Panels:
    """Panels [a_p, b_p] of width h_p with ``PANEL_NODES`` Gauss nodes each (shape (p, m))."""

    def __init__(self, edges: np.ndarray, smoothing: float) -> None:
        y, w, C = _panel_rule(PANEL_NODES)
        self.a, self.b = edges[:-1], edges[1:]
        self.h = self.b - self.a
        half = 0.5 * self.h[:, None]
        self.r = self.a[:, None] + half * (1.0 + y)
        self.w = half * w
        self.C = C
        self.s = smoothing
        # exp(-(r - a) / s) and exp(-(b - r) / s) on each panel, and the panels' decay factors.
        self.from_a = np.exp(-(self.r - self.a[:, None]) / smoothing)
        self.to_b = np.exp(-(self.b[:, None] - self.r) / smoothing)
        self.decay = np.exp(-self.h / smoothing)
        self.wall = np.exp(-self.r / smoothing)

    def cumulative(self, g: np.ndarray) -> np.ndarray:
        """Integral from each panel's start to each node of the panel interpolant of g."""
        return 0.5 * self.h[:, None] * (g @ self.C.T)

    def green(self, f: np.ndarray) -> np.ndarray:
        """u = Integral_0^R G(r, r') f(r') dr' at the nodes (module docstring)."""
        s = self.s
        # Left sweep: I1(r) = Integral_0^r exp(-(r - r') / s) f, through each panel's start.
        g_left = f / self.from_a  # exp((r' - a) / s) f, at most e^(h/s) f
        local_left = self.cumulative(g_left)
        total_left = (self.w * g_left).sum(axis=1)
        # Right sweep: I2(r) = Integral_r^R exp(-(r' - r) / s) f, through each panel's end.
        g_right = f / self.to_b  # exp((b - r') / s) f
        local_right = (self.w * g_right).sum(axis=1)[:, None] - self.cumulative(g_right)
        total_right = (self.w * g_right).sum(axis=1)
        count = len(self.a)
        start, end = np.empty(count), np.empty(count)
        acc = 0.0
        for p in range(count):
            start[p] = acc
            acc = self.decay[p] * (acc + total_left[p])
        acc = 0.0
        for p in range(count - 1, -1, -1):
            end[p] = acc
            acc = self.decay[p] * (acc + total_right[p])
        I1 = self.from_a * (start[:, None] + local_left)
        I2 = self.to_b * (end[:, None] + local_right)
        I3 = float((self.w * self.wall * f).sum())
        return (I1 + I2 + self.wall * I3) / (2.0 * s)


class SmoothedSolution:
    """The converged reference on one set of panels: A, and V(r), phi(r) anywhere in [0, R]."""

    def __init__(self, panels: _Panels, phi: np.ndarray, A: float, K: np.ndarray,
                 phi_inf: float, steps: int) -> None:
        self.panels, self.phi_nodes, self.A, self.steps = panels, phi, A, steps
        tail_in = (panels.w * K).sum(axis=1)
        after = np.concatenate([np.cumsum(tail_in[::-1])[::-1][1:], [0.0]])
        self.V_nodes = A * (tail_in[:, None] - panels.cumulative(K) + after[:, None])
        self.V_starts = A * (tail_in + after)
        self.phi_inf = phi_inf

    def _at(self, r: np.ndarray, nodes: np.ndarray, starts: np.ndarray | None,
            beyond: float) -> np.ndarray:
        """The panel interpolants of ``nodes`` at r (``starts``: values at the panel starts)."""
        from scipy.interpolate import BarycentricInterpolator

        panels = self.panels
        r = np.asarray(r, dtype=float)
        out = np.full(r.shape, beyond)
        index = np.searchsorted(panels.b, r, side="left")
        for p in np.unique(index[index < len(panels.a)]):
            sel = index == p
            x, v = panels.r[p], nodes[p]
            if starts is not None:
                x, v = np.append(panels.a[p], x), np.append(starts[p], v)
            out[sel] = BarycentricInterpolator(x, v)(r[sel])
        return out

    def velocity(self, r: np.ndarray) -> np.ndarray:
        """V(r) (wall speeds), the panel interpolant of the node values, V(0) = 1 at the wall."""
        return self._at(r, self.V_nodes, self.V_starts, 0.0)

    def phi(self, r: np.ndarray) -> np.ndarray:
        return self._at(r, self.phi_nodes, None, self.phi_inf)


def _edges(model: Model, halvings: int) -> np.ndarray:
    """Panel edges: geometric from the wall layer's eighth up to the uniform width, then uniform."""
    from ..numerics._coupled import truncation

    density = model.density
    assert isinstance(density, CoupledDensity)
    D = model.dimension
    R = 1.25 * truncation(model)
    log_p0 = float(model.p0.log_p0(np.float64(density.phi_inf)))
    band = (-1.0 / log_p0) ** (1.0 / (D - 1.0))
    width = min(density.smoothing, band / 8.0) / 2.0**halvings
    # The wall layer of phi_ss(A r), D = 3 (A at most its uniform value at the densest phi).
    A_max = -(D - 1.0) * min(log_p0, float(model.p0.log_p0(np.float64(density.phi_inf - density.delta_phi))))
    first = min(width, density.rate_scale / A_max / 8.0 if D == 3.0 else width / 64.0)
    first /= 2.0**halvings
    graded = first * 2.0 ** np.arange(math.ceil(math.log2(width / first)) + 1)
    graded = graded[graded < width]
    edges = np.concatenate([[0.0], graded, np.arange(width, R, width), [R]])
    edges = edges[np.concatenate([[True], np.diff(edges) > 1e-3 * width])]
    return edges


def _solve(model: Model, halvings: int, start: SmoothedSolution | None) -> SmoothedSolution:
    """Newton-GMRES on u = G f(u) on the panels of ``_edges(model, halvings)``."""
    from scipy.sparse.linalg import LinearOperator, gmres

    density = model.density
    assert isinstance(density, CoupledDensity)
    panels = _Panels(_edges(model, halvings), density.smoothing)
    D, p0 = model.dimension, model.p0
    r = panels.r
    size, scale = r ** (D - 1.0), r ** (D - 2.0)
    phi_inf, dphi, rs = density.phi_inf, density.delta_phi, density.rate_scale
    def rates(u):
        K = scale * np.exp(size * p0.log_p0(phi_inf + u))
        A = 1.0 / float((panels.w * K).sum())
        return K, A, A * K

    u = np.zeros(r.shape) if start is None else start.phi(r) - phi_inf
    # Picard steps u <- G f(u) first: Newton from phi = phi_inf overshoots the wall layer.
    for _ in range(PICARD_STEPS if start is None else 0):
        _, _, P = rates(u)
        u = panels.green(-dphi * P / (P + rs))

    def residual(u):
        _, _, P = rates(u)
        return u - panels.green(-dphi * P / (P + rs))

    shape, steps, converged = r.shape, 0, False
    R = residual(u)
    while steps < NEWTON_STEPS and not converged:
        steps += 1
        K, A, P = rates(u)
        dlp = (p0.log_p0(phi_inf + u + DIFF_PHI) - p0.log_p0(phi_inf + u - DIFF_PHI)) / (2 * DIFF_PHI)
        dK = K * size * dlp  # d K_i / d u_i
        df = -dphi * rs / (P + rs) ** 2  # d f / d P

        def jv(v, dK=dK, df=df, A=A, P=P):
            v = v.reshape(shape)
            dA_term = A * float((panels.w * dK * v).sum())
            dP = A * dK * v - P * dA_term
            return (v - panels.green(df * dP)).ravel()

        op = LinearOperator((R.size, R.size), matvec=jv, dtype=float)
        delta, info = gmres(op, R.ravel(), rtol=1e-14, atol=0.0, restart=200, maxiter=20)
        if not np.all(np.isfinite(delta)):
            raise RuntimeError(f"GMRES met a non-finite value (info {info})")
        # Backtracking on max |R|, every iterate kept in phi_inf - delta_phi <= phi <= phi_inf
        # (where every solution lies): a full step through a steep front overshoots.
        norm, damping = float(np.max(np.abs(R))), 1.0
        for _ in range(LINE_SEARCH):
            new = np.clip(u - damping * delta.reshape(shape), -dphi, 0.0)
            R_new = residual(new)
            if float(np.max(np.abs(R_new))) < norm or damping < 1.0 / 2**LINE_SEARCH:
                break
            damping *= 0.5
        step = float(np.max(np.abs(new - u)))
        u, R = new, R_new
        converged = step <= STEP_TOL
    if not converged:
        raise RuntimeError(f"Newton did not converge in {NEWTON_STEPS} steps (last step {step:.3g})")
    K, A, _ = rates(u)
    return SmoothedSolution(panels, phi_inf + u, A, K, phi_inf, steps)


def smoothed_reference_solution(model: Model) -> tuple[SmoothedSolution, float]:
    """(solution, its error estimate): solved on the panels, halved until two agree to TARGET.

    The estimate is max(|A_h / A_h/2 - 1|, max |V_h - V_h/2| at the finer nodes); the halving
    stops before a solve of more than ``MAX_NODES`` (RuntimeError when even the first halving
    would need more: no estimate).
    """
    if not supports(model):
        raise ValueError("the Green's-function reference needs a flat-kernel coupled density with "
                         "smoothing > 0, delta_phi > 0 and D in {2, 3}")
    if PANEL_NODES * (len(_edges(model, 1)) - 1) > MAX_NODES:
        raise RuntimeError(f"more than {MAX_NODES} panel nodes (the band is too wide for the "
                           "smoothing)")
    coarse = _solve(model, 0, None)
    estimate = math.inf
    for halvings in range(1, MAX_HALVINGS + 1):
        if PANEL_NODES * (len(_edges(model, halvings)) - 1) > MAX_NODES:
            break
        fine = _solve(model, halvings, coarse)
        r = fine.panels.r.ravel()
        estimate = max(abs(coarse.A / fine.A - 1.0),
                       float(np.max(np.abs(coarse.velocity(r) - fine.V_nodes.ravel()))))
        coarse = fine
        if estimate <= TARGET:
            break
    return coarse, estimate
