"""planck_bayes/model/crossing.py: a crossing on the attitude stream.

On Planck's ring scan (a fixed axis, the phase linear in time) the closest
approach must be the ring model's crossing: the on-board phase at its time
the phase of :func:`~planck_bayes.model.geometry.transit`, its ordinate
transit's eta. On a LiteBIRD-like scan (the axis precessing while it spins)
it is checked against a direct minimisation of the distance.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import minimize_scalar

from planck_bayes.mission.focalplane import default_focal_plane
from planck_bayes.model.crossing import calibration_rotation, closest_approach, detector_attitude
from planck_bayes.model.geometry import transit
from planck_bayes.model.quaternions import (boresight_attitude, multiply, rotate, rotation_x,
                                            rotation_y, rotation_z)
from planck_bayes.units import ARCMIN, ARCSEC, DEG

Z = np.array([0.0, 0.0, 1.0])
NOMINAL = 85.0 * DEG
OMEGA = 2 * np.pi / 60.0  # 1 rpm [rad/s]


def _unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _ring_cases(n, seed, calibration_arcsec=60.0):
    rng = np.random.default_rng(seed)
    fp = default_focal_plane()
    k = rng.integers(len(fp), size=n)
    x = fp.x[k] + rng.normal(0, 5, n) * ARCSEC
    y = fp.y[k] + rng.normal(0, 5, n) * ARCSEC
    psi_ref, d_alpha, rho = rng.uniform(-calibration_arcsec, calibration_arcsec, (3, n)) * ARCSEC
    s = _unit(rng.normal(size=(n, 3)))
    phi0 = rng.uniform(0, 2 * np.pi, n)
    t_star = rng.uniform(10, 50, n)  # the crossing's time within a minute's turn [s]
    eta0 = rng.uniform(-20, 20, n) * ARCMIN
    cal = calibration_rotation(psi_ref, d_alpha, rho, nominal_boresight=NOMINAL)
    q_star = boresight_attitude(s, phi0 + OMEGA * t_star, boresight=NOMINAL)
    d = rotate(detector_attitude(q_star, cal, x, y), Z)  # the true line of sight then
    away = _unit(d - np.sum(d * s, axis=1, keepdims=True) * s)  # in the meridian, from the axis
    e = _unit(away - np.sum(away * d, axis=1, keepdims=True) * d)
    planet = np.cos(eta0)[:, None] * d + np.sin(eta0)[:, None] * (
        e * np.sign(np.sum(e * s, axis=1) * -1.0)[:, None])
    return dict(x=x, y=y, psi_ref=psi_ref, d_alpha=d_alpha, rho=rho, s=s, phi0=phi0,
                t_star=t_star, cal=cal, planet=_unit(planet), guess=t_star + rng.uniform(-3, 3, n))


@pytest.mark.parametrize("calibration_arcsec", [60.0, 3600.0])
def test_on_a_ring_the_closest_approach_is_the_ring_models_crossing(calibration_arcsec):
    c = _ring_cases(300, 1, calibration_arcsec)

    def attitude(t):
        return boresight_attitude(c["s"], c["phi0"] + OMEGA * t, boresight=NOMINAL)

    t_c, eta, speed = closest_approach(attitude, lambda t: c["planet"], c["guess"], c["x"], c["y"],
                                       c["cal"], nominal_boresight=NOMINAL)
    phase, eta_ring = transit(c["s"], c["planet"], c["x"], c["y"], boresight=NOMINAL + c["d_alpha"],
                              psi_ref=c["psi_ref"], roll=c["rho"])
    dphase = np.angle(np.exp(1j * (c["phi0"] + OMEGA * t_c - phase)))
    assert np.max(np.abs(dphase)) / ARCSEC < 1e-6
    assert np.max(np.abs(eta - eta_ring)) / ARCSEC < 1e-6
    assert np.all(np.abs(eta) <= 20 * ARCMIN + 1e-9)
    # the planet crosses the detector's frame at the line of sight's speed, omega sin(opening)
    assert np.all((speed > 0.9 * OMEGA * np.sin(75 * DEG)) & (speed < OMEGA))


def test_a_calibration_error_moves_the_crossing():
    """A negative control: the ring model's crossing with psi_ref's sign
    flipped is missed by twice psi_ref."""
    c = _ring_cases(50, 2)

    def attitude(t):
        return boresight_attitude(c["s"], c["phi0"] + OMEGA * t, boresight=NOMINAL)

    t_c, _, _ = closest_approach(attitude, lambda t: c["planet"], c["guess"], c["x"], c["y"], c["cal"],
                                 nominal_boresight=NOMINAL)
    wrong, _ = transit(c["s"], c["planet"], c["x"], c["y"], boresight=NOMINAL + c["d_alpha"],
                       psi_ref=-c["psi_ref"], roll=c["rho"])
    miss = np.angle(np.exp(1j * (c["phi0"] + OMEGA * t_c - wrong)))
    assert np.allclose(np.abs(miss), 2 * np.abs(c["psi_ref"]), rtol=1e-6, atol=1e-9 * ARCSEC)


# -- a LiteBIRD-like scan: the spin axis precessing 45 deg about the anti-Sun line -------------

SPIN = 2 * np.pi / (20 * 60.0)  # 0.05 rpm
PRECESSION = 2 * np.pi / (192.348 * 60.0)
KAPPA, BORESIGHT_LB = 45.0 * DEG, 50.0 * DEG


def _litebird_attitude(t):
    t = np.asarray(t, dtype=float)
    q = multiply(rotation_x(PRECESSION * t), rotation_y(np.full(t.shape, 0.5 * np.pi + KAPPA)))
    q = multiply(q, rotation_z(SPIN * t))
    return multiply(q, rotation_y(np.full(t.shape, BORESIGHT_LB)))


def test_on_a_precessing_scan_the_closest_approach_is_the_distances_minimum():
    rng = np.random.default_rng(3)
    n = 40
    fp = default_focal_plane()
    k = rng.integers(len(fp), size=n)
    x, y = fp.x[k], fp.y[k]
    cal = calibration_rotation(*(rng.uniform(-60, 60, (3, n)) * ARCSEC),
                               nominal_boresight=BORESIGHT_LB)
    t_star = rng.uniform(0, 3 * 3600.0, n)
    d = rotate(detector_attitude(_litebird_attitude(t_star), cal, x, y), Z)
    offset = rng.uniform(-20, 20, (n, 3)) * ARCMIN
    p0 = _unit(d + offset - np.sum(offset * d, axis=1, keepdims=True) * d)
    drift = rng.normal(0, 1e-7, (n, 3))  # the planet moving, about 0.02 arcsec/s

    def planet(t):
        return _unit(p0 + (np.asarray(t) - t_star)[:, None] * drift)

    t_c, eta, _ = closest_approach(_litebird_attitude, planet, t_star + rng.uniform(-20, 20, n),
                                   x, y, cal, nominal_boresight=BORESIGHT_LB)
    for i in range(n):
        def chord2(t, i=i):
            q = detector_attitude(_litebird_attitude(np.array([t])), cal[i], x[i], y[i])
            los = rotate(q, Z)[0]
            p = _unit(p0[i] + (t - t_star[i]) * drift[i])
            return float(np.sum((los - p) ** 2))

        # Brent's tolerance is relative to the abscissa: search about a centre, then about the first minimum
        centre = t_star[i]
        for half in (300.0, 1e-3):
            best = minimize_scalar(lambda tau: chord2(centre + tau), bounds=(-half, half),
                                   method="bounded", options={"xatol": 1e-12})
            centre = centre + best.x
        # the direct minimum resolves its time only to sqrt(2 chord eps) / speed (the chord's
        # rounding flattens its square's minimum): up to 5e-7 s, 4e-4 arcsec along the scan
        speed = SPIN * np.sin(BORESIGHT_LB)
        floor = np.sqrt(2 * np.sqrt(best.fun) * np.finfo(float).eps) / speed
        assert abs(t_c[i] - centre) < 4 * floor, (i, t_c[i] - centre, floor)
        assert abs(abs(eta[i]) - 2 * np.arcsin(0.5 * np.sqrt(best.fun))) / ARCSEC < 1e-6, i


def test_a_guess_on_the_far_side_is_refused():
    c = _ring_cases(5, 4)

    def attitude(t):
        return boresight_attitude(c["s"], c["phi0"] + OMEGA * t, boresight=NOMINAL)

    with pytest.raises(RuntimeError, match="farthest approach"):
        closest_approach(attitude, lambda t: c["planet"], c["t_star"] + 30.0, c["x"], c["y"],
                         c["cal"], nominal_boresight=NOMINAL)


# -- the scan law that makes such an attitude (planck_bayes/mission/scanning.py) ---------------


def test_spinning_scan_has_its_published_geometry():
    from planck_bayes.mission.scanning import SpinningScan

    scan = SpinningScan()  # LiteBIRD's: 45 deg, 192.348 min, 0.05 rpm, 50 deg
    t = np.linspace(0.0, 2 * 86400.0, 5001)
    lam = 2 * np.pi * t / (365.25 * 86400.0) + 0.3
    anti_sun = np.stack([np.cos(lam), np.sin(lam), np.zeros_like(lam)], axis=1)
    s = scan.spin_axis(t, lam)
    f = rotate(scan.attitude(t, lam), Z)
    assert np.allclose(np.degrees(np.arccos(np.sum(s * anti_sun, axis=1))), 45.0, atol=1e-10)
    assert np.allclose(np.degrees(np.arccos(np.sum(s * f, axis=1))), 50.0, atol=1e-10)
    # without the precession, one spin period (20 min) later the attitude is the same
    still = SpinningScan(precession_period_s=1e30)
    q0, q1 = still.attitude(np.array([1000.0]), 0.3), still.attitude(np.array([2200.0]), 0.3)
    assert min(np.max(np.abs(q0 - q1)), np.max(np.abs(q0 + q1))) < 1e-13
    q2 = still.attitude(np.array([1600.0]), 0.3)  # half a turn: the boresight mirrored
    assert np.degrees(np.arccos(np.sum(rotate(q0, Z) * rotate(q2, Z)))) == pytest.approx(100.0)
    with pytest.raises(Exception, match="spin_sun_angle"):
        SpinningScan(spin_sun_angle=100 * DEG)
    with pytest.raises(Exception, match="spin_period_s"):
        SpinningScan(spin_period_s=0.0)


def test_the_crossing_on_a_spinning_scan_law():
    """The crossing model on SpinningScan's attitude: planets placed at a
    known closest approach are found there."""
    from planck_bayes.mission.scanning import SpinningScan

    scan = SpinningScan()
    rng = np.random.default_rng(8)
    n = 30
    fp = default_focal_plane()
    k = rng.integers(len(fp), size=n)
    x, y = fp.x[k], fp.y[k]
    cal = calibration_rotation(*(rng.uniform(-60, 60, (3, n)) * ARCSEC),
                               nominal_boresight=scan.boresight)
    t_star = rng.uniform(0, 86400.0, n)

    def attitude(t):
        return scan.attitude(t, 1.1)

    q = detector_attitude(attitude(t_star), cal, x, y)
    los = rotate(q, Z)
    v = (rotate(detector_attitude(attitude(t_star + 1e-3), cal, x, y), Z)
         - rotate(detector_attitude(attitude(t_star - 1e-3), cal, x, y), Z)) / 2e-3
    across = _unit(np.cross(los, v))  # perpendicular to the scan at the line of sight
    eta0 = rng.uniform(-10, 10, n) * ARCMIN
    p = np.cos(eta0)[:, None] * los + np.sin(eta0)[:, None] * across
    t_c, eta, _ = closest_approach(attitude, lambda t: p, t_star + rng.uniform(-30, 30, n), x, y,
                                   cal, nominal_boresight=scan.boresight)
    speed = np.linalg.norm(v, axis=1)
    # the scan's path curves, so the closest approach is the perpendicular's foot to second order
    assert np.max(np.abs(t_c - t_star) * speed) / ARCSEC < 0.05
    assert np.max(np.abs(np.abs(eta) - np.abs(eta0))) / ARCSEC < 0.05
