"""One function per table of a case file: model, p0, density, solver, output, transient.

Each takes the shared :class:`~._keys.Keys` checker and the parsed tables, and returns the
validated object of its section; sizes (output points, solver nodes, transient cells) are
checked here against documented limits, before anything is allocated.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..model import (
    KERNELS,
    AbstractDensity,
    AbstractP0Law,
    ConstantP0,
    CoupledDensity,
    ExponentialDensity,
    FreeVolumeP0,
    GaussianDensity,
    Model,
    TableDensity,
    TableP0,
    UniformDensity,
)
from ..numerics._relaxation import dense_memory
from ..solvers import AUTO, METHODS, OutputGrid, make_solver
from ._keys import Keys, show
from ._tables import check_increasing, read_table

__all__ = [
    "MAX_MEMORY_GIB", "MAX_POINTS", "MAX_RADIUS", "SECTIONS", "SolverSettings", "TransientSettings",
    "check_memory", "check_range", "density", "dimension_and_kernel", "output", "p0_law", "solver",
    "transient",
]

SECTIONS = ("model", "p0", "density", "solver", "output", "transient")
MODEL_KEYS = ("dimension", "kernel")
P0_KEYS = {"constant": ("value",), "free_volume": ("p0_ref", "phi_ref", "phi_max"), "table": ("file",)}
DENSITY_KEYS = {
    "uniform": ("phi_inf",),
    "exponential": ("phi_inf", "delta_phi", "length"),
    "gaussian": ("phi_inf", "delta_phi", "length"),
    "table": ("file",),
    "coupled": ("phi_inf", "delta_phi", "rate_scale", "smoothing"),
}
SOLVER_KEYS = ("method", "rtol", "atol", "options", "max_memory")
OUTPUT_KEYS = ("r", "r_max", "n_points", "max_points")
TRANSIENT_KEYS = ("relaxation_time", "t_end", "n_snapshots", "snapshots", "cells")

#: Default of ``[solver] max_memory`` (GiB): the most a solve or relax may allocate by estimate.
MAX_MEMORY_GIB = 4.0
#: Default of ``[output] max_points``: 10^6 points write an 85 MB profile.csv in about 12 s.
MAX_POINTS = 1_000_000
#: Measured per output point: profile.csv bytes (5 columns of 17 digits) and peak memory
#: (profile arrays, the CSV text, the plot's copies).
CSV_BYTES_PER_POINT, MEMORY_BYTES_PER_POINT = 85, 500
#: Largest output radius (grain diameters): beyond it V is 0 to double precision for every
#: admissible case, and the plot's axis arithmetic overflows near the float range.
MAX_RADIUS = 1e12


@dataclass(frozen=True)
class SolverSettings:
    """``[solver]``: the method name (or ``auto``), tolerances, method options and the memory
    budget ``max_memory`` in GiB."""

    method: str = AUTO
    rtol: float = 1e-10
    atol: float = 0.0
    options: Mapping[str, Any] = field(default_factory=dict)
    max_memory: float = MAX_MEMORY_GIB


@dataclass(frozen=True)
class TransientSettings:
    """``[transient]``: the scene after shearing starts from phi = phi_inf (coupled density).

    ``relaxation_time`` and ``t_end`` in tau0; ``snapshots`` the recorded times (from
    ``n_snapshots`` evenly spaced over [0, t_end], default 11, or an explicit ``snapshots``
    list); ``cells`` the grid cells on [0, R] (default 256).
    """

    relaxation_time: float
    t_end: float
    snapshots: tuple[float, ...]
    cells: int = 256


def dimension_and_kernel(keys: Keys, t: dict[str, Any]) -> tuple[float, str]:
    """``[model]``: the space dimension D > 1 and the kernel name."""
    keys.check_keys("model", t, MODEL_KEYS, "[model]")
    dimension = keys.number("model", t, "dimension", "a real number > 1 (D)", lambda v: v > 1.0)
    return dimension, keys.choice("model", t, "kernel", KERNELS, default="flat")


def p0_law(keys: Keys, t: dict[str, Any], base_dir: Path | None) -> AbstractP0Law:
    """``[p0]``: the slip-probability law p0(phi)."""
    law = keys.choice("p0", t, "law", tuple(P0_KEYS))
    keys.check_keys("p0", t, ("law", *P0_KEYS[law]), f"law {law!r}")
    unit = "a number in (0, 1)"
    if law == "constant":
        return ConstantP0(keys.number("p0", t, "value", unit, lambda v: 0.0 < v < 1.0))
    if law == "free_volume":
        p0_ref = keys.number("p0", t, "p0_ref", unit, lambda v: 0.0 < v < 1.0)
        phi_max = keys.number("p0", t, "phi_max", "a packing fraction in (0, 1]", lambda v: 0.0 < v <= 1.0)
        phi_ref = keys.number("p0", t, "phi_ref", f"a packing fraction in (0, phi_max = {phi_max:g})",
                              lambda v: 0.0 < v < phi_max)
        return FreeVolumeP0(p0_ref=p0_ref, phi_ref=phi_ref, phi_max=phi_max)
    phi, values = read_table(keys, "p0", t, ("phi", "p0"), base_dir)
    check_increasing(keys, "p0.file", t["file"], "phi", phi)
    for i, v in enumerate(values):
        if not 0.0 < v < 1.0:
            raise keys.bad("p0.file", t["file"], f"p0 in (0, 1) in every row (row {i + 2}: {v!r})")
    return TableP0(phi=tuple(phi), values=tuple(values), source=str(t["file"]))


def density(keys: Keys, t: dict[str, Any], base_dir: Path | None) -> AbstractDensity:
    """``[density]``: the packing-fraction profile phi(r); an empty table (constant p0 only)
    leaves phi undefined (NaN in the outputs)."""
    if not t:
        return UniformDensity(phi_inf=math.nan)
    profile = keys.choice("density", t, "profile", tuple(DENSITY_KEYS))
    keys.check_keys("density", t, ("profile", *DENSITY_KEYS[profile]), f"profile {profile!r}")
    if profile == "table":
        r, phi = read_table(keys, "density", t, ("r", "phi"), base_dir)
        check_increasing(keys, "density.file", t["file"], "r", r)
        if r[0] != 0.0:
            raise keys.bad("density.file", t["file"], f"the first row at the wall, r = 0 (got r = {r[0]!r})")
        for i, v in enumerate(phi):
            if not 0.0 < v < 1.0:
                raise keys.bad("density.file", t["file"], f"phi in (0, 1) in every row (row {i + 2}: {v!r})")
        return TableDensity(r=tuple(r), values=tuple(phi), source=str(t["file"]))
    phi_inf = keys.number("density", t, "phi_inf", "a packing fraction in (0, 1)", lambda v: 0.0 < v < 1.0)
    if profile == "uniform":
        return UniformDensity(phi_inf=phi_inf)
    delta = keys.number("density", t, "delta_phi", f"a number in [0, phi_inf = {phi_inf:g})",
                        lambda v: 0.0 <= v < phi_inf)
    if profile == "coupled":
        rate = keys.number("density", t, "rate_scale", "a rate > 0 (1/tau0)", lambda v: v > 0.0)
        smoothing = keys.number("density", t, "smoothing", "a length >= 0 (grain diameters)",
                                lambda v: v >= 0.0, default=0.0)
        return CoupledDensity(phi_inf=phi_inf, delta_phi=delta, rate_scale=rate, smoothing=smoothing)
    length = keys.number("density", t, "length", "a length > 0 (grain diameters)", lambda v: v > 0.0)
    cls = ExponentialDensity if profile == "exponential" else GaussianDensity
    return cls(phi_inf=phi_inf, delta_phi=delta, length=length)


def check_range(keys: Keys, p0: AbstractP0Law, density: AbstractDensity) -> None:
    """Every packing fraction the profile takes must lie in the p0 law's domain."""
    if p0.is_constant:
        return
    lo, hi = density.phi_range()
    d_lo, d_hi, hi_inclusive = p0.domain()
    inside = lo >= d_lo and (hi <= d_hi if hi_inclusive else hi < d_hi)
    if p0.name == "free_volume":
        inside = inside and lo > 0.0
    if not inside:
        if p0.name == "free_volume":
            need = f"0 < phi < p0.phi_max = {d_hi:g}"
        else:
            need = f"phi inside the table's range [{d_lo:g}, {d_hi:g}]"
        raise keys.fail("density", f"phi spans [{lo:g}, {hi:g}] but the {p0.name!r} p0 law needs {need} everywhere")


