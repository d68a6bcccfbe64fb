"""A sweep's plan: every point's model and method as arrays, never as one ``Case`` per point.

The axes are of two kinds:

- **numeric** axes vary a number of the p0 law or the density (a key of
  :data:`shearband._ranges.RANGES`, such as ``p0.p0_ref`` or ``density.delta_phi``). They are
  checked whole, as arrays, against those ranges and the p0 law's domain;
- **structural** axes are all the others (strings, D, solver settings). Their product, the
  *combos*, is validated as cases: one ``Case.with_values`` per combo, at the first value of
  every numeric axis. That case is the combo's *template*.

A point's model is its combo's template with the numbers of its numeric axes put in, so a batch
of points is built directly as one stacked model (:meth:`Plan.stack`). The method a point runs
(``auto`` resolved, or the named one checked by ``unsupported``) is resolved once per distinct
density of a combo: method choice reads the p0 law's type, never its numbers
(``tests/study/test_plan.py`` checks that on every registered method).

Points the array checks flag are then checked exactly, one by one, in C order, by the case
parser and the method resolution; the first that fails is the sweep's error, with the parser's
message. The array checks are a filter: too strict costs time, never a wrong verdict.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from .._case import Case
from .._ranges import RANGES, in_range, phi_inside
from ..errors import CaseFileError
from ..model import Model
from ..numerics._stack import ModelStack
from ..solvers import AUTO

__all__ = ["Group", "Plan", "build_plan"]

#: check(values) -> (case, method): the exact check of one point (raises CaseFileError).
Check = Callable[[Mapping[str, Any]], tuple[Case, str]]
#: resolve(case, model) -> method: the method a point runs (raises ValueError).
Resolve = Callable[[Case, Model], str]


@dataclass(frozen=True)
class Group:
    """The points of one combo that run one method: one ``solve_batch`` call per batch."""

    solver: tuple[Any, ...]
    """(method, rtol, atol, sorted options)."""
    model: Model
    """The combo's template model; its numeric-axis numbers are replaced per point."""
    auto: bool = False
    """The method was chosen by ``auto``: a failed point runs the rest of its fallback chain."""


@dataclass(frozen=True, eq=False)
class Plan:
    """Every point of a sweep of shape ``shape`` (C order), as arrays of that shape."""

    shape: tuple[int, ...]
    numeric: tuple[tuple[int, str, str], ...]
    """(axis position, section, field) of each numeric axis."""
    values: tuple[np.ndarray, ...]
    """The values of each numeric axis, as floats."""
    groups: tuple[Group, ...]
    group_of: np.ndarray
    """(shape) int32: each point's index in ``groups``."""
    phi_range: np.ndarray
    """(shape + (2,)): each point's smallest and largest packing fraction."""
    files: tuple[str, ...]
    """Every table file a point reads."""

    def stack(self, group: int, flat: np.ndarray) -> ModelStack:
        """The points ``flat`` (flat indices, all of ``group``) as one stacked model.

        A number equal at every point stays a Python float, one that varies becomes a (B, 1, 1)
        array: the stack :func:`~shearband.numerics._stack.stack_models` makes of their models.
        """
        template = self.groups[group].model
        index = np.unravel_index(flat, self.shape)
        changes: dict[str, dict[str, Any]] = {"p0": {}, "density": {}}
        for (pos, section, name), values in zip(self.numeric, self.values, strict=True):
            v = values[index[pos]]
            changes[section][name] = float(v[0]) if np.all(v == v[0]) else v.reshape(-1, 1, 1)
        parts = {section: dataclasses.replace(getattr(template, section), **c)
                 for section, c in changes.items() if c}
        stacked = dataclasses.replace(template, **parts) if parts else template
        ranges = self.phi_range.reshape(-1, 2)[flat]
        return ModelStack(stacked=stacked, phi_ranges=ranges)


def numeric_axis(key: str, values: Sequence[Any]) -> tuple[str, str, np.ndarray] | None:
    """(section, field, float values) when ``key`` is a numeric axis, else None."""
    section, _, name = key.partition(".")
    if (section, name) not in RANGES:
        return None
    if not all(isinstance(v, int | float) and not isinstance(v, bool) for v in values):
        return None
    try:
        return section, name, np.array(values, dtype=float)
    except OverflowError:  # an integer beyond float range: the parser says what it makes of it
        return None


