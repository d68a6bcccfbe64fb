"""The output stage: atomic files, profile tables, summaries and charts."""

from ._atomic import OutputSet as OutputSet
from ._atomic import atomic_path as atomic_path
from ._atomic import check_outdir as check_outdir
from ._atomic import output_set as output_set
from ._atomic import write_bytes as write_bytes
from ._atomic import write_json as write_json
from ._atomic import write_text as write_text
from ._forces import write_forces as write_forces
from ._profile import write_profile as write_profile
from ._relax import write_relax as write_relax
from ._simulation import npz_stream as npz_stream
from ._simulation import write_simulation as write_simulation
