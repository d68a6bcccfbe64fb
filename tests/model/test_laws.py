"""p0 laws and density profiles: the formulas of MODEL.md, checked by value."""

import numpy as np
import pytest

from shearband.model import (
    ExponentialDensity,
    FreeVolumeP0,
    GaussianDensity,
    TableDensity,
    TableP0,
    UniformDensity,
)


def test_free_volume_passes_through_its_reference():
    law = FreeVolumeP0(p0_ref=0.9, phi_ref=0.6, phi_max=0.64)
    assert law.p0(np.float64(0.6)) == pytest.approx(0.9, rel=1e-15)
    b = -np.log(0.9) * 0.04 / 0.6
    assert law.b == pytest.approx(b, rel=1e-15)
    phi = np.array([0.5, 0.62])
    np.testing.assert_allclose(law.log_p0(phi), -b * phi / (0.64 - phi), rtol=1e-15)
    assert law.p0(np.float64(0.58)) > 0.9 > law.p0(np.float64(0.62))  # looser slips more easily


def test_profiles():
    r = np.array([0.0, 1.0, 4.0])
    np.testing.assert_allclose(ExponentialDensity(0.6, 0.02, 2.0).phi(r), 0.6 - 0.02 * np.exp(-r / 2))
    np.testing.assert_allclose(GaussianDensity(0.6, 0.02, 2.0).phi(r), 0.6 - 0.02 * np.exp(-(r**2) / 8))
    assert UniformDensity(0.6).phi(r).tolist() == [0.6] * 3
    assert ExponentialDensity(0.6, 0.02, 2.0).phi_range() == (0.58, 0.6)


def test_tables_are_monotone_pchip_and_hold_their_last_value():
    dens = TableDensity(r=(0.0, 1.0, 3.0), values=(0.58, 0.59, 0.6))
    phi = dens.phi(np.linspace(0.0, 3.0, 301))
    assert np.all(np.diff(phi) >= 0) and phi[0] == 0.58
    assert dens.phi(np.array([10.0, 100.0])).tolist() == [0.6, 0.6]
    law = TableP0(phi=(0.5, 0.6, 0.7), values=(0.999, 0.99, 0.9))
    p0 = law.p0(np.linspace(0.5, 0.7, 201))
    assert np.all(np.diff(p0) <= 0) and np.all((p0 > 0) & (p0 < 1))
    assert law.p0(np.float64(0.6)) == pytest.approx(0.99, rel=1e-15)