def build_plan(axes: Mapping[str, list[Any]], check: Check, resolve: Resolve,
               solver_key: Callable[[Case, str], tuple[Any, ...]]) -> Plan:
    """Validate every point of ``axes`` and plan it (see the module docstring)."""
    keys = list(axes)
    shape = tuple(len(v) for v in axes.values())
    numeric: list[tuple[int, str, str]] = []
    values: list[np.ndarray] = []
    for pos, key in enumerate(keys):
        found = numeric_axis(key, axes[key])
        if found is not None:
            numeric.append((pos, found[0], found[1]))
            values.append(found[2])
    num_pos = [pos for pos, _, _ in numeric]
    struct_pos = [pos for pos in range(len(keys)) if pos not in num_pos]
    n_shape = tuple(shape[p] for p in num_pos)
    s_shape = tuple(shape[p] for p in struct_pos)
    n_combos = math.prod(s_shape)

    group_of = np.full((n_combos, *n_shape), -1, dtype=np.int32)
    ranges = np.full((n_combos, *n_shape, 2), np.nan)
    flagged = np.zeros((n_combos, *n_shape), dtype=bool)
    groups: dict[tuple[int, str], int] = {}
    group_list: list[Group] = []
    files: set[str] = set()

    def group_id(combo: int, case: Case, method: str) -> int:
        if (combo, method) not in groups:
            groups[(combo, method)] = len(group_list)
            group_list.append(Group(solver=solver_key(case, method), model=case.model,
                                    auto=case.solver.method == AUTO))
        return groups[(combo, method)]

    first = {keys[p]: axes[keys[p]][0] for p in num_pos}
    for combo, struct in enumerate(itertools.product(*(axes[keys[p]] for p in struct_pos))):
        point = dict(zip((keys[p] for p in struct_pos), struct, strict=True)) | first
        try:
            case, _ = check({k: point[k] for k in keys})
        except CaseFileError:
            flagged[combo] = True  # its first point fails the exact check below
            continue
        files.update(_table_files(case))
        ok, lo_hi, methods = _check_combo(case, numeric, values, n_shape, resolve)
        flagged[combo] = ~ok
        ranges[combo] = lo_hi
        ids = np.array([-1 if m is None else group_id(combo, case, m) for m in methods[0]],
                       dtype=np.int32)
        group_of[combo] = ids[methods[1]]

    # The combo-major arrays, with the axes back in file order.
    order = [*struct_pos, *num_pos]
    perm = [order.index(p) for p in range(len(keys))]
    group_of = group_of.reshape(*s_shape, *n_shape).transpose(perm)
    ranges = ranges.reshape(*s_shape, *n_shape, 2).transpose([*perm, len(keys)])
    flagged = flagged.reshape(*s_shape, *n_shape).transpose(perm)
    group_of, ranges = np.ascontiguousarray(group_of), np.ascontiguousarray(ranges)
    for flat in np.flatnonzero(flagged):
        idx = np.unravel_index(flat, shape)
        point = {k: axes[k][i] for k, i in zip(keys, idx, strict=True)}
        case, method = check(point)  # the sweep's error, when this point is invalid
        # Valid after all (the array checks are stricter than the parser): plan it exactly.
        combo = int(np.ravel_multi_index([idx[p] for p in struct_pos], s_shape)) if s_shape else 0
        files.update(_table_files(case))
        group_of[idx] = group_id(combo, case, method)
        ranges[idx] = case.model.density.phi_range()
    return Plan(shape=shape, numeric=tuple(numeric), values=tuple(values),
                groups=tuple(group_list), group_of=group_of, phi_range=ranges,
                files=tuple(sorted(files)))


def _check_combo(case: Case, numeric: list[tuple[int, str, str]], values: list[np.ndarray],
                 n_shape: tuple[int, ...], resolve: Resolve):
    """The array checks of one combo's numeric sub-grid (shape ``n_shape``).

    Returns the mask of points that pass, their phi ranges (n_shape + (2,)), and the methods as
    (distinct names or None for "cannot run", index of each point into those names).
    """
    model = case.model
    k = len(numeric)

    def along(j: int) -> np.ndarray:  # axis j's values, shaped to broadcast over the sub-grid
        return values[j].reshape([-1 if i == j else 1 for i in range(k)])

    numbers = {section: {f.name: getattr(getattr(model, section), f.name)
                         for f in dataclasses.fields(getattr(model, section)) if f.init}
               for section in ("p0", "density")}
    for j, (_, section, name) in enumerate(numeric):
        numbers[section][name] = along(j)
    # Every number the case gives for the law and the density, not only the axes: a fixed one
    # may have its bound on an axis (phi_ref < phi_max with phi_max swept).
    ok = np.ones(n_shape, dtype=bool)
    swept = {(section, name) for _, section, name in numeric}
    for (section, name) in RANGES:
        table = case.data.get(section)
        given = (section, name) in swept or (isinstance(table, dict) and name in table)
        if given and name in numbers[section]:
            ok &= in_range(section, name, np.asarray(numbers[section][name]), numbers[section])

    # Per distinct density: its phi range and the method (method choice ignores p0 numbers).
    dens = [j for j, (_, section, _) in enumerate(numeric) if section == "density"]
    d_shape = tuple(len(values[j]) for j in dens)
    lo_hi = np.empty((*d_shape, 2))
    names: list[str | None] = []
    which = np.empty(d_shape, dtype=np.int64)
    for d_idx in itertools.product(*(range(n) for n in d_shape)):
        changes = {numeric[j][2]: float(values[j][i]) for j, i in zip(dens, d_idx, strict=True)}
        density = dataclasses.replace(model.density, **changes) if changes else model.density
        try:
            lo_hi[d_idx] = density.phi_range()
            method: str | None = resolve(case, dataclasses.replace(model, density=density))
        except (ArithmeticError, ValueError):
            method = None
        if method not in names:
            names.append(method)
        which[d_idx] = names.index(method)
    expand = [n_shape[j] if j in dens else 1 for j in range(k)]
    lo_hi = np.broadcast_to(lo_hi.reshape(*expand, 2), (*n_shape, 2))
    which = np.broadcast_to(which.reshape(expand), n_shape)
    p0 = model.p0
    p0_changes = {name: numbers["p0"][name] for _, section, name in numeric if section == "p0"}
    if p0_changes:
        p0 = dataclasses.replace(p0, **p0_changes)
    ok &= phi_inside(p0, lo_hi[..., 0], lo_hi[..., 1])
    ok &= np.array([n is not None for n in names])[which]
    return ok, lo_hi, (names, which)


def _table_files(case: Case) -> list[str]:
    """The table files ``case`` reads (p0 law and density tables), as resolved paths."""
    out = []
    for section, kind in (("p0", "law"), ("density", "profile")):
        table = case.data.get(section)
        if isinstance(table, dict) and table.get(kind) == "table":
            out.append(str(table["file"]))
    return out
