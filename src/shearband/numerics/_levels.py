"""Adaptive node counts and the Chebyshev coefficient-tail error estimate of the coupled solvers.

A level is one solve at n nodes. Its error estimate is read off the Chebyshev coefficients c_k of
the node values of V and phi: for a geometrically convergent expansion the interpolation error at n
nodes is of the size of the last coefficients, so

    estimate = 10 (tail(V) + tail(phi) + tail(phi_ss(P)) + floor),   tail(x) = max_{k >= n - n/8} |c_k(x)|

with ``floor`` the solver's own noise level (its last Newton step or Picard increment); the factor
10 covers the amplification of phi errors into V and A (ln Pi = N_g <ln p0>). The target
phi_ss(P) at the nodes is the forcing of the smoothed equation phi - s^2 (phi'' + ...) = phi_ss(P):
collocation solves it for the forcing's interpolant, so phi inherits the interpolation error of
the forcing (the operator's inverse has sup-norm <= 1), and the smoothed phi's own tail does not
show it. Measured on a 3-D flat-kernel cell (p0 = 0.3, delta_phi = 0.01, rate_scale = 0.1,
smoothing 2, whose wall layer in phi_ss is ~0.05 grains wide): at 65 nodes the V and phi tails
were 2e-12 and 3e-12, the target's 1.2e-7, and A was off by 2.3e-8. Without smoothing the target
equals phi at the nodes. The tests check it
against runs at much higher n. When a level misses the tolerance, the decay rate of the
coefficients predicts the n that reaches it, rounded up to one of ``SIZES`` (so each size's
operators are built once and cached).
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from .._interrupt import check as check_interrupt
from .._result import Status
from ._chebyshev import cc_nodes
from ._map import IDENTITY, NodeMap

__all__ = ["SIZES", "Level", "LevelRun", "check_nodes", "coefficient_envelope", "coefficient_tail",
           "run_levels", "tail_estimate"]

SIZES = (17, 25, 33, 49, 65, 97, 129, 193, 257, 385, 513)
FIRST = 33
#: A level whose coefficients predict more nodes than this asks the solver for a clustering map.
REMAP_NEED = 129
#: How many times a run may ask for a map.
MAX_REMAPS = 2


def check_nodes(method: str, nodes: int | None, max_nodes: int) -> None:
    """Reject node counts that are not one of ``SIZES``."""
    for key, n in (("nodes", nodes), ("max_nodes", max_nodes)):
        if n is not None and n not in SIZES:
            raise ValueError(f"{method}: {key} = {n}: expected one of {', '.join(map(str, SIZES))}")


@dataclass
class Level:
    """One solve at n nodes: node values, A, and how the solve went."""

    n: int
    phi: np.ndarray
    A: float
    V: np.ndarray
    ok: bool
    iterations: int = 0
    evaluations: int = 0
    residual: float = float("nan")
    floor: float = 0.0
    """The solver's own noise level in phi (last Newton step, Picard increment)."""
    note: str = ""
    """Why the solve failed (``ok`` False), or a remark for the message."""
    status: Status = Status.solver_failed
    """The status to report when ``ok`` is False."""
    P: np.ndarray | None = None
    """P at the nodes (None: not computed)."""
    node_map: NodeMap = IDENTITY
    """The map of the nodes (:mod:`._map`) the level was solved on."""
    target: np.ndarray | None = None
    """phi_ss(P) at the nodes (None: not computed; the same as ``phi`` without smoothing)."""


@functools.lru_cache(maxsize=32)
def _to_coefficients(n: int) -> np.ndarray:
    from numpy.polynomial import chebyshev as C

    return np.linalg.inv(C.chebvander(cc_nodes(n), n - 1))


