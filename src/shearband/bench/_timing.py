"""Timed solves: a first (cold) call, a warm-up, then the minimum over adaptive repeats."""

from __future__ import annotations

import math
import statistics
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
    """``first``: the first call (includes JIT compilation and caches); ``best`` and ``median``:
    the minimum and median of the warm repeats; ``compile``: first - best (the one-off cost, ~0
    for numpy methods)."""

    first: float
    best: float
    repeats: int
    median: float = math.nan

    @property
    def compile(self) -> float:
        return max(self.first - self.best, 0.0)


def time_call(fn: Callable[[], Any], repeats: int | None = None, warmup: int = 1
              ) -> tuple[Any, Timing]:
    """Call ``fn`` once cold, warm it up, then repeat it; return (first result, Timing).

    With ``repeats`` None the repeats are adaptive (up to MAX_REPEATS, stopping once they have
    taken REPEAT_BUDGET_S; after a first call slower than SLOW_S, one repeat and no warm-up);
    otherwise exactly ``repeats`` after ``warmup`` warm-up calls (the benchmark scripts).
    Exceptions propagate from the first call (the caller records a failed run).
    """
    t0 = time.perf_counter()
    result = fn()
    first = time.perf_counter() - t0
    adaptive = repeats is None
    for _ in range(warmup if not adaptive or first < SLOW_S else 0):
        fn()  # warm-up: caches filled, branch predictors and allocator settled
    times: list[float] = []
    while (len(times) < MAX_REPEATS and (not times or (sum(times) < REPEAT_BUDGET_S
                                                        and min(times) < SLOW_S))
           if adaptive else len(times) < repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return result, Timing(first=first, best=min(times), repeats=len(times),
                          median=statistics.median(times))
