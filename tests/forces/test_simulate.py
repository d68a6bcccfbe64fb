"""The stochastic signal against the layer-sum theory, with errors measured from the segments."""

import functools

import numpy as np
import pytest
from _cases import solved
from scipy.integrate import dblquad
from scipy.signal import welch

from shearband.forces import (
    Layers,
    check_simulation,
    layers,
    sampled_spectrum,
    sampled_telegraph,
    simulate,
)

Z_MAX = 4.0  # a band may sit at most 4 standard errors from the theory


@functools.cache
def run(pulses: str):
    _, sol = solved("uniform_2d")
    return simulate(layers(sol, 2.0), 4e5, dt=0.05, seed=12345, pulses=pulses)


@pytest.mark.parametrize("pulses", ["exponential", "fixed"])
def test_spectrum_matches_the_layer_sum_in_every_band(pulses):
    sim = run(pulses)
    th = sim.band_theory()
    z = (sim.band_Q - th) / sim.band_se
    assert len(z) >= 5
    # The bands span the plateau (w << 1) and the 1/w^2 regime (w >> 1).
    assert sim.omega[sim.bands[0][1] - 1] < 0.2 and sim.omega[sim.bands[-1][0]] > 20.0
    assert np.all(np.abs(z) < Z_MAX), z
    # The error is that of K segments, measured: about 1/sqrt(K) of the band or larger (the
    # force is far from Gaussian: big peaks move all frequencies together).
    bins = sim.bands[:, 1] - sim.bands[:, 0]
    gaussian = 1.0 / np.sqrt(sim.n_segments * bins)
    assert np.all(sim.band_se / sim.band_Q > 0.5 * gaussian)
    assert np.all(sim.band_se / sim.band_Q < 0.1)


def test_fixed_pulses_are_not_lorentzian():
    sim = run("fixed")
    z_wrong = (sim.band_Q - sim.band_theory("exponential")) / sim.band_se
    assert np.max(np.abs(z_wrong)) > 20.0
    # The plateau is half the Lorentzian one.
    low = sim.band_Q[0] / sim.band_theory("exponential")[0]
    assert 0.45 < low < 0.55


@pytest.mark.parametrize("pulses", ["exponential", "fixed"])
def test_peak_heights_follow_the_layer_pmf(pulses):
    _, p, dof = run(pulses).peak_test()
    assert dof >= 10
    assert p > 1e-3


@pytest.mark.parametrize("pulses", ["exponential", "fixed"])
def test_time_average_is_the_expected_mean(pulses):
    sim = run(pulses)
    assert abs(sim.mean_signal - sim.expected_mean) < Z_MAX * sim.mean_se
    assert sim.mean_se < 0.01 * sim.expected_mean


def _small():
    return Layers(r=np.arange(3) + 0.5, F=np.array([0.5, 1.5, 2.5]), P=np.array([0.5, 0.2, 0.05]))


def test_same_seed_same_signal_whatever_the_chunks():
    a = simulate(_small(), 2000.0, dt=0.1, seed=7, nperseg=256, keep_signal=True)
    b = simulate(_small(), 2000.0, dt=0.1, seed=7, nperseg=256, keep_signal=True)
    c = simulate(_small(), 2000.0, dt=0.1, seed=7, nperseg=256, chunk=512, keep_signal=True)
    d = simulate(_small(), 2000.0, dt=0.1, seed=8, nperseg=256, keep_signal=True)
    np.testing.assert_array_equal(a.signal, b.signal)
    np.testing.assert_allclose(c.signal, a.signal, rtol=0, atol=1e-10)
    np.testing.assert_array_equal(c.counts, a.counts)
    assert not np.allclose(d.signal, a.signal)
    # Bin averages lie between 0 and the sum of all heights (up to the round-off of diff(H)).
    assert a.signal.min() > -1e-9 and a.signal.max() < 4.5 + 1e-9


def test_accumulated_estimate_is_welch_of_the_whole_signal():
    sim = simulate(_small(), 3000.0, dt=0.05, seed=3, nperseg=1024, chunk=2048, keep_signal=True)
    f, G = welch(sim.signal, fs=1.0 / sim.dt, nperseg=1024, noverlap=0)
    # All bins but the Nyquist one (which scipy does not double: left out on purpose).
    np.testing.assert_allclose(sim.omega, 2 * np.pi * f[:-1], rtol=1e-15)
    np.testing.assert_allclose(sim.Q_sim, G[:-1] / (4 * np.pi), rtol=1e-12)
    assert sim.n_segments == sim.n_samples // 1024


@pytest.mark.parametrize("dt", [0.05, 0.5])
def test_image_sum_converges_to_the_closed_form(dt):
    # The telegraph's sampled spectrum in closed form against the image sum, whose truncation
    # error falls like aliases^-3: 64 images a side leave < 1e-6.
    lay = _small()
    w = np.linspace(0.01, np.pi / dt, 50)
    exact = sampled_telegraph(lay, w, dt)
    for m, bound in [(8, 3e-4), (64, 1e-6)]:
        err = np.max(np.abs(sampled_spectrum(lay, w, dt, aliases=m) / exact - 1.0))
        assert err < bound
    # Over one Nyquist band it integrates to the variance of a bin average, which is
    # (1/dt^2) Integral Integral C(t - s) over a bin squared (scipy dblquad, per layer).
    ws = np.linspace(-np.pi / dt, np.pi / dt, 4001)
    var_y = np.sum(np.trapezoid(sampled_telegraph(lay, ws, dt), ws))
    ref = 0.0
    for F, P in zip(lay.F, lay.P, strict=True):
        nu = P / (1 + P)
        # Twice the half s < t (the kink of |t - s| on the diagonal stays on the boundary).
        ref += 2.0 * dblquad(lambda s, t, F=F, nu=nu, P=P: F**2 * nu * (1 - nu)
                             * np.exp(-(t - s) * (1 + P)) / dt**2, 0, dt, 0, lambda t: t,
                             epsabs=0, epsrel=1e-12)[0]
    assert abs(var_y / ref - 1.0) < 1e-9


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"duration": -1.0}, "duration"),
    ({"duration": np.inf}, "duration"),
    ({"dt": 0.0}, "dt"),
    ({"pulses": "square"}, "pulses"),
    ({"nperseg": 10**6}, "nperseg"),
    ({"chunk": 300}, "chunk"),
])
def test_bad_arguments_are_named(kwargs, match):
    args = {"duration": 100.0, "dt": 0.1, "pulses": "exponential", "nperseg": 256, "chunk": None}
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        check_simulation(_small(), **args)
