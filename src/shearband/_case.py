"""Case files: TOML in, a validated :class:`Case` out.

Validation is strict and happens before any solve: an unknown key, a wrong type, a value out of
range or an unusable table is a :class:`~shearband.errors.CaseFileError` whose one-line message names
the file, the dotted key, the value and what was expected.
"""

from __future__ import annotations

import copy
import csv
import itertools
import math
import tomllib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .errors import CaseFileError, did_you_mean
from .model import (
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
from .solvers import AUTO, METHODS, OutputGrid, make_solver

__all__ = ["Case", "SolverSettings", "TransientSettings", "load_case", "parse_case"]

SECTIONS = ("model", "p0", "density", "solver", "output", "transient")
P0_KEYS = {"constant": ("value",), "free_volume": ("p0_ref", "phi_ref", "phi_max"), "table": ("file",)}
DENSITY_KEYS = {
    "uniform": ("phi_inf",),
    "exponential": ("phi_inf", "delta_phi", "length"),
    "gaussian": ("phi_inf", "delta_phi", "length"),
    "table": ("file",),
    "coupled": ("phi_inf", "delta_phi", "rate_scale", "smoothing"),
}
OPTIONAL = {("density", "coupled", "smoothing"): 0.0}
SOLVER_KEYS = ("method", "rtol", "atol", "options")
OUTPUT_KEYS = ("r", "r_max", "n_points")
TRANSIENT_KEYS = ("relaxation_time", "t_end", "n_snapshots", "snapshots", "cells")


@dataclass(frozen=True)
class SolverSettings:
    """``[solver]``: the method name (or ``auto``), tolerances and method options."""

    method: str = AUTO
    rtol: float = 1e-10
    atol: float = 0.0
    options: Mapping[str, Any] = field(default_factory=dict)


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


@dataclass(frozen=True)
class Case:
    """A validated case: the model, how to solve it and where to report it."""

    model: Model
    solver: SolverSettings
    output: OutputGrid
    source: str
    """The case file's path (or a label for a case built in memory)."""
    data: Mapping[str, Any] = field(repr=False)
    """The parsed TOML tables the case was built from (relative paths already resolved)."""
    transient: TransientSettings | None = None
    """The ``[transient]`` scene, when the case has one."""

    def with_values(self, values: Mapping[str, Any]) -> Case:
        """A new case with dotted keys replaced, e.g. ``{"density.delta_phi": 0.01}``.

        The result is validated like a case file; errors name the key.
        """
        data = copy.deepcopy(dict(self.data))
        for dotted, value in values.items():
            section, _, key = dotted.partition(".")
            if not key:
                raise CaseFileError(
                    f"{self.source}: {dotted!r}: expected a dotted key such as 'density.delta_phi'",
                    file=self.source,
                    key=dotted,
                )
            table = data.setdefault(section, {})
            if not isinstance(table, dict):
                raise CaseFileError(f"{self.source}: {section}: expected a table", key=section)
            table[key] = value
        return parse_case(data, source=self.source, base_dir=None)


def load_case(path: str | Path) -> Case:
    """Read and validate the case file at ``path``. Relative table paths are relative to it."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise CaseFileError(f"{path}: cannot read the case file ({exc.strerror})", file=str(path)) from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise CaseFileError(f"{path}: not valid TOML: {exc}", file=str(path)) from None
    return parse_case(data, source=str(path), base_dir=path.parent)


def parse_case(data: Mapping[str, Any], *, source: str, base_dir: Path | None) -> Case:
    """Validate parsed TOML tables ``data`` into a :class:`Case`.

    ``base_dir`` resolves relative table paths; with None they must already be absolute or
    relative to the working directory.
    """
    return _Parser(data, source, base_dir).case()


class _Parser:
    def __init__(self, data: Mapping[str, Any], source: str, base_dir: Path | None):
        self.data = copy.deepcopy(dict(data))
        self.source = source
        self.base_dir = base_dir

    # -- errors and typed getters -------------------------------------------------------------
    def fail(self, key: str, message: str) -> CaseFileError:
        return CaseFileError(f"{self.source}: {key}: {message}", file=self.source, key=key)

    def bad(self, key: str, value: Any, expected: str) -> CaseFileError:
        return self.fail(key, f"{_show(value)}: expected {expected}")

    def table(self, name: str, required: bool) -> dict[str, Any]:
        value = self.data.get(name)
        if value is None:
            if required:
                raise self.fail(name, "missing table [" + name + "]")
            return {}
        if not isinstance(value, dict):
            raise self.bad(name, value, f"a table [{name}]")
        return value

    def check_keys(self, section: str, table: Mapping[str, Any], allowed: tuple[str, ...], what: str):
        for key in table:
            if key not in allowed:
                raise self.fail(
                    f"{section}.{key}",
                    f"unknown key{did_you_mean(key, allowed)}; {what} takes: {', '.join(allowed)}",
                )

    def number(self, section: str, table: Mapping[str, Any], key: str, expected: str,
               ok: Callable[[float], bool], default: float | None = None) -> float:
        dotted = f"{section}.{key}"
        if key not in table:
            if default is not None:
                return default
            raise self.fail(dotted, f"missing; expected {expected}")
        value = table[key]
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self.bad(dotted, value, expected)
        value = float(value)
        if not (math.isfinite(value) and ok(value)):
            raise self.bad(dotted, value, expected)
        return value

    def choice(self, section: str, table: Mapping[str, Any], key: str, choices: tuple[str, ...],
               default: str | None = None) -> str:
        dotted = f"{section}.{key}"
        if key not in table:
            if default is not None:
                return default
            raise self.fail(dotted, f"missing; expected one of: {', '.join(choices)}")
        value = table[key]
        if not isinstance(value, str) or value not in choices:
            hint = did_you_mean(value, choices) if isinstance(value, str) else ""
            raise self.bad(dotted, value, f"one of: {', '.join(choices)}{hint}")
        return value

    # -- sections -----------------------------------------------------------------------------
    def case(self) -> Case:
        for name in self.data:
            if name not in SECTIONS:
                raise self.fail(name, f"unknown table{did_you_mean(name, SECTIONS)}; "
                                f"a case has: {', '.join(SECTIONS)}")
        model_t = self.table("model", required=True)
        self.check_keys("model", model_t, ("dimension", "kernel"), "[model]")
        dimension = self.number("model", model_t, "dimension", "a real number > 1 (D)",
                                lambda v: v > 1.0)
        kernel = self.choice("model", model_t, "kernel", KERNELS, default="flat")
        p0 = self.p0_law()
        density = self.density(p0)
        self.check_range(p0, density)
        model = Model(dimension=dimension, kernel=kernel, p0=p0, density=density)
        solver = self.solver()
        output = self.output()
        transient = self.transient(density)
        return Case(model=model, solver=solver, output=output, source=self.source, data=self.data,
                    transient=transient)

    def p0_law(self) -> AbstractP0Law:
        t = self.table("p0", required=True)
        law = self.choice("p0", t, "law", tuple(P0_KEYS))
        self.check_keys("p0", t, ("law", *P0_KEYS[law]), f"law {law!r}")
        unit = "a number in (0, 1)"
        if law == "constant":
            return ConstantP0(self.number("p0", t, "value", unit, lambda v: 0.0 < v < 1.0))
        if law == "free_volume":
            p0_ref = self.number("p0", t, "p0_ref", unit, lambda v: 0.0 < v < 1.0)
            phi_max = self.number("p0", t, "phi_max", "a packing fraction in (0, 1]",
                                  lambda v: 0.0 < v <= 1.0)
            phi_ref = self.number("p0", t, "phi_ref", f"a packing fraction in (0, phi_max = {phi_max:g})",
                                  lambda v: 0.0 < v < phi_max)
            return FreeVolumeP0(p0_ref=p0_ref, phi_ref=phi_ref, phi_max=phi_max)
        phi, values = self.csv_table("p0", t, ("phi", "p0"))
        self.monotone("p0.file", t["file"], "phi", phi)
        for i, v in enumerate(values):
            if not 0.0 < v < 1.0:
                raise self.bad("p0.file", t["file"], f"p0 in (0, 1) in every row (row {i + 2}: {v!r})")
        return TableP0(phi=tuple(phi), values=tuple(values), source=str(t["file"]))

    def density(self, p0: AbstractP0Law) -> AbstractDensity:
        t = self.table("density", required=not p0.is_constant)
        if not t:
            # A constant p0 needs no density; phi is then undefined (NaN in the outputs).
            return UniformDensity(phi_inf=math.nan)
        profile = self.choice("density", t, "profile", tuple(DENSITY_KEYS))
        self.check_keys("density", t, ("profile", *DENSITY_KEYS[profile]), f"profile {profile!r}")
        frac = "a packing fraction in (0, 1)"
        if profile == "table":
            r, phi = self.csv_table("density", t, ("r", "phi"))
            self.monotone("density.file", t["file"], "r", r)
            if r[0] != 0.0:
                raise self.bad("density.file", t["file"], f"the first row at the wall, r = 0 (got r = {r[0]!r})")
            for i, v in enumerate(phi):
                if not 0.0 < v < 1.0:
                    raise self.bad("density.file", t["file"], f"phi in (0, 1) in every row (row {i + 2}: {v!r})")
            return TableDensity(r=tuple(r), values=tuple(phi), source=str(t["file"]))
        phi_inf = self.number("density", t, "phi_inf", frac, lambda v: 0.0 < v < 1.0)
        if profile == "uniform":
            return UniformDensity(phi_inf=phi_inf)
        delta = self.number("density", t, "delta_phi",
                            f"a number in [0, phi_inf = {phi_inf:g})", lambda v: 0.0 <= v < phi_inf)
        if profile == "coupled":
            rate = self.number("density", t, "rate_scale", "a rate > 0 (1/tau0)", lambda v: v > 0.0)
            smoothing = self.number("density", t, "smoothing", "a length >= 0 (grain diameters)",
                                    lambda v: v >= 0.0, default=0.0)
            return CoupledDensity(phi_inf=phi_inf, delta_phi=delta, rate_scale=rate, smoothing=smoothing)
        length = self.number("density", t, "length", "a length > 0 (grain diameters)", lambda v: v > 0.0)
        cls = ExponentialDensity if profile == "exponential" else GaussianDensity
        return cls(phi_inf=phi_inf, delta_phi=delta, length=length)

    def check_range(self, p0: AbstractP0Law, density: AbstractDensity) -> None:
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
            raise self.fail(
                "density", f"phi spans [{lo:g}, {hi:g}] but the {p0.name!r} p0 law needs {need} everywhere"
            )

    def csv_table(self, section: str, t: Mapping[str, Any], columns: tuple[str, str]):
        key = f"{section}.file"
        name = t.get("file")
        if not isinstance(name, str):
            raise self.bad(key, name, f"the path of a CSV file with columns {','.join(columns)}")
        path = Path(name)
        if not path.is_absolute() and self.base_dir is not None:
            path = self.base_dir / path
        t["file"] = str(path)
        try:
            with path.open(newline="", encoding="utf-8") as fh:
                rows = list(csv.reader(fh))
        except OSError as exc:
            raise self.bad(key, name, f"a readable CSV file ({exc.strerror})") from None
        rows = [row for row in rows if row and not row[0].lstrip().startswith("#")]
        header = [c.strip() for c in rows[0]] if rows else []
        if header != list(columns):
            raise self.bad(key, name, f"a header line '{','.join(columns)}' (found {','.join(header)!r})")
        out: list[list[float]] = [[], []]
        for i, row in enumerate(rows[1:], start=2):
            if len(row) != 2:
                raise self.bad(key, name, f"2 columns in every row (row {i} has {len(row)})")
            for j, cell in enumerate(row):
                try:
                    v = float(cell)
                except ValueError:
                    v = math.nan
                if not math.isfinite(v):
                    raise self.bad(key, name, f"finite numbers (row {i}, column {columns[j]}: {cell.strip()!r})")
                out[j].append(v)
        if len(out[0]) < 2:
            raise self.bad(key, name, "at least 2 data rows")
        return out[0], out[1]

    def monotone(self, key: str, name: str, column: str, values: list[float]) -> None:
        d = np.diff(values)
        if np.any(d <= 0.0):
            i = int(np.argmax(d <= 0.0)) + 3
            raise self.bad(key, name, f"column {column} strictly increasing (row {i}: {values[i - 2]!r})")

    def solver(self) -> SolverSettings:
        t = self.table("solver", required=False)
        self.check_keys("solver", t, SOLVER_KEYS, "[solver]")
        method = self.choice("solver", t, "method", (AUTO, *METHODS), default=AUTO)
        rtol = self.number("solver", t, "rtol", "a tolerance in (0, 1)", lambda v: 0.0 < v < 1.0, 1e-10)
        atol = self.number("solver", t, "atol", "a tolerance in [0, 1)", lambda v: 0.0 <= v < 1.0, 0.0)
        options = t.get("options", {})
        if not isinstance(options, dict):
            raise self.bad("solver.options", options, "a table of method options")
        if options:
            if method == AUTO:
                raise self.fail("solver.options", "options need an explicit solver.method")
            try:
                make_solver(method, options)
            except (TypeError, ValueError) as exc:
                raise self.fail("solver.options", f"{_show(options)}: {_option_message(method, exc)}") from None
        return SolverSettings(method=method, rtol=rtol, atol=atol, options=options)

    def output(self) -> OutputGrid:
        t = self.table("output", required=False)
        self.check_keys("output", t, OUTPUT_KEYS, "[output]")
        if "r" in t:
            if "r_max" in t or "n_points" in t:
                raise self.fail("output.r", "give either r or r_max/n_points, not both")
            r = t["r"]
            if (not isinstance(r, list) or not r or any(isinstance(v, bool) or not isinstance(v, int | float)
                                                        or not math.isfinite(v) or v < 0 for v in r)):
                raise self.bad("output.r", r, "a non-empty list of radii >= 0 (grain diameters)")
            return OutputGrid(r=tuple(float(v) for v in r))
        r_max = None
        if "r_max" in t:
            r_max = self.number("output", t, "r_max", "a radius > 0 (grain diameters)", lambda v: v > 0.0)
        n = t.get("n_points", 201)
        if isinstance(n, bool) or not isinstance(n, int) or n < 2:
            raise self.bad("output.n_points", n, "an integer >= 2")
        return OutputGrid(r_max=r_max, n_points=n)


    def transient(self, density: AbstractDensity) -> TransientSettings | None:
        t = self.table("transient", required=False)
        if "transient" not in self.data:
            return None
        self.check_keys("transient", t, TRANSIENT_KEYS, "[transient]")
        if not isinstance(density, CoupledDensity):
            raise self.fail("transient", f"the transient scene needs [density] profile = "
                            f"'coupled' (got {density.name!r})")
        tau = self.number("transient", t, "relaxation_time", "a time > 0 (tau0)", lambda v: v > 0.0)
        t_end = self.number("transient", t, "t_end", "a time > 0 (tau0)", lambda v: v > 0.0)
        cells = self.integer("transient", t, "cells", 8, 256)
        if "snapshots" in t:
            if "n_snapshots" in t:
                raise self.fail("transient.snapshots", "give either snapshots or n_snapshots, "
                                "not both")
            times = t["snapshots"]
            expected = (f"a non-empty list of increasing times in [0, t_end = {t_end:g}] (tau0)")
            if (not isinstance(times, list) or not times
                    or any(isinstance(v, bool) or not isinstance(v, int | float)
                           or not math.isfinite(v) or not 0.0 <= v <= t_end for v in times)
                    or any(b <= a for a, b in itertools.pairwise(times))):
                raise self.bad("transient.snapshots", times, expected)
            snapshots = tuple(float(v) for v in times)
        else:
            n = self.integer("transient", t, "n_snapshots", 2, 11)
            snapshots = tuple(float(v) for v in np.linspace(0.0, t_end, n))
        return TransientSettings(relaxation_time=tau, t_end=t_end, snapshots=snapshots,
                                 cells=cells)

    def integer(self, section: str, table: Mapping[str, Any], key: str, least: int,
                default: int) -> int:
        value = table.get(key, default)
        if isinstance(value, bool) or not isinstance(value, int) or value < least:
            raise self.bad(f"{section}.{key}", value, f"an integer >= {least}")
        return value


def _option_message(method: str, exc: Exception) -> str:
    text = str(exc)
    if isinstance(exc, TypeError) and "unexpected keyword argument" in text:
        bad = text.rsplit("'", 2)[-2] if text.count("'") >= 2 else text
        fields = [f for f in METHODS[method].__dataclass_fields__ if f not in ("rtol", "atol")]
        return (f"unknown option {bad!r} for method {method!r}{did_you_mean(bad, fields)}; "
                f"it takes: {', '.join(fields) or 'no options'}")
    return text


def _show(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."
