"""The marginalised-offsets sampler against plain emcee over all
parameters, on a reduced focal plane: means and standard deviations agree
within their Monte Carlo errors."""

import emcee
import numpy as np
import pytest

from planck_bayes.mission.config import Config
from planck_bayes.bayes.marginal import MarginalOffsets
from planck_bayes.bayes.posterior import Posterior
from planck_bayes.lsq.method import solve
from planck_bayes.detections.observations import Observations
from planck_bayes.bayes.sampling import initial_walkers
from planck_bayes.simulation.simulator import prepare, simulate
from planck_bayes.units import ARCSEC

DETECTORS = ("217-1", "LFI-27M")


@pytest.mark.slow
def test_marginal_sampler_matches_plain_emcee(short_mission):
    """On the short mission (the autumn 2008 transits, 958 detections:
    eight times fewer than the full mission, which took 115 s here)."""
    _, obs, _ = short_mission
    lsq = solve(obs)
    post = Posterior(obs, detectors=DETECTORS, reference=lsq.calibration)
    marg = MarginalOffsets(post)
    rng = np.random.default_rng(11)
    x0 = lsq.calibration.as_vector() / ARCSEC
    cov = lsq.covariance / ARCSEC**2
    names = list(lsq.focal_plane.detectors)
    start = list(x0)
    full_cov = np.zeros((post.ndim, post.ndim))
    full_cov[:6, :6] = cov
    for j, d in enumerate(DETECTORS):
        k = names.index(d)
        start += [lsq.focal_plane.dx[k] / ARCSEC, lsq.focal_plane.dy[k] / ARCSEC]
        full_cov[6 + 2 * j:8 + 2 * j, 6 + 2 * j:8 + 2 * j] = lsq.focal_plane.cov[k] / ARCSEC**2

    plain = emcee.EnsembleSampler(24, post.ndim, post, vectorize=True)
    plain.random_state = np.random.RandomState(1).get_state()
    plain.run_mcmc(initial_walkers(np.array(start), full_cov, 24, rng, post), 3000, progress=False)
    tau_p = plain.get_autocorr_time(tol=0)
    xp = plain.get_chain(discard=int(3 * tau_p.max()), flat=True)

    fast = emcee.EnsembleSampler(16, 6, marg, vectorize=True)
    fast.random_state = np.random.RandomState(2).get_state()
    fast.run_mcmc(initial_walkers(x0, cov, 16, rng, marg), 2000, progress=False)
    tau_m = fast.get_autocorr_time(tol=0)
    th = fast.get_chain(discard=int(3 * tau_m.max()), thin=5, flat=True)
    xm = np.concatenate([th, marg.draw_offsets(th, rng)], axis=1)

    ess_p = len(xp) / tau_p
    ess_m = np.full(post.ndim, len(th) * 5 / tau_m.max())
    for k, name in enumerate(post.names):
        sp, sm = xp[:, k].std(), xm[:, k].std()
        err_mean = np.hypot(sp / np.sqrt(ess_p[k]), sm / np.sqrt(ess_m[k]))
        assert abs(xp[:, k].mean() - xm[:, k].mean()) < 4 * err_mean, name
        err_ratio = np.sqrt(1 / (2 * ess_p[k]) + 1 / (2 * ess_m[k]))
        assert abs(sm / sp - 1) < 4 * err_ratio, name


def test_marginal_equals_the_full_posterior_with_arcsec_offsets():
    """With true detector offsets of arcsec (every detector that saw a
    planet, random 1 arcsec, on the short mission) the marginal of the
    globals equals the full posterior at the offsets' conditional mode, up
    to a constant, across draws of the globals' posterior: the spread of the
    difference is below 0.1 with the default refinement (0.022 measured at
    1 sd; it was 0.19 before build_posterior rebuilt the posterior at its
    mode until the mode stood still), and at draws 2 sd out below 0.5 with
    it (0.12) and above 1 without (1.7). The first version, expanded about
    zero offsets, was wrong by a spread of hundreds and a gradient of 95 sd
    in the boresight on the full mission."""
    from planck_bayes.bayes.job import build_posterior

    config = Config().override(mission__start="2008-09-15", mission__n_rings=1500,
                               truth__detector_offsets="random", truth__offset_sigma_arcsec=1.0)
    sim = simulate(config)
    detectors = tuple(dict.fromkeys(np.asarray(sim.detections["detector"]).astype(str)))
    setup = build_posterior(sim, detectors=detectors)
    post, center = setup.posterior, setup.start
    mode, cov = post.mode(center)
    converged = MarginalOffsets(post, refine=8)

    def spread(marg, scale):
        draws = np.random.default_rng(4).multivariate_normal(mode[:6], scale**2 * cov[:6, :6], 8)
        gaps = []
        for t in draws:
            full = post(np.concatenate([t, converged.conditional_mean(t[None])[0]])[None])[0]
            gaps.append(full - marg(t[None])[0])
        return np.ptp(gaps)

    assert spread(MarginalOffsets(post), 1) < 0.1
    assert spread(MarginalOffsets(post), 2) < 0.5
    assert spread(MarginalOffsets(post, refine=0), 2) > 1.0
