"""Branches of the coupled steady state: :func:`continuation` of a case in one parameter."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ._case import DENSITY_KEYS, P0_KEYS, Case
from ._result import _readonly
from .errors import CaseFileError, did_you_mean
from .model import CoupledDensity
from .numerics._continuation import BranchEnd, ContinuationSettings

__all__ = ["Branch", "BranchEnd", "FoldPoint", "continuation"]

#: The default first step, as a fraction of |to - start|; the largest step is MAX_STEP of it.
FIRST_STEP = 0.05
MAX_STEP = 0.1
#: Parameter values sampled between start and target for the branch's fixed truncation bound.
T_SAMPLES = 9
#: The node limit when neither the caller nor the case's spectral options give one.
DEFAULT_MAX_NODES = 257


@dataclass(frozen=True)
class FoldPoint:
    """A turning point of a branch: the parameter value and A (1/tau0) there."""

    value: float
    A: float
    located: bool
    """True when Newton's method on the extended fold system converged (else a secant estimate)."""


@dataclass(frozen=True, eq=False)
class Branch:
    """A solution branch of the coupled steady state, followed in ``key`` from its case value.

    Per point (arrays in branch order): ``value`` (the parameter), ``A`` (1/tau0), ``r_half`` and
    ``r_1e`` (grain diameters), ``phi_wall`` (phi at r = 0), ``status`` (``success``, ``fold``, or
    ``fold_estimate`` for a fold Newton did not locate), ``eigenvalue`` (leading eigenvalue of
    the transient equation linearised there, in 1/relaxation_time; NaN when not computed),
    ``error_estimate``, ``nodes`` and ``node_maps`` (where the nodes are clustered, in words; ""
    for plain Chebyshev nodes). ``end`` says how the branch ended and ``message`` why.
    """

    case: Case
    key: str
    start: float
    to: float
    value: np.ndarray
    A: np.ndarray
    r_half: np.ndarray
    r_1e: np.ndarray
    phi_wall: np.ndarray
    eigenvalue: np.ndarray
    error_estimate: np.ndarray
    nodes: tuple[int, ...]
    node_maps: tuple[str, ...]
    status: tuple[str, ...]
    folds: tuple[FoldPoint, ...]
    end: BranchEnd
    message: str
    settings: dict[str, Any]
    stats: dict[str, Any]
    _profiles: Callable[[int], tuple[Callable, Callable, Callable]] = field(repr=False, compare=False)

    def __post_init__(self) -> None:
        for name in ("value", "A", "r_half", "r_1e", "phi_wall", "eigenvalue", "error_estimate"):
            object.__setattr__(self, name, _readonly(getattr(self, name)))

    @property
    def success(self) -> bool:
        """True when the branch reached the target value."""
        return self.end.success

    @property
    def stable(self) -> np.ndarray | None:
        """Per point: leading eigenvalue < 0 (None when stability was not computed)."""
        if not self.settings["stability"]:
            return None
        return self.eigenvalue < 0.0

    def profiles(self, i: int) -> tuple[Callable, Callable, Callable]:
        """The dense V(r) (V0), P(r) (1/tau0 per d_g) and phi(r) of point ``i`` (r in d_g)."""
        return self._profiles(i)


def numeric_keys(case: Case) -> tuple[str, ...]:
    """The dotted keys a branch can follow in ``case``: numeric fields of [density] and [p0]."""
    law = case.model.p0.name
    p0 = tuple(f"p0.{k}" for k in P0_KEYS[law] if k != "file")
    density = tuple(f"density.{k}" for k in DENSITY_KEYS["coupled"])
    return density + p0


def _fail(case: Case, key: str, message: str) -> CaseFileError:
    return CaseFileError(f"{case.source}: {key}: {message}", file=case.source, key=key)


