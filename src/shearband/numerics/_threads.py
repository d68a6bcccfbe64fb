"""Small dense linear algebra runs with one BLAS thread.

The coupled solvers factor dense n x n systems with n = 33 to 257 collocation nodes. A BLAS
(OpenBLAS, MKL) thread pool cannot speed up a matrix that small, and when another process keeps
the cores busy its threads wait for each other: issue 11 measured a 130 x 130 Newton at 1.2 ms
alone and 108 ms beside one CPU-bound job on a 2-core machine. :func:`blas_limited` runs a call
with the BLAS pools of the process limited to ``SHEARBAND_BLAS_THREADS`` threads (default 1)
and restores them afterwards; ``SHEARBAND_BLAS_THREADS=0`` leaves BLAS alone.

threadpoolctl finds the loaded BLAS libraries by scanning the process (about 0.3 ms); the scan is
kept and redone only when modules were imported since, so a limited call costs about 10 us.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable
from typing import Any, TypeVar

__all__ = ["blas_limited", "blas_threads"]

T = TypeVar("T")

_controller: Any = None
_modules_seen = -1


def blas_threads() -> int:
    """The BLAS thread limit of :func:`blas_limited`: ``SHEARBAND_BLAS_THREADS`` or 1 (0: none)."""
    text = os.environ.get("SHEARBAND_BLAS_THREADS", "1")
    try:
        n = int(text)
    except ValueError:
        n = -1
    if n < 0:
        raise ValueError(f"SHEARBAND_BLAS_THREADS = {text!r}: expected an integer >= 0 "
                         "(0 leaves BLAS threading alone)")
    return n


def blas_limited(fn: Callable[..., T], *args: Any, **kwargs: Any) -> T:
    """``fn(*args, **kwargs)`` with at most :func:`blas_threads` BLAS threads."""
    global _controller, _modules_seen
    limit = blas_threads()
    if limit == 0:
        return fn(*args, **kwargs)
    if _controller is None or len(sys.modules) != _modules_seen:
        from threadpoolctl import ThreadpoolController

        _controller = ThreadpoolController()
        _modules_seen = len(sys.modules)
    with _controller.limit(limits=limit, user_api="blas"):
        return fn(*args, **kwargs)
