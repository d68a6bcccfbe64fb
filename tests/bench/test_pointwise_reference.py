"""The pointwise reference of the flat-kernel, unsmoothed coupled cells (bench/_reference.py).

Checked against the closed form (delta_phi = 0) and against mpmath at 30 digits
(tests/data/pointwise_reference.json, from tests/data/make_pointwise_reference.py: the model
re-typed in mpmath, its own root finder and tanh-sinh quadrature); errors normalised by the
reference's accuracy, ``POINT_ACCURACY`` = 1e-13.
"""

import json
import math
from pathlib import Path

import numpy as np
import pytest

from shearband.bench import reference_for
from shearband.bench._reference import POINT_ACCURACY, closed_form, pointwise_reference
from shearband.bench._stability import Grid, cell_models, run_cell
from shearband.model import CoupledDensity, FreeVolumeP0, Model

DATA = json.loads((Path(__file__).parents[1] / "data" / "pointwise_reference.json").read_text())


def flat_model(D, p0_ref, delta_phi, rate_scale, phi_ref=0.6, phi_max=0.64, phi_inf=None, smoothing=0.0,
               kernel="flat"):
    return Model(D, kernel, FreeVolumeP0(p0_ref, phi_ref, phi_max),
                 CoupledDensity(phi_ref if phi_inf is None else phi_inf, delta_phi, rate_scale, smoothing))


@pytest.mark.parametrize("D", [1.5, 2.0, 3.0])
@pytest.mark.parametrize("p0", [0.3, 0.99])
def test_closed_form_at_zero_dilatancy(D, p0):
    model = flat_model(D, p0, 0.0, 1e-3)
    ref, exact = pointwise_reference(model), closed_form(model)
    err_A, _ = ref.errors(exact.A, ref.V)
    err_V = float(np.max(np.abs(ref.V - np.exp(ref.r ** (D - 1.0) * math.log(p0)))))
    # Round-off only: 1e-14 is a hundred times tighter than any method's tolerance it checks.
    assert max(err_A, err_V) / 1e-14 <= 1.0, (err_A, err_V)
    assert ref.V[-1] == pytest.approx(1e-10, rel=1e-3)  # the error points end where V = 1e-10


@pytest.mark.parametrize("name", sorted(DATA))
def test_matches_mpmath(name):
    cell = DATA[name]
    assert float(cell["quad_error"]) < 1e-20  # mpmath's own estimate: a reference for 1e-13
    model = flat_model(cell["D"], *cell["law"][:1], cell["delta_phi"], cell["rate_scale"],
                       phi_ref=cell["law"][1], phi_max=cell["law"][2], phi_inf=cell["phi_inf"])
    ref = pointwise_reference(model, np.array(cell["radii"], dtype=float))
    assert ref is not None
    err_A = abs(ref.A / float(cell["A"]) - 1.0)
    err_V = np.abs(ref.V - np.array([float(v) for v in cell["V"]]))
    assert err_A / POINT_ACCURACY <= 1.0 and np.max(err_V) / POINT_ACCURACY <= 1.0, (err_A, err_V)
    assert ref.tolerance <= POINT_ACCURACY


def test_a_non_unique_cell_has_no_pointwise_reference():
    """D = 3, flat, p0 = 0.3, delta_phi = 0.05, rate_scale = 0.01: three local roots near r = 2.8
    (tests/numerics/test_uniqueness.py): a root per node is not a steady state there."""
    assert pointwise_reference(flat_model(3.0, 0.3, 0.05, 0.01)) is None


def test_other_models_are_refused():
    with pytest.raises(ValueError, match="flat kernel and smoothing 0"):
        pointwise_reference(flat_model(3.0, 0.3, 0.05, 0.1, kernel="hemisphere"))
    with pytest.raises(ValueError, match="flat kernel and smoothing 0"):
        pointwise_reference(flat_model(3.0, 0.3, 0.05, 0.1, smoothing=0.5))


def test_the_map_uses_it_for_flat_unsmoothed_coupled_cells():
    flat = reference_for(flat_model(3.0, 0.3, 0.05, 0.1))
    assert flat.method is None and flat.label.startswith("pointwise root")
    assert reference_for(flat_model(3.0, 0.3, 0.05, 0.1, kernel="uniform"), "spectral").method is not None


@pytest.mark.parametrize("method", ["spectral", "picard"])
def test_the_d15_cell_no_method_could_check_is_correct(method):
    """D = 1.5, flat, p0 = 0.3, delta_phi = 0.05, rate_scale = 1e-3 was `unchecked` on the full
    grid: no registered method reaches 1e-12 there (spectral stops at an estimate of 1.4e-11)
    and scipy_bvp cannot run D < 2. Against the pointwise reference both methods are correct."""
    [model] = [m for c, m in cell_models(Grid(p0=(0.3,), delta_phi=(0.05,), rate_scale=(1e-3,),
                                              dimension=(1.5,), kernel=("flat",)))
               if c["family"] == "coupled"]
    ref = reference_for(model, method)
    assert ref.label.startswith("pointwise root")
    assert abs(ref.A / float(DATA["d1.5_p0.3_dphi0.05_rate1e-3"]["A"]) - 1.0) <= POINT_ACCURACY
    cls, status, error, _, tol, reason = run_cell(method, model, ref)
    assert (cls, status) == ("correct", "success"), reason
    assert error <= tol
