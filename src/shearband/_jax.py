"""Lazy access to JAX with float64 on. Import this only inside functions that need JAX, so that a
numpy-only path (``analytic``, ``quadrature``) never imports jax.
"""

from __future__ import annotations

import functools
from typing import Any

__all__ = ["jax_modules"]


@functools.cache
def jax_modules() -> tuple[Any, Any]:
    """``(jax, jax.numpy)`` with ``jax_enable_x64`` set: every JAX method computes in float64."""
    import jax

    jax.config.update("jax_enable_x64", True)
    import jax.numpy as jnp

    return jax, jnp
