"""The paper's scanning laws (Section 4.1)."""

import numpy as np
import pytest

from planck_bayes.errors import InputError
from planck_bayes.mission.scanning import PrecessionalLaw, SinusoidalLaw, TableLaw, get_law
from planck_bayes.units import ARCMIN, DEG


def test_sinusoidal_law():
    law = SinusoidalLaw()
    rings = np.arange(10000)
    lon, lat = law.spin_axis(rings, 1.0)
    steps = np.diff(np.unwrap(lon))
    assert np.allclose(steps, 2.5 * ARCMIN)
    assert np.isclose(np.abs(lat).max(), 10 * DEG, atol=1e-3 * DEG)
    assert np.allclose(lat, 10 * DEG * np.sin(2 * (1.0 + rings * 2.5 * ARCMIN)))


def test_precessional_law_stays_at_amplitude_from_anti_sun():
    """The precessional law keeps the spin axis at angle A from the point
    (nu, 0) on the ecliptic, following the anti-Sun direction."""
    law = PrecessionalLaw()
    rings = np.arange(20000)
    lambda0 = 0.3
    lon, lat = law.spin_axis(rings, lambda0)
    nu = lambda0 + rings * 2.5 * ARCMIN
    cos_sep = np.cos(lat) * np.cos(lon - nu)
    assert np.allclose(np.arccos(cos_sep), 10 * DEG, atol=1e-9)
    # latitude follows -A sin(n_p nu)
    assert np.allclose(np.sin(lat), -np.sin(10 * DEG) * np.sin(2.05 * nu))
    # longitude is continuous (no branch jumps beyond a ring's step)
    jumps = np.abs(np.angle(np.exp(1j * np.diff(lon))))
    assert jumps.max() < 10 * 2.5 * ARCMIN


def test_table_law_and_errors():
    law = TableLaw(np.array([0.1, 0.2]), np.array([0.0, 0.01]))
    lon, lat = law.spin_axis(np.array([1]), None)
    assert lon[0] == 0.2 and lat[0] == 0.01
    with pytest.raises(InputError, match="n_rings"):
        law.spin_axis(np.array([2]), None)
    with pytest.raises(InputError, match="strategy"):
        get_law("cycloidal")
    assert isinstance(get_law("Precessional"), PrecessionalLaw)
