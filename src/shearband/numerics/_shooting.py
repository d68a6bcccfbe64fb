"""Single shooting from the wall for the smoothed coupled density (diffrax + optimistix).

Not a registered method by itself: the ``diffrax`` solver dispatches coupled models here
(:func:`solve_coupled_shooting`, :func:`shooting_unsupported`).
"""

from __future__ import annotations

import functools
import math
import time
from typing import Any

import numpy as np

from .._jax import jax_modules
from .._result import Solution, Stats, Status
from ..model import CoupledDensity, Model
from ._coupled import coupled_unsupported, truncation
from ._newton import model_params
from ._output import OutputGrid, finish

__all__ = ["SHOOTING_SOLVERS", "shooting_unsupported", "solve_coupled_shooting"]

SHOOTING_SOLVERS = ("Tsit5", "Dopri8")
#: The shooting domain ends where the rate bound gives V < tol / SAFETY (see the docstring).
SAFETY = 100.0
#: The tightest step-control tolerance the shooting uses.
ODE_RTOL_FLOOR = 1e-14
#: Refused before integrating when exp(R / smoothing) eps phi_inf (round-off of phi(0) carried to
#: R by the growing mode, a floor of the error) exceeds the tolerance by this factor (see below).
REFUSE_FACTOR = 1e3


def shooting_unsupported(model: Model) -> str | None:
    """Why coupled shooting cannot run ``model``, or None.

    smoothing = 0: phi = phi_ss(P) is algebraic, there is no ODE for phi to shoot on (and for
    the flat kernel the local equation is solved node by node by ``spectral``'s pointwise route,
    its exact analogue). Kernels other than flat and w(s) = 1 (``uniform``; ``hemisphere`` in
    D = 3) need phi at every s r < r, which an initial-value integration does not carry.
    """
    reason = coupled_unsupported(model)
    if reason is not None:
        return reason
    density = model.density
    assert isinstance(density, CoupledDensity)
    if density.smoothing == 0.0:
        return ("smoothing = 0: phi = phi_ss(P) is algebraic, so there is no ODE for phi to shoot; "
                "use spectral (its pointwise route solves that case node by node)")
    if not _local_kernel(model) and not _running_mean_kernel(model):
        return (f"the {model.kernel!r} kernel in D = {model.dimension:g} averages phi over "
                "0 < s < 1 with a weight an ODE state cannot carry (flat, uniform and the 3-D "
                "hemisphere can)")
    if model.dimension < 2.0:
        return "P is singular at the wall for D < 2"
    return None


def _local_kernel(model: Model) -> bool:
    return model.kernel == "flat"


def _running_mean_kernel(model: Model) -> bool:
    """w(s) = 1: the kernel average is (1/r) Integral_0^r ln p0(phi) dr', one extra state."""
    return model.kernel == "uniform" or (model.kernel == "hemisphere" and model.dimension == 3.0)


