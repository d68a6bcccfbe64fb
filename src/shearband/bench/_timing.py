"""Timed solves: a first (cold) call, a warm-up, then the minimum over adaptive repeats."""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

__all__ = ["Timing", "time_call"]

#: Repeats stop once their summed time passes this (seconds), or at MAX_REPEATS.
REPEAT_BUDGET_S = 0.25
MAX_REPEATS = 25
#: A first call slower than this is followed by a single timed repeat and no separate warm-up.
SLOW_S = 2.0


@dataclass(frozen=True)
class Timing:
    """``first``: the first call (includes JIT compilation and caches); ``best``: the minimum of
    the warm repeats; ``compile``: first - best (the one-off cost, ~0 for numpy methods)."""

    first: float
    best: float
    repeats: int

    @property
    def compile(self) -> float:
        return max(self.first - self.best, 0.0)


def time_call(fn: Callable[[], Any]) -> tuple[Any, Timing]:
    """Call ``fn`` once cold, warm it up, then repeat it adaptively; return (first result, Timing).

    Exceptions propagate from the first call (the caller records a failed run).
    """
    t0 = time.perf_counter()
    result = fn()
    first = time.perf_counter() - t0
    if first < SLOW_S:
        fn()  # warm-up: caches filled, branch predictors and allocator settled
    best, spent, n = math.inf, 0.0, 0
    while n < MAX_REPEATS and (n == 0 or (spent < REPEAT_BUDGET_S and best < SLOW_S)):
        t0 = time.perf_counter()
        fn()
        dt = time.perf_counter() - t0
        best, spent, n = min(best, dt), spent + dt, n + 1
    return result, Timing(first=first, best=best, repeats=n)
