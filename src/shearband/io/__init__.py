"""The output stage: atomic files, profile tables, summaries and charts."""

from ._atomic import atomic_path as atomic_path
from ._atomic import write_bytes as write_bytes
from ._atomic import write_json as write_json
from ._atomic import write_text as write_text
from ._profile import write_profile as write_profile
