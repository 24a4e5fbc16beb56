"""The marginalised-offsets sampler against plain emcee over all
parameters, on a reduced focal plane: means and standard deviations agree
within their Monte Carlo errors."""

import emcee
import numpy as np
import pytest

from planck_bayes.config import Config
from planck_bayes.bayes.posterior.marginal import MarginalOffsets
from planck_bayes.bayes.posterior.density import Posterior
from planck_bayes.lsq.method import solve
from planck_bayes.detections.observations import Observations
from planck_bayes.bayes.sampling.driver import initial_walkers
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


#: module fixtures built once under -n: their tests on one worker (tests/conftest.py)
XDIST_SHARED = ("arcsec_offsets",)


@pytest.fixture(scope="module")
def arcsec_offsets():
    """The short mission with true detector offsets of arcsec (every
    detector that saw a planet, random 1 arcsec), its posterior over all of
    their offsets at its mode (build_posterior), the mode and the Laplace
    covariance."""
    from planck_bayes.bayes.job import build_posterior

    config = Config().override(mission__start="2008-09-15", mission__n_rings=1500,
                               truth__detector_offsets="random", truth__offset_sigma_arcsec=1.0)
    sim = simulate(config)
    detectors = tuple(dict.fromkeys(np.asarray(sim.detections["detector"]).astype(str)))
    setup = build_posterior(sim, detectors=detectors)
    post = setup.posterior
    mode, cov = post.mode(setup.start)
    return post, mode, cov


def _draws(mode, cov, scale):
    return np.random.default_rng(4).multivariate_normal(mode[:6], scale**2 * cov[:6, :6], 8)


def test_refinement_converges_with_arcsec_offsets(arcsec_offsets):
    """Self-consistency only (the class against itself; the independent
    reference is the next test): the marginal of the globals, with the
    default refinement, equals the full posterior at the class's own
    8-refinement conditional mean up to a constant, across draws of the
    globals' posterior: the spread of the difference below 0.01 at 1 sd
    (1.1e-3 measured), below 0.05 at 2 sd (1.3e-2), and above 0.1 without
    the refinement (0.32). The first version, expanded about zero offsets,
    was wrong by a spread of hundreds and a gradient of 95 sd in the
    boresight on the full mission."""
    post, mode, cov = arcsec_offsets
    converged = MarginalOffsets(post, refine=8)

    def spread(marg, scale):
        t = _draws(mode, cov, scale)
        full = post(np.concatenate([t, converged.conditional_mean(t)], axis=1))
        return np.ptp(full - marg(t))

    assert spread(MarginalOffsets(post), 1) < 0.01
    assert spread(MarginalOffsets(post), 2) < 0.05
    assert spread(MarginalOffsets(post, refine=0), 2) > 0.1


def _conditional_maximum(post, mode, cov, theta, h=1e-3, tol=1e-5):
    """The full posterior maximised over the offsets at each row of
    ``theta``, by brute force on ``post`` itself: Newton steps with the
    offsets' conditional precision from the full posterior's Laplace
    covariance (Posterior.mode) and gradients by central differences of
    ``h`` arcsec (the log-posterior's third derivative in an offset reaches
    2e4 per arcsec^3 where its curvature is 4e6: h = 0.05 gives gradient
    errors of 9 and the steps diverge). Returns the offsets and the
    log-posterior there; asserts that the last step's predicted gain is
    below ``tol``."""
    n = post.ndim - 6
    hinv = np.linalg.inv(np.linalg.inv(cov)[6:, 6:])
    delta = np.tile(mode[6:], (len(theta), 1))
    steps = np.concatenate([np.eye(n), -np.eye(n)]) * h
    for _ in range(12):
        points = np.concatenate([np.hstack([np.tile(t, (2 * n, 1)), d + steps])
                                 for t, d in zip(theta, delta)])
        f = post(points).reshape(len(theta), 2, n)
        grad = (f[:, 0] - f[:, 1]) / (2 * h)
        step = grad @ hinv
        delta = delta + step
        if np.max(np.einsum("wi,wi->w", grad, step)) < tol:
            break
    assert np.max(np.einsum("wi,wi->w", grad, step)) < tol
    return delta, post(np.hstack([theta, delta]))