def solver(keys: Keys, t: dict[str, Any], model: Model) -> SolverSettings:
    """``[solver]``: method, tolerances, options (validated by the method) and memory budget.

    An explicit method must be able to solve ``model``. The method's own estimate of its
    largest allocation (at the finest resolution its options allow) must fit in ``max_memory``
    GiB.
    """
    keys.check_keys("solver", t, SOLVER_KEYS, "[solver]")
    method = keys.choice("solver", t, "method", (AUTO, *METHODS), default=AUTO)
    if method != AUTO:
        why_not = METHODS[method].unsupported(model)
        if why_not is not None:
            raise keys.fail("solver.method", f"{method!r} cannot solve this case: {why_not}")
    rtol = keys.number("solver", t, "rtol", "a tolerance in (0, 1)", lambda v: 0.0 < v < 1.0, 1e-10)
    atol = keys.number("solver", t, "atol", "a tolerance in [0, 1)", lambda v: 0.0 <= v < 1.0, 0.0)
    budget = keys.number("solver", t, "max_memory", "a memory budget > 0 (GiB)", lambda v: v > 0.0,
                         MAX_MEMORY_GIB)
    options = t.get("options", {})
    if not isinstance(options, dict):
        raise keys.bad("solver.options", options, "a table of method options")
    if options:
        if method == AUTO:
            raise keys.fail("solver.options", "options need an explicit solver.method")
        try:
            need = make_solver(method, options).working_memory()
        except (TypeError, ValueError) as exc:
            raise keys.fail("solver.options", f"{show(options)}: {exc}") from None
        check_memory(keys, "solver.options", need, budget, f"method {method!r} with {show(options)}")
    return SolverSettings(method=method, rtol=rtol, atol=atol, options=options, max_memory=budget)