def coefficient_tail(values: np.ndarray) -> float:
    """max |c_k| over the last n/8 (at least 3) Chebyshev coefficients of n node values."""
    c = np.abs(_to_coefficients(len(values)) @ values)
    return float(c[-max(3, len(values) // 8):].max())


def coefficient_envelope(values: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """e_k = max_{j >= k} sum_i weights_i |c_j(values[:, i])|: the envelope of the weighted sum
    of the Chebyshev coefficients of the columns of ``values`` (node values, n rows)."""
    c = np.abs(_to_coefficients(len(values)) @ values) @ weights
    return np.maximum.accumulate(c[::-1])[::-1]


def tail_estimate(level: Level) -> tuple[float, float]:
    """(error estimate, coefficient decay factor per degree) of one level (see module doc)."""
    to_coef = _to_coefficients(level.n)
    k = max(3, level.n // 8)
    cV, cphi = np.abs(to_coef @ level.V), np.abs(to_coef @ level.phi)
    cT = np.zeros_like(cV) if level.target is None else np.abs(to_coef @ level.target)
    est = 10.0 * (cV[-k:].max() + cphi[-k:].max() + cT[-k:].max() + level.floor)
    # Decay factor from the envelope of |c_k| over the upper half (for predicting n).
    env = np.maximum.accumulate((cV + cphi + cT)[::-1])[::-1]
    half = np.arange(level.n // 2, level.n)
    logs = np.log(np.maximum(env[half], 1e-300))
    # The least-squares slope in closed form (np.polyfit's LAPACK call costs more than the solve);
    # the means as sums over counts, the same numbers as ndarray.mean without its Python layer.
    dx = half - 0.5 * (half[0] + half[-1])
    slope = (float(dx @ (logs - logs.sum() / len(logs)) / (dx @ dx)) if np.all(np.isfinite(logs))
             else 0.0)
    return float(est), float(np.exp(slope))


@dataclass
class LevelRun:
    """The outcome of :func:`run_levels`: the last level, its estimate and the overall status."""

    level: Level
    estimate: float
    status: Status
    levels: int
    iterations: int
    evaluations: int
    tolerance: float = 0.0
    """The tolerance (atol + rtol) the run was asked for."""


def _need(n: int, est: float, decay: float, tol: float) -> int:
    """The n the coefficient decay predicts for the tolerance (n + 1 when it predicts nothing)."""
    if 0.0 < decay < 0.999:
        return n + int(np.ceil(np.log(2.0 * est / tol) / -np.log(decay)))
    return n + 1


def run_levels(solve_level: Callable[[int, Level | None, NodeMap], Level], tol: float,
               nodes: int | None, max_nodes: int,
               remap: Callable[[Level], NodeMap | None] | None = None,
               first: int | None = None) -> LevelRun:
    """Solve at increasing n until the tail estimate is at most ``tol`` (or n = ``max_nodes``).

    ``solve_level(n, previous, node_map)`` solves at n nodes on the node map ``node_map``,
    starting from the previous level if given (on its own map). With ``nodes`` fixed, one level
    at that n.

    ``first`` (adaptive n only; one of ``SIZES``, capped at ``max_nodes``): the n of the first
    level, predicted by the caller, instead of ``FIRST``. It only moves where the run starts:
    the estimate still decides acceptance and every later step is as below. When the solve at
    that n fails, the run starts again at ``FIRST`` exactly as without a prediction (the failed
    solve counted in the stats), so a prediction never changes how a failing start is handled.

    ``remap`` (optional, adaptive n only): given a level that misses ``tol`` and whose coefficient
    decay predicts more than ``REMAP_NEED`` nodes (or any such level on a map already), returns
    a node map clustered at the layers and fronts it finds (None: none found, or the level too
    coarse to tell; the next level is then at most ``REMAP_NEED`` nodes, to look again). When
    that map differs from the current one (``NodeMap.close_to``) the run starts again from
    ``FIRST`` nodes on it, seeded with the level. At most ``MAX_REMAPS`` looks that return a map:
    the second sees the front where the first mapped level, with its better A, puts it. When a
    solve on an adopted map fails, the map is dropped and the run goes on from the level before
    it (on its map) without further maps. A solve that fails (``solver_failed``) off a map is
    retried once at the next size, from the same previous level. With ``nodes`` fixed the nodes
    are the plain Chebyshev points.
    """
    start = min(FIRST, max_nodes)
    n = nodes if nodes is not None else min(first or start, max_nodes)
    previous, count, iterations, evaluations = None, 0, 0, 0
    node_map, remaps = IDENTITY, 0 if remap is not None else MAX_REMAPS
    # The last level before the current map was adopted, to go back to if the map fails.
    before_map: Level | None = None
    retried = False
    while True:
        check_interrupt()
        level = solve_level(n, previous, node_map)
        count += 1
        iterations += level.iterations
        evaluations += level.evaluations
        if not level.ok and previous is None and nodes is None and n != start:
            # The predicted first level failed: the run without a prediction.
            n = start
            continue
        if not level.ok and before_map is not None:
            # A solve on the adopted map failed: drop the map, go on from the level before it.
            level, node_map, remaps, before_map = before_map, before_map.node_map, MAX_REMAPS, None
            n = level.n
        elif (not level.ok and not retried and previous is not None and nodes is None
              and level.status is Status.solver_failed and n < max_nodes):
            # One retry at the next size from the same coarse level: a level too coarse to show
            # a smoothed front can seed a solve that fails at n and converges at the next size
            # (D = 2, p0 0.3, delta_phi 0.08, rate_scale 1e-3, smoothing 0.5: fails at 129
            # nodes from 33, converges at 193).
            retried = True
            n = next(s for s in SIZES if s > n)
            continue
        elif not level.ok:
            return LevelRun(level, np.inf, level.status, count, iterations, evaluations, tol)
        est, decay = tail_estimate(level)
        declined = False
        if est > tol and nodes is None and remaps < MAX_REMAPS and (
                not node_map.identity or _need(n, est, decay, tol) > REMAP_NEED):
            found = remap(level)  # type: ignore[misc]
            declined = found is None
            remaps += 0 if declined else 1
            if not declined and not found.close_to(node_map):
                before_map, previous = level, level
                node_map, n = found, min(FIRST, max_nodes)
                continue
        if est <= tol:
            return LevelRun(level, est, Status.success, count, iterations, evaluations, tol)
        if nodes is not None or n >= max_nodes:
            return LevelRun(level, est, Status.max_refinements, count, iterations, evaluations,
                            tol)
        need = _need(n, est, decay, tol)
        if declined and n < REMAP_NEED:
            # No map from this level (its profile may be too coarse to show a front): look
            # again from a level of REMAP_NEED nodes before jumping further.
            need = min(need, REMAP_NEED)
        bigger = [s for s in SIZES if s > n and s <= max_nodes]
        n = next((s for s in bigger if s >= need), bigger[-1])
        previous = level
