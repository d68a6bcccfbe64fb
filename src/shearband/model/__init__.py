"""The model stage: p0 laws, density profiles, kernels and the rate K(r)."""

from ._density import (
    AbstractDensity as AbstractDensity,
    CoupledDensity as CoupledDensity,
    ExponentialDensity as ExponentialDensity,
    GaussianDensity as GaussianDensity,
    TableDensity as TableDensity,
    UniformDensity as UniformDensity,
)
from ._kernels import KERNELS as KERNELS, kernel_nodes as kernel_nodes
from ._model import Model as Model
from ._p0 import (
    AbstractP0Law as AbstractP0Law,
    ConstantP0 as ConstantP0,
    FreeVolumeP0 as FreeVolumeP0,
    TableP0 as TableP0,
)