def _check(case: Case, key: str, to: float) -> float:
    """Validate (key, to) for ``case``; return the start value of ``key``."""
    from .numerics._smoothed_green import green_route
    from .solvers._spectral import JAX_LAWS, Spectral

    density = case.model.density
    if not isinstance(density, CoupledDensity):
        raise _fail(case, "density.profile", f"{density.name!r}: continuation needs profile = 'coupled' "
                    "(a prescribed density has no steady-state branch to follow)")
    keys = numeric_keys(case)
    section, _, name = key.partition(".")
    if key not in keys:
        given = case.data.get(section, {}) if section in ("density", "p0") else None
        if given is None:
            why = "not a key of [density] or [p0]"
        elif name in given or name in ("profile", "law", "file"):
            why = "not a numeric key of this case"
        else:
            why = "not a key of this case"
        raise _fail(case, key, f"{why}{did_you_mean(key, keys)}; continuation takes one of: {', '.join(keys)}")
    start = float(getattr(density if section == "density" else case.model.p0, name))
    if isinstance(to, bool) or not isinstance(to, int | float) or not math.isfinite(to):
        raise _fail(case, key, f"target {to!r}: expected a finite number")
    to = float(to)
    if to == start:
        raise _fail(case, key, f"target {to!r}: expected a value other than the case's own ({start!r})")
    if name == "smoothing" and (start == 0.0 or to == 0.0):
        raise _fail(case, key, f"{start!r} -> {to!r}: expected smoothing > 0 at both ends (smoothing = 0 "
                    "is another equation, phi = phi_ss(P) pointwise)")
    try:
        case.with_values({key: to})
    except CaseFileError as exc:
        detail = str(exc).removeprefix(f"{case.source}: ")
        raise _fail(case, key, f"target {to!r} is outside the valid range ({detail})") from None
    why = Spectral.unsupported(case.model)
    if why is None and green_route(case.model):
        why = ("smoothing > 0 at D < 2, which it solves by its Green's function (_smoothed_green), "
               "not by the collocation residual the continuation follows")
    if why is None and not isinstance(case.model.p0, JAX_LAWS):
        why = f"the {case.model.p0.name!r} p0 law is numpy-only (its Newton Jacobian needs a JAX law)"
    if why is not None:
        raise _fail(case, key, f"continuation runs on spectral's discretisation, which cannot: {why}")
    return start


def continuation(
    case: Case,
    key: str,
    to: float,
    *,
    step: float | None = None,
    max_steps: int = 200,
    stability: bool = False,
    rtol: float | None = None,
    atol: float | None = None,
    max_nodes: int | None = None,
) -> Branch:
    """Follow the coupled steady state of ``case`` in ``key`` from its case value to ``to``.

    Pseudo-arclength continuation (``numerics._continuation``) of the collocation equations of
    the ``spectral`` solver (``numerics._coupled_branch``): R(phi, lambda) = 0 with lambda the
    numeric field ``key`` (``density.delta_phi``, ``density.rate_scale``, ``p0.p0_ref``, ...) of the
    coupled density or the p0 law. The start is solved by ``spectral``'s adaptive Newton (with its
    node maps clustered at wall layers and fronts); every later point by a corrector from the last
    one, on the same nodes, re-mapped or refined (and the point re-solved) when its Chebyshev tail
    estimate exceeds atol + rtol (the case's unless given), up to ``max_nodes`` nodes (default:
    the case's ``[solver] options.max_nodes`` when its method is spectral, else 257).
    ``step`` is the first step in units of the parameter (default |to - start| / 20); steps adapt
    and never exceed |to - start| / 10 in the weighted arclength. Folds (turning points) are
    located; with ``stability`` each point gets the leading eigenvalue of the linearised transient
    equation relaxation_time d phi/dt = smoothing^2 phi'' - (phi - phi_ss(P[phi])).

    Bad input (a key that is not numeric or not in the case, a density that is not coupled, a
    target outside the key's valid range, a law spectral cannot run) raises CaseFileError. A
    branch that cannot be followed returns with ``end`` and ``message`` saying why, keeping the
    points found.
    """
    from .numerics._threads import blas_limited

    # Small dense linear algebra (the error estimate's round-off solves, the eigenvalues) on one
    # BLAS thread, as solve runs it: with the BLAS pool a warm point of the fronts branch cost
    # 10.2 ms against 4.5 ms on the shared 2-core machine (benchmarks/continuation_speed.py).
    return blas_limited(_follow_case, case, key, to, step=step, max_steps=max_steps, stability=stability,
                        rtol=rtol, atol=atol, max_nodes=max_nodes)