def check_memory(keys: Keys, key: str, need: int | None, budget: float, what: str) -> None:
    """Refuse an estimated allocation of ``need`` bytes above ``budget`` GiB."""
    if need is not None and need > budget * 2**30:
        raise keys.fail(key, f"{what} needs {_size(need)} of memory by estimate; the limit is "
                        f"solver.max_memory = {budget:g} GiB (raise it in [solver] if the machine has it)")


def output(keys: Keys, t: dict[str, Any]) -> OutputGrid:
    """``[output]``: explicit radii ``r``, or ``n_points`` from 0 to ``r_max``; at most
    ``max_points`` points (default :data:`MAX_POINTS`)."""
    keys.check_keys("output", t, OUTPUT_KEYS, "[output]")
    most = keys.integer("output", t, "max_points", 2, MAX_POINTS)
    if "r" in t:
        if "r_max" in t or "n_points" in t:
            raise keys.fail("output.r", "give either r or r_max/n_points, not both")
        r = t["r"]
        if isinstance(r, list):
            _check_points(keys, "output.r", len(r), most)
        if (not isinstance(r, list) or not r or any(isinstance(v, bool) or not isinstance(v, int | float)
                                                    or not 0 <= v <= MAX_RADIUS for v in r)):
            raise keys.bad("output.r", r, f"a non-empty list of radii in [0, {MAX_RADIUS:g}] (grain diameters)")
        return OutputGrid(r=tuple(float(v) for v in r))
    r_max = None
    if "r_max" in t:
        r_max = keys.number("output", t, "r_max", f"a radius in (0, {MAX_RADIUS:g}] (grain diameters)",
                            lambda v: 0.0 < v <= MAX_RADIUS)
    n = keys.integer("output", t, "n_points", 2, 201)
    _check_points(keys, "output.n_points", n, most)
    return OutputGrid(r_max=r_max, n_points=n)


def _check_points(keys: Keys, key: str, n: int, most: int) -> None:
    if n > most:
        raise keys.fail(key, f"{_count(n)} points would write {_size(CSV_BYTES_PER_POINT * n)} of "
                        f"profile.csv and need {_size(MEMORY_BYTES_PER_POINT * n)} of memory; the "
                        f"limit is output.max_points = {most} (raise it in [output])")


def transient(keys: Keys, t: dict[str, Any], density: AbstractDensity, budget: float) -> TransientSettings:
    """``[transient]``: relaxation time, duration, snapshot times and grid cells; the dense
    Jacobian of ``cells`` cells must fit in the ``[solver] max_memory`` budget."""
    keys.check_keys("transient", t, TRANSIENT_KEYS, "[transient]")
    if not isinstance(density, CoupledDensity):
        raise keys.fail("transient", f"the transient scene needs [density] profile = 'coupled' (got {density.name!r})")
    tau = keys.number("transient", t, "relaxation_time", "a time > 0 (tau0)", lambda v: v > 0.0)
    t_end = keys.number("transient", t, "t_end", "a time > 0 (tau0)", lambda v: v > 0.0)
    cells = keys.integer("transient", t, "cells", 8, 256)
    if "snapshots" in t:
        if "n_snapshots" in t:
            raise keys.fail("transient.snapshots", "give either snapshots or n_snapshots, not both")
        times = t["snapshots"]
        expected = f"a non-empty list of increasing times in [0, t_end = {t_end:g}] (tau0)"
        if (not isinstance(times, list) or not times
                or any(isinstance(v, bool) or not isinstance(v, int | float) or not 0.0 <= v <= t_end
                       for v in times)
                or any(b <= a for a, b in itertools.pairwise(times))):
            raise keys.bad("transient.snapshots", times, expected)
        n = len(times)
    else:
        n = keys.integer("transient", t, "n_snapshots", 2, 11)
    # The snapshots store phi and V on the cell faces: 16 (cells + 1) bytes each.
    check_memory(keys, "transient.cells", dense_memory(cells) + 16 * n * (cells + 1), budget,
                 f"the transient scene on {_count(cells)} cells with {_count(n)} snapshots")
    if "snapshots" in t:
        snapshots = tuple(float(v) for v in times)
    else:
        snapshots = tuple(float(v) for v in np.linspace(0.0, t_end, n))
    return TransientSettings(relaxation_time=tau, t_end=t_end, snapshots=snapshots, cells=cells)


def _size(n: int) -> str:
    """About ``n`` bytes, in the largest binary unit that keeps the number >= 1."""
    if n >= 2**100:
        return "more than 2^100 bytes"
    for unit, scale in (("TiB", 2**40), ("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
        if n >= scale:
            return f"about {n / scale:.3g} {unit}"
    return f"about {n} bytes"


def _count(n: int) -> str:
    """A count for a message: ``n`` itself, or its order of magnitude when it has over 60
    digits (10**400 read "an integer of 401 digits points would write about more than ...")."""
    if n.bit_length() <= 200:
        return str(n)
    return f"about 10^{int(math.log10(n))}"

