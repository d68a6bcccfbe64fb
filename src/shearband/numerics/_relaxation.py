"""The transient dilatancy equation on a py-pde grid: the machinery of ``pypde`` and ``relax``.

    relaxation_time d(phi)/dt = smoothing^2 phi'' - (phi - phi_ss(P[phi](r))),
    phi'(0) = 0,   smoothing phi'(R) + phi(R) = phi_inf                      (MODEL.md)

Grid: a py-pde ``CartesianGrid`` of N cells on [0, R], phi at the cell centres x_i = (i + 1/2) h.
R is the quadrature solver's truncation bound, (40 / |ln p0|_min)^(1/(D-1)) with the least
negative ln p0 the density can reach: beyond it ln Pi <= -40 for any phi, so P and V are below
e^-40 and phi = phi_inf there to the same accuracy. phi'' is py-pde's 3-point Laplacian with the
Neumann and mixed conditions as ghost cells (second order; Dirichlet without smoothing), built
once as a sparse matrix by py-pde's ``scipy`` backend (no numba compile).

The nonlocal rate P[phi] is recomputed at every evaluation of the evolution rate:
ln Pi(x_i) = x_i^(D-1) sum_j w_j ln p0(phi(s_j x_i)) with the kernel's Gauss(-Jacobi) rule and phi
interpolated linearly between cell centres (phi(0) = phi_0 by the Neumann condition, phi(R) =
phi_inf); K = x^(D-2) Pi, A = 1 / (h sum_i K_i) (midpoint rule), P = A K. V at the cell faces
r_k = k h is A h sum_{i >= k} K_i (so V(0) = 1 exactly). Every piece is second order in h.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from .._interrupt import check as check_interrupt
from ..model import CoupledDensity, Model, kernel_nodes
from ._radial import TRUNCATION, max_log_p0

__all__ = ["RadialGrid", "dense_memory", "domain_radius", "make_pde"]

#: Kernel rule size for the non-flat kernels (phi is only piecewise linear in s).
KERNEL_NODES = 16


def dense_memory(cells: int) -> int:
    """Bytes of the dense cells x cells float64 matrices of a run on ``cells`` cells: about 8
    (identity, Laplacian, rate Jacobian and its products, the implicit solver's matrix and LU)."""
    return 8 * 8 * cells**2


def domain_radius(model: Model, truncation: float = TRUNCATION) -> float:
    """R = (L / |ln p0|_min)^(1/(D-1)) grain diameters: ln Pi(R) <= -L for any phi (L = 40)."""
    return (truncation / -max_log_p0(model)) ** (1.0 / (model.dimension - 1.0))


@dataclass(frozen=True, eq=False)
class RadialGrid:
    """The discrete rate operator P[phi] and velocity V[phi] on N cells of [0, R]."""

    model: Model
    cells: int
    R: float

    def __post_init__(self) -> None:
        s, w = kernel_nodes(self.model.kernel, self.model.dimension, KERNEL_NODES)
        object.__setattr__(self, "_s", s)
        object.__setattr__(self, "_w", w)

    @property
    def density(self) -> CoupledDensity:
        return self.model.density  # type: ignore[return-value]

    @property
    def h(self) -> float:
        return self.R / self.cells

    @property
    def x(self) -> np.ndarray:
        """Cell centres (grain diameters)."""
        return (np.arange(self.cells) + 0.5) * self.h

    @property
    def faces(self) -> np.ndarray:
        """Cell faces r_k = k h, k = 0..N (grain diameters)."""
        return np.arange(self.cells + 1) * self.h

    @property
    def far_weight(self) -> float:
        """a in phi(R) = a phi_{N-1} + (1 - a) phi_inf, the far condition on the last centre.

        smoothing > 0: beyond R, P < e^-L and phi_ss(P) = phi_inf, so phi - phi_inf is the
        decaying mode exp(-r / smoothing): smoothing phi'(R) + phi(R) = phi_inf, the condition
        spectral imposes at T. With the ghost cell of py-pde's mixed condition, phi(R) =
        (phi_{N-1} + phi_inf h / (2 smoothing)) / (1 + h / (2 smoothing)). A Dirichlet
        phi(R) = phi_inf instead cut the decaying tail off at R: on D = 3, flat, p0 = 0.3,
        smoothing 2 (R ~ 4 grains at rtol 1e-4) A was off by 1e-2 on every grid, which the
        grid-refinement estimate (7e-5) cannot see. smoothing = 0: phi(R) = phi_inf (a = 0).
        """
        smoothing = self.density.smoothing
        return 1.0 / (1.0 + 0.5 * self.h / smoothing) if smoothing > 0.0 else 0.0

    def phi_at(self, phi: np.ndarray, r: np.ndarray) -> np.ndarray:
        """phi anywhere: linear between centres, phi_0 at the wall, phi(R) by the far condition
        (:attr:`far_weight`) and phi_inf + (phi(R) - phi_inf) exp(-(r - R) / smoothing) beyond."""
        density = self.density
        far = self.far_weight * phi[-1] + (1.0 - self.far_weight) * density.phi_inf
        r = np.asarray(r, dtype=float)
        xp = np.concatenate([[0.0], self.x, [self.R]])
        fp = np.concatenate([[phi[0]], phi, [far]])
        inside = np.interp(r, xp, fp)
        if density.smoothing == 0.0:
            return np.where(r <= self.R, inside, density.phi_inf)
        beyond = density.phi_inf + (far - density.phi_inf) * np.exp(
            -np.maximum(r - self.R, 0.0) / density.smoothing)
        return np.where(r <= self.R, inside, beyond)

    def log_pi(self, phi: np.ndarray, r: np.ndarray) -> np.ndarray:
        """ln Pi(r) = r^(D-1) sum_j w_j ln p0(phi(s_j r)) for the grid profile ``phi``."""
        r = np.asarray(r, dtype=float)
        if self.model.kernel == "flat":
            mean = self.model.p0.log_p0(self.phi_at(phi, r))
        else:
            mean = self.model.p0.log_p0(self.phi_at(phi, r[..., None] * self._s)) @ self._w
        return self.model.n_grains(r) * mean

    def _interp_weights(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """phi at r_ij = s_j x_i as (1 - theta) phi[lo] + theta phi[hi] (+ the far value).

        Returns flat (row i, lo cell, hi cell, theta) with the cell -1 standing for the fixed
        value at r = R beyond the last centre (:attr:`far_weight`): the linear map behind
        :meth:`phi_at`.
        """
        x = self.x
        r = (x[:, None] * self._s).ravel()
        rows = np.repeat(np.arange(self.cells), self._s.size)
        nodes = np.concatenate([[0.0], x, [self.R]])
        m = np.clip(np.searchsorted(nodes, r, side="right") - 1, 0, self.cells)
        theta = (r - nodes[m]) / (nodes[m + 1] - nodes[m])
        lo = np.maximum(m - 1, 0)                       # node 0 (the wall) copies cell 0
        hi = np.where(m + 1 <= self.cells, m, -1)       # node N + 1 (r = R): the far value
        return rows, lo, hi, theta

    def kernel_rate(self, phi: np.ndarray) -> tuple[float, np.ndarray]:
        """A and K at the cell centres for the profile ``phi``."""
        x = self.x
        K = x ** (self.model.dimension - 2.0) * np.exp(self.log_pi(phi, x))
        return 1.0 / (self.h * np.sum(K)), K

    def rate(self, phi: np.ndarray) -> np.ndarray:
        """P[phi] = A K at the cell centres (1/tau0 per grain diameter)."""
        A, K = self.kernel_rate(phi)
        return A * K

    def rate_jacobian(self, phi: np.ndarray) -> np.ndarray:
        """dP_i / dphi_k (N x N): the local dependence through K_i and the global one via A.

        With dK_ik = K_i x_i^(D-1) d<ln p0>_i/dphi_k,  dP = A dK - P_i A h sum_m dK_mk.
        d ln p0/dphi is a central difference of the law (the laws give values only); the
        Jacobian only steers the implicit steps, the residual itself stays exact.
        """
        A, K = self.kernel_rate(phi)
        n = self.cells
        law = self.model.p0.log_p0
        eps = 1e-7
        if self.model.kernel == "flat":
            slope = (law(phi + eps) - law(phi - eps)) / (2.0 * eps)
            dmean = np.diag(slope)
        else:
            rows, lo, hi, theta = self._interp_weights()
            q = self.phi_at(phi, (self.x[:, None] * self._s).ravel())
            g = (law(q + eps) - law(q - eps)) / (2.0 * eps) * np.tile(self._w, n)
            dmean = np.zeros(n * n)
            np.add.at(dmean, rows * n + lo, g * (1.0 - theta))
            inside = hi >= 0
            np.add.at(dmean, rows[inside] * n + hi[inside], (g * theta)[inside])
            # phi(R) = a phi_{N-1} + (1 - a) phi_inf
            np.add.at(dmean, rows[~inside] * n + n - 1, (g * theta)[~inside] * self.far_weight)
            dmean = dmean.reshape(n, n)
        dK = (K * self.model.n_grains(self.x))[:, None] * dmean
        return A * dK - (A * K)[:, None] * (A * self.h * dK.sum(axis=0))[None, :]

    def velocity_faces(self, phi: np.ndarray) -> tuple[float, np.ndarray]:
        """A and V at the faces: V_k = A h sum_{i >= k} K_i; V_0 = 1, V_N = 0."""
        A, K = self.kernel_rate(phi)
        tail = np.concatenate([np.cumsum(K[::-1])[::-1], [0.0]])
        return A, A * self.h * tail

    def dense(self, phi: np.ndarray) -> tuple[float, Callable, Callable, Callable]:
        """A and the dense V(r), P(r), phi(r) of the grid profile ``phi``.

        V: a cubic spline through the faces (fourth order, so the midpoint rule's second
        order dominates), zero beyond R (V(R) < e^-40).
        """
        from scipy.interpolate import CubicSpline

        A, V = self.velocity_faces(phi)
        spline = CubicSpline(self.faces, V)
        dm1 = self.model.dimension - 1.0

        def velocity(r: np.ndarray) -> np.ndarray:
            r = np.asarray(r, dtype=float)
            return np.where(r <= self.R, spline(np.minimum(r, self.R)), 0.0)

        def rate(r: np.ndarray) -> np.ndarray:
            r = np.asarray(r, dtype=float)
            with np.errstate(divide="ignore"):  # P(0) is infinite for D < 2
                return A * r ** (dm1 - 1.0) * np.exp(self.log_pi(phi, r))

        def density(r: np.ndarray) -> np.ndarray:
            return self.phi_at(phi, np.asarray(r, dtype=float))

        return A, velocity, rate, density


def make_pde(grid: RadialGrid, relaxation_time: float) -> tuple[Any, Any]:
    """The py-pde ``PDEBase`` of the transient equation on ``grid``, and its initial state.

    The initial state is phi = phi_inf everywhere (shearing starts from the bulk packing).
    """
    import pde

    density = grid.density
    cart = pde.CartesianGrid([[0.0, grid.R]], grid.cells, periodic=False)
    # Far end: the decaying mode, smoothing phi' + phi = phi_inf (RadialGrid.far_weight).
    far = ({"type": "mixed", "value": 1.0 / density.smoothing,
            "const": density.phi_inf / density.smoothing}
           if density.smoothing > 0.0 else {"value": density.phi_inf})
    bc = {"x-": {"derivative": 0.0}, "x+": far}
    smoothing2 = density.smoothing**2
    # The Laplacian is only needed with smoothing; py-pde's scipy backend makes it a sparse
    # matrix product (no numba compilation).
    laplace = (cart.make_operator("laplace", bc=bc, backend="scipy")
               if smoothing2 > 0.0 else None)
    eye = np.eye(grid.cells)
    # The Laplacian is affine (the Dirichlet value); its matrix is L(e_k) - L(0), built once.
    lap_matrix = None
    if laplace is not None:
        lap_matrix = np.column_stack([laplace(e) for e in eye]) - laplace(0.0 * eye[0])[:, None]

    class TransientDilatancy(pde.PDEBase):
        """tau d(phi)/dt = smoothing^2 phi'' - (phi - phi_ss(P[phi])), P recomputed each call."""

        def rate_data(self, phi: np.ndarray, t: float = 0.0) -> np.ndarray:
            check_interrupt()
            out = density.phi_ss(grid.rate(phi)) - phi
            if laplace is not None:
                out = out + smoothing2 * laplace(phi)
            return out / relaxation_time

        def jacobian(self, phi: np.ndarray, t: float = 0.0) -> np.ndarray:
            """d(rate_data)/d(phi), for the implicit steps (solve_ivp's ``jac``)."""
            P = grid.rate(phi)
            e = 1e-7 * (P + density.rate_scale)
            dss = (density.phi_ss(P + e) - density.phi_ss(P - e)) / (2.0 * e)
            out = dss[:, None] * grid.rate_jacobian(phi) - eye
            if lap_matrix is not None:
                out = out + smoothing2 * lap_matrix
            return out / relaxation_time

        def jac(self, t: float, y: np.ndarray) -> np.ndarray:
            """:meth:`jacobian` with solve_ivp's signature ``jac(t, y)``."""
            return self.jacobian(y, t)

        def evolution_rate(self, state: Any, t: float = 0.0) -> Any:
            return pde.ScalarField(state.grid, self.rate_data(state.data, t))

    state = pde.ScalarField(cart, density.phi_inf)
    return TransientDilatancy(), state
