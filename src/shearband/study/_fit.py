"""Least-squares fits of the model V(r) to a measured profile.

Minimises sum_i ((V(r_i; theta) - V_i) / sigma_i)^2 over the free dotted keys theta
(``scipy.optimize.least_squares``, trust-region reflective, with bounds). Without a sigma
column sigma_i = 1.

Jacobian: where the case is a prescribed profile solved by ``quadrature`` or ``analytic`` and
every free key is a number of the p0 law or the density, J = dV(r_i)/dtheta comes from
``jax.jacfwd`` through the quadrature's rate integral on the nodes of the current solve
(:func:`~shearband.solvers._quadrature.velocity_at`); otherwise from 3-point finite
differences. ``fit.json`` says which.

Uncertainties: cov = (J^T W J)^-1 with W = diag(1/sigma_i^2) at the optimum. With sigma given
it is used as is (absolute sigma); without, it is scaled by the reduced chi-square
chi2 / (m - k), the residual variance (m points, k free keys; NaN when m = k).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .._api import solve
from .._case import Case
from ..errors import CaseFileError, DataFileError
from ..model import ConstantP0, ExponentialDensity, FreeVolumeP0, GaussianDensity, UniformDensity
from ._data import Measured

__all__ = ["FitResult", "default_bounds", "fit_profile"]

#: Laws and densities whose formulas run with xp = jax.numpy.
_JAX_PARTS = (ConstantP0, FreeVolumeP0, UniformDensity, ExponentialDensity, GaussianDensity)


@dataclass(frozen=True)
class FitResult:
    """The optimum and its uncertainties (see the module docstring for the conventions)."""

    free: tuple[str, ...]
    params: dict[str, float]
    stderr: dict[str, float]
    covariance: list[list[float]]
    correlation: list[list[float]]
    cost: float
    chi2: float
    dof: int
    reduced_chi2: float
    nfev: int
    njev: int
    jacobian: str
    success: bool
    status: int
    message: str
    absolute_sigma: bool
    method: str
    residuals: np.ndarray
    """(V(r_i) - V_i) / sigma_i at the optimum."""
    V_fit: np.ndarray
    bounds: dict[str, tuple[float, float]]

    def to_json(self) -> dict[str, Any]:
        return {
            "params": self.params,
            "stderr": self.stderr,
            "free": list(self.free),
            "bounds": {k: list(v) for k, v in self.bounds.items()},
            "covariance": self.covariance,
            "correlation": self.correlation,
            "cost": self.cost,
            "chi2": self.chi2,
            "dof": self.dof,
            "reduced_chi2": self.reduced_chi2,
            "absolute_sigma": self.absolute_sigma,
            "nfev": self.nfev,
            "njev": self.njev,
            "jacobian": self.jacobian,
            "success": self.success,
            "status": self.status,
            "message": self.message,
            "method": self.method,
            "residuals": self.residuals.tolist(),
        }


def free_value(case: Case, key: str) -> float:
    """The case's number at dotted ``key``; CaseFileError if it is absent or not a number."""
    section, _, name = key.partition(".")
    table = case.data.get(section)
    if not name or not isinstance(table, Mapping) or name not in table:
        present = [f"{s}.{k}" for s, t in case.data.items() if isinstance(t, Mapping) for k in t]
        from ..errors import did_you_mean

        raise CaseFileError(f"{case.source}: --free {key}: no such key in the case"
                            f"{did_you_mean(key, present)}", key=key)
    value = table[name]
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise CaseFileError(f"{case.source}: --free {key}: {value!r} is not a number", key=key)
    return float(value)


def default_bounds(case: Case, key: str) -> tuple[float, float]:
    """Bounds a key's validation implies (open intervals are closed by a hair)."""
    eps = 1e-12
    d = case.data.get("density", {})
    p = case.data.get("p0", {})
    known = {
        "p0.value": (eps, 1.0 - eps),
        "p0.p0_ref": (eps, 1.0 - eps),
        "p0.phi_ref": (eps, float(p.get("phi_max", 1.0)) - eps),
        "p0.phi_max": (float(p.get("phi_ref", 0.0)) + eps, 1.0),
        "density.phi_inf": (eps, 1.0 - eps),
        "density.delta_phi": (0.0, float(d.get("phi_inf", 1.0)) - eps),
        "density.length": (eps, math.inf),
        "density.rate_scale": (eps, math.inf),
        "density.smoothing": (0.0, math.inf),
        "model.dimension": (1.0 + eps, math.inf),
    }
    return known.get(key, (-math.inf, math.inf))


def _jax_route(case: Case, free: Sequence[str], method: str) -> bool:
    model = case.model
    if method not in ("quadrature", "analytic") or not model.density.prescribed:
        return False
    if not (isinstance(model.p0, _JAX_PARTS) and isinstance(model.density, _JAX_PARTS)):
        return False
    for key in free:
        section, _, name = key.partition(".")
        part = {"p0": model.p0, "density": model.density}.get(section)
        if part is None or name not in {f.name for f in dataclasses.fields(part)}:
            return False
    return True


_JITTED: dict[Any, Callable[..., Any]] = {}


