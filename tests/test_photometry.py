"""Signal and noise: Table 1, the disc in a Gaussian beam, ring noise, eq. (9)."""

import numpy as np
import pytest

from planck_bayes.errors import InputError
from planck_bayes.model.photometry import (
    BRIGHTNESS_TEMPERATURE_K,
    brightness_temperature,
    disc_beam_response,
    phase_error,
    ring_noise,
)
from planck_bayes.units import ARCMIN, ARCSEC, DEG, FWHM_TO_SIGMA


def test_table1_values():
    assert BRIGHTNESS_TEMPERATURE_K["jupiter"][217] == 172.0
    assert BRIGHTNESS_TEMPERATURE_K["neptune"][857] == 62.2
    assert BRIGHTNESS_TEMPERATURE_K["mars"][30] == 211.7
    assert np.array_equal(brightness_temperature("Saturn", [30, 545]), [143.9, 124.0])
    with pytest.raises(InputError, match="pluto"):
        brightness_temperature("pluto", [30])
    with pytest.raises(InputError, match="channel_ghz"):
        brightness_temperature("mars", [31])


def brute_force(eta, radius, sigma, t_b, n=801):
    """Direct 2-D integral of the disc times the beam over a grid."""
    g = np.linspace(-radius, radius, n)
    xx, yy = np.meshgrid(g, g)
    inside = xx**2 + yy**2 <= radius**2
    beam = np.exp(-((xx - eta) ** 2 + yy**2) / (2 * sigma**2))
    cell = (g[1] - g[0]) ** 2
    return t_b * np.sum(beam * inside) * cell / (2 * np.pi * sigma**2)


@pytest.mark.parametrize("radius_arcsec, fwhm_arcmin, eta_arcmin", [
    (22.0, 4.7, 0.0), (22.0, 4.7, 3.0), (120.0, 4.7, 2.0), (1.2, 32.0, 10.0),
])
def test_disc_beam_response_matches_direct_integral(radius_arcsec, fwhm_arcmin, eta_arcmin):
    r, s, e = radius_arcsec * ARCSEC, fwhm_arcmin * ARCMIN * FWHM_TO_SIGMA, eta_arcmin * ARCMIN
    exact = disc_beam_response(e, r, s, 170.0)
    assert np.isclose(exact, brute_force(e, r, s, 170.0), rtol=2e-3)


def test_disc_beam_response_peak_closed_form_and_small_disc_limit():
    r, s = 20 * ARCSEC, 5 * ARCMIN * FWHM_TO_SIGMA
    peak = disc_beam_response(0.0, r, s, 100.0)
    assert np.isclose(peak, 100 * (1 - np.exp(-r**2 / (2 * s**2))), rtol=1e-12)
    # small disc: disc solid angle x T_b / beam solid angle
    assert np.isclose(peak, 100 * np.pi * r**2 / (2 * np.pi * s**2), rtol=0.01)
    # off the peak: nearly a Gaussian broadened by the disc's second moment,
    # sigma_eff^2 = sigma^2 + R^2 / 4 (1.25 % above the bare beam at 2 sigma)
    e = 2 * s
    ratio = disc_beam_response(e, r, s, 100.0) / peak
    assert np.isclose(ratio, np.exp(-e**2 / (2 * (s**2 + r**2 / 4))), rtol=1e-3)
    assert ratio > 1.01 * np.exp(-e**2 / (2 * s**2))


def test_ring_noise_scaling():
    fwhm, a = 5 * ARCMIN, 85 * DEG
    s1 = ring_noise(3e-5, fwhm, a)
    # 60 circles, each fwhm / (6 deg/s sin a) seconds on the patch
    t = 60 * fwhm / (2 * np.pi * np.sin(a) / 60)
    assert np.isclose(s1, 3e-5 / np.sqrt(t))
    assert np.isclose(ring_noise(3e-5, fwhm, a, n_circles=240), s1 / 2)


def test_phase_error_eq9():
    sb = 2 * ARCMIN
    assert np.isclose(phase_error(1e9, sb, sigma_nu=ARCSEC), ARCSEC)
    assert np.isclose(phase_error(34.0, sb, sigma_nu=0.0), 1.7 * sb / 34)
    assert np.isclose(phase_error(34.0, sb, sigma_nu=ARCSEC) ** 2, (1.7 * sb / 34) ** 2 + ARCSEC**2)
