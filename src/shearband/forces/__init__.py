"""Wall-force statistics of a solved profile: the force PDF, the power spectrum, layer sums, and a
stochastic simulation of the telegraph signal that checks both (paper section 3)."""

from ._layers import LAYER_TAIL as LAYER_TAIL
from ._layers import Layers as Layers
from ._layers import check_force_range as check_force_range
from ._layers import compare_sum_integral as compare_sum_integral
from ._layers import layers as layers
from ._pdf import ForcePDF as ForcePDF
from ._pdf import force_pdf as force_pdf
from ._pdf import rho_of_force as rho_of_force
from ._simulate import Simulation as Simulation
from ._simulate import check_simulation as check_simulation
from ._simulate import estimate_simulation as estimate_simulation
from ._simulate import sampled_spectrum as sampled_spectrum
from ._simulate import sampled_telegraph as sampled_telegraph
from ._simulate import simulate as simulate
from ._spectrum import PULSES as PULSES
from ._spectrum import Spectrum as Spectrum
from ._spectrum import fixed_pulse_spectrum as fixed_pulse_spectrum
from ._spectrum import one_sided_from_paper as one_sided_from_paper
from ._spectrum import paper_from_one_sided as paper_from_one_sided
from ._spectrum import spectrum as spectrum
from ._spectrum import spectrum_limits as spectrum_limits
from ._spectrum import telegraph_spectrum as telegraph_spectrum
from ._stats import ForceStatistics as ForceStatistics
from ._stats import force_statistics as force_statistics
