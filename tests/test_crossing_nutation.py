"""The nutation of a scan without rings: the body tilted against its
spin axis, fixed in the spinning frame, a random direction per pass
(planck_bayes/model/local_attitude.py, ``TiltedAttitude``); its draws
(planck_bayes/simulation/crossings.py) and its marginalisation
(planck_bayes/bayes/posterior/crossing_density.py)."""

from __future__ import annotations

import numpy as np
import pytest

from _crossing_cases import SAMPLED, focal_plane, found, random_truth, simulate, truth_params
from planck_bayes.bayes.posterior.crossing_density import CrossingPosterior
from planck_bayes.model.local_attitude import (TiltedAttitude, crossing_observables,
                                               nutation_responses)
from planck_bayes.model.quaternions import rotate
from planck_bayes.units import ARCSEC

Z = np.array([0.0, 0.0, 1.0])


def test_the_tilt_opens_the_boresight_angle_or_moves_it_along_the_scan():
    """On the case's passes (LiteBIRD's scan, boresight 50 deg): a tilt
    ``(0, t)`` opens the boresight's angle from the spin axis by ``t``
    (to 1e-6 of it; 5e-11 measured); ``(t, 0)`` leaves that angle
    unchanged to first order (below 1e-4 of ``t``; 4e-6 measured) and
    moves the boresight by ``cos(50 deg) t`` (to 1e-5 of it; 5e-11)."""
    att = found()["attitude"]
    n, t = len(att), 1e-5
    s = att.spin_axis()
    b0 = rotate(att(np.zeros(n)), Z)
    for tilt in ((0.0, t), (t, 0.0)):
        b1 = rotate(TiltedAttitude(att, np.tile(tilt, (n, 1)))(np.zeros(n)), Z)
        opened = np.arccos(np.sum(b1 * s, axis=1)) - np.arccos(np.sum(b0 * s, axis=1))
        moved = np.linalg.norm(np.cross(b0, b1), axis=1)  # sin: exact where arccos is not
        if tilt[1]:
            assert np.max(np.abs(opened / t - 1)) < 1e-6
        else:
            assert np.max(np.abs(opened)) < 1e-4 * t
            assert np.max(np.abs(moved / (np.cos(att.boresight) * t) - 1)) < 1e-5


def test_the_responses_are_the_tilts_first_order():
    """A 1 arcsec tilt of random direction moves each crossing's phase and
    ordinate by its responses times the tilt, to 1e-4 arcsec (the second
    order; measured 2.6e-5 and 2.3e-6 arcsec); the responses are not small
    (the ordinate's about 1 arcsec per arcsec: the test can fail)."""
    f, fp = found(), focal_plane()
    n = len(f["det"])
    x, y, zero = fp.x[f["det"]], fp.y[f["det"]], np.zeros(n)
    angle = np.random.default_rng(0).uniform(0, 2 * np.pi, n)
    tilt = ARCSEC * np.stack([np.cos(angle), np.sin(angle)], axis=1)
    p0, e0, _ = crossing_observables(f["attitude"], f["planet_track"], x, y, zero, zero, zero)
    p1, e1, _ = crossing_observables(TiltedAttitude(f["attitude"], tilt), f["planet_track"], x, y,
                                     zero, zero, zero)
    j_p, j_e = nutation_responses(f["attitude"], f["planet_track"], x, y, zero, zero, zero)
    assert np.max(np.abs(p1 - p0 - np.sum(j_p * tilt, axis=1))) / ARCSEC < 1e-4
    assert np.max(np.abs(e1 - e0 - np.sum(j_e * tilt, axis=1))) / ARCSEC < 1e-4
    assert np.median(np.hypot(*j_e.T)) > 0.5


