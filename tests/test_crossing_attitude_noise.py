"""The correlated attitude error of a scan without rings: the simulator's
draws (planck_bayes/simulation/crossings.py, ``attitude_errors``), the
posterior's marginalisation of them
(planck_bayes/bayes/posterior/crossing_density.py), the configuration's
keys (planck_bayes/simulation/crossing_mission.py), and the recovery of
random truths with the correlation modelled, as white, and left out."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest

from _crossing_cases import SAMPLED, focal_plane, random_truth, simulate, truth_params
from planck_bayes.bayes.posterior.crossing_density import CrossingPosterior
from planck_bayes.mission.scanning import SpinningScan
from planck_bayes.simulation.crossings import attitude_errors
from planck_bayes.units import ARCSEC

SPIN_S = SpinningScan().spin_period_s  # 1200 s


def test_the_correlated_draws_have_the_stated_covariance():
    """4000 draws (1000 seeds x 3 axes) of 40 passes, correlation time 5
    passes: the sd at the first and last pass is the stated one and the
    correlation of passes 1, 4 and 20 apart is ``exp(-dk / 5)``, each
    within 4 of its sampling sd (``(1 - rho^2) / sqrt(n)`` for a
    correlation); a correlation time three times longer is outside that
    (the statistic can fail). The white part alone is uncorrelated."""
    passes = np.arange(40)
    draws = np.concatenate([attitude_errors(np.random.default_rng(s), passes, 40, sigma_white=0.0,
                                            sigma_corr=2.0, corr_passes=5.0).T
                            for s in range(1000)])  # (3000 + ..., 40): rows a draw of one axis
    n = len(draws)
    for k in (0, 39):
        assert abs(np.std(draws[:, k]) / 2.0 - 1) < 4 / np.sqrt(2 * n)
    for lag in (1, 4, 20):
        r = np.mean([np.corrcoef(draws[:, k], draws[:, k + lag])[0, 1] for k in (0, 10, 19)])
        want, wrong = np.exp(-lag / 5.0), np.exp(-lag / 15.0)
        tol = 4 * (1 - want**2) / np.sqrt(n)
        assert abs(r - want) < tol
        assert abs(r - wrong) > tol
    white = np.concatenate([attitude_errors(np.random.default_rng(s), passes, 40, sigma_white=1.0).T
                            for s in range(300)])
    assert abs(np.corrcoef(white[:, 5], white[:, 6])[0, 1]) < 4 / np.sqrt(len(white))


def test_the_correlated_part_is_common_to_a_pass_and_leaves_the_white_draws():
    """With the correlated part on, each crossing's attitude error changes
    by an amount common to its pass (and not zero); the detections' noise
    draws, made first, are the same."""
    truth = random_truth(np.random.default_rng(2))
    a = simulate(3, truth, sigma_attitude_arcsec=1.0)
    b = simulate(3, truth, sigma_attitude_arcsec=1.0, sigma_attitude_corr_arcsec=5.0,
                 attitude_corr_hours=48.0)
    ca, cb = a.crossings, b.crossings
    assert np.array_equal(ca.ring, cb.ring) and np.array_equal(ca.amp_err, cb.amp_err)
    d = b.attitude_error - a.attitude_error
    for p in np.unique(ca.ring):
        sel = ca.ring == p
        assert np.all(d[sel] == d[sel][0])
    assert np.min(np.abs(d)) > 0
    assert cb.sigma_attitude_corr == 5.0 * ARCSEC and cb.attitude_corr_s == 48.0 * 3600.0
    with pytest.raises(ValueError, match="attitude_corr_hours"):
        simulate(3, truth, sigma_attitude_corr_arcsec=1.0, attitude_corr_hours=0.0)
    with pytest.raises(ValueError, match="sigma_attitude_corr_arcsec"):
        simulate(3, truth, sigma_attitude_corr_arcsec=-1.0)


def _dense_quad(post, r, white, corr, hours):
    """``r^T C^-1 r`` and ``log det C`` with ``C`` the phases' covariance
    formed densely from the simulator's law: white noise, each pass's
    white attitude error and the correlated one, ``corr^2 exp(-|dk| T /
    tau)`` between passes ``dk`` apart, through the posterior's responses."""
    obs = post.obs
    j = post.responses.j_psi  # (N, 3)
    same = obs.ring[:, None] == obs.ring[None, :]
    ar = np.exp(-np.abs(obs.ring[:, None] - obs.ring[None, :]) * SPIN_S / (hours * 3600.0))
    cov = np.diag(obs.phase_err**2) + (j @ j.T) * (white**2 * same + corr**2 * ar)
    sign, logdet = np.linalg.slogdet(cov)
    assert sign > 0
    return np.einsum("wi,wi->w", r, np.linalg.solve(cov, r.T).T), logdet