def solve_coupled_shooting(model: Model, grid: OutputGrid, rtol: float = 1e-10,
                           atol: float = 0.0, solver: str = "Tsit5",
                           max_steps: int = 100_000, method: str = "diffrax") -> Solution:
    """Shoot from r = 0 for the smoothed coupled density; never returns an untrusted profile.

    Solves (r in grain diameters, MODEL.md ``coupled`` with smoothing > 0) the initial-value
    problem from the wall

        U' = K(r) = r^(D-2) exp(r^(D-1) m(r)),  phi' = psi,
        psi' = (phi - phi_ss(A K)) / smoothing^2,       U(0) = 0, phi(0) = phi_0, psi(0) = 0,

    m = ln p0(phi) (flat kernel) or m = Q / r with Q' = ln p0(phi) (w(s) = 1 kernels), with
    diffrax (Tsit5 or Dopri8, PID step control from rtol/100, atol/100, tightened as below),
    and finds the two unknown
    start values (phi_0, A) with optimistix's Newton so that

        A U(R) = 1            (V(0) = 1, V(R) = 0; V = 1 - A U),
        psi(R) + (phi(R) - phi_inf) / smoothing = 0   (only the decaying mode beyond R).

    R is where the rate bound of ``spectral`` gives ln Pi(R) <= ln(tol / 100): beyond it P < tol
    and phi - phi_inf ~ exp(-r / smoothing), the condition imposed. The growing mode
    exp(r / smoothing) makes the far-end conditions move by G ~ exp(R / smoothing) per unit change
    of phi_0 (G from the shooting Jacobian): when G * eps * phi_0 (round-off of phi_0 carried to
    R) exceeds the tolerance, when the root find stops above tol / 100 or when the integration
    blows up, the result is ``Status.unstable`` (or ``nonfinite``) with a message, and arrays of
    NaN. Beyond the band phi'' = (phi - phi_inf) / smoothing^2, so G >= ~exp(R / smoothing)
    (measured on the stability grid: G = 0.88-1.0 x exp(R / smoothing) for R / smoothing from 10.8
    to 41); where exp(R / smoothing) eps phi_inf > ``REFUSE_FACTOR`` (atol + rtol), no step
    control can succeed, and the run is refused as ``unstable`` before any compile or integration
    (it took 4-45 s of JIT compile and integration to end ``nonfinite`` or ``unstable``). The growing
    mode amplifies the integration error the same way, so the step-control tolerance is
    tightened (to at most 1e-14) until G * ode_rtol * phi_0 <= (rtol + atol) / 10.
    Order: that of the Runge-Kutta pair (5 or 8) under step control. Error estimate:
    (rtol + atol) / 100 + G (eps + ode_rtol) phi_0.

    Wiring: the ``diffrax`` solver calls this for a coupled model (see ``docs/methods.md``).
    """
    start = time.perf_counter()
    reason = shooting_unsupported(model)
    if reason is not None:
        raise ValueError(f"{method}: {reason}")
    if solver not in SHOOTING_SOLVERS:
        raise ValueError(f"{method}: solver = {solver!r}: expected one of {SHOOTING_SOLVERS}")
    jax, jnp = jax_modules()  # first: a missing JAX is said as such, whatever the case
    density = model.density
    assert isinstance(density, CoupledDensity)
    tol = rtol + atol
    R = _domain(model, tol)
    growth = R / density.smoothing
    floor = math.exp(min(growth, 700.0)) * np.finfo(float).eps * density.phi_inf
    if floor > REFUSE_FACTOR * tol:
        return _refused(model, grid, method, solver, R, growth, floor, tol, start)
    params = model_params(model, truncation(model))
    shoot = _shooter(model.dimension, _local_kernel(model), type(model.p0), solver, max_steps)
    D = model.dimension
    A0 = -(D - 1.0) * float(model.p0.log_p0(np.float64(density.phi_inf)))
    x0 = jnp.asarray([density.phi_inf - 0.5 * density.delta_phi, A0])
    # The growing mode amplifies the integration error too: start at tol / 100 and tighten the
    # step control until gain * ode_rtol * phi_0 <= tol / 10 (gain from the shooting Jacobian).
    ode_rtol, ode_atol, steps = rtol / SAFETY, max(atol, 1e-300) / SAFETY, 0
    last = None
    while True:
        x, ok, residual, gain, k = shoot["root"](x0, params, R, ode_rtol, ode_atol)
        x, residual, gain = np.asarray(x), float(residual), float(gain)
        steps += int(k)
        if last is not None and not np.isfinite(residual):
            # The tighter integration failed (step limit, blow-up): judge the last finite one.
            x, ok, residual, gain, ode_rtol, ode_atol = last
            break
        amplified = gain * ode_rtol * abs(x[0])
        if not (np.isfinite(amplified) and amplified > 0.1 * tol and ode_rtol > ODE_RTOL_FLOOR):
            break
        last = (x, ok, residual, gain, ode_rtol, ode_atol)
        ode_rtol = max(0.1 * tol / (gain * abs(x[0])), ODE_RTOL_FLOOR)
        ode_atol = min(ode_atol, ode_rtol)
        x0 = jnp.asarray(x)
    eps_growth = gain * (np.finfo(float).eps + ode_rtol) * abs(x[0])
    est = tol / SAFETY + eps_growth
    if not np.all(np.isfinite(x)) or not np.isfinite(residual):
        status = Status.nonfinite
        why = (f"the integration failed or blew up (the growing mode exp(R/smoothing) = "
               f"exp({growth:.3g}) over R = {R:.4g})")
    elif eps_growth > tol:
        status = Status.unstable
        why = (f"the far-end conditions move by {gain:.3g} per unit change of phi(0) (growing "
               f"mode exp(R/smoothing) = exp({growth:.3g}), R = {R:.4g}), which amplifies "
               f"round-off and integration error (step rtol {ode_rtol:.3g}) to "
               f"{eps_growth:.3g} > atol + rtol = {tol:.3g}; use spectral, or multiple shooting")
    elif not residual <= tol / SAFETY:
        status = Status.unstable
        why = (f"the root find on (phi(0), A) stopped at residual {residual:.3g} > tol / "
               f"{SAFETY:g} (optimistix: {'converged' if bool(ok) else 'failed'})")
    else:
        status, why = Status.success, ""
    message = status.value + (f" {why}" if why else "") + f" ({solver} shooting, R = {R:.4g})"
    if status is not Status.success:
        x = np.full(2, np.nan)
        est = np.inf
        dense = None
    else:
        dense = shoot["dense"](jnp.asarray(x), params, R, ode_rtol, ode_atol)
    A = float(x[1])

    def states(r: np.ndarray) -> np.ndarray:
        r = np.asarray(r, dtype=float)
        if dense is None:
            return np.full((*r.shape, 4), np.nan)
        flat = np.minimum(r.ravel(), R)
        ys = np.asarray(jax.vmap(dense.evaluate)(jnp.asarray(flat)))
        return ys.reshape(*r.shape, ys.shape[-1])

    def velocity(r: np.ndarray) -> np.ndarray:
        r = np.asarray(r, dtype=float)
        return np.where(r <= R, 1.0 - A * states(r)[..., 0], 0.0)

    def phi_at(r: np.ndarray) -> np.ndarray:
        r = np.asarray(r, dtype=float)
        return np.where(r <= R, states(r)[..., 1], density.phi_inf)

    def rate(r: np.ndarray) -> np.ndarray:
        r = np.asarray(r, dtype=float)
        y = states(r)
        if _local_kernel(model):
            m = model.p0.log_p0(y[..., 1])
        else:
            with np.errstate(invalid="ignore", divide="ignore"):
                m = np.where(r > 0.0, y[..., 3] / np.where(r > 0.0, r, 1.0),
                             model.p0.log_p0(y[..., 1]))
        return np.where(r <= R, A * r ** (D - 2.0) * np.exp(r ** (D - 1.0) * m), 0.0)

    return finish(
        method=method, grid=grid, velocity=velocity, rate=rate, phi=phi_at,
        log_p0=model.p0.log_p0, A=A, r_scale=R / 10.0, status=status, message=message,
        error_estimate=est,
        stats=Stats(iterations=steps, residual=residual),
        started=start,
    )