def _follow_case(case: Case, key: str, to: float, *, step: float | None, max_steps: int, stability: bool,
                 rtol: float | None, atol: float | None, max_nodes: int | None) -> Branch:
    """:func:`continuation`'s body."""
    from .numerics._continuation import follow
    from .numerics._coupled import level_map, truncation
    from .numerics._coupled_branch import CoupledBranch, model_at
    from .numerics._levels import check_nodes, run_levels
    from .numerics._uniqueness import applies
    from .solvers._spectral import _newton_level

    started = time.perf_counter()
    start = _check(case, key, to)
    to = float(to)
    rtol = case.solver.rtol if rtol is None else rtol
    atol = case.solver.atol if atol is None else atol
    if not 0.0 < rtol < 1.0 or not 0.0 <= atol < 1.0:
        raise _fail(case, "solver.rtol", f"rtol = {rtol!r}, atol = {atol!r}: expected tolerances in (0, 1), [0, 1)")
    if isinstance(max_steps, bool) or not isinstance(max_steps, int) or max_steps < 1:
        raise _fail(case, "max_steps", f"{max_steps!r}: expected an integer >= 1")
    span = abs(to - start)
    if step is not None and not (math.isfinite(step) and 0.0 < abs(step) <= span):
        raise _fail(case, "step", f"{step!r}: expected a step with 0 < |step| <= |to - start| = {span:g}")
    if max_nodes is None:
        spectral_options = case.solver.options if case.solver.method == "spectral" else {}
        max_nodes = spectral_options.get("max_nodes", DEFAULT_MAX_NODES)
    try:
        check_nodes("continuation", None, max_nodes)
    except ValueError as exc:
        raise _fail(case, "max_nodes", str(exc)) from None
    model = case.model
    samples = [model_at(model, key, v) for v in np.linspace(start, to, T_SAMPLES)]
    T = max(truncation(m) for m in samples)
    ranges = [m.density.phi_range() for m in samples]
    x_scale = max(max(hi - lo for lo, hi in ranges), abs(ranges[-1][1] - ranges[0][1]), 1e-4)
    first = FIRST_STEP if step is None else abs(step) / span
    settings = ContinuationSettings(step=first, max_step=max(MAX_STEP, first), max_steps=max_steps,
                                    tol=atol + rtol, stability=stability)
    problem = CoupledBranch(model, key, T, x_scale=x_scale, max_nodes=max_nodes)
    run = run_levels(lambda n, prev, node_map: _newton_level(model, T, n, prev, node_map),
                     atol + rtol, None, max_nodes, remap=lambda level: level_map(model, T, level))
    record = {"key": key, "start": start, "to": to, "step": first * span, "max_steps": max_steps,
              "stability": stability, "rtol": rtol, "atol": atol, "max_nodes": max_nodes, "truncation_T": T,
              "x_scale": x_scale, "max_step": settings.max_step * span, "miss": settings.miss}
    if not run.status.success_flag:
        trace_points, folds, end = [], [], BranchEnd.start_failed
        message = f"{end.value} spectral at {key} = {start:.12g}: {run.status.name} ({run.level.note or run.estimate})"
        stats = {"accepted": 0, "rejected": 0, "corrector_iterations": 0}
    else:
        trace = follow(problem.at(run.level.n, run.level.node_map), run.level.phi, start, to, settings)
        trace_points, folds, end = trace.points, trace.folds, trace.end
        message = f"{end.value} {trace.message}"
        stats = {"accepted": trace.accepted, "rejected": trace.rejected,
                 "corrector_iterations": trace.corrector_iterations, "start_nodes": run.level.n,
                 "start_iterations": run.iterations}
    obs = [problem.observables(p.x, p.lam, p.disc.label) for p in trace_points]
    kinds = {"regular": "success", "end": "success"}
    located = {id(f.point): f.located for f in folds}
    status = tuple(kinds.get(p.kind, "fold" if located.get(id(p), False) else "fold_estimate")
                   for p in trace_points)
    unresolved = (BranchEnd.max_refinements, BranchEnd.step_too_small, BranchEnd.start_failed)
    if end in unresolved and applies(model_at(model, key, trace_points[-1].lam if trace_points else start)):
        message += (" With the flat kernel and smoothing = 0 the profile steepens into a jump where the "
                    "local equation phi = phi_ss(A K(r, phi)) gets several roots (MODEL.md, non-uniqueness); "
                    "a case with smoothing > 0 has a front there that the branch can follow.")
    stats["points"] = len(trace_points)
    stats["wall_time_s"] = time.perf_counter() - started
    fold_points = tuple(FoldPoint(value=f.point.lam, A=problem.observables(f.point.x, f.point.lam,
                                                                           f.point.disc.label)["A"],
                                  located=f.located) for f in folds)

    def column(name: str) -> np.ndarray:
        return np.array([o[name] for o in obs], dtype=float)

    return Branch(
        case=case, key=key, start=start, to=to,
        value=np.array([p.lam for p in trace_points], dtype=float),
        A=column("A"), r_half=column("r_half"), r_1e=column("r_1e"), phi_wall=column("phi_wall"),
        eigenvalue=np.array([p.eigenvalue for p in trace_points], dtype=float),
        error_estimate=np.array([p.estimate for p in trace_points], dtype=float),
        nodes=tuple(p.disc.n for p in trace_points),
        node_maps=tuple(p.disc.label.describe() for p in trace_points), status=status, folds=fold_points, end=end,
        message=message, settings=record, stats=stats,
        _profiles=lambda i: problem.profiles(trace_points[i].x, trace_points[i].lam, trace_points[i].disc.label),
    )
