"""The :class:`Case` and its two constructors: :func:`load_case` (a file) and :func:`parse_case`."""

from __future__ import annotations

import copy
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .._text import load_toml
from ..errors import CaseFileError, did_you_mean
from ..model import Model
from ..solvers import OutputGrid
from . import _sections as sections
from ._keys import Keys
from ._sections import SECTIONS, SolverSettings, TransientSettings

__all__ = ["Case", "load_case", "parse_case"]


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
    """Read and validate the case file at ``path``. Relative table paths are relative to it.

    The file is read by :func:`shearband._text.read_text`: UTF-8 (a byte-order mark is
    accepted), at most ``SHEARBAND_MAX_INPUT_BYTES`` bytes (64 MiB by default).
    """
    path = Path(path)
    data, _ = load_toml(path, "case file")
    return parse_case(data, source=str(path), base_dir=path.parent)


def parse_case(data: Mapping[str, Any], *, source: str, base_dir: Path | None) -> Case:
    """Validate parsed TOML tables ``data`` into a :class:`Case`.

    ``base_dir`` resolves relative table paths; with None they must already be absolute or
    relative to the working directory. The sections are read in dependency order: the density
    needs the p0 law (a constant p0 needs no density), the transient scene the density and the
    solver's memory budget.
    """
    keys = Keys(source)
    keys.check_depth(data)
    data = copy.deepcopy(dict(data))
    for name in data:
        if name not in SECTIONS:
            raise keys.fail(name, f"unknown table{did_you_mean(name, SECTIONS)}; a case has: {', '.join(SECTIONS)}")
    dimension, kernel = sections.dimension_and_kernel(keys, keys.table(data, "model", required=True))
    p0 = sections.p0_law(keys, keys.table(data, "p0", required=True), base_dir)
    density = sections.density(keys, keys.table(data, "density", required=not p0.is_constant), base_dir)
    sections.check_range(keys, p0, density)
    model = Model(dimension=dimension, kernel=kernel, p0=p0, density=density)
    solver = sections.solver(keys, keys.table(data, "solver", required=False), model)
    output = sections.output(keys, keys.table(data, "output", required=False))
    transient = None
    if "transient" in data:
        transient = sections.transient(keys, keys.table(data, "transient", required=False), density,
                                       solver.max_memory)
    return Case(model=model, solver=solver, output=output, source=source, data=data, transient=transient)