def _refused(model: Model, grid: OutputGrid, method: str, solver: str, R: float, growth: float,
             floor: float, tol: float, started: float) -> Solution:
    """The ``unstable`` result of a shooting refused before integrating (arrays of NaN)."""
    message = (f"{Status.unstable.value} the growing mode exp(R/smoothing) = exp({growth:.3g}) over "
               f"R = {R:.4g} carries the round-off of phi(0) alone to {floor:.3g} > "
               f"{REFUSE_FACTOR:g} x (atol + rtol) = {REFUSE_FACTOR * tol:.3g}: refused before "
               f"integrating; use spectral or scipy_bvp ({solver} shooting, R = {R:.4g})")

    def nan(r: np.ndarray) -> np.ndarray:
        return np.full(np.shape(r), np.nan)

    return finish(method=method, grid=grid, velocity=nan, rate=nan, phi=nan,
                  log_p0=model.p0.log_p0, A=np.nan, r_scale=R / 10.0, status=Status.unstable,
                  message=message, error_estimate=np.inf, stats=Stats(iterations=0),
                  started=started)


def _domain(model: Model, tol: float) -> float:
    """R (grain diameters) where ln Pi <= ln(tol / SAFETY) for every reachable phi."""
    lo, hi = model.density.phi_range()
    worst = float(np.max(model.p0.log_p0(np.linspace(lo, hi, 65))))
    return (np.log(SAFETY / tol) / -worst) ** (1.0 / (model.dimension - 1.0))