@pytest.mark.slow
def test_marginal_equals_the_full_posterior_with_arcsec_offsets(arcsec_offsets):
    """The marginal of the globals equals the full posterior at the
    offsets' conditional maximum up to a constant, across draws of the
    globals' posterior, against an independent reference: the conditional
    maximum found by brute force on the full Posterior alone
    (:func:`_conditional_maximum`, no MarginalOffsets code; its last
    step's gradient norm 0.002-0.14). Measured: a spread of 1.1e-3 at 1 sd and 1.3e-2 at 2 sd
    (bounds 0.01 and 0.05), the 8-refinement conditional mean within
    1.4e-3 arcsec of the reference's (bound 0.01 arcsec). The class with
    the Jacobian fixed at the reference failed every one: a spread of 0.22
    and 0.87, 0.23 arcsec off (dy[545-2]), 0.06-1.0 below the maximum.

    What this does not compare: the Laplace marginal has ``-log det
    H(theta) / 2`` more, the class's ``H`` is constant, and ``H`` at the
    conditional point spreads that term by 0.042 at 1 sd and 0.105 at 2 sd
    (the module's notes): equality up to a constant holds for the maximum
    over the offsets, not for the integral."""
    post, mode, cov = arcsec_offsets
    marg = MarginalOffsets(post)
    converged = MarginalOffsets(post, refine=8)
    for scale, bound in ((1, 0.01), (2, 0.05)):
        t = _draws(mode, cov, scale)
        delta, best = _conditional_maximum(post, mode, cov, t)
        mean = converged.conditional_mean(t)
        at_class = post(np.concatenate([t, mean], axis=1))
        assert np.all(at_class <= best + 1e-4), best - at_class
        assert np.max(best - at_class) < 1e-3, best - at_class
        assert np.abs(mean - delta).max() < 0.01, np.abs(mean - delta).max()
        assert np.ptp(best - marg(t)) < bound, (scale, np.ptp(best - marg(t)))


def test_far_from_the_mode_log_p_falls(arcsec_offsets):
    """Along eight random directions of the globals, 1 to 300 sd from the
    mode, the marginal's log p falls at least as 0.9 of the quadratic its
    1 sd value sets (measured: 0.997 of it or more), and near the mode (2 sd,
    where the chi-square reached and Gauss-Newton's predicted minimum
    agree) it is the predicted minimum's. Without the guard the predicted
    minimum ran below the chi-square reached by up to 741 at 10 sd, and log
    p rose to +4e14 above the mode's at 30 sd (measured on this fixture)."""
    post, mode, cov = arcsec_offsets
    marg = MarginalOffsets(post)
    sd = np.sqrt(np.diag(cov)[:6])
    u = np.random.default_rng(1).standard_normal((8, 6))
    u /= np.linalg.norm(u, axis=1)[:, None]
    at_mode = marg(mode[None, :6])[0]
    curvature = -2 * (marg(mode[:6] + u * sd) - at_mode)  # per sd^2, along each direction
    for k in (2, 5, 10, 30, 100, 300):
        drop = marg(mode[:6] + k * u * sd) - at_mode
        assert np.all(drop <= -0.9 * k**2 * curvature / 2), (k, drop / (k**2 * curvature / 2))
    near = mode[:6] + 2 * u * sd
    point, b, chi2 = marg._conditional(near)
    predicted = chi2 - np.sum(b * (b @ marg._hinv), axis=1)
    prior = -0.5 * np.sum((near / post.priors.global_sd_arcsec) ** 2, 1)
    np.testing.assert_array_equal(marg(near), prior - 0.5 * predicted)