def _jax_jacobian(case: Case, free: tuple[str, ...], r: np.ndarray
                  ) -> Callable[[np.ndarray], np.ndarray]:
    """theta -> dV(r_i)/dtheta by jax.jacfwd on the nodes of a quadrature solve at theta."""
    from .._jax import jax_modules
    from ..solvers._quadrature import Quadrature, discretization, velocity_at

    jax, jnp = jax_modules()
    solver = Quadrature(rtol=case.solver.rtol, atol=case.solver.atol)
    template = case.model

    def jacobian(theta: np.ndarray) -> np.ndarray:
        disc = discretization(solver, case.with_values(dict(zip(free, theta, strict=True))).model)
        key = (template, free, disc.q, disc.a, disc.n, disc.n_kernel, len(r))
        fn = _JITTED.get(key)
        if fn is None:
            def v_of(th: Any, T: Any, W: Any) -> Any:
                parts = {"p0": {}, "density": {}}
                for i, k in enumerate(free):
                    section, _, name = k.partition(".")
                    parts[section][name] = th[i]
                model = dataclasses.replace(
                    template, p0=dataclasses.replace(template.p0, **parts["p0"]),
                    density=dataclasses.replace(template.density, **parts["density"]))
                return velocity_at(model, dataclasses.replace(disc, T=T), W, jnp)

            fn = _JITTED[key] = jax.jit(jax.jacfwd(v_of))
        W = disc.interpolation_matrix(r)
        return np.asarray(fn(jnp.asarray(theta), disc.T, jnp.asarray(W)))

    return jacobian


def fit_profile(case: Case, data: Measured, free: Sequence[str],
                bounds: Mapping[str, tuple[float, float]] | None = None) -> FitResult:
    """Fit the free dotted keys of ``case`` to ``data``; see the module docstring."""
    from scipy.optimize import least_squares

    free = tuple(free)
    if not free:
        raise CaseFileError("--free: expected at least one dotted key", key="free")
    if len(set(free)) != len(free):
        raise CaseFileError(f"--free: {','.join(free)}: a key is given twice", key="free")
    theta0 = np.array([free_value(case, k) for k in free])
    m, k = len(data.r), len(free)
    if m < k:
        raise DataFileError(f"{data.source}: {m} data rows but {k} free parameters: "
                            f"expected at least {k} rows")
    bounds = dict(bounds or {})
    for key in bounds:
        if key not in free:
            raise CaseFileError(f"--bounds {key}: not a free key ({','.join(free)})", key=key)
    box = {key: bounds.get(key, default_bounds(case, key)) for key in free}
    for key, (lo, hi), x0 in zip(free, box.values(), theta0, strict=True):
        if not lo < hi:
            raise CaseFileError(f"--bounds {key}={lo}:{hi}: expected lo < hi", key=key)
        x0 = float(x0)
        if not lo <= x0 <= hi:
            raise CaseFileError(f"{case.source}: {key} = {x0!r} lies outside its bounds "
                                f"[{lo}, {hi}]", key=key)
    sigma = data.sigma if data.sigma is not None else np.ones(m)

    def case_at(theta: np.ndarray) -> Case:
        try:
            return case.with_values(dict(zip(free, (float(x) for x in theta), strict=True)))
        except CaseFileError as exc:
            raise CaseFileError(f"the fit left the valid range ({exc}); give --bounds") from None

    method_used: list[str] = []

    def model_V(theta: np.ndarray) -> np.ndarray:
        sol = solve(case_at(theta), throw=True)
        method_used.append(sol.method)
        return sol.velocity(data.r)

    def residuals(theta: np.ndarray) -> np.ndarray:
        return (model_V(theta) - data.V) / sigma

    method0 = solve(case, throw=True).method
    if _jax_route(case, free, method0):
        jac_v = _jax_jacobian(case, free, data.r)
        jac: Any = lambda theta: jac_v(theta) / sigma[:, None]  # noqa: E731
        jac_name = ("jax.jacfwd (the quadrature rate integral on the nodes and truncation "
                    "radius of the current solve)")
    else:
        jac, jac_name = "3-point", "finite differences (scipy least_squares '3-point')"
    lo = np.array([b[0] for b in box.values()])
    hi = np.array([b[1] for b in box.values()])
    res = least_squares(residuals, theta0, jac=jac, bounds=(lo, hi), method="trf",
                        x_scale="jac", xtol=1e-12, ftol=1e-12, gtol=1e-12)
    J = res.jac
    chi2 = float(np.sum(res.fun**2))
    dof = m - k
    reduced = chi2 / dof if dof > 0 else math.nan
    try:
        cov = np.linalg.inv(J.T @ J)
    except np.linalg.LinAlgError:
        cov = np.full((k, k), np.nan)
    if data.sigma is None:
        cov = cov * reduced
    err = np.sqrt(np.diag(cov))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(err, err)
    return FitResult(
        free=free,
        params={key: float(x) for key, x in zip(free, res.x, strict=True)},
        stderr={key: float(e) for key, e in zip(free, err, strict=True)},
        covariance=cov.tolist(),
        correlation=corr.tolist(),
        cost=float(res.cost),
        chi2=chi2,
        dof=dof,
        reduced_chi2=reduced,
        nfev=int(res.nfev),
        njev=int(res.njev or 0),
        jacobian=jac_name,
        success=bool(res.success),
        status=int(res.status),
        message=str(res.message),
        absolute_sigma=data.sigma is not None,
        method=method_used[-1] if method_used else method0,
        residuals=res.fun.copy(),
        V_fit=model_V(res.x),
        bounds=box,
    )
