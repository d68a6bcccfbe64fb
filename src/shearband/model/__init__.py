"""The model stage: p0 laws, density profiles, kernels and the rate K(r)."""

from ._density import AbstractDensity as AbstractDensity
from ._density import CoupledDensity as CoupledDensity
from ._density import ExponentialDensity as ExponentialDensity
from ._density import GaussianDensity as GaussianDensity
from ._density import TableDensity as TableDensity
from ._density import UniformDensity as UniformDensity
from ._kernels import KERNELS as KERNELS
from ._kernels import kernel_nodes as kernel_nodes
from ._model import Model as Model
from ._p0 import AbstractP0Law as AbstractP0Law
from ._p0 import ConstantP0 as ConstantP0
from ._p0 import FreeVolumeP0 as FreeVolumeP0
from ._p0 import TableP0 as TableP0
