"""The output stage: atomic files, profile tables, summaries and charts."""

from ._atomic import (
    atomic_path as atomic_path,
    write_bytes as write_bytes,
    write_json as write_json,
    write_text as write_text,
)
from ._profile import write_profile as write_profile
from ._relax import write_relax as write_relax
