"""blas_limited: a call runs with one BLAS thread, the limit is restored, solve uses it."""

import os

import pytest
from threadpoolctl import threadpool_info, threadpool_limits

import shearband
from shearband.numerics._threads import blas_limited
from shearband.solvers import Analytic


def _blas_threads() -> list[int]:
    return [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"]


def test_one_thread_inside_then_restored():
    with threadpool_limits(limits=2, user_api="blas"):
        before = _blas_threads()
        assert before and all(n == 2 for n in before)
        assert blas_limited(_blas_threads) == [1] * len(before)
        assert _blas_threads() == before


def test_environment_sets_or_lifts_the_limit(monkeypatch):
    with threadpool_limits(limits=2, user_api="blas"):
        before = _blas_threads()
        monkeypatch.setenv("SHEARBAND_BLAS_THREADS", "0")
        assert blas_limited(_blas_threads) == before
        monkeypatch.setenv("SHEARBAND_BLAS_THREADS", "2")
        assert blas_limited(_blas_threads) == [2] * len(before)
        monkeypatch.setenv("SHEARBAND_BLAS_THREADS", "one")
        with pytest.raises(ValueError, match="SHEARBAND_BLAS_THREADS = 'one'"):
            blas_limited(_blas_threads)


@pytest.mark.parametrize("method", ["auto", "analytic"])
@pytest.mark.parametrize("dense", [True, False])
def test_solve_limits_blas_for_methods_that_use_it(cases_dir, monkeypatch, method, dense):
    """A method with dense linear algebra runs with one BLAS thread; one without (analytic,
    quadrature) runs directly, since the limit costs ~20 us per call: the pools stay as set."""
    seen = []
    original = Analytic.solve

    def recording(self, model, grid):
        seen.append(_blas_threads())
        return original(self, model, grid)

    monkeypatch.setattr(Analytic, "solve", recording)
    monkeypatch.setattr(Analytic, "dense_linear_algebra", dense)
    with threadpool_limits(limits=2, user_api="blas"):
        sol = shearband.solve(shearband.load_case(os.path.join(cases_dir, "uniform_3d.toml")),
                              method=method)
    assert sol.success and seen[0] and all(n == (1 if dense else 2) for n in seen[0])
