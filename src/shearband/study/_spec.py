"""Sweep files: a base case plus axes of dotted case keys, validated strictly.

    base = "../dilatancy_exponential_3d.toml"   # a path relative to this file, or a [base] table
    [axes]                                      # one dimension per key, in file order
    "density.delta_phi" = { linspace = [0.0, 0.02, 5] }   # numpy.linspace(a, b, n)
    "density.length" = [1.0, 3.0, 10.0]                    # explicit values
    "p0.p0_ref" = { logspace = [-3, -1, 3] }               # numpy.logspace: 10^a ... 10^b
    [sweep]                                     # optional: how the sweep is stored and run
    r = { linspace = [0.0, 30.0, 61] }          # the fixed r grid of V and phi (or a list)
    batch_size = 8192                           # points per batch (and per Zarr chunk)
    max_points = 1000000                        # the largest sweep it accepts (a size check)

Every point is validated when the sweep is loaded, before anything is solved or written: the
axes as arrays, the cases once per combination of the non-numeric axes (see ``_plan``); an error
names the sweep file, the axis key and the value. A sweep larger than ``max_points`` is refused
before its axes are even built, with its size estimate in the message.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .._case import Case, load_case, parse_case
from .._case._keys import Keys
from .._case._keys import show as _show
from .._text import load_toml
from ..errors import CaseFileError, did_you_mean
from ..model import Model
from ..solvers import AUTO, METHODS, select_method
from ._plan import Plan, build_plan
from ._toml import dumps_toml

__all__ = ["Sweep", "load_sweep", "parse_sweep"]

TOP_KEYS = ("base", "axes", "sweep")
SWEEP_KEYS = ("r", "batch_size", "max_points")
#: Points per batch (one Zarr chunk of every variable) unless ``[sweep] batch_size`` says: zarr
#: costs about 1 ms of CPU per chunk written, 10 chunks per batch, so 2048 points paid 3.4 us per
#: point for the store and 8192 pay 1.5 (the solver is 25 us). The solver works on pieces of at
#: most ``SOLVE_BATCH`` points whatever the batch (``_engine``).
DEFAULT_BATCH = 8192
#: The largest sweep accepted unless ``[sweep] max_points`` says more: 10^6 points is about
#: 10 s of quadrature at 10^5 solves/s, and a store of 2.6 GB with V and phi at 161 radii.
DEFAULT_MAX_POINTS = 1_000_000
#: Bytes per point in the store besides V and phi: four float64, status, method, nodes, done.
_SCALAR_BYTES = 4 * 8 + 1 + 1 + 4 + 1
#: Most radii a { linspace = [a, b, n] } output grid may hold (the axes are limited by max_points).
MAX_AXIS = 1_000_000


@dataclass(frozen=True)
class Sweep:
    """A validated sweep: base case, axes (dotted key -> values), r grid and batch size."""

    source: str
    base: Case
    base_text: str
    axes: dict[str, list[Any]]
    r: np.ndarray
    batch_size: int
    plan: Plan = field(repr=False)
    """Every point's model and method, as arrays in C order (the last axis varies fastest)."""
    inputs: tuple[tuple[str, str], ...] = ()
    """(path, SHA-256 of its bytes when loaded) of every table file a point reads."""

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(len(v) for v in self.axes.values())

    @property
    def size(self) -> int:
        return math.prod(self.shape)

    @property
    def methods(self) -> np.ndarray:
        """The method each point runs (``auto`` resolved), an array of names of ``shape``."""
        names = np.array([g.solver[0] for g in self.plan.groups], dtype=object)
        return names[self.plan.group_of]

    def model(self, index: tuple[int, ...]) -> Model:
        """The model of the point at ``index`` (one index per axis)."""
        flat = np.ravel_multi_index(index, self.shape)
        return self.plan.stack(int(self.plan.group_of[index]), np.array([flat])).stacked

    def spec_hash(self) -> str:
        """A hash of everything that determines the results and the store's layout, including
        the contents of every table file the points read (not only their paths)."""
        spec = {
            "base": _canonical(dict(self.base.data)),
            "axes": {k: _canonical(v) for k, v in self.axes.items()},
            "r": self.r.tolist(),
            "batch_size": self.batch_size,
            "inputs": [list(item) for item in self.inputs],
        }
        text = json.dumps(spec, sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()


def load_sweep(path: str | Path) -> Sweep:
    """Read and validate the sweep file at ``path`` (every point is validated)."""
    path = Path(path)
    data, _ = load_toml(path, "sweep file")
    return parse_sweep(data, source=str(path), base_dir=path.parent)


def parse_sweep(data: Mapping[str, Any], *, source: str, base_dir: Path) -> Sweep:
    """Validate parsed sweep TOML ``data``; relative paths are relative to ``base_dir``."""
    return _SweepParser(source, base_dir).parse(data)


class _SweepParser(Keys):
    """The case parser's error helpers (``fail``, ``bad``) applied to a sweep file."""

    def __init__(self, source: str, base_dir: Path):
        super().__init__(source)
        self.base_dir = base_dir
        self.max_points = DEFAULT_MAX_POINTS
        self.n_radii = 0
        self.base_case: Case | None = None

    def parse(self, data: Mapping[str, Any]) -> Sweep:
        for key in data:
            if key not in TOP_KEYS:
                raise self.fail(key, f"unknown key{did_you_mean(key, TOP_KEYS)}; "
                                f"a sweep file has: {', '.join(TOP_KEYS)}")
        base, base_text = self.base(data.get("base"))
        self.base_case = base
        options = data.get("sweep", {})
        if not isinstance(options, dict):
            raise self.bad("sweep", options, "a table [sweep]")
        for key in options:
            if key not in SWEEP_KEYS:
                raise self.fail(f"sweep.{key}", f"unknown key{did_you_mean(key, SWEEP_KEYS)}; "
                                f"[sweep] takes: {', '.join(SWEEP_KEYS)}")
        r = self.r_grid(options, base)
        batch = options.get("batch_size", DEFAULT_BATCH)
        if isinstance(batch, bool) or not isinstance(batch, int) or batch < 1:
            raise self.bad("sweep.batch_size", batch, "an integer >= 1")
        self.max_points = options.get("max_points", DEFAULT_MAX_POINTS)
        if (isinstance(self.max_points, bool) or not isinstance(self.max_points, int)
                or self.max_points < 1):
            raise self.bad("sweep.max_points", self.max_points, "an integer >= 1")
        self.n_radii = len(r)
        axes = self.axes(data.get("axes"))
        self.check_size("axes", math.prod(len(v) for v in axes.values()))
        plan = build_plan(axes, self.check_point, _resolve, _solver_key)
        inputs = tuple((path, _digest(path)) for path in plan.files)
        return Sweep(source=self.source, base=base, base_text=base_text, axes=axes, r=r,
                     batch_size=batch, plan=plan, inputs=inputs)

    def check_size(self, where: str, n: int) -> None:
        """Refuse more than ``max_points`` points before any of them is built."""
        if n <= self.max_points:
            return
        store = n * (2 * self.n_radii * 8 + _SCALAR_BYTES)
        raise self.fail(where, f"{n:,} points: a store of about {store / 1e9:.3g} GB (V and phi "
                        f"at {self.n_radii} radii) and at least {n / 1e5:.3g} s of solving at "
                        f"10^5 solves/s; more than [sweep] max_points = {self.max_points:,}: "
                        "raise max_points to run it")

    def base(self, value: Any) -> tuple[Case, str]:
        if value is None:
            raise self.fail("base", "missing; expected the path of a case file or a [base] table")
        if isinstance(value, str):
            path = Path(value)
            if not path.is_absolute():
                path = self.base_dir / path
            if not path.is_file():
                where = str(path) if str(path).isprintable() else repr(str(path))  # one line
                raise self.bad("base", value, f"an existing case file (looked for {where})")
            return load_case(path), load_toml(path, "case file")[1]
        if isinstance(value, dict):
            case = parse_case(value, source=f"{self.source} [base]", base_dir=self.base_dir)
            return case, dumps_toml(dict(case.data))
        raise self.bad("base", value, "the path of a case file or a [base] table")

    def axes(self, value: Any) -> dict[str, list[Any]]:
        if value is None:
            raise self.fail("axes", "missing table [axes]; expected at least one axis")
        if not isinstance(value, dict) or not value:
            raise self.bad("axes", value, "a table [axes] with at least one dotted key")
        flat: dict[str, Any] = {}
        _flatten(value, "", flat)
        axes = {}
        for key, spec in flat.items():
            where = f"axes.{key!r}"
            if "." not in key:
                raise self.bad(where, spec, "a dotted case key such as 'density.delta_phi'")
            if key.startswith("output."):
                raise self.fail(where, "the output grid of a sweep is [sweep] r, not an axis")
            axes[key] = self.values(where, spec)
        return axes

    def values(self, where: str, spec: Any, sized: bool = True) -> list[Any]:
        """An axis's values (or, with ``sized=False``, the r grid's, which max_points does not
        limit)."""
        if isinstance(spec, dict) and len(spec) == 1 and next(iter(spec)) in ("linspace",
                                                                                "logspace"):
            ((kind, args),) = spec.items()
            if (not isinstance(args, list) or len(args) != 3
                    or not all(_is_number(x) and _finite(x) for x in args[:2])
                    or isinstance(args[2], bool) or not isinstance(args[2], int) or args[2] < 1):
                raise self.bad(where, spec, f"{{ {kind} = [a, b, n] }} with finite numbers a, b "
                               "and an integer n >= 1")
            if sized:
                self.check_size(where, args[2])
            elif args[2] > MAX_AXIS:
                raise self.bad(where, spec, f"at most {MAX_AXIS:,} radii")
            fn = np.linspace if kind == "linspace" else np.logspace
            with np.errstate(over="ignore"):
                values = [float(x) for x in fn(float(args[0]), float(args[1]), args[2])]
            if not all(math.isfinite(v) for v in values):
                raise self.bad(where, spec, "values within the float range (10^a and 10^b < 1.8e308)")
        elif isinstance(spec, list):
            if sized:
                self.check_size(where, len(spec))
            if not spec or any(isinstance(v, dict | list) for v in spec):
                raise self.bad(where, spec, "a non-empty list of values, or "
                               "{ linspace = [a, b, n] } or { logspace = [a, b, n] }")
            values = list(spec)
        else:
            raise self.bad(where, spec, "a list of values, { linspace = [a, b, n] } or "
                           "{ logspace = [a, b, n] }")
        kinds = {"number" if _is_number(v) else type(v).__name__ for v in values}
        if len(kinds) > 1:
            raise self.bad(where, spec, "values of one type (all numbers or all strings)")
        if len(set(values)) != len(values):
            raise self.bad(where, spec, "distinct values (each is a coordinate)")
        if kinds == {"number"} and any(isinstance(v, float) for v in values):
            if not all(_finite(v) for v in values):
                raise self.bad(where, spec, "numbers within the float range")
            values = [float(v) for v in values]
        return values

    def r_grid(self, options: Mapping[str, Any], base: Case) -> np.ndarray:
        spec = options.get("r")
        if spec is None:
            out = base.output
            if out.r is not None:
                return np.asarray(out.r, dtype=float)
            if out.r_max is None:
                raise self.fail("sweep.r", "missing, and the base case sets no output r or "
                                "r_max; expected a list of radii or { linspace = [a, b, n] }")
            return np.linspace(0.0, out.r_max, out.n_points)
        if isinstance(spec, dict) and set(spec) == {"linspace"}:
            r = np.asarray(self.values("sweep.r", spec, sized=False), dtype=float)
        elif isinstance(spec, list) and spec and all(_is_number(v) and _finite(v) for v in spec):
            r = np.asarray(spec, dtype=float)
        else:
            raise self.bad("sweep.r", spec, "a list of radii or { linspace = [a, b, n] }")
        if not (np.all(np.isfinite(r)) and np.all(r >= 0.0) and np.all(np.diff(r) > 0.0)):
            raise self.bad("sweep.r", spec, "increasing radii >= 0 (grain diameters)")
        return r

    def check_point(self, values: Mapping[str, Any]) -> tuple[Case, str]:
        """The exact check of one point: its whole case, and the method it runs."""
        assert self.base_case is not None
        try:
            case = self.base_case.with_values(values)
        except CaseFileError as exc:
            raise self.point_error(values, exc) from None
        try:
            return case, _resolve(case, case.model)
        except ValueError as exc:
            raise self.point_error(values, exc) from None

    def point_error(self, values: Mapping[str, Any], exc: Exception) -> CaseFileError:
        where = ", ".join(f"{k} = {_show(v)}" for k, v in values.items())
        key = getattr(exc, "key", None)
        text = str(exc)
        # The base case's message starts with its own source; the point is what matters here.
        for prefix in (f"{self.source} [base]: ", ):
            text = text.removeprefix(prefix)
        return CaseFileError(f"{self.source}: axes at ({where}): {text}", file=self.source,
                             key=key)


def _resolve(case: Case, model: Model) -> str:
    """The method ``case``'s solver settings run on ``model``; ValueError if it cannot."""
    method = case.solver.method
    if method == AUTO:
        return select_method(model)[0]
    if method in METHODS:
        why = METHODS[method].unsupported(model)
        if why is not None:
            raise ValueError(f"method {method!r}: {why}")
    return method


def _solver_key(case: Case, method: str) -> tuple[Any, ...]:
    """(method, rtol, atol, sorted options): points with equal keys share a solver."""
    s = case.solver
    return (method, s.rtol, s.atol, tuple(sorted(s.options.items())))


def _digest(path: str) -> str:
    try:
        return hashlib.sha256(Path(path).read_bytes()).hexdigest()
    except OSError as exc:
        raise CaseFileError(f"{path}: cannot read the table file ({exc.strerror})",
                            file=path) from None


def _flatten(table: Mapping[str, Any], prefix: str, out: dict[str, Any]) -> None:
    """``density = { delta_phi = [...] }`` and ``"density.delta_phi" = [...]`` are one axis."""
    for key, value in table.items():
        dotted = f"{prefix}{key}"
        is_spec = isinstance(value, dict) and len(value) == 1 and next(iter(value)) in (
            "linspace", "logspace")
        if isinstance(value, dict) and value and not is_spec:  # {} is a bad axis, not a table
            _flatten(value, dotted + ".", out)
        else:
            if dotted in out:
                raise CaseFileError(f"axes: {dotted!r} is given twice", key=f"axes.{dotted}")
            out[dotted] = value


def _finite(v: int | float) -> bool:
    try:
        return math.isfinite(v)
    except OverflowError:  # an integer beyond the float range
        return False


def _is_number(v: Any) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool)


