"""Shared test setup: floating-point errors raise, JAX in float64, a seeded generator."""

import os

# One BLAS thread, set before numpy loads OpenBLAS: on the shared 2-core machine a threaded
# dense LU of 256 x 256 (the implicit py-pde steps) is ~200x slower than a serial one.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np
import pytest

os.environ.setdefault("JAX_ENABLE_X64", "1")

CASES = os.path.join(os.path.dirname(__file__), os.pardir, "cases")


@pytest.fixture(autouse=True)
def _fp_errors():
    """Overflow, division by zero and invalid operations raise (underflow is fine)."""
    with np.errstate(all="raise", under="ignore"):
        yield


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20261213)


@pytest.fixture
def cases_dir() -> str:
    return os.path.abspath(CASES)
