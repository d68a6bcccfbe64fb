"""Solved cases shared by the force tests (each solve is cheap; cached per session)."""

import functools
import os

import shearband as sb

CASES = os.path.join(os.path.dirname(__file__), os.pardir, os.pardir, "cases")


@functools.cache
def solved(name: str, method: str | None = None):
    case = sb.load_case(os.path.join(CASES, f"{name}.toml"))
    return case, sb.solve(case, method=method)


def uniform_case(dimension: float, p0: float, method: str = "analytic"):
    data = {"model": {"dimension": dimension, "kernel": "flat"},
            "p0": {"law": "constant", "value": p0}, "solver": {"method": method}}
    case = sb.parse_case(data, source=f"uniform D={dimension} p0={p0}", base_dir=None)
    return case, sb.solve(case)

