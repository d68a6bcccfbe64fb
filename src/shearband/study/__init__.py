"""The study stage: parameter sweeps stored in Zarr (and netCDF), and fits to measured profiles.

Uses xarray, zarr, netCDF4 and dask.distributed (all in the base install); imported only by the
commands that use it, so the numpy-only path never loads them.
"""

from ._engine import SweepReport as SweepReport
from ._engine import available_cores as available_cores
from ._engine import run_sweep as run_sweep
from ._spec import Sweep as Sweep
from ._spec import load_sweep as load_sweep
from ._spec import parse_sweep as parse_sweep