def test_the_nutation_is_one_tilt_a_pass_of_the_stated_amplitude():
    """Each crossing's tilt has the stated amplitude, one direction a pass,
    the directions spread round the circle (their mean vector within 4 of
    its sampling sd of zero); the other draws are unchanged (the times'
    normalised errors equal); the list carries the amplitude."""
    truth = random_truth(np.random.default_rng(1))
    a = simulate(4, truth, snr_min=-np.inf, sigma_attitude_arcsec=1.0)
    b = simulate(4, truth, snr_min=-np.inf, sigma_attitude_arcsec=1.0, nutation_arcsec=5.0)
    tilt = b.nutation_tilt
    assert np.allclose(np.hypot(*tilt.T), 5.0 * ARCSEC, rtol=1e-12)
    ring = b.crossings.ring
    for p in np.unique(ring):
        assert np.all(tilt[ring == p] == tilt[ring == p][0])
    _, first = np.unique(ring, return_index=True)
    unit = tilt[first] / (5.0 * ARCSEC)
    assert np.hypot(*unit.mean(axis=0)) < 4 * np.sqrt(0.5 / len(first))
    za, zb = ((s.crossings.time_s - s.true_time_s) / s.crossings.time_err_s for s in (a, b))
    assert np.allclose(za, zb, rtol=1e-9, atol=1e-9)
    assert np.array_equal(a.attitude_error, b.attitude_error)
    assert b.crossings.sigma_nutation == 5.0 * ARCSEC
    with pytest.raises(ValueError, match="nutation_arcsec"):
        simulate(4, truth, nutation_arcsec=-1.0)


def _fit(seed, model, nutation=5.0):
    """A random truth, each pass's attitude off by 1 arcsec and its body
    tilted by ``nutation`` arcsec, the posterior's mode and Laplace
    covariance (recentred once), the nutation marginalised ("nutation") or
    left out ("none"): the truth's squared Mahalanobis distance."""
    rng = np.random.default_rng(seed)
    truth = random_truth(rng)
    sim = simulate(int(rng.integers(2**31)), truth, sigma_attitude_arcsec=1.0,
                   nutation_arcsec=nutation)
    kw = {} if model == "nutation" else dict(sigma_nutation_arcsec=0.0)
    post = CrossingPosterior(sim.crossings, detectors=SAMPLED, **kw)
    x, _ = post.mode(iterations=3)
    post = post.recentred(x)
    x, cov = post.mode(iterations=2)
    r = x - truth_params(truth)
    return float(r @ np.linalg.solve(cov, r)), r / np.sqrt(np.diag(cov))


def test_the_sparse_laplace_is_the_dense_one_with_the_nutation():
    """The nutation's columns are ring nuisances SparseLaplace holds: its
    mode and the globals' covariance are the dense posterior's (1e-6 sd and
    1e-6 of the sd's product, as tests/test_crossing_laplace.py allows)."""
    from planck_bayes.bayes.posterior.crossing_laplace import SparseLaplace

    sim = simulate(7, random_truth(np.random.default_rng(3)), sigma_attitude_arcsec=1.0,
                   nutation_arcsec=5.0)
    post = CrossingPosterior(sim.crossings, detectors=tuple(focal_plane().names))
    assert post.responses.j_psi.shape[1] == 5 and post.responses.nutation.sum() == 2
    post = post.recentred(post.mode()[0])
    x, cov = post.mode()
    xs, factors = SparseLaplace(post).mode()
    sd = np.sqrt(np.diag(cov))
    assert np.max(np.abs(xs - x) / sd) < 1e-6
    assert np.max(np.abs(factors.globals_covariance() - cov[:6, :6])
                  / np.outer(sd[:6], sd[:6])) < 1e-6


@pytest.mark.slow
def test_the_nutation_marginalised_recovers_truths_and_left_out_does_not():
    """Forty random truths, each pass's attitude off by 1 arcsec and its
    body tilted by 5 arcsec: with the nutation marginalised the mean
    squared Mahalanobis distance of the truth is the chi-square's 10 (sd
    0.71; 3 of it allowed), every z-score within 5; left out, the mean is
    beyond 10 + 10 sd (the negative control)."""
    seeds = range(800, 840)
    fits = [_fit(s, "nutation") for s in seeds]
    d2 = np.array([d for d, _ in fits])
    z = np.array([v for _, v in fits])
    none = np.array([_fit(s, "none")[0] for s in seeds])
    sd = np.sqrt(2 * 10 / len(d2))
    print(f"nutation marginalised: mean d2 {d2.mean():.2f} (10 +- {sd:.2f}), rms z "
          f"{np.sqrt(np.mean(z**2, axis=0)).round(2)}; left out: mean d2 {none.mean():.1f}")
    assert abs(d2.mean() - 10.0) < 3 * sd
    assert np.max(np.abs(z)) < 5.0
    assert none.mean() > 10.0 + 10 * sd
