"""The ranges of the numbers of the p0 laws and densities, as one table.

``RANGES[(section, key)]`` is the set of values a case file accepts for that number. A bound is
a constant or the dotted key of another number of the same table (``delta_phi < phi_inf``);
every value must also be finite. The case parser checks one case at a time; a sweep checks whole
axes at once with :func:`in_range` (numpy arrays, bounds broadcast), then the packing fraction
against the p0 law's domain with :func:`phi_inside`. The parser's messages stay the reference
(``tests/test_ranges.py`` holds the two to the same verdicts); the parser can read its bounds
from here too.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

__all__ = ["RANGES", "Range", "in_range", "phi_inside"]


@dataclass(frozen=True)
class Range:
    """lo < value < hi, with ``<=`` at a closed end; a bound named by a key is that key's value."""

    lo: float | str
    hi: float | str
    lo_closed: bool = False
    hi_closed: bool = False


RANGES: dict[tuple[str, str], Range] = {
    ("p0", "value"): Range(0.0, 1.0),
    ("p0", "p0_ref"): Range(0.0, 1.0),
    ("p0", "phi_max"): Range(0.0, 1.0, hi_closed=True),
    ("p0", "phi_ref"): Range(0.0, "phi_max"),
    ("density", "phi_inf"): Range(0.0, 1.0),
    ("density", "delta_phi"): Range(0.0, "phi_inf", lo_closed=True),
    ("density", "length"): Range(0.0, math.inf),
    ("density", "rate_scale"): Range(0.0, math.inf),
    ("density", "smoothing"): Range(0.0, math.inf, lo_closed=True),
}


def in_range(section: str, key: str, value: np.ndarray, numbers: dict[str, Any]) -> np.ndarray:
    """Which of ``value`` (an array) the case file accepts for ``section.key``.

    ``numbers`` gives the other numbers of the same table (arrays that broadcast against
    ``value``, or scalars), for the bounds that name a key.
    """
    rule = RANGES[(section, key)]
    lo = numbers[rule.lo] if isinstance(rule.lo, str) else rule.lo
    hi = numbers[rule.hi] if isinstance(rule.hi, str) else rule.hi
    above = (value >= lo) if rule.lo_closed else (value > lo)
    below = (value <= hi) if rule.hi_closed else (value < hi)
    return np.isfinite(value) & above & below


def phi_inside(p0: Any, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Whether packing fractions in [lo, hi] lie in the domain of the p0 law ``p0``.

    ``p0`` may hold (B, 1, 1) parameter arrays; ``lo`` and ``hi`` broadcast against them. The
    free-volume law also needs phi > 0. A constant p0 takes any phi.
    """
    if p0.is_constant:
        return np.ones(np.broadcast(lo, hi).shape, dtype=bool)
    d_lo, d_hi, hi_inclusive = p0.domain()
    inside = (lo >= d_lo) & ((hi <= d_hi) if hi_inclusive else (hi < d_hi))
    if p0.name == "free_volume":
        inside = inside & (lo > 0.0)
    return inside
