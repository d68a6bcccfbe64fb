"""Case files: TOML in, a validated :class:`Case` out (stage 1 of the pipeline).

Validation is strict and happens before any solve: an unknown key, a wrong type, a value out of
range, an unusable table or a size beyond its limit is a :class:`~shearband.errors.CaseFileError`
whose one-line message names the file, the dotted key, the value and what was expected.

- ``_load``: :class:`Case`, :func:`load_case` and :func:`parse_case`, which reads the sections in order;
- ``_sections``: one function per table (model, p0, density, solver, output, transient);
- ``_keys``: the key-checking helpers every section (and a sweep file) shares;
- ``_tables``: the CSV tables of ``p0.file`` and ``density.file``.
"""

from ._load import Case as Case
from ._load import load_case as load_case
from ._load import parse_case as parse_case
from ._sections import DENSITY_KEYS as DENSITY_KEYS
from ._sections import P0_KEYS as P0_KEYS
from ._sections import SolverSettings as SolverSettings
from ._sections import TransientSettings as TransientSettings

__all__ = ["DENSITY_KEYS", "P0_KEYS", "Case", "SolverSettings", "TransientSettings", "load_case", "parse_case"]