@functools.lru_cache(maxsize=16)
def _shooter(dimension: float, local: bool, law_cls: type, solver: str,
             max_steps: int) -> dict[str, Any]:
    """Jitted shooting functions for one static configuration (parameters are arguments)."""
    import diffrax
    import optimistix as optx

    jax, jnp = jax_modules()
    D = dimension

    def field(r, y, args):
        A, params = args
        p0 = law_cls(**params["p0"])
        density = CoupledDensity(**params["density"])
        _, phi, psi, Q = y
        L = p0.log_p0(phi, jnp)
        if local:
            m = L
        else:
            safe = jnp.where(r > 0.0, r, 1.0)
            m = jnp.where(r > 0.0, Q / safe, L)
        K = r ** (D - 2.0) * jnp.exp(r ** (D - 1.0) * m)
        dpsi = (phi - density.phi_ss(A * K, jnp)) / density.smoothing**2
        return jnp.stack([K, psi, dpsi, L])

    rk = {"Tsit5": diffrax.Tsit5, "Dopri8": diffrax.Dopri8}[solver]()

    def integrate(x, params, R, rtol, atol, dense):
        y0 = jnp.stack([0.0, x[0], 0.0, 0.0])
        return diffrax.diffeqsolve(
            diffrax.ODETerm(field), rk, t0=0.0, t1=R, dt0=None, y0=y0, args=(x[1], params),
            stepsize_controller=diffrax.PIDController(rtol=rtol, atol=atol),
            saveat=diffrax.SaveAt(dense=True) if dense else diffrax.SaveAt(t1=True),
            max_steps=max_steps, throw=False,
            # Forward mode: Newton's Jacobian (and the condition check) are jvps.
            adjoint=diffrax.ForwardMode(),
        )

    def residual(x, args):
        params, R, rtol, atol = args
        sol = integrate(x, params, R, rtol, atol, False)
        y = sol.ys[-1]
        smoothing = params["density"]["smoothing"]
        phi_inf = params["density"]["phi_inf"]
        ok = sol.result == diffrax.RESULTS.successful
        out = jnp.stack([x[1] * y[0] - 1.0, smoothing * y[2] + (y[1] - phi_inf)])
        return jnp.where(ok, out, jnp.nan)

    newton = optx.Newton(rtol=1e-13, atol=1e-13)

    @jax.jit
    def root(x0, params, R, rtol, atol):
        args = (params, R, rtol, atol)
        sol = optx.root_find(residual, newton, x0, args=args, throw=False, max_steps=60)
        x = sol.value
        J = jax.jacfwd(residual)(x, args)
        res = jnp.max(jnp.abs(residual(x, args)))
        ok = sol.result == optx.RESULTS.successful
        # How much a round-off change of phi(0) moves the far-end conditions: the growing mode.
        growth = jnp.max(jnp.abs(J[:, 0]))
        return x, ok, res, growth, sol.stats["num_steps"]

    @jax.jit
    def dense(x, params, R, rtol, atol):
        return integrate(x, params, R, rtol, atol, True)

    return {"root": root, "dense": dense}
