"""planck_bayes/simulation/crossings.py: the crossing simulator on a
LiteBIRD-like scan."""

from __future__ import annotations

import numpy as np
import pytest

from _crossing_cases import START, found, focal_plane, random_truth, simulate
from planck_bayes.mission.scanning import SpinningScan
from planck_bayes.model.quaternions import detector_rotation, multiply, rotate
from planck_bayes.units import ARCMIN

Z = np.array([0.0, 0.0, 1.0])


def test_the_search_finds_every_pass_of_one_day():
    """Against a brute-force search on a 1 s grid over the first day (the
    planet and the anti-Sun longitude linear from the day's first
    crossing): every pass closer than 80 arcmin is found, at its time to
    2 s, and every pass found closer than 80 arcmin is one of the brute
    force's within 90 (the band; the margin for the linear planet)."""
    f = found()
    scan, fp = SpinningScan(), focal_plane()
    i0 = np.argmin(f["t_s"])
    t0, att, track = f["t_s"][i0], f["attitude"], f["planet_track"]
    t = np.arange(0.0, 86400.0, 1.0)
    q = scan.attitude(t, att.anti_sun_lon[i0] + att.anti_sun_rate[i0] * (t - t0))
    p = track.direction[i0] + (t - t0)[:, None] * track.velocity[i0]
    p /= np.linalg.norm(p, axis=1, keepdims=True)
    first = f["t_s"] < 86400.0
    for k in range(len(fp)):
        los = rotate(multiply(q, detector_rotation(fp.x[k], fp.y[k])), Z)
        d = np.arccos(np.clip(np.sum(los * p, axis=1), -1, 1))
        m = np.flatnonzero((d[1:-1] <= d[:-2]) & (d[1:-1] < d[2:])) + 1
        brute = {limit: t[m[d[m] < limit * ARCMIN]] for limit in (80, 90)}
        mine = f["t_s"][first & (f["det"] == k)]
        close = f["t_s"][first & (f["det"] == k) & (np.abs(f["eta"]) < 80 * ARCMIN)]
        assert len(brute[80]) > 0
        assert all(np.min(np.abs(mine - tc)) < 2.0 for tc in brute[80])
        assert all(np.min(np.abs(brute[90] - tc)) < 2.0 for tc in close)


def test_the_simulation_is_reproducible_and_its_noise_as_stated():
    """Same seed, same bytes; another seed, other draws; the observed times
    scattered about the true ones by their stated errors (chi-square of
    N values within 4 sigma of N)."""
    truth = random_truth(np.random.default_rng(1))
    a, b, c = simulate(7, truth), simulate(7, truth), simulate(8, truth)
    assert np.array_equal(a.crossings.time_s, b.crossings.time_s)
    assert np.array_equal(a.crossings.amp, b.crossings.amp)
    assert not np.array_equal(a.crossings.amp[:5], c.crossings.amp[:5])
    z = (a.crossings.time_s - a.true_time_s) / a.crossings.time_err_s
    n = len(z)
    assert abs(np.sum(z**2) - n) < 4 * np.sqrt(2 * n)
    assert np.all(a.crossings.amp / a.crossings.amp_err >= 5.0)


def test_the_truth_moves_the_crossings():
    """A psi_ref of 60 arcsec delays every crossing by about psi_ref over the
    spin rate (a turn of the spin phase; the precession makes it differ
    by up to the rates' ratio); with no truth the crossings stay at their
    nominal epochs."""
    from planck_bayes.model.geometry import CalibrationParameters
    from planck_bayes.simulation.crossings import CrossingTruth

    fp = focal_plane()
    zero = CrossingTruth(CalibrationParameters(), np.zeros(len(fp)), np.zeros(len(fp)))
    still = simulate(3, zero)
    assert np.max(np.abs(still.true_time_s)) < 1e-6
    shifted = simulate(3, CrossingTruth(CalibrationParameters.from_arcsec(psi_ref0=60.0),
                                        np.zeros(len(fp)), np.zeros(len(fp))))
    expected = 60.0 / (360 * 3600) * SpinningScan().spin_period_s  # [s]
    ratio = shifted.true_time_s / expected
    assert np.all((ratio > 0.7) & (ratio < 1.3)) and np.std(ratio) > 1e-3


def test_bad_input_is_refused():
    from dataclasses import replace

    from planck_bayes.simulation.crossings import find_crossings

    with pytest.raises(ValueError, match="duration_days"):
        find_crossings(SpinningScan(), focal_plane(), ("jupiter",), start=START, duration_days=0)
    truth = random_truth(np.random.default_rng(0))
    with pytest.raises(ValueError, match="one offset per detector"):
        simulate(1, replace(truth, dx=truth.dx[:2]))
    with pytest.raises(ValueError, match="sigma_attitude_arcsec"):
        simulate(1, truth, sigma_attitude_arcsec=-1.0)
    sim = simulate(1, truth)
    with pytest.raises(ValueError, match="time_err_s"):
        replace(sim.crossings, time_err_s=0 * sim.crossings.time_err_s)
    with pytest.raises(ValueError, match="nutation"):
        replace(sim.crossings, sigma_nutation=-1e-6)


def test_the_attitude_errors_are_common_to_a_pass():
    """With sigma_attitude_arcsec = 5: each pass's crossings share one
    rotation, the passes' rotations scatter by 5 arcsec per axis (within
    the sample sd's 4 sigma), the crossing list states the sd; without,
    none is drawn."""
    from planck_bayes.units import ARCSEC

    truth = random_truth(np.random.default_rng(2))
    a = simulate(9, truth, sigma_attitude_arcsec=5.0)
    c = a.crossings
    assert c.sigma_star_tracker == 5.0 * ARCSEC
    passes, first = np.unique(c.ring, return_index=True)
    assert np.array_equal(a.attitude_error, a.attitude_error[first][np.searchsorted(passes, c.ring)])
    sd = np.std(a.attitude_error[first]) / ARCSEC
    n = a.attitude_error[first].size
    assert abs(sd - 5.0) < 4 * 5.0 / np.sqrt(2 * n)
    assert len(passes) < len(c)  # some passes cross the planet with several detectors
    assert not np.any(simulate(9, truth).attitude_error)
