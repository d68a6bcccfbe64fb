"""The JAX core of the ``spectral`` solver: the collocation residual and its Newton iteration.

Pure functions of ``(phi0, params)`` for one static configuration (n, m, D, kernel, q, p0 law class,
smoothed or not), jitted once per configuration and cached here, so repeated solves and a later
``jax.vmap`` over ``params`` do not recompile. ``params`` is a pytree of floats:
``{"p0": {law fields}, "density": {CoupledDensity fields}, "T": T}``.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any

from .._jax import jax_modules
from ..model import CoupledDensity, Model
from ._coupled import (
    CoupledGrid,
    collocation_residual,
    mean_log_p0_at_nodes,
    mean_log_p0_jacobian,
    node_rates,
    smoothing_operator,
    smoothing_weight,
)

__all__ = ["MAX_NEWTON", "STEP_TOL", "grid_arrays", "model_params", "newton_solver"]

#: Newton stops when the largest update of phi falls below this (phi is O(1)).
STEP_TOL = 1e-13
#: A step below this that shrinks by less than 10x marks the round-off floor (converged).
STALL_TOL = 1e-9
MAX_NEWTON = 40


def model_params(model: Model, T: float, delta_phi: float | None = None) -> dict[str, Any]:
    """The physical parameters of ``model`` as the pytree the compiled functions take."""
    density = model.density
    assert isinstance(density, CoupledDensity)
    fields = {f.name: float(getattr(density, f.name)) for f in dataclasses.fields(density)}
    if delta_phi is not None:
        fields["delta_phi"] = float(delta_phi)
    law = {f.name: float(getattr(model.p0, f.name))
           for f in dataclasses.fields(model.p0) if f.init}
    return {"p0": law, "density": fields, "T": float(T)}


#: The array fields of a CoupledGrid, passed to the compiled solver as arguments (so that a new
#: node map is new data, not a new compile); the rest of the grid is static.
GRID_ARRAYS = ("x", "xi", "average", "s", "w", "cum", "d1", "d2", "r_pow")


@functools.lru_cache(maxsize=32)
def grid_arrays(grid: CoupledGrid) -> dict[str, Any]:
    """The arrays of ``grid`` that ``newton_solver``'s function takes as its third argument, as
    JAX arrays (cached per grid, itself cached: the kernel average matrix is copied to the device
    once, not at every solve)."""
    _, jnp = jax_modules()
    return {name: jnp.asarray(getattr(grid, name)) for name in GRID_ARRAYS}


@functools.lru_cache(maxsize=64)
def newton_solver(n: int, m: int, dimension: float, kernel: str, q: float, law_cls: type,
                  smoothed: bool):
    """The jitted ``newton(phi0, params, arrays) -> dict``: phi, iterations, converged, residual,
    floor (round-off level of phi), and A, V, P at the nodes; ``arrays`` = ``grid_arrays(grid)``
    of the n-node grid of this configuration, on any node map.

    Residual R(phi) (n equations for the n node values):
      smoothing = 0:  R_i = phi_i - phi_ss(P_i[phi])
      smoothing > 0:  R_i = smoothing^2 phi''(r_i) - phi_i + phi_ss(P_i[phi]) at interior nodes
                      (times q^2 t_i^(2q-2), see ``smoothing_operator``), R_0 = phi'(0),
                      R_{n-1} = smoothing phi'(T) + phi(T) - phi_inf (decaying mode only).
    A is eliminated (A = 1 / Integral K). The Jacobian is exact, by JAX autodiff split along the
    chain rule: R depends on phi directly and through the kernel averages
    mlp_i = sum_k Q[i, k] ln p0(phi_k) (``_coupled.mean_log_p0_at_nodes``);
    d mlp / d phi = Q diag(ln p0'(phi)) costs n^2.
    """
    jax, jnp = jax_modules()
    static = {"n": n, "m": m, "dimension": dimension, "kernel": kernel, "q": q,
              "a": q * (dimension - 1.0), "node_map": None}

    def parts(params):
        return law_cls(**params["p0"]), CoupledDensity(**params["density"]), params["T"]

    def residual(phi, mlp, params, grid):
        p0, density, T = parts(params)
        return collocation_residual(phi, mlp, p0, density, T, grid, smoothed, jnp)

    jac_parts = jax.jacfwd(residual, argnums=(0, 1))

    def full_residual(phi, params, grid):
        p0, _, _ = parts(params)
        return residual(phi, mean_log_p0_at_nodes(phi, grid, p0, jnp), params, grid)

    def step(phi, params, grid):
        p0, _, _ = parts(params)
        logp, dlogp = jax.jvp(lambda v: p0.log_p0(v, jnp), (phi,), (jnp.ones_like(phi),))
        mlp = grid.average @ logp
        R = residual(phi, mlp, params, grid)
        J_phi, J_mlp = jac_parts(phi, mlp, params, grid)
        dmlp = mean_log_p0_jacobian(dlogp, grid)
        delta = jnp.linalg.solve(J_phi + J_mlp @ dmlp, -R)
        return phi + delta, jnp.max(jnp.abs(delta))

    def newton(phi0, params, arrays):
        grid = CoupledGrid(**static, **arrays)

        def cond(state):
            _, k, last, prev = state
            # Stop at STEP_TOL, or when a small step no longer shrinks quadratically: the
            # iteration has reached the round-off floor of the collocation matrices.
            stalled = (last < STALL_TOL) & (last > 0.1 * prev)
            return (k < MAX_NEWTON) & (last > STEP_TOL) & ~stalled & jnp.isfinite(last)

        def body(state):
            phi, k, last, _ = state
            phi, new = step(phi, params, grid)
            return phi, k + 1, new, last

        one = jnp.asarray(1.0)
        phi, k, last, prev = jax.lax.while_loop(cond, body, (phi0, 0, one, one))
        res = jnp.max(jnp.abs(full_residual(phi, params, grid)))
        converged = (last <= STEP_TOL) | ((last < STALL_TOL) & (last > 0.1 * prev))
        p0, density, T = parts(params)
        rates = node_rates(phi, grid, p0, density, T, jnp)
        # The round-off floor of the collocation equations (it grows like n^4 for phi'' rows):
        # the residual of the unweighted equation, which bounds the phi error, as
        # |(smoothing^2 d^2/dr^2 - 1)^-1| <= 1.
        if smoothed:
            w = smoothing_weight(grid, T)[1:-1]
            L = smoothing_operator(grid, density.smoothing, T, jnp)
            eq = (L @ phi)[1:-1] / w + rates.phi_target[1:-1]
        else:
            eq = phi - rates.phi_target
        floor = jnp.maximum(last, jnp.max(jnp.abs(eq)))
        return {"phi": phi, "iterations": k, "converged": converged & jnp.isfinite(res),
                "residual": res, "floor": floor, "A": rates.A, "V": rates.V, "P": rates.P}

    return jax.jit(newton)
