"""The benchmark scenes: case files of ``cases/``, some with a value changed."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .._case import Case, load_case

__all__ = ["SCENES", "Scene", "cases_dir"]


@dataclass(frozen=True)
class Scene:
    """A named benchmark scene: ``case`` (a file name in the cases directory) with ``values``
    replaced (dotted keys, as :meth:`~shearband.Case.with_values`)."""

    name: str
    title: str
    case: str
    values: Mapping[str, Any] = field(default_factory=dict)

    def load(self, directory: Path) -> Case | None:
        """The case, or None when its file does not exist (yet)."""
        path = directory / self.case
        if not path.is_file():
            return None
        case = load_case(path)
        return case.with_values(self.values) if self.values else case


SCENES: dict[str, Scene] = {s.name: s for s in (
    Scene("uniform_2d", "uniform 2-D, p0 = 0.7, flat", "uniform_2d.toml"),
    Scene("uniform_3d", "uniform 3-D, p0 = 0.99 (wide band), flat", "uniform_3d.toml"),
    Scene("prescribed_3d_flat", "prescribed exponential phi, 3-D, flat", "dilatancy_exponential_3d.toml"),
    Scene("prescribed_3d_hemisphere", "prescribed exponential phi, 3-D, hemisphere",
          "dilatancy_exponential_3d.toml", {"model.kernel": "hemisphere"}),
    Scene("prescribed_2d_hemisphere", "prescribed Gaussian phi, 2-D, hemisphere",
          "dilatancy_gaussian_2d_hemisphere.toml"),
    Scene("coupled_3d", "coupled density, 3-D, flat", "dilatancy_coupled_3d.toml"),
    Scene("coupled_3d_smoothed", "coupled density with smoothing, 3-D, hemisphere",
          "dilatancy_coupled_smoothed_3d.toml"),
    Scene("coupled_2d_smoothed", "coupled density with smoothing, 2-D, flat",
          "dilatancy_coupled_smoothed_2d.toml"),
)}


def cases_dir() -> Path:
    """``./cases`` when it exists, else the repository's ``cases/`` next to ``src/``."""
    here = Path("cases")
    if here.is_dir():
        return here
    return Path(__file__).resolve().parents[3] / "cases"
