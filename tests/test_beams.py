"""Tests of planck_bayes.model.beams against brute-force integrals and convolutions."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import minimize_scalar
from scipy.signal import fftconvolve

from planck_bayes.model.beams import (
    beam_covariance,
    compress,
    detection_response,
    disc_beam_peak,
    time_constant_peak,
)
from planck_bayes.model.photometry import disc_beam_response

SIGMA = 1.0


def _brute(a, eta, radius, e, angle, n_r=300, n_t=256):
    """Disc-in-beam signal by midpoint integration over the disc (polar grid)."""
    r = (np.arange(n_r) + 0.5) / n_r * radius
    t = (np.arange(n_t) + 0.5) / n_t * 2 * np.pi
    rr, tt = np.meshgrid(r, t, indexing="ij")
    x = rr * np.cos(tt) + a
    y = rr * np.sin(tt) + eta
    # the covariance built here, independently of beam_covariance
    c, s = np.cos(angle), np.sin(angle)
    rot = np.array([[c, -s], [s, c]])
    cov = rot @ np.diag([SIGMA**2 * e, SIGMA**2 / e]) @ rot.T
    inv = np.linalg.inv(cov)
    q = inv[0, 0] * x * x + 2 * inv[0, 1] * x * y + inv[1, 1] * y * y
    area = rr * (radius / n_r) * (2 * np.pi / n_t)
    return np.sum(np.exp(-q / 2) * area) / (2 * np.pi * SIGMA**2)


def _brute_peak(eta, radius, e, angle):
    res = minimize_scalar(lambda a: -_brute(a, eta, radius, e, angle),
                          bounds=(-3.0, 3.0), method="bounded", options={"xatol": 1e-9})
    return res.x, -res.fun


def test_covariance():
    s_aa, s_ac, s_cc = beam_covariance(2.0, 1.5, np.radians(30.0))
    assert s_aa * s_cc - s_ac**2 == pytest.approx(16.0, rel=1e-14)  # det = sigma^4
    assert s_ac > 0 and s_aa > s_cc  # major axis in the first quadrant, nearer along
    assert beam_covariance(2.0, 1.0, 0.7) == (4.0, 0.0, 4.0)
    # the major axis across the scan
    s_aa, s_ac, s_cc = beam_covariance(1.0, 2.0, np.pi / 2)
    assert s_cc == pytest.approx(2.0) and s_aa == pytest.approx(0.5) and abs(s_ac) < 1e-15


@pytest.mark.parametrize("eta", [-1.5, -0.4, 0.7, 2.0])
def test_tilted_beam_peak_against_brute_force(eta):
    # 30 deg tilt, ellipticity 1.3; a disc of 0.2 sigma (Jupiter is 0.18
    # sigma at 857 GHz): the approximation is good to ~(R/sigma)^4
    e, angle, radius = 1.3, np.radians(30.0), 0.2
    a_true, amp_true = _brute_peak(eta, radius, e, angle)
    a_peak, amp, _ = disc_beam_peak(eta, radius, 1.0, sigma=SIGMA, ellipticity=e, angle=angle)
    assert abs(a_true) > 0.05  # the tilt matters here ...
    assert abs(a_peak - a_true) < 1e-4  # ... and is reproduced
    # ... and so does the disc's widening of the beam (Sigma_cc + R^2/4)
    s_aa, s_ac, s_cc = beam_covariance(SIGMA, e, angle)
    assert abs(a_true - s_ac / s_cc * eta) > 10 * abs(a_peak - a_true)
    assert amp == pytest.approx(amp_true, rel=3e-5)


def test_approximation_order():
    # the error shrinks like (R/sigma)^4: from R = 0.2 to 0.05 by ~256
    e, angle, eta = 1.3, np.radians(30.0), 0.7
    errs = []
    for radius in (0.2, 0.05):
        _, amp_true = _brute_peak(eta, radius, e, angle)
        _, amp, _ = disc_beam_peak(eta, radius, 1.0, sigma=SIGMA, ellipticity=e, angle=angle)
        errs.append(abs(amp / amp_true - 1))
    assert errs[1] < errs[0] / 30


def test_along_scan_width_against_brute_force():
    e, angle, radius, eta = 1.3, np.radians(30.0), 0.2, 0.7
    a_peak, amp, sigma_along = disc_beam_peak(eta, radius, 1.0, sigma=SIGMA, ellipticity=e,
                                              angle=angle)
    # curvature of log S along the scan at the peak = -1 / sigma_along^2
    h = 1e-2
    f = [np.log(_brute(a_peak + d, eta, radius, e, angle)) for d in (-h, 0.0, h)]
    curv = (f[0] - 2 * f[1] + f[2]) / h**2
    assert -1 / curv == pytest.approx(sigma_along**2, rel=1e-3)


def test_circular_limit_is_disc_beam_response_exactly():
    rng = np.random.default_rng(1)
    eta = rng.normal(0, 2e-3, 200)
    radius = rng.uniform(5e-5, 1.2e-4, 200)
    sigma = rng.uniform(5e-4, 4e-3, 200)
    t_b = rng.uniform(60, 220, 200)
    a_peak, amp, sigma_along = disc_beam_peak(eta, radius, t_b, sigma=sigma, ellipticity=1.0,
                                              angle=rng.uniform(0, np.pi, 200))
    assert np.array_equal(amp, disc_beam_response(eta, radius, sigma, t_b))
    assert np.all(a_peak == 0.0)
    assert np.allclose(sigma_along, np.sqrt(sigma**2 + radius**2 / 4), rtol=1e-15)


def _numerical_filter_peak(k):
    """Gaussian (sigma 1) through exp(-t/tau)/tau, tau = 1/k, on a grid."""
    tau = 1.0 / k
    dt = min(1.0, tau) / 2000
    t = np.arange(-8.0, 8.0 + 3 * tau, dt)
    g = np.exp(-t**2 / 2)
    kernel = np.exp(-np.arange(0, 40 * tau, dt) / tau) / tau * dt
    kernel[0] *= 0.5  # trapezoid
    y = fftconvolve(g, kernel)[: len(t)]
    i = int(np.argmax(y))
    # parabola through the three samples about the maximum
    d = 0.5 * (y[i - 1] - y[i + 1]) / (y[i - 1] - 2 * y[i] + y[i + 1])
    peak = y[i] - 0.25 * (y[i - 1] - y[i + 1]) * d
    return t[i] + d * dt, peak


@pytest.mark.parametrize("k", [0.1, 0.5, 1.16, 3.0, 20.0])
def test_time_constant_against_numerical_convolution(k):
    delay, gain = time_constant_peak(1.0, 1.0 / k)
    t_num, peak_num = _numerical_filter_peak(k)
    assert delay == pytest.approx(t_num, abs=2e-4 * max(1.0, 1.0 / k))
    assert gain == pytest.approx(peak_num, rel=1e-5)


def test_time_constant_limits():
    delay, gain = time_constant_peak(np.array([1.0, 2.0]), np.array([0.0, 0.0]))
    assert np.all(delay == 0.0) and np.all(gain == 1.0)
    # tau << sigma_t: the delay tends to tau, the loss to tau^2 / 2 sigma_t^2
    delay, gain = time_constant_peak(1.0, 1e-3)
    assert delay == pytest.approx(1e-3, rel=1e-5)
    assert 1 - gain == pytest.approx(0.5e-6, rel=1e-2)
    # scale invariance
    d1, g1 = time_constant_peak(1.0, 0.7)
    d2, g2 = time_constant_peak(5e-3, 3.5e-3)
    assert d2 == pytest.approx(5e-3 * d1, rel=1e-12) and g2 == pytest.approx(g1, rel=1e-12)


def test_compress():
    assert compress(2.0, np.inf) == 2.0
    assert compress(2.0, 2.0) == pytest.approx(1.0)
    assert np.all(np.diff(compress(np.linspace(0, 10, 50), 3.0)) > 0)


def test_detection_response_signs():
    kw = dict(sigma=1e-3, opening_angle=np.radians(85.0))
    # a time constant delays the peak: phase later
    dphase, amp = detection_response(0.0, 1e-4, 150.0, tau=4.4e-3, **kw)
    assert dphase > 0
    base = disc_beam_response(0.0, 1e-4, 1e-3, 150.0)
    assert amp < base
    # a tilted beam (major axis at +30 deg) and a planet away from the spin
    # axis: seen ahead of the beam centre, i.e. at an earlier phase
    dphase, _ = detection_response(1e-3, 1e-4, 150.0, ellipticity=1.3,
                                   angle=np.radians(30.0), **kw)
    assert dphase < 0
    dphase, amp0 = detection_response(1e-3, 1e-4, 150.0, **kw)
    assert dphase == 0.0 and amp0 == disc_beam_response(1e-3, 1e-4, 1e-3, 150.0)
