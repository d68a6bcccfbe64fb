"""The coupled steady state as a continuation problem R(phi, lambda) = 0 on ``spectral``'s nodes.

The equations are those of the ``spectral`` solver (``_newton.collocation_system``, MODEL.md ``coupled``;
phi dimensionless, r in grain diameters, rates in 1/tau0) at n Chebyshev nodes of t in [0, T],
r = t^q, clustered by spectral's node map (``_map``: wall layers, internal fronts), with one
numeric field of the p0 law or of the coupled density made the argument lambda:

    smoothing = 0:  R_i = phi_i - phi_ss(P_i[phi; lambda])
    smoothing > 0:  R_i = q^2 t_i^(2q-1) (smoothing^2 phi''(r_i) - phi_i + phi_ss(P_i)) inside,
                    R_0 = d^q phi / dt^q (0),   R_{n-1} = smoothing phi'(T) + phi(T) - phi_inf.

T is fixed along a branch (the largest truncation bound over its parameter interval), so that the
unknowns keep their meaning. The node map is chosen as ``spectral`` chooses it (``level_map``) at the
start and again whenever a point misses the tolerance (the front moves along a branch); the grid's
operators are arguments of the compiled functions, so one compilation per n serves every map.
The Jacobian is exact (JAX): d R / d phi split along the chain rule through the kernel averages
as in ``collocation_system``, d R / d lambda by one forward-mode derivative.
The transient equation relaxation_time d phi/dt = smoothing^2 phi'' - (phi - phi_ss(P)) is
M d phi/dt = R with M = diag(0, q^2 t_i^(2q-1), 0) (time in units of relaxation_time; the boundary
rows are constraints), or M = -I without smoothing.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any

import numpy as np

from .._jax import jax_modules
from ..model import CoupledDensity, Model
from ._continuation import Discretisation
from ._coupled import (
    collocation_residual,
    coupled_grid,
    coupled_power,
    dense_profiles,
    kernel_size,
    level_map,
    mean_log_p0_at_nodes,
    mean_log_p0_jacobian,
    node_band_radii,
    node_rates,
    resample,
    smoothing_operator,
    smoothing_roundoff,
    smoothing_weight,
)
from ._levels import SIZES, Level, tail_estimate
from ._map import IDENTITY, NodeMap
from ._newton import model_params

__all__ = ["CoupledBranch", "model_at"]


def model_at(model: Model, key: str, value: float) -> Model:
    """``model`` with the field ``key`` (``density.NAME`` or ``p0.NAME``) set to ``value``."""
    section, _, name = key.partition(".")
    if section == "density":
        return dataclasses.replace(model, density=dataclasses.replace(model.density, **{name: value}))
    return dataclasses.replace(model, p0=dataclasses.replace(model.p0, **{name: value}))


@functools.lru_cache(maxsize=32)
def _functions(n: int, m: int, dimension: float, kernel: str, q: float, law_cls: type, smoothed: bool,
               key: str):
    """(residual, jacobian) of R(phi, lambda, params) for one static configuration."""
    jax, jnp = jax_modules()
    template = coupled_grid(n, m, dimension, kernel, q)
    section, _, name = key.partition(".")

    def parts(lam, params):
        fields = {"p0": dict(params["p0"]), "density": dict(params["density"])}
        fields[section][name] = lam
        grid = dataclasses.replace(template, **params["grid"])
        return law_cls(**fields["p0"]), CoupledDensity(**fields["density"]), params["T"], grid

    def residual_mlp(phi, mlp, lam, params):
        p0, density, T, grid = parts(lam, params)
        return collocation_residual(phi, mlp, p0, density, T, grid, smoothed, jnp)

    def residual(phi, lam, params):
        p0, _, _, grid = parts(lam, params)
        return residual_mlp(phi, mean_log_p0_at_nodes(phi, grid, p0, jnp), lam, params)

    jac_parts = jax.jacfwd(residual_mlp, argnums=(0, 1))

    def jacobian(phi, lam, params):
        p0, _, _, grid = parts(lam, params)
        logp, dlogp = jax.jvp(lambda v: p0.log_p0(v, jnp), (phi,), (jnp.ones_like(phi),))
        J_phi, J_mlp = jac_parts(phi, grid.average @ logp, lam, params)
        dmlp = mean_log_p0_jacobian(dlogp, grid)
        J_lam = jax.jvp(lambda s: residual(phi, s, params), (lam,), (jnp.ones_like(lam),))[1]
        return J_phi + J_mlp @ dmlp, J_lam

    return residual, jacobian


@dataclasses.dataclass(frozen=True, eq=False)
class CoupledBranch:
    """The coupled problem of ``model`` with ``key`` free, at a fixed truncation T (see module doc).

    The methods that take node values ``phi`` also take the node map they sit on (a
    :class:`Discretisation`'s ``label``).
    """

    model: Model
    key: str
    T: float
    x_scale: float
    """The variation of phi along the branch (the weight of phi in the arclength)."""
    max_nodes: int = 257

    def power(self) -> float:
        return coupled_power(self.model)[0]

    def grid(self, n: int, node_map: NodeMap = IDENTITY):
        return coupled_grid(n, kernel_size(self.model.kernel, n), self.model.dimension, self.model.kernel,
                            self.power(), node_map)

    def smoothed(self) -> bool:
        return self.model.density.smoothing > 0.0  # type: ignore[attr-defined]

    def mass(self, n: int, node_map: NodeMap = IDENTITY) -> np.ndarray:
        """M of the transient equation M d phi/dt = R (time in units of relaxation_time)."""
        if not self.smoothed():
            return -np.eye(n)
        w = np.zeros(n)
        w[1:-1] = np.asarray(smoothing_weight(self.grid(n, node_map), self.T))[1:-1]
        return np.diag(w)

    def rates(self, phi: np.ndarray, lam: float, node_map: NodeMap = IDENTITY):
        """A, V, P and phi_ss(P) at the nodes (numpy) for the node values phi at lambda."""
        model = model_at(self.model, self.key, lam)
        return node_rates(np.asarray(phi), self.grid(len(phi), node_map), model.p0, model.density, self.T)

    def profiles(self, phi: np.ndarray, lam: float, node_map: NodeMap = IDENTITY):
        """The dense V(r), P(r), phi(r) of a branch point (``dense_profiles``)."""
        model = model_at(self.model, self.key, lam)
        grid = self.grid(len(phi), node_map)
        rates = node_rates(np.asarray(phi), grid, model.p0, model.density, self.T)
        return dense_profiles(model, grid, self.T, np.asarray(phi), float(rates.A), np.asarray(rates.V),
                              np.asarray(rates.P))

    def observables(self, phi: np.ndarray, lam: float, node_map: NodeMap = IDENTITY) -> dict[str, float]:
        """A (1/tau0), r_half and r_1e (grain diameters) and phi at the wall of a branch point."""
        model = model_at(self.model, self.key, lam)
        grid = self.grid(len(phi), node_map)
        rates = node_rates(np.asarray(phi), grid, model.p0, model.density, self.T)
        velocity, rate, _ = dense_profiles(model, grid, self.T, np.asarray(phi), float(rates.A),
                                           np.asarray(rates.V), np.asarray(rates.P))
        r_nodes = (0.5 * self.T * grid.xi) ** grid.q
        r_half, r_1e = node_band_radii(velocity, rate, r_nodes, np.asarray(rates.V),
                                       (0.5, float(np.exp(-1.0))))
        return {"A": float(rates.A), "r_half": r_half, "r_1e": r_1e, "phi_wall": float(phi[0])}

    def _level(self, phi: np.ndarray, lam: float, node_map: NodeMap, floor: float) -> Level | None:
        """The point as a solved ``Level`` (for the tail estimate and the node map), with its noise
        floor; None when its rates are not finite."""
        rates = self.rates(phi, lam, node_map)
        if not np.all(np.isfinite(np.asarray(rates.V))):
            return None
        target = np.asarray(rates.phi_target)
        if self.smoothed():
            model = model_at(self.model, self.key, lam)
            grid = self.grid(len(phi), node_map)
            smoothing = model.density.smoothing  # type: ignore[attr-defined]
            phi_inf = model.density.phi_inf  # type: ignore[attr-defined]
            L = smoothing_operator(grid, smoothing, self.T, np)
            w = np.asarray(smoothing_weight(grid, self.T))[1:-1]
            eq = (L @ (phi - phi_inf))[1:-1] / w + target[1:-1] - phi_inf
            roundoff = smoothing_roundoff(grid, smoothing, self.T, np.asarray(phi) - phi_inf)
            floor = max(floor, roundoff)
        else:
            eq = phi - target
        floor = max(floor, float(np.max(np.abs(eq))))
        return Level(len(phi), np.asarray(phi), float(rates.A), np.asarray(rates.V), True, floor=floor,
                     node_map=node_map, target=target)

    def estimate(self, phi: np.ndarray, lam: float, floor: float, node_map: NodeMap = IDENTITY) -> float:
        """The Chebyshev coefficient-tail estimate of ``spectral`` (``_levels.tail_estimate``).

        Its noise floor is the largest of the corrector's last step, the residual of the unweighted
        equation (smoothing^2 phi'' - phi + phi_ss(P), whose round-off grows like n^4) and, as in
        ``spectral``, the sampled round-off of the smoothing operator (``smoothing_roundoff``).
        """
        level = self._level(phi, lam, node_map, floor)
        return float("inf") if level is None else tail_estimate(level)[0]

    def params(self, n: int, node_map: NodeMap) -> dict[str, Any]:
        """The model's parameters and the operators of the grid (n nodes on ``node_map``)."""
        jax, _ = jax_modules()
        grid = self.grid(n, node_map)
        operators = {"xi": grid.xi, "x": grid.x, "r_pow": grid.r_pow, "average": grid.average,
                     "cum": grid.cum[:1], "d1": grid.d1, "d2": grid.d2}
        return {**model_params(self.model, self.T), "grid": jax.device_put(operators)}

    def remap(self, phi: np.ndarray, lam: float, node_map: NodeMap) -> NodeMap | None:
        """The node map ``spectral`` would choose for this point (``level_map``), None if none."""
        level = self._level(phi, lam, node_map, 0.0)
        return None if level is None else level_map(model_at(self.model, self.key, lam), self.T, level)

    def at(self, n: int, node_map: NodeMap = IDENTITY, remapped: bool = False) -> Discretisation:
        """The :class:`Discretisation` at n nodes on ``node_map``. Refinement of a point that
        misses the tolerance: the same n on the map ``spectral`` would choose for it, when that
        differs from this one and this one is not itself such a remap; else the next of ``SIZES``
        on this map."""
        density = self.model.density
        assert isinstance(density, CoupledDensity)
        m = kernel_size(self.model.kernel, n)
        static = (n, m, float(self.model.dimension), self.model.kernel, self.power(), type(self.model.p0),
                  self.smoothed(), self.key)
        residual, jacobian = _functions(*static)
        bigger = [s for s in SIZES if n < s <= self.max_nodes]

        def refine(x: np.ndarray, lam: float) -> Discretisation | None:
            if not remapped:
                found = self.remap(x, lam, node_map)
                if found is not None and not found.close_to(node_map):
                    return self.at(n, found, remapped=True)
            return self.at(bigger[0], node_map) if bigger else None

        return Discretisation(
            n=n, residual=residual, jacobian=jacobian, key=static, params=self.params(n, node_map),
            x_scale=self.x_scale, mass=self.mass(n, node_map),
            estimate=lambda x, lam, floor: self.estimate(x, lam, floor, node_map),
            refine=refine,
            transfer=lambda x, finer: resample(x, finer.n, node_map, finer.label),
            label=node_map,
        )