def test_the_posterior_marginalises_the_correlated_errors_with_the_simulators_covariance():
    """The phases' quadratic form and log-determinant of the crossing
    posterior (the correlated error taken from the crossing list, AR(1)
    over the passes) against the dense covariance of the simulator's law,
    at points a few arcsec from the truth: equal to 1e-8 of the value
    (the ring noise's own bound against dense algebra, tests/test_noise.py);
    the correlation time read as passes instead of hours misses by more
    than 1 %."""
    white, corr, hours = 1.0 * ARCSEC, 5.0 * ARCSEC, 48.0
    rng = np.random.default_rng(5)
    truth = random_truth(rng)
    sim = simulate(6, truth, sigma_attitude_arcsec=1.0, sigma_attitude_corr_arcsec=5.0,
                   attitude_corr_hours=hours)
    post = CrossingPosterior(sim.crossings, detectors=SAMPLED, use_amplitudes=False)
    assert post.star_tracker_corr == pytest.approx((corr, hours * 3600.0 / SPIN_S))
    assert len(np.unique(post.obs.ring)) > 10
    p = truth_params(truth) + rng.normal(0, 3.0, (4, post.ndim))
    r = post.residuals(p)[0]
    quad, logdet = _dense_quad(post, r, white, corr, hours)
    assert np.max(np.abs(post.noise.quad(r) / quad - 1)) < 1e-8
    assert abs(post.noise.logdet() - logdet) < 1e-8 * abs(logdet)
    wrong, _ = _dense_quad(post, r, white, corr, hours * SPIN_S / 3600.0)
    assert np.min(np.abs(post.noise.quad(r) / wrong - 1)) > 0.01
    # left out (star_tracker_corr's sd zero): the white part alone
    bare = CrossingPosterior(sim.crossings, detectors=SAMPLED, use_amplitudes=False,
                             star_tracker_corr=(0.0, 1.0))
    quad0, _ = _dense_quad(bare, r, white, 0.0, hours)
    assert np.max(np.abs(bare.noise.quad(r) / quad0 - 1)) < 1e-8


def test_the_sparse_laplace_refuses_the_correlated_errors():
    """SparseLaplace does not reproduce the AR(1) chain: refused, by name."""
    from planck_bayes.bayes.posterior.crossing_laplace import SparseLaplace

    sim = simulate(6, random_truth(np.random.default_rng(5)), sigma_attitude_corr_arcsec=5.0)
    post = CrossingPosterior(sim.crossings, detectors=SAMPLED)
    with pytest.raises(ValueError, match="ar1"):
        SparseLaplace(post)


