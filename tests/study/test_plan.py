"""The sweep plan: models and methods built from axes equal those of one Case per point."""

import dataclasses
import itertools
import os

import numpy as np
import pytest

import shearband
from shearband._case import Case
from shearband.errors import CaseFileError
from shearband.model import ConstantP0, FreeVolumeP0
from shearband.solvers import METHODS, select_method
from shearband.study import _plan as plan_module
from shearband.study import load_sweep
from shearband.study._spec import _resolve

MIXED = """
    [axes]
    "density.profile" = ["exponential", "gaussian"]
    "density.delta_phi" = [0.0, 0.01, 0.03]
    "model.kernel" = ["flat", "hemisphere"]
    "p0.p0_ref" = [0.98, 0.99]
    "density.length" = [0.5, 4.0]
    [sweep]
    r = [0.0, 2.0, 8.0]
    """


def _per_point(sweep):
    """(index, values, case, method) of every point, the slow way: one Case per point."""
    for idx in itertools.product(*(range(n) for n in sweep.shape)):
        values = {k: v[i] for (k, v), i in zip(sweep.axes.items(), idx, strict=True)}
        case = sweep.base.with_values(values)
        yield idx, values, case, _resolve(case, case.model)


def _assert_plan_matches(sweep):
    for idx, values, case, method in _per_point(sweep):
        assert sweep.model(idx) == case.model, values
        assert sweep.methods[idx] == method, values
        assert tuple(sweep.plan.phi_range[idx]) == case.model.density.phi_range(), values


def test_models_and_methods_equal_one_case_per_point(write_sweep):
    sweep = load_sweep(write_sweep(MIXED))
    assert sweep.shape == (2, 3, 2, 2, 2)
    _assert_plan_matches(sweep)
    assert set(sweep.methods.ravel()) == {"analytic", "quadrature"}  # delta_phi = 0: uniform


def test_one_case_per_combination_of_the_non_numeric_axes(write_sweep, monkeypatch):
    calls = []
    original = Case.with_values
    monkeypatch.setattr(Case, "with_values", lambda self, v: calls.append(v) or original(self, v))
    sweep = load_sweep(write_sweep("""
        [axes]
        "p0.p0_ref" = { linspace = [0.98, 0.995, 20] }
        "model.kernel" = ["flat", "hemisphere"]
        "density.delta_phi" = { linspace = [0.001, 0.03, 25] }
        "density.length" = { logspace = [-0.5, 1.5, 30] }
        """))
    assert sweep.size == 30000
    assert len(calls) == 2 and [c["model.kernel"] for c in calls] == ["flat", "hemisphere"]
    assert sweep.model((7, 1, 3, 29)) == sweep.base.with_values(
        {k: v[i] for (k, v), i in zip(sweep.axes.items(), (7, 1, 3, 29), strict=True)}).model


def test_array_checks_are_a_filter_the_exact_check_overrides(write_sweep, monkeypatch):
    # Array checks that flag every point: each is then checked exactly and planned from its case.
    monkeypatch.setattr(plan_module, "in_range", lambda section, key, value, numbers:
                        np.zeros(np.shape(value), dtype=bool))
    _assert_plan_matches(load_sweep(write_sweep(MIXED)))


@pytest.mark.parametrize(("body", "where"), [
    # Only the combination is invalid: delta_phi = 0.605 needs phi_inf > 0.605.
    ('"density.phi_inf" = [0.61, 0.6]\n"density.delta_phi" = [0.0, 0.605]\n'
     '"p0.phi_max" = [0.64, 0.7]\n',
     "density.phi_inf = 0.6, density.delta_phi = 0.605, p0.phi_max = 0.64"),
    # phi_ref (not swept) must stay below the swept phi_max.
    ('"density.length" = [1.0, 2.0]\n"p0.phi_max" = [0.64, 0.6]\n',
     "density.length = 1.0, p0.phi_max = 0.6"),
    # The packing fraction against the free-volume domain, across sections.
    ('"p0.phi_max" = [0.64, 0.62]\n"density.phi_inf" = [0.6, 0.63]\n',
     "p0.phi_max = 0.62, density.phi_inf = 0.63"),
    # A method that cannot run some points (analytic needs a uniform packing).
    ('"solver.method" = ["analytic"]\n"density.delta_phi" = [0.0, 0.01]\n',
     "solver.method = 'analytic', density.delta_phi = 0.01"),
])
def test_first_invalid_point_in_c_order_with_the_parser_message(write_sweep, body, where):
    with pytest.raises(CaseFileError) as info:
        load_sweep(write_sweep("[axes]\n" + body))
    message = str(info.value)
    assert f"axes at ({where})" in message and "\n" not in message


def test_method_choice_ignores_the_p0_numbers(cases_dir):
    # The plan resolves methods once per density; that is exact only while no method's
    # `unsupported` (nor `auto`) reads the numbers of the p0 law.
    alternatives = {FreeVolumeP0: [{"p0_ref": p} for p in (1e-6, 0.5, 0.999999)]
                    + [{"phi_ref": 0.2, "phi_max": 0.99}],
                    ConstantP0: [{"value": v} for v in (1e-6, 0.5, 0.999999)]}
    seen = 0
    for name in sorted(os.listdir(cases_dir)):
        if not name.endswith(".toml"):
            continue
        model = shearband.load_case(os.path.join(cases_dir, name)).model
        for changes in alternatives.get(type(model.p0), []):
            other = dataclasses.replace(model, p0=dataclasses.replace(model.p0, **changes))
            for cls in METHODS.values():
                assert cls.unsupported(other) == cls.unsupported(model), (name, cls.name)
            try:
                expected = select_method(model)[0]
            except ValueError:
                expected = None
            try:
                got = select_method(other)[0]
            except ValueError:
                got = None
            assert got == expected, name
            seen += 1
    assert seen >= 20
