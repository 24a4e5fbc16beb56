"""Invariants of the exact forward model, and its distance from the paper's
approximations."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from planck_bayes.model.clock import MissionClock
from planck_bayes.model.geometry import (
    NOMINAL_BORESIGHT,
    CalibrationParameters,
    detector_direction,
    detector_in_spin_frame,
    lonlat_to_vector,
    paper_expected_phase,
    paper_nominal_offsets,
    paper_ordinate,
    roll_offsets,
    rotate_small,
    spin_frame,
    transit,
    vector_to_lonlat,
)
from planck_bayes.units import ARCMIN, ARCSEC, DEG

lon = st.floats(0.0, 2 * np.pi)
lat = st.floats(-0.3, 0.3)  # the scanning laws keep the axis near the ecliptic
offset = st.floats(-6 * DEG, 6 * DEG)
small = st.floats(-0.05, 0.05)
phase = st.floats(0.0, 2 * np.pi)


def angle(a, b):
    """Angle between unit vectors, accurate at small angles."""
    return np.arctan2(np.linalg.norm(np.cross(a, b), axis=-1), np.sum(a * b, axis=-1))


def test_spin_frame_is_orthonormal_and_points_north():
    s = lonlat_to_vector(np.array([0.3, 2.0]), np.array([0.1, -0.2]))
    e_n, e_t = spin_frame(s)
    for a, b in ((s, e_n), (s, e_t), (e_n, e_t)):
        assert np.allclose(np.sum(a * b, axis=-1), 0, atol=1e-15)
    assert np.allclose(np.linalg.norm(e_n, axis=-1), 1)
    assert np.all(e_n[:, 2] > 0)  # towards the NEP
    # e_t = (sin lon, -cos lon, 0)
    assert np.allclose(e_t, [[np.sin(0.3), -np.cos(0.3), 0], [np.sin(2.0), -np.cos(2.0), 0]])


@settings(max_examples=200, deadline=None)
@given(lon, lat, offset, offset, small, small, phase)
def test_line_of_sight_keeps_opening_angle_at_every_phase(lo, la, x, y, da, rho, psi):
    s = lonlat_to_vector(lo, la)
    boresight = NOMINAL_BORESIGHT + da
    alpha_d, _ = detector_in_spin_frame(*roll_offsets(x, y, rho), boresight)
    d = detector_direction(s, x, y, boresight=boresight, roll=rho, frp_phase=psi)
    assert np.isclose(np.linalg.norm(d), 1.0, atol=1e-14)
    assert abs(angle(d, s) - alpha_d) < 1e-12


@settings(max_examples=200, deadline=None)
@given(lon, lat, offset, offset, small, small, st.floats(-3 * DEG, 3 * DEG),
       st.floats(-np.pi, np.pi), st.floats(-0.01, 0.01))
def test_predicted_phase_is_closest_approach(lo, la, x, y, da, rho, dq, along, psi_ref):
    s = lonlat_to_vector(lo, la)
    boresight = NOMINAL_BORESIGHT + da
    # a planet near the detector's scan circle
    alpha_d, lead = detector_in_spin_frame(*roll_offsets(x, y, rho), boresight)
    e_n, e_t = spin_frame(s)
    a = alpha_d + dq
    q = np.cos(a) * s + np.sin(a) * (np.cos(along) * e_n + np.sin(along) * e_t)
    ph, eta = transit(s, q, x, y, boresight=boresight, psi_ref=psi_ref, roll=rho)
    assert abs(eta - dq) < 1e-12
    frp = ph - psi_ref
    d = detector_direction(s, x, y, boresight=boresight, roll=rho, frp_phase=frp)
    assert abs(angle(d, q) - abs(eta)) < 1e-11
    # every other phase is farther from the planet
    grid = frp + np.linspace(-0.2, 0.2, 401)
    dist = angle(detector_direction(s, x, y, boresight=boresight, roll=rho, frp_phase=grid), q)
    assert dist.min() >= abs(eta) - 1e-12


@settings(max_examples=200, deadline=None)
@given(lon, lat, offset, offset)
def test_zero_offsets_reproduce_nominal_layout(lo, la, x, y):
    """With no roll and nominal boresight the detector sits at (x, y) in
    azimuthal-equidistant coordinates about the FRP."""
    s = lonlat_to_vector(lo, la)
    f = detector_direction(s, 0.0, 0.0, boresight=NOMINAL_BORESIGHT)
    d = detector_direction(s, x, y, boresight=NOMINAL_BORESIGHT)
    e_n, e_t = spin_frame(s)
    u = e_t  # scan direction at the FRP, phase 0
    w = -np.sin(NOMINAL_BORESIGHT) * s + np.cos(NOMINAL_BORESIGHT) * e_n
    r = angle(f, d)
    assert abs(r - np.hypot(x, y)) < 1e-12
    if r > 1e-9:
        t = d - np.cos(r) * f
        assert abs(np.dot(t, u) / np.sin(r) * r - x) < 1e-11
        assert abs(np.dot(t, w) / np.sin(r) * r - y) < 1e-11


@settings(max_examples=200, deadline=None)
@given(lon, lat, offset, offset, offset, offset, st.floats(-np.pi, np.pi), small)
def test_roll_turns_layout_rigidly_about_frp(lo, la, x1, y1, x2, y2, rho, da):
    s = lonlat_to_vector(lo, la)
    b = NOMINAL_BORESIGHT + da
    f = detector_direction(s, 0.0, 0.0, boresight=b, roll=rho)
    f0 = detector_direction(s, 0.0, 0.0, boresight=b)
    assert angle(f, f0) < 1e-15  # the FRP does not move
    d1 = detector_direction(s, x1, y1, boresight=b, roll=rho)
    d2 = detector_direction(s, x2, y2, boresight=b, roll=rho)
    n1 = detector_direction(s, x1, y1, boresight=b)
    n2 = detector_direction(s, x2, y2, boresight=b)
    assert abs(angle(d1, d2) - angle(n1, n2)) < 1e-12
    assert abs(angle(d1, f) - angle(n1, f)) < 1e-12
    # the turn is a right-handed rotation by rho about f (w x u = f, so
    # positive roll turns +y towards +x)
    expected = rotate_small(n1, rho * f)
    assert angle(d1, expected) < 1e-12


def test_roll_sign_convention():
    x, y = roll_offsets(0.0, 1.0, 0.1)
    assert x > 0 and np.isclose(np.hypot(x, y), 1.0)  # +y turns towards +x


def test_leading_detector_sees_planet_first():
    s = lonlat_to_vector(1.0, 0.05)
    e_n, e_t = spin_frame(s)
    q = np.cos(NOMINAL_BORESIGHT) * s + np.sin(NOMINAL_BORESIGHT) * (np.cos(1.0) * e_n + np.sin(1.0) * e_t)
    ph_frp, _ = transit(s, q, 0.0, 0.0, boresight=NOMINAL_BORESIGHT)
    ph_lead, _ = transit(s, q, 1 * DEG, 0.0, boresight=NOMINAL_BORESIGHT)
    assert np.isclose(ph_frp, 1.0)
    assert ph_lead < ph_frp
    # the phase lead is x / sin(alpha) to first order
    assert abs((ph_frp - ph_lead) - 1 * DEG / np.sin(NOMINAL_BORESIGHT)) < 1e-5 * DEG
    # a detector away from the spin axis has a larger opening angle
    alpha_d, _ = detector_in_spin_frame(0.0, 1 * DEG, NOMINAL_BORESIGHT)
    assert np.isclose(alpha_d, NOMINAL_BORESIGHT + 1 * DEG)


def test_reference_phase_adds_to_phase():
    s = lonlat_to_vector(0.4, -0.1)
    q = lonlat_to_vector(0.4 + 85 * DEG, 0.02)
    a, _ = transit(s, q, 0.01, 0.02, boresight=NOMINAL_BORESIGHT)
    b, _ = transit(s, q, 0.01, 0.02, boresight=NOMINAL_BORESIGHT, psi_ref=10 * ARCSEC)
    assert np.isclose(b - a, 10 * ARCSEC, rtol=0, atol=1e-14)


def test_transit_broadcasts_over_walkers():
    rng = np.random.default_rng(1)
    n = 50
    s = lonlat_to_vector(rng.uniform(0, 6, n), rng.uniform(-0.2, 0.2, n))
    q = lonlat_to_vector(rng.uniform(0, 6, n), rng.uniform(-0.2, 0.2, n))
    x = rng.normal(0, 0.02, n)
    y = rng.normal(0, 0.02, n)
    rho = rng.normal(0, 1e-3, (7, 1))
    ph, eta = transit(s, q, x, y, boresight=NOMINAL_BORESIGHT, roll=rho)
    assert ph.shape == (7, n)
    ph3, eta3 = transit(s, q, x, y, boresight=NOMINAL_BORESIGHT, roll=rho[3])
    assert np.array_equal(ph[3], ph3) and np.array_equal(eta[3], eta3)


def test_calibration_parameters_eq1():
    p = CalibrationParameters.from_arcsec(psi_ref0=1, psi_ref1=2, alpha_frp0=3,
                                          alpha_frp1=4, rho0=5, rho1=6)
    t = MissionClock.regular(101, 1.0).t((np.array([0, 50, 100]) + 0.5) / 24.0)
    assert np.allclose(t, [-0.5, 0, 0.5])
    psi, da, rho = p.at(t)
    assert np.allclose(psi / ARCSEC, [0, 1, 2])
    assert np.allclose(rho / ARCSEC, [2, 5, 8])
    assert np.allclose(CalibrationParameters.from_vector(p.as_vector()).as_vector(), p.as_vector())
    with pytest.raises(TypeError):
        CalibrationParameters.from_arcsec(bogus=1)


def test_lonlat_round_trip():
    lo, la = np.array([0.1, 3.0, 6.2]), np.array([-0.5, 0.0, 1.2])
    lo2, la2 = vector_to_lonlat(lonlat_to_vector(lo, la))
    assert np.allclose(lo, lo2) and np.allclose(la, la2)


# --- the paper's approximations against the exact model -------------------


def test_paper_equations_agree_to_first_order():
    """Eqs. (3), (5), (6) match the exact model at the FRP, and differ from
    it at second order across the focal plane (docs/geometry.md)."""
    s_lon, s_lat = 1.2, 0.08
    s = lonlat_to_vector(s_lon, s_lat)
    e_n, e_t = spin_frame(s)
    a = NOMINAL_BORESIGHT + 0.5 * DEG
    q = np.cos(a) * s + np.sin(a) * (np.cos(2.0) * e_n + np.sin(2.0) * e_t)
    p_lon, p_lat = vector_to_lonlat(q)
    # at the FRP the two agree to rounding
    ph, eta = transit(s, q, 0.0, 0.0, boresight=NOMINAL_BORESIGHT)
    assert abs(paper_expected_phase(s_lon, s_lat, p_lon, p_lat, 0.0) - ph) < 1e-10
    assert abs(paper_ordinate(s_lon, s_lat, p_lon, p_lat, NOMINAL_BORESIGHT, 0.0) - eta) < 1e-10
    # at 1 arcmin off the FRP: eq. (3) takes the scan offset as a phase,
    # missing the 1/sin(alpha) of the exact model (0.23 arcsec here); the
    # rest agrees to better than 0.01 arcsec
    x = y = 1 * ARCMIN
    ph, eta = transit(s, q, x, y, boresight=NOMINAL_BORESIGHT)
    flat = x * (1 / np.sin(NOMINAL_BORESIGHT) - 1)
    assert 0.2 * ARCSEC < flat < 0.25 * ARCSEC
    assert abs(paper_expected_phase(s_lon, s_lat, p_lon, p_lat, x) - ph - flat) < 0.01 * ARCSEC
    assert abs(paper_ordinate(s_lon, s_lat, p_lon, p_lat, NOMINAL_BORESIGHT, y) - eta) < 0.01 * ARCSEC
    # 3 deg along the scan (the LFI horns are 2-5 deg from the FRP): the
    # phase is off by x (1/sin(alpha) - 1) = 41 arcsec and the ordinate by
    # the curvature of the scan circle, x^2 cot(alpha) / 2 = 25 arcsec
    x = 3 * DEG
    ph, eta = transit(s, q, x, 0.0, boresight=NOMINAL_BORESIGHT)
    d_phase = paper_expected_phase(s_lon, s_lat, p_lon, p_lat, x) - ph
    d_eta = paper_ordinate(s_lon, s_lat, p_lon, p_lat, NOMINAL_BORESIGHT, 0.0) - eta
    assert abs(d_phase - x * (1 / np.sin(NOMINAL_BORESIGHT) - 1)) < 0.5 * ARCSEC
    assert abs(d_eta - 0.5 * x**2 / np.tan(NOMINAL_BORESIGHT)) < 0.5 * ARCSEC
    assert d_eta > 20 * ARCSEC


def test_paper_eq8_inverts_roll():
    rng = np.random.default_rng(2)
    x, y, rho = rng.normal(size=3)
    xr, yr = roll_offsets(x, y, rho)
    x0, y0 = paper_nominal_offsets(xr, yr, rho)
    assert np.allclose([x0, y0], [x, y])
