"""The range table and the case parser give the same verdict on every number they both check.

A sweep checks its numeric axes as arrays against ``_ranges`` (through the plan's array checks)
and trusts them for every point they accept, so a value the parser rejects but the table
accepts would be a silently wrong sweep. Probed at and beside every bound, one key at a time
and in the pairs whose bounds depend on each other.
"""

import itertools
import math
import os

import numpy as np
import pytest

import shearband
from shearband._ranges import RANGES
from shearband.errors import CaseFileError
from shearband.study._plan import _check_combo
from shearband.study._spec import _resolve

CASE_OF = {"p0": "dilatancy_exponential_3d.toml", "density": "dilatancy_exponential_3d.toml"}
CASE_OF_KEY = {"p0.value": "uniform_3d.toml", "density.rate_scale": "dilatancy_coupled_3d.toml",
               "density.smoothing": "dilatancy_coupled_3d.toml"}


def _probes(*bounds: float) -> list[float]:
    """Each bound and its two float neighbours, plus values far outside and non-finite ones."""
    out = {-1.0, 0.5, 2.0, 1e308, -1e308, math.inf, -math.inf}
    for b in bounds:
        if math.isfinite(b):
            out.update({b, math.nextafter(b, -math.inf), math.nextafter(b, math.inf)})
    return [*sorted(out), math.nan]


def _verdicts(case, keys, grids):
    """(array-check verdicts, parser verdicts) on the product of ``grids`` for ``keys``."""
    numeric = [(j, *key.split(".")) for j, key in enumerate(keys)]
    values = [np.array(g, dtype=float) for g in grids]
    ok, _, _ = _check_combo(case, numeric, values, tuple(len(g) for g in grids), _resolve)
    exact = np.zeros(ok.shape, dtype=bool)
    for idx in itertools.product(*(range(len(g)) for g in grids)):
        point = {k: g[i] for k, g, i in zip(keys, grids, idx, strict=True)}
        try:
            c = case.with_values(point)
            _resolve(c, c.model)
        except (CaseFileError, ValueError):
            continue
        exact[idx] = True
    return ok, exact


@pytest.mark.parametrize(("section", "key"), sorted(RANGES))
def test_one_key_at_a_time(cases_dir, section, key):
    dotted = f"{section}.{key}"
    case = shearband.load_case(os.path.join(cases_dir, CASE_OF_KEY.get(dotted, CASE_OF[section])))
    table = getattr(case.model, section)
    rule = RANGES[(section, key)]
    bounds = [getattr(table, b) if isinstance(b, str) else b for b in (rule.lo, rule.hi)]
    # The bounds of the other numbers that depend on this one (phi_ref < phi_max, ...).
    bounds += [getattr(table, f) for (s, f), r in RANGES.items() if s == section
               and key in (r.lo, r.hi) and hasattr(table, f)]
    ok, exact = _verdicts(case, [dotted], [_probes(*bounds)])
    assert exact.any() and not exact.all()  # the probes straddle the range
    assert np.array_equal(ok, exact), dotted


@pytest.mark.parametrize(("keys", "grids"), [
    (["density.phi_inf", "density.delta_phi"],
     [_probes(0.3, 0.6), [0.0, 0.3, math.nextafter(0.3, 1.0), 0.599, 0.6, 0.61]]),
    (["p0.phi_max", "p0.phi_ref"],
     [[0.6, math.nextafter(0.6, 1.0), 0.64, 1.0], [0.5, 0.6, math.nextafter(0.6, 1.0), 0.64]]),
    # The packing fraction against the free-volume domain: phi_inf < phi_max, across sections.
    (["p0.phi_max", "density.phi_inf"],
     [[0.59, 0.6, math.nextafter(0.6, 1.0), 0.64], [0.58, 0.6, math.nextafter(0.6, 1.0), 0.63]]),
])
def test_keys_whose_bounds_depend_on_each_other(cases_dir, keys, grids):
    case = shearband.load_case(os.path.join(cases_dir, "dilatancy_exponential_3d.toml"))
    ok, exact = _verdicts(case, keys, grids)
    assert exact.any() and not exact.all()
    assert np.array_equal(ok, exact)


def test_every_key_is_a_field_of_its_law_or_density():
    from dataclasses import fields

    from shearband._case import DENSITY_KEYS, P0_KEYS
    from shearband.model import (
        ConstantP0,
        CoupledDensity,
        ExponentialDensity,
        FreeVolumeP0,
        GaussianDensity,
    )

    classes = {"p0": (ConstantP0, FreeVolumeP0),
               "density": (ExponentialDensity, GaussianDensity, CoupledDensity)}
    case_keys = {"p0": set(itertools.chain(*P0_KEYS.values())),
                 "density": set(itertools.chain(*DENSITY_KEYS.values()))}
    for section, key in RANGES:
        assert key in case_keys[section]
        assert any(key in {f.name for f in fields(cls)} for cls in classes[section])
