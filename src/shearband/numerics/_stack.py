"""Stacks of models: B scenes that differ only in numbers, held as one :class:`Model`.

The p0 laws and densities are frozen dataclasses whose formulas broadcast, so a law whose
parameters are arrays of shape (B, 1, 1) evaluates B laws at once on arrays of shape (B, m, k)
(B scenes, m radii, k kernel nodes). A stack is valid when the models share the dimension, the
kernel and the law and density types, and every non-numeric field (a table) is equal.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..model import Model

__all__ = ["ModelStack", "make_stack", "stack_key", "stack_models", "take"]


def stack_key(model: Model) -> tuple[Any, ...]:
    """Models with equal keys can be stacked (tables must also be equal; see stack_models)."""
    return (model.dimension, model.kernel, type(model.p0), type(model.density))


def _stack_part(parts: Sequence[Any]) -> Any | None:
    """One law or density whose varying numeric fields are (B, 1, 1) arrays; None if impossible."""
    first = parts[0]
    if not dataclasses.is_dataclass(first) or any(type(p) is not type(first) for p in parts):
        return None
    changes: dict[str, np.ndarray] = {}
    for f in dataclasses.fields(first):
        if not f.init:
            continue
        values = [getattr(p, f.name) for p in parts]
        if len(set(map(id, values))) == 1 or values.count(values[0]) == len(values):
            continue
        if not {type(v) for v in values} <= {float, int}:  # numbers only (bool is not int here)
            return None
        changes[f.name] = np.array(values, dtype=float).reshape(-1, 1, 1)
    return dataclasses.replace(first, **changes) if changes else first


def stack_models(models: Sequence[Model]) -> Model | None:
    """One model holding ``models`` (parameters of shape (B, 1, 1)), or None if they differ in
    anything but numbers. A single model, or models that are all equal, come back unchanged
    (scalar parameters broadcast against any B).
    """
    if isinstance(models, ModelStack):
        return models.stacked
    if not models:
        raise ValueError("stack_models: no models")
    key = stack_key(models[0])
    if any(stack_key(m) != key for m in models):
        return None
    p0 = _stack_part([m.p0 for m in models])
    density = _stack_part([m.density for m in models])
    if p0 is None or density is None:
        return None
    return dataclasses.replace(models[0], p0=p0, density=density)


def _take_part(part: Any, rows: np.ndarray | slice) -> Any:
    changes = {
        f.name: getattr(part, f.name)[rows]
        for f in dataclasses.fields(part)
        if f.init and isinstance(getattr(part, f.name), np.ndarray)
    }
    return dataclasses.replace(part, **changes) if changes else part


def take(model: Model, rows: np.ndarray | slice) -> Model:
    """The sub-stack of ``model`` at ``rows`` (an index, a boolean mask or a slice along B)."""
    return dataclasses.replace(
        model, p0=_take_part(model.p0, rows), density=_take_part(model.density, rows)
    )


@dataclass(frozen=True, eq=False)
class ModelStack(Sequence[Model]):
    """B stackable models held as one stacked model: a sequence whose items are rebuilt on
    demand (with the same Python floats they were stacked from).

    Cheap to pickle (a few arrays instead of B objects), which is how a sweep ships its batches
    to Dask workers; ``quadrature.solve_batch`` uses ``stacked`` and ``phi_ranges`` directly.
    """

    stacked: Model
    phi_ranges: np.ndarray
    """(B, 2): each model's smallest and largest packing fraction."""

    def __len__(self) -> int:
        return len(self.phi_ranges)

    def __getitem__(self, i: int) -> Model:  # type: ignore[override]
        if not isinstance(i, int | np.integer):
            raise TypeError("ModelStack indices are integers")
        if not -len(self) <= i < len(self):
            raise IndexError(i)

        def one(part: Any) -> Any:
            changes = {f.name: float(getattr(part, f.name)[i, 0, 0])
                       for f in dataclasses.fields(part)
                       if f.init and isinstance(getattr(part, f.name), np.ndarray)}
            return dataclasses.replace(part, **changes) if changes else part

        m = self.stacked
        return dataclasses.replace(m, p0=one(m.p0), density=one(m.density))


def make_stack(models: Sequence[Model]) -> ModelStack | None:
    """``models`` as a :class:`ModelStack`, or None when they cannot be stacked."""
    stacked = stack_models(models)
    if stacked is None:
        return None
    ranges = np.array([m.density.phi_range() for m in models], dtype=float).reshape(-1, 2)
    return ModelStack(stacked=stacked, phi_ranges=ranges)
