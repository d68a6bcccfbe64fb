"""Shared test setup: floating-point errors raise, JAX in float64, a seeded generator."""

import os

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