def _canonical(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _canonical(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_canonical(v) for v in value]
    if isinstance(value, float):
        return repr(value)
    return value


def iter_regions(shape: tuple[int, ...], batch_size: int) -> Iterator[tuple[slice, ...]]:
    """Rectangular blocks of at most ``batch_size`` points covering ``shape`` in C order.

    The trailing axes are taken whole while they fit, the next axis in runs of c, the leading
    ones one index at a time, so a block is also a Zarr chunk (see :func:`chunk_shape`).
    """
    chunks = chunk_shape(shape, batch_size)
    ranges = [range(0, n, c) for n, c in zip(shape, chunks, strict=True)]
    for starts in itertools.product(*ranges):
        yield tuple(slice(s, min(s + c, n)) for s, c, n in zip(starts, chunks, shape, strict=True))


def chunk_shape(shape: tuple[int, ...], batch_size: int) -> tuple[int, ...]:
    """The block shape of :func:`iter_regions`: (1, ..., 1, c, n_j, ..., n_k)."""
    chunks = list(shape)
    inner = 1
    for j in range(len(shape) - 1, -1, -1):
        if inner * shape[j] <= batch_size:
            inner *= shape[j]
            continue
        chunks[j] = max(1, batch_size // inner)
        for i in range(j):
            chunks[i] = 1
        break
    return tuple(chunks)