def _fit(seed, model, *, white=1.0, corr=5.0, hours=72.0):
    """A random truth, its simulation with the white and the correlated
    attitude errors, and the posterior's mode and Laplace covariance
    (recentred once) under ``model``: "ar1" (the list's own, the
    simulator's law), "white" (white of the same total variance) or
    "none" (the correlated part left out). The truth's squared Mahalanobis
    distance over the ten parameters, and over the mission means of psi_ref
    and alpha_frp."""
    rng = np.random.default_rng(seed)
    truth = random_truth(rng)
    sim = simulate(int(rng.integers(2**31)), truth, sigma_attitude_arcsec=white,
                   sigma_attitude_corr_arcsec=corr, attitude_corr_hours=hours)
    kw = {"ar1": {}, "white": dict(star_tracker_corr=(0.0, 1.0),
                                   sigma_star_tracker_arcsec=float(np.hypot(white, corr))),
          "none": dict(star_tracker_corr=(0.0, 1.0))}[model]
    post = CrossingPosterior(sim.crossings, detectors=SAMPLED, **kw)
    x, _ = post.mode(iterations=3)
    post = post.recentred(x)
    x, cov = post.mode(iterations=2)
    r = x - truth_params(truth)
    means = [0, 2]  # psi_ref0, alpha_frp0
    return (float(r @ np.linalg.solve(cov, r)),
            float(r[means] @ np.linalg.solve(cov[np.ix_(means, means)], r[means])),
            r / np.sqrt(np.diag(cov)))


@pytest.mark.slow
def test_the_correlated_errors_marginalised_recover_truths_and_white_ones_do_not():
    """Forty random truths and noise draws, each pass's attitude off by a
    white 1 arcsec and a correlated 5 arcsec (correlation time 72 h, about
    six passes of the case's 27 in two weeks), about each ecliptic axis.

    With the correlation modelled (the simulator's AR(1)), the mean over
    the truths of the squared Mahalanobis distance is the chi-square's 10
    (its sd 0.71 for 40 draws; 3 of it allowed) and that of the mission
    means (psi_ref0, alpha_frp0) the chi-square's 2 (sd 0.32); every
    z-score within 5. The negative controls: the correlated part left out
    (the white 1 arcsec only) is far too narrow (mean distance beyond 30);
    the correlation ignored (white of the same total variance, 5.1 arcsec)
    makes the mission means' intervals too narrow: their distance above
    2 + 3 sd."""
    seeds = range(300, 340)
    d2, d2_means, z = (np.array(v) for v in zip(*[_fit(s, "ar1") for s in seeds]))
    white = np.array([_fit(s, "white")[1] for s in seeds])
    none = np.array([_fit(s, "none")[0] for s in seeds])
    sd, sd_means = np.sqrt(2 * 10 / len(d2)), np.sqrt(2 * 2 / len(d2))
    print(f"AR(1): mean d2 {d2.mean():.2f} (10 +- {sd:.2f}), the means' {d2_means.mean():.2f} "
          f"(2 +- {sd_means:.2f}), rms z {np.sqrt(np.mean(z**2, axis=0)).round(2)}; "
          f"white: the means' {white.mean():.2f}; left out: mean d2 {none.mean():.1f}")
    assert abs(d2.mean() - 10.0) < 3 * sd
    assert abs(d2_means.mean() - 2.0) < 3 * sd_means
    assert np.max(np.abs(z)) < 5.0
    assert none.mean() > 30.0
    assert white.mean() > 2.0 + 3 * sd_means


EXAMPLE = Path(__file__).resolve().parent.parent / "examples" / "litebird.toml"


def test_the_configuration_names_the_correlated_error():
    """``noise.star_tracker_corr_arcsec`` on a continuous scan is the
    correlated attitude error's sd, its time ``star_tracker_corr_rings``
    rings of ``mission.ring_hours``; off in the example."""
    from planck_bayes.config import load_config
    from planck_bayes.simulation.crossing_mission import crossing_mission

    config = load_config(EXAMPLE)
    with warnings.catch_warnings():  # ERFA's "dubious year" for leap seconds after 2030
        warnings.simplefilter("ignore")
        assert crossing_mission(config).sigma_attitude_corr_arcsec == 0.0
        mission = crossing_mission(config.override(noise__star_tracker_corr_arcsec=2.0,
                                                   noise__star_tracker_corr_rings=12.0,
                                                   mission__ring_hours=2.0, mission__n_rings=12))
    assert mission.sigma_attitude_corr_arcsec == 2.0 and mission.attitude_corr_hours == 24.0


