"""The beams' widths on crossings: the simulator's FWHM scatter
(planck_bayes/simulation/crossings.py), the crossing stand-in's circular
beams (planck_bayes/bayes/model/crossing_surrogate.py) and the width
nuisances the posterior marginalises
(planck_bayes/bayes/posterior/crossing_density.py)."""

from __future__ import annotations

import numpy as np
import pytest

from _crossing_cases import SAMPLED, focal_plane, random_truth, simulate, truth_params
from planck_bayes.bayes.posterior.crossing_density import CrossingPosterior
from planck_bayes.config import BeamPriorsConfig, BeamsConfig
from planck_bayes.errors import InputError
from planck_bayes.model.beams import nominal_beams

BEAMS = nominal_beams(BeamsConfig(), focal_plane())  # circular, the table's FWHM


def _posterior(sim, frac=0.03, **kw):
    return CrossingPosterior(sim.crossings, detectors=SAMPLED, beams=BEAMS,
                             beam_priors=BeamPriorsConfig(fwhm_frac_sd=frac), **kw)


def test_the_true_widths_are_drawn_last_and_change_only_the_amplitudes():
    """With the FWHM scatter on, the same crossings with the same noise
    draws (the scatter is drawn last: the times' normalised errors equal),
    the amplitudes the true beams'; the true widths scatter by the stated
    sd (40 detectors' worth over ten seeds: their sd within 4 of its
    sampling sd)."""
    truth = random_truth(np.random.default_rng(1))
    a = simulate(4, truth, snr_min=-np.inf)  # every pass kept: no cut at the margin
    b = simulate(4, truth, snr_min=-np.inf, fwhm_scatter_percent=3.0)
    assert a.true_fwhm is None and b.true_fwhm.shape == (4,)
    ca, cb = a.crossings, b.crossings
    assert np.array_equal(ca.ring, cb.ring) and np.array_equal(ca.det, cb.det)
    za, zb = ((s.crossings.time_s - s.true_time_s) / s.crossings.time_err_s for s in (a, b))
    assert np.allclose(za, zb, rtol=1e-9, atol=1e-9)
    assert not np.array_equal(ca.amp, cb.amp)
    ratio = np.concatenate([simulate(s, truth, fwhm_scatter_percent=3.0).true_fwhm
                            / focal_plane().fwhm for s in range(10)])
    assert abs(np.std(ratio - 1) / 0.03 - 1) < 4 / np.sqrt(2 * len(ratio))
    with pytest.raises(ValueError, match="fwhm_scatter_percent"):
        simulate(4, truth, fwhm_scatter_percent=-1.0)


def test_the_table_beams_given_are_the_default_model():
    """Circular beams of the table's FWHM given as ``beams``: the same
    profiles to the last bit and no phase shift, so the same log posterior
    (the width nuisances off: a zero prior sd)."""
    sim = simulate(4, random_truth(np.random.default_rng(1)), sigma_attitude_arcsec=1.0)
    plain = CrossingPosterior(sim.crossings, detectors=SAMPLED)
    given = CrossingPosterior(sim.crossings, detectors=SAMPLED, beams=BEAMS)
    assert np.array_equal(plain.expansion.s0, given.expansion.s0)
    assert np.all(given.expansion._phase0 == 0) and np.all(given.expansion._phase1 == 0)
    p = plain.reference_params + np.random.default_rng(0).normal(0, 2.0, (4, plain.ndim))
    assert np.max(np.abs(plain(p) - given(p))) < 1e-9 * np.max(np.abs(plain(p)))


def test_what_the_crossing_model_does_not_hold_is_refused():
    """Elliptical beams, time constants, and the ellipticity's,
    orientation's or time constant's nuisances are refused by name; so is
    the sparse Laplace with the width nuisances."""
    from planck_bayes.bayes.posterior.crossing_laplace import SparseLaplace

    sim = simulate(4, random_truth(np.random.default_rng(1)))
    with pytest.raises(ValueError, match="circular Gaussian beams only"):
        CrossingPosterior(sim.crossings, beams=BEAMS._replace(ellipticity=np.full(4, 1.1)))
    with pytest.raises(ValueError, match="circular Gaussian beams only"):
        CrossingPosterior(sim.crossings, beams=BEAMS._replace(tau_bol=np.full(4, 5e-3)))
    for name in ("ellipticity_sd", "angle_sd_deg", "tau_frac_sd"):
        with pytest.raises(InputError, match=f"priors.beams.{name}"):
            CrossingPosterior(sim.crossings, beams=BEAMS,
                              beam_priors=BeamPriorsConfig(**{name: 0.1}))
    with pytest.raises(ValueError, match="extra"):
        SparseLaplace(_posterior(sim))


def _fit(seed, model):
    """A random truth, each detector's FWHM off by 3 % (and each pass's
    attitude by 1 arcsec), the posterior's mode and Laplace covariance
    (recentred once) with the widths' nuisances ("beams") or the table's
    beams ("table"): the truth's squared Mahalanobis distance."""
    rng = np.random.default_rng(seed)
    truth = random_truth(rng)
    sim = simulate(int(rng.integers(2**31)), truth, fwhm_scatter_percent=3.0,
                   sigma_attitude_arcsec=1.0)
    post = _posterior(sim) if model == "beams" else CrossingPosterior(sim.crossings,
                                                                     detectors=SAMPLED)
    x, _ = post.mode(iterations=3)
    post = post.recentred(x)
    x, cov = post.mode(iterations=2)
    r = x - truth_params(truth)
    return float(r @ np.linalg.solve(cov, r)), r / np.sqrt(np.diag(cov)), post, sim


def test_the_widths_marginalised_recover_a_truth_and_the_table_beams_do_not():
    """One truth with each FWHM off by 3 %: with the widths' nuisances the
    truth's squared Mahalanobis distance is within the chi-square's (10
    degrees of freedom) 0.9999 quantile, 35.6, and each detector's width
    fitted at the reference within 1e-3 of its true one (measured 7e-5 to
    5e-4); with the table's beams it is far beyond."""
    d2, _, post, sim = _fit(500, "beams")
    assert d2 < 35.6
    seen = np.unique(post.obs.det)
    assert np.max(np.abs(post.width_scale[seen] - sim.true_fwhm[seen] / focal_plane().fwhm[seen])) \
        < 1e-3
    assert _fit(500, "table")[0] > 35.6


@pytest.mark.slow
def test_the_widths_marginalised_are_calibrated_over_truths():
    """Forty random truths, each detector's FWHM off by 3 %: with the
    widths' nuisances the mean squared Mahalanobis distance of the truth is
    the chi-square's 10 (sd 0.71 for 40; 3 of it allowed) and every
    z-score within 5; the table's beams are far off (the negative control:
    beyond 10 times it)."""
    seeds = range(600, 640)
    fits = [_fit(s, "beams")[:2] for s in seeds]
    d2 = np.array([d for d, _ in fits])
    z = np.array([v for _, v in fits])
    table = np.array([_fit(s, "table")[0] for s in seeds])
    sd = np.sqrt(2 * 10 / len(d2))
    print(f"widths marginalised: mean d2 {d2.mean():.2f} (10 +- {sd:.2f}), rms z "
          f"{np.sqrt(np.mean(z**2, axis=0)).round(2)}; table beams: mean d2 {table.mean():.1f}")
    assert abs(d2.mean() - 10.0) < 3 * sd
    assert np.max(np.abs(z)) < 5.0
    assert table.mean() > 100.0
