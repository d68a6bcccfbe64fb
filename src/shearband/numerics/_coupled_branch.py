"""The coupled steady state as a continuation problem R(phi, lambda) = 0 on ``spectral``'s nodes.

The equations are those of the ``spectral`` solver (``_newton.collocation_system``, MODEL.md ``coupled``;
phi dimensionless, r in grain diameters, rates in 1/tau0) at n Chebyshev nodes of t in [0, T],
r = t^q, with one numeric field of the p0 law or of the coupled density made the argument lambda:

    smoothing = 0:  R_i = phi_i - phi_ss(P_i[phi; lambda])
    smoothing > 0:  R_i = q^2 t_i^(2q-1) (smoothing^2 phi''(r_i) - phi_i + phi_ss(P_i)) inside,
                    R_0 = d^q phi / dt^q (0),   R_{n-1} = smoothing phi'(T) + phi(T) - phi_inf.

T is fixed along a branch (the largest truncation bound over its parameter interval), so that the
unknowns keep their meaning. The Jacobian is exact (JAX): d R / d phi split along the chain rule
through the kernel averages as in ``collocation_system``, d R / d lambda by one forward-mode derivative.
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
    mean_log_p0_at_nodes,
    mean_log_p0_jacobian,
    node_band_radii,
    node_rates,
    resample,
    smoothing_operator,
    smoothing_weight,
)
from ._levels import SIZES, Level, tail_estimate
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
    grid = coupled_grid(n, m, dimension, kernel, q)
    section, _, name = key.partition(".")

    def parts(lam, params):
        fields = {"p0": dict(params["p0"]), "density": dict(params["density"])}
        fields[section][name] = lam
        return law_cls(**fields["p0"]), CoupledDensity(**fields["density"]), params["T"]

    def residual_mlp(phi, mlp, lam, params):
        p0, density, T = parts(lam, params)
        return collocation_residual(phi, mlp, p0, density, T, grid, smoothed, jnp)

    def residual(phi, lam, params):
        p0, _, _ = parts(lam, params)
        return residual_mlp(phi, mean_log_p0_at_nodes(phi, grid, p0, jnp), lam, params)

    jac_parts = jax.jacfwd(residual_mlp, argnums=(0, 1))

    def jacobian(phi, lam, params):
        p0, _, _ = parts(lam, params)
        logp, dlogp = jax.jvp(lambda v: p0.log_p0(v, jnp), (phi,), (jnp.ones_like(phi),))
        J_phi, J_mlp = jac_parts(phi, grid.average @ logp, lam, params)
        dmlp = mean_log_p0_jacobian(dlogp, grid)
        J_lam = jax.jvp(lambda s: residual(phi, s, params), (lam,), (jnp.ones_like(lam),))[1]
        return J_phi + J_mlp @ dmlp, J_lam

    return residual, jacobian


@dataclasses.dataclass(frozen=True, eq=False)
class CoupledBranch:
    """The coupled problem of ``model`` with ``key`` free, at a fixed truncation T (see module doc)."""

    model: Model
    key: str
    T: float
    x_scale: float
    """The variation of phi along the branch (the weight of phi in the arclength)."""
    max_nodes: int = 257

    def power(self) -> float:
        return coupled_power(self.model)[0]

    def grid(self, n: int):
        return coupled_grid(n, kernel_size(self.model.kernel, n), self.model.dimension, self.model.kernel,
                            self.power())

    def smoothed(self) -> bool:
        return self.model.density.smoothing > 0.0  # type: ignore[attr-defined]

    def mass(self, n: int) -> np.ndarray:
        """M of the transient equation M d phi/dt = R (time in units of relaxation_time)."""
        if not self.smoothed():
            return -np.eye(n)
        w = np.zeros(n)
        w[1:-1] = np.asarray(smoothing_weight(self.grid(n), self.T))[1:-1]
        return np.diag(w)

    def rates(self, phi: np.ndarray, lam: float):
        """A, V, P and phi_ss(P) at the nodes (numpy) for the node values phi at lambda."""
        model = model_at(self.model, self.key, lam)
        grid = self.grid(len(phi))
        return node_rates(np.asarray(phi), grid, model.p0, model.density, self.T)

    def observables(self, phi: np.ndarray, lam: float) -> dict[str, float]:
        """A (1/tau0), r_half and r_1e (grain diameters) and phi at the wall of a branch point."""
        model = model_at(self.model, self.key, lam)
        n = len(phi)
        grid = self.grid(n)
        rates = node_rates(np.asarray(phi), grid, model.p0, model.density, self.T)
        velocity, rate, _ = dense_profiles(model, grid, self.T, np.asarray(phi), float(rates.A),
                                           np.asarray(rates.V), np.asarray(rates.P))
        r_nodes = (0.5 * self.T * (1.0 + grid.x)) ** grid.q
        r_half, r_1e = node_band_radii(velocity, rate, r_nodes, np.asarray(rates.V),
                                       (0.5, float(np.exp(-1.0))))
        return {"A": float(rates.A), "r_half": r_half, "r_1e": r_1e, "phi_wall": float(phi[0])}

    def profiles(self, phi: np.ndarray, lam: float):
        """The dense V(r), P(r), phi(r) of a branch point (``dense_profiles``)."""
        model = model_at(self.model, self.key, lam)
        grid = self.grid(len(phi))
        rates = node_rates(np.asarray(phi), grid, model.p0, model.density, self.T)
        return dense_profiles(model, grid, self.T, np.asarray(phi), float(rates.A), np.asarray(rates.V),
                              np.asarray(rates.P))

    def estimate(self, phi: np.ndarray, lam: float, floor: float) -> float:
        """The Chebyshev coefficient-tail estimate of ``spectral`` (``_levels.tail_estimate``).

        Its noise floor is, as in ``collocation_newton``, the larger of the corrector's last step and
        the residual of the unweighted equation (smoothing^2 phi'' - phi + phi_ss(P), whose
        round-off grows like n^4), which bounds the phi error.
        """
        rates = self.rates(phi, lam)
        if not np.all(np.isfinite(np.asarray(rates.V))):
            return float("inf")
        target = np.asarray(rates.phi_target)
        if self.smoothed():
            model = model_at(self.model, self.key, lam)
            grid = self.grid(len(phi))
            L = smoothing_operator(grid, model.density.smoothing, self.T, np)
            w = np.asarray(smoothing_weight(grid, self.T))[1:-1]
            eq = (L @ phi)[1:-1] / w + target[1:-1]
        else:
            eq = phi - target
        floor = max(floor, float(np.max(np.abs(eq))))
        level = Level(len(phi), np.asarray(phi), float(rates.A), np.asarray(rates.V), True, floor=floor,
                      target=np.asarray(target))
        return tail_estimate(level)[0]

    def params(self) -> dict[str, Any]:
        return model_params(self.model, self.T)

    def at(self, n: int) -> Discretisation:
        """The :class:`Discretisation` at n nodes (refinement: the next of ``SIZES``)."""
        density = self.model.density
        assert isinstance(density, CoupledDensity)
        m = kernel_size(self.model.kernel, n)
        static = (n, m, float(self.model.dimension), self.model.kernel, self.power(), type(self.model.p0),
                  self.smoothed(), self.key)
        residual, jacobian = _functions(*static)
        bigger = [s for s in SIZES if n < s <= self.max_nodes]
        return Discretisation(
            n=n, residual=residual, jacobian=jacobian, key=static, params=self.params(),
            x_scale=self.x_scale, mass=self.mass(n),
            estimate=self.estimate,
            refine=(lambda: self.at(bigger[0])) if bigger else (lambda: None),
            transfer=lambda x, finer: resample(x, finer.n),
        )