@pytest.mark.parametrize("line, message", [
    ("star_tracker_corr_arcsec = -1.0", "noise.star_tracker_corr_arcsec = -1.0"),
    ("star_tracker_corr_rings = 0.0", "noise.star_tracker_corr_rings = 0.0"),
])
def test_a_bad_correlated_error_is_one_line_and_status_2(tmp_path, capsys, line, message):
    from planck_bayes.cli import main

    text = EXAMPLE.read_text().replace("[noise]\n", f"[noise]\n{line}\n")
    path = tmp_path / "bad.toml"
    path.write_text(text)
    assert main(["simulate", "--config", str(path), "-o", str(tmp_path / "x.ecsv")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]
    assert not (tmp_path / "x.ecsv").exists()


@pytest.mark.slow  # a day's search of 22 detectors and its simulation: about 3 s
def test_a_simulated_table_read_back_carries_the_correlated_error(tmp_path):
    """``planck-bayes simulate`` with the correlated error on: the table
    read back carries its sd and time to its posterior."""
    from planck_bayes.cli import main
    from planck_bayes.simulation.crossing_mission import read_crossings

    text = EXAMPLE.read_text().replace(
        "[noise]\n", "[noise]\nstar_tracker_corr_arcsec = 3.0\nstar_tracker_corr_rings = 48.0\n")
    text = text.replace("n_rings = 720", "n_rings = 72")
    path = tmp_path / "c.toml"
    path.write_text(text)
    out = tmp_path / "lb.ecsv"
    assert main(["-q", "simulate", "--config", str(path), "-o", str(out)]) == 0
    crossings, _, _ = read_crossings(out)
    assert crossings.sigma_attitude_corr == 3.0 * ARCSEC
    assert crossings.attitude_corr_s == 48.0 * 3600.0
    post = CrossingPosterior(crossings)
    assert post.star_tracker_corr == pytest.approx((3.0 * ARCSEC, 48.0 * 3600.0 / SPIN_S))


@pytest.mark.slow
def test_every_attitude_and_beam_error_at_once_is_calibrated():
    """Forty random truths with each pass off by a white 1 arcsec, a
    correlated 3 arcsec (48 h) and a 3 arcsec nutation, and each FWHM off
    by 3 %: the posterior with all of them (the list's attitude errors,
    the widths' nuisances) gives a mean squared Mahalanobis distance of
    the chi-square's 10 (sd 0.71; 3 of it allowed), every z-score within
    5; the AR(1) chain's and the nutation's columns are both there."""
    from planck_bayes.config import BeamPriorsConfig, BeamsConfig
    from planck_bayes.model.beams import nominal_beams

    beams = nominal_beams(BeamsConfig(), focal_plane())
    d2, z = [], []
    for seed in range(900, 940):
        rng = np.random.default_rng(seed)
        truth = random_truth(rng)
        sim = simulate(int(rng.integers(2**31)), truth, sigma_attitude_arcsec=1.0,
                       sigma_attitude_corr_arcsec=3.0, attitude_corr_hours=48.0,
                       nutation_arcsec=3.0, fwhm_scatter_percent=3.0)
        post = CrossingPosterior(sim.crossings, detectors=SAMPLED, beams=beams,
                                 beam_priors=BeamPriorsConfig(fwhm_frac_sd=0.03))
        assert post.star_tracker_corr is not None and post.responses.nutation.sum() == 2
        x, _ = post.mode(iterations=3)
        post = post.recentred(x)
        x, cov = post.mode(iterations=2)
        r = x - truth_params(truth)
        d2.append(float(r @ np.linalg.solve(cov, r)))
        z.append(r / np.sqrt(np.diag(cov)))
    d2, z = np.array(d2), np.array(z)
    sd = np.sqrt(2 * 10 / len(d2))
    print(f"all at once: mean d2 {d2.mean():.2f} (10 +- {sd:.2f}), rms z "
          f"{np.sqrt(np.mean(z**2, axis=0)).round(2)}")
    assert abs(d2.mean() - 10.0) < 3 * sd
    assert np.max(np.abs(z)) < 5.0
