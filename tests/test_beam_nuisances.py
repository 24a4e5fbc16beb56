"""The extended (real-beam) posterior: its stand-in against the exact
beam model, the beam priors' propagation against draws, the exclusion
rule, and the fit of a realistic mission that today's model gets wrong."""

import numpy as np
import pytest

from planck_bayes.bayes.model.beam_nuisances import beam_prior_sd
from planck_bayes.bayes.job import build_posterior, excluded, truth_arcsec
from planck_bayes.bayes.posterior.density import Posterior
from planck_bayes.detections.observations import Observations
from planck_bayes.errors import FitError, InputError
from planck_bayes.mission.focalplane_io import focal_plane_of
from planck_bayes.model.beams import beam_covariance, nominal_beams
from planck_bayes.simulation.simulator import prepare, simulate
from planck_bayes.simulation.truth import true_beams
from planck_bayes.units import ARCSEC, FWHM_TO_SIGMA

from conftest import realistic_beams

# the real beams of examples/realistic.toml alone (its [beams] and
# [priors.beams]; the pointing noise and drift it also holds at their
# defaults): the instrument these beam tests were written for
REALISTIC = realistic_beams()
SHORT = REALISTIC.override(mission__start="2008-09-15", mission__n_rings=1500)


@pytest.fixture(scope="module")
def mission():
    prep = prepare(SHORT)
    return prep, [simulate(SHORT, prepared=prep, noise_seed=np.random.SeedSequence([7, k]))
                  for k in range(3)]


def test_stand_in_matches_the_exact_beam_model(mission):
    """With elliptical, tilted beams and time constants, the stand-in's
    phase residuals, ordinates and profiles against the exact model."""
    _, sims = mission
    obs = Observations.from_simulation(sims[0])
    post = Posterior(obs, detectors=("217-1",), beams=nominal_beams(SHORT.beams, obs.focal_plane))
    rng = np.random.default_rng(0)
    p = post.reference_params + rng.normal(0, 2.0, (3, post.ndim))
    r_psi, profile, eta = post.model(p)
    r_x, profile_x, eta_x = post.model(p, exact=True)
    assert np.max(np.abs(eta - eta_x)) < 1e-10
    assert np.max(np.abs(r_psi - r_x)) < 1e-10
    c = post.peak_amplitudes[post.groups]
    assert np.max(np.abs(c * (profile - profile_x)) / post.obs.amp_err) < 0.1
    # the beam's phase shift is there: far beyond the phase errors
    circular = Posterior(obs, detectors=("217-1",))
    shift = post.model(p)[0] - circular.model(p)[0]
    assert np.median(np.abs(shift) / post.obs.phase_err) > 5


def test_prior_propagation_matches_draws_of_the_true_beams():
    """The width scale's and kappa's prior sd per detector, propagated from
    [priors.beams], against the spread of the simulator's true beams drawn
    with the same scatter (200 draws: 5 % sampling error on an sd)."""
    fp = focal_plane_of(REALISTIC)
    nominal = nominal_beams(REALISTIC.beams, fp)
    width_sd, kappa_sd = beam_prior_sd(nominal, REALISTIC.priors.beams)

    def features(b):
        _, s_ac, s_cc = beam_covariance(b.fwhm * FWHM_TO_SIGMA, b.ellipticity, b.angle)
        return 0.5 * np.log(s_cc), s_ac / s_cc

    rng = np.random.default_rng(1)
    draws = np.array([features(true_beams(REALISTIC, fp, rng)) for _ in range(200)])
    assert np.allclose(draws[:, 0].std(0) / width_sd, 1, atol=0.2)
    # kappa is linear in the angle only near the truth: compare the median ratio
    ratio = draws[:, 1].std(0) / kappa_sd
    assert abs(np.median(ratio) - 1) < 0.1 and ratio.min() > 0.7


def test_exclusion_rule(mission):
    _, sims = mission
    obs = Observations.from_simulation(sims[0])
    kept = excluded(obs, REALISTIC.priors.beams)
    planets = np.asarray(obs.planets)[obs.planet]
    channel = obs.focal_plane.channel_ghz[obs.det]
    drop = (planets == "jupiter") & (channel > 217)
    assert drop.sum() > 0 and len(kept) == len(obs) - drop.sum()
    assert not np.any((np.asarray(kept.planets)[kept.planet] == "jupiter")
                      & (kept.focal_plane.channel_ghz[kept.det] > 217))
    with pytest.raises(InputError, match="beams"):
        build_posterior(sims[0], beams="gaussian")


@pytest.mark.slow
def test_extended_model_fits_a_realistic_mission_that_today_s_gets_wrong(mission):
    """Three realisations of the realistic short mission: with the
    extended model every |z| of the globals and of 217-1's and LFI-27M's
    offsets below 4; with today's circular, exactly known beams, the
    boresight and the roll are off by more than 20 sigma, or it finds no
    mode at all (FitError)."""
    _, sims = mission
    worst_ext, worst_today = 0.0, np.inf
    for sim in sims:
        zs = {}
        for beams in ("circular", "extended"):
            try:
                s = build_posterior(sim, detectors=("217-1", "LFI-27M"), beams=beams)
            except FitError:  # today's model may find no mode at all
                assert beams == "circular"
                zs[beams] = np.full(10, np.inf)
                continue
            mode, cov = s.posterior.mode(s.start)
            truth = truth_arcsec(sim, s.posterior.names)
            zs[beams] = (mode - np.array([truth[n] for n in s.posterior.names])) / np.sqrt(np.diag(cov))
        worst_ext = max(worst_ext, np.abs(zs["extended"]).max())
        worst_today = min(worst_today, np.abs(zs["circular"][2:6]).max())
    assert worst_ext < 4
    assert worst_today > 20
