"""Measured convergence orders of every registered method, against its declared ``order``.

Parametrised over ``METHODS``, so a method that lands is covered without editing this file:

- ``order = "exact"``: the method must reproduce the closed form to round-off;
- ``order = "spectral"``: geometric convergence, asserted as a rate: the digits gained per added
  node stay roughly constant along the refinement (algebraic convergence e ~ n^-p would halve
  them at every doubling of n);
- a numeric order p: ``linregress`` of log error on log step h over the method's resolution
  levels (``bench/_knobs.py``) has a slope within +-0.1 of p;
- exempt: methods whose declared order is that of a tolerance-controlled adaptive integrator
  (``Knob(adaptive=True)``, e.g. solve_ivp's DOP853 and diffrax's dopri8). Their refinement is a
  tolerance, not a step sequence: the controller picks the steps, so the error against the
  tolerance says nothing about the order of the Runge-Kutta pair, and a fit of it could not test
  the declared number. (Their accuracy is tested against the tolerance elsewhere.)

A method with a numeric or spectral order but no resolution entry in the knob table fails here,
with a message saying to add one.

Errors are measured against an independent reference (``bench/_reference.py``): the closed form,
tanh-sinh quadrature for a prescribed density, or another registered method at rtol = 1e-15 for
a coupled one. The scene is smooth (analytic density, hemisphere kernel for the coupled one).
"""

import math

import numpy as np
import pytest
from scipy.stats import linregress

from shearband.bench import knob_for, numeric_order, reference_for
from shearband.model import ConstantP0, CoupledDensity, ExponentialDensity, FreeVolumeP0, Model, UniformDensity
from shearband.solvers import METHODS, OutputGrid, make_solver

LAW = FreeVolumeP0(p0_ref=0.99, phi_ref=0.6, phi_max=0.64)
PRESCRIBED = Model(3.0, "flat", LAW, ExponentialDensity(0.6, 0.02, 3.0))
# Nonlocal (hemisphere) but unsmoothed: the smoothed collocation rows have a round-off floor
# near 1e-10, too close to the fits' floor for a reference two orders tighter.
COUPLED = Model(3.0, "hemisphere", LAW, CoupledDensity(0.6, 0.02, 0.1, smoothing=0.0))
UNIFORM = Model(3.0, "flat", ConstantP0(0.99), UniformDensity(0.6))
#: Errors below this are round-off and left out of the fits.
FLOOR = 1e-12


def smooth_model(name):
    for model in (PRESCRIBED, COUPLED):
        if METHODS[name].unsupported(model) is None:
            return model
    pytest.skip(f"{name} solves neither smooth test scene")


def errors_along(name, model, settings):
    ref = reference_for(model, name)
    if ref is None:
        pytest.skip(f"no independent reference for {name} on this scene yet")
    out = []
    for s in settings:
        sol = make_solver(name, dict(s.options)).solve(model, OutputGrid(r=tuple(ref.r)))
        out.append(max(ref.errors(sol.A, sol.V)))
    return np.array(out)


@pytest.mark.parametrize("name", sorted(METHODS))
def test_declared_order_is_observed(name):
    cls = METHODS[name]
    knob = knob_for(name)
    order = cls.order
    if order == "exact":
        sol = make_solver(name).solve(UNIFORM, OutputGrid(n_points=101))
        V = 0.99 ** (sol.r**2)
        assert abs(sol.A / (-2 * math.log(0.99)) - 1) <= 1e-14
        assert np.max(np.abs(sol.V - V)) <= 1e-14
        return
    if knob.adaptive:
        pytest.skip(f"{name}: order {order!r} is that of a tolerance-controlled adaptive integrator (exempt)")
    p = numeric_order(order)
    if order != "spectral" and p is None:
        pytest.fail(f"{name}: order {order!r} is neither 'exact', 'spectral' nor a number; declare "
                    f"Knob(adaptive=True) in shearband/bench/_knobs.py if it is an adaptive integrator")
    if knob.resolution is None:
        pytest.fail(f"{name} declares order {order!r} but has no resolution option in "
                    f"shearband/bench/_knobs.py KNOBS: add Knob(resolution=..., levels=..., step=...)")
    settings = knob.resolution_settings()
    model = smooth_model(name)
    e = errors_along(name, model, settings)
    n = np.array([s.value for s in settings])
    keep = e > FLOOR
    assert keep.sum() >= 3, f"{name}: fewer than 3 levels above round-off: {e}"
    if order == "spectral":
        n_k, e_k = n[keep], e[keep]
        digits_per_node = np.log10(e_k[:-1] / e_k[1:]) / np.diff(n_k)
        assert np.all(digits_per_node > 0.02), digits_per_node
        # Geometric: constant digits per node (ratio ~1); algebraic would give ratio 1/2 per doubling.
        assert np.min(digits_per_node[1:] / digits_per_node[:-1]) > 0.7, digits_per_node
        fit = linregress(n_k, np.log(e_k))
        assert fit.rvalue**2 > 0.95
    else:
        h = np.array([knob.step(int(v)) for v in n[keep]])
        fit = linregress(np.log(h), np.log(e[keep]))
        assert abs(fit.slope - p) <= 0.1, f"{name}: observed order {fit.slope:.3f}, declared {p}"
