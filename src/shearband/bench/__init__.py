"""The benchmark stage: work-precision sweeps, convergence studies and the stability map.

The one per-method table of what to sweep is :data:`KNOBS` (``_knobs.py``); every registered
method is covered, with a tolerance sweep when it has no entry.
"""

from ._bench import BenchResult as BenchResult
from ._bench import run_bench as run_bench
from ._knobs import KNOBS as KNOBS
from ._knobs import Knob as Knob
from ._knobs import knob_for as knob_for
from ._knobs import numeric_order as numeric_order
from ._reference import Reference as Reference
from ._reference import reference_for as reference_for
from ._scenes import SCENES as SCENES
from ._scenes import Scene as Scene
from ._scenes import cases_dir as cases_dir
from ._work_precision import Point as Point
