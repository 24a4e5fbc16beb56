"""The ring-error widths as hyperparameters (planck_bayes/bayes/posterior/hyper.py):
the quadrature against a brute-force integral over the width, the width
recovered, and the posterior widened where the data's star tracker is
worse than the nominal one."""

import warnings

import numpy as np
import pytest
from scipy.special import logsumexp

from planck_bayes.bayes.posterior.hyper import WidthMarginal
from planck_bayes.bayes.posterior.density import Posterior
from planck_bayes.detections.observations import Observations
from planck_bayes.errors import InputError
from planck_bayes.lsq.method import solve
from planck_bayes.config import Config
from planck_bayes.simulation.simulator import simulate
from planck_bayes.units import ARCSEC


#: module fixtures built once under -n: their tests on one worker (tests/conftest.py)
XDIST_SHARED = ("wide",)


@pytest.fixture(scope="module")
def wide():
    """A short mission simulated with a 1.5 arcsec star tracker, its
    posterior built with the nominal 1.0 arcsec (at its mode)."""
    config = Config().override(mission__start="2008-09-15", mission__n_rings=1500,
                               noise__star_tracker_arcsec=1.5)
    obs = Observations.from_simulation(simulate(config))
    lsq = solve(obs, focal_plane=False)
    post = Posterior(obs, reference=lsq.calibration, sigma_star_tracker_arcsec=1.0)
    post = post.recentred(post.mode()[0])
    return post, WidthMarginal(post, ("star_tracker",), log_sd=1.0, nodes=3)


def test_quadrature_matches_a_brute_force_integral(wide):
    post, wm = wide
    x, cov = wm.laplace()
    sd = np.sqrt(np.diag(cov))
    thetas = np.array([x, x + 2 * sd * np.eye(6)[2], x - 2 * sd * np.eye(6)[3], x + 1.5 * sd * np.eye(6)[0]])
    # the integral over h = log(sigma / sigma0) on a fine grid (trapezoid)
    h_sd = np.sqrt(wm.h_cov[0, 0])
    grid = wm.h_hat[0] + np.linspace(-7, 7, 33) * h_sd
    logf = []
    for h in grid:
        node = post.with_widths(sigma_star_tracker=wm.sigma0[0] * np.exp(h))
        logf.append(-0.5 * h**2 / wm.log_sd**2 + node.log_likelihood(thetas) - 0.5 * node.noise.logdet())
    logf = np.array(logf)  # (grid, theta)
    brute = logsumexp(logf, axis=0) + np.log(grid[1] - grid[0])
    quad = wm.log_likelihood(thetas)
    assert np.allclose(quad - quad[0], brute - brute[0], atol=0.02)
    # negative control: the width fixed at the prior median is far off
    fixed = post.log_likelihood(thetas)
    assert np.max(np.abs((fixed - fixed[0]) - (brute - brute[0]))) > 0.3


def test_width_recovered_and_posterior_widened(wide):
    post, wm = wide
    median, log_sd = wm.width_summary()["star_tracker"]
    assert abs(np.log(median / 1.5)) < 4 * log_sd
    assert log_sd < 0.2  # the data fix it far better than the prior (1.0)
    _, cov = wm.laplace()
    _, cov0 = post.mode()
    ratio = np.sqrt(np.diag(cov) / np.diag(cov0))
    assert np.all(ratio[2:4] > 1.1)  # the boresight: the star tracker's parameters
    assert np.all(ratio > 0.98)


def test_width_posterior_reported_near_the_true_width(wide):
    """The reported posterior of the width (data simulated with 1.5 arcsec,
    the prior's median 1.0, log-sd 1): its median within 4 of its log-sd
    of 1.5 and more than 2 above 1.0 (the data, not the prior, put it
    there; the short mission fixes it to 13 %); the log-normal's mean above its
    median and the central 68 % interval about it; the interval the
    sandwich's, wider than the Laplace curvature's (the second-order terms'
    fourth moments, module notes)."""
    _, wm = wide
    rec = wm.width_posterior()["star_tracker"]
    assert rec["method"] == "adjusted"
    assert abs(np.log(rec["median"] / 1.5)) < 4 * rec["sd_log"], rec
    assert np.log(rec["median"] / 1.0) > 2 * rec["sd_log"], rec
    assert rec["low_68"] < rec["median"] < rec["mean"] < rec["high_68"]
    assert rec["sd"] == pytest.approx(rec["mean"] * np.sqrt(np.expm1(rec["sd_log"]**2)))
    assert np.sqrt(wm.h_cov_reported[0, 0]) == pytest.approx(rec["sd_log"])
    assert rec["sd_log"] > 1.2 * rec["sd_log_laplace"]
    assert wm.width_summary(sandwich=False)["star_tracker"][1] == pytest.approx(rec["sd_log_laplace"])


def test_score_covariance_is_the_curvature_under_the_models_own_gaussian(wide):
    """The sandwich's ``J`` against a known answer: replicates drawn from the
    model's own Gaussian (``noise.draw``: the second-order terms Gaussian,
    as the model takes them) give a score covariance equal to the
    likelihood's curvature, within 4 of its sampling error (the score nearly
    Gaussian then: relative sd sqrt(2 / M)); the replicates with the exact
    sum of squares give twice that and more (the 1.4 times too narrow
    Laplace interval of docs/validation.md, squared)."""
    _, wm = wide
    h_lik = 1.0 / wm.h_cov[0, 0] - 1.0 / wm.log_sd**2
    node = wm._at(wm.sigma0 * np.exp(wm.h_hat))
    rng = np.random.default_rng(3)
    m = 600
    j_gauss = wm.score_covariance(m, rng, draws=node.noise.draw(rng, m))[0, 0]
    assert abs(j_gauss / h_lik - 1.0) < 4 * np.sqrt(2.0 / m), j_gauss / h_lik
    j_exact = wm.score_covariance(1024, np.random.default_rng(4))[0, 0]
    assert j_exact / h_lik > 2.0, j_exact / h_lik
    # the interval is a function of the data and the seed, not of chance
    again = WidthMarginal(wm.post, ("star_tracker",), log_sd=1.0, nodes=3)
    assert np.array_equal(again.h_cov_sandwich, wm.h_cov_sandwich)


def test_replicates_have_the_models_covariance(wide):
    """The exact quadratic replicates and the model's Gaussian share their
    first two moments (the model's second-order columns match the sum of
    squares' covariance): per detection the amplitude errors' variance
    agrees within 5 sampling sd (heavy tails allowed for: the fourth moment
    estimated from the draws), and the mean is zero (the blur takes
    ``E deta^2`` out)."""
    _, wm = wide
    node, d_psi, d_amp = wm.replicate_residuals(np.random.default_rng(5), 4000)
    g_psi, g_amp = node.noise.draw(np.random.default_rng(6), 4000)
    jup = np.argsort(np.var(g_amp, axis=0))[-20:]  # the amplitudes the ring errors move most
    for d, g in ((d_psi, g_psi), (d_amp[:, jup], g_amp[:, jup])):
        v_d, v_g = d.var(axis=0), g.var(axis=0)
        sd = np.sqrt((np.mean(d**4, axis=0) - v_d**2 + 2 * v_g**2) / len(d))
        assert np.all(np.abs(v_d - v_g) < 5 * sd)
        assert np.all(np.abs(d.mean(axis=0)) < 5 * np.sqrt(v_d / len(d)))


def test_bad_hyperparameters(wide):
    post, _ = wide
    with pytest.raises(InputError, match="hyper_widths"):
        WidthMarginal(post, ("spin",))
    with pytest.raises(InputError, match="width_log_sd"):
        WidthMarginal(post, ("star_tracker",), log_sd=0.0)


def test_uncorrelated_ar1_is_the_white_star_tracker(short_mission):
    """A correlation length far below a ring (consecutive rings
    uncorrelated to 1e-40) is a white star tracker of variance white^2 + corr^2: the same
    log-likelihood and log-determinant; a long one is not."""
    _, obs, lsq = short_mission
    ref = lsq.calibration
    white = Posterior(obs, reference=ref, sigma_star_tracker_arcsec=np.hypot(1.0, 0.8))
    ar1 = Posterior(obs, reference=ref, sigma_star_tracker_arcsec=1.0,
                    star_tracker_corr=(0.8, 0.01))
    assert ar1.noise._factor.rho.max() < 1e-40  # exp(-1 / 0.01) between consecutive rings
    p = white.reference_params + 0.3 * np.random.default_rng(2).standard_normal((4, 6))
    assert np.allclose(ar1.log_likelihood(p), white.log_likelihood(p), rtol=1e-8, atol=1e-6)
    assert np.isclose(ar1.noise.logdet(), white.noise.logdet(), rtol=1e-10)
    slow = Posterior(obs, reference=ref, sigma_star_tracker_arcsec=1.0,
                     star_tracker_corr=(0.8, 50.0))
    assert slow.noise._factor.rho.max() > 0.9
    assert abs(slow.noise.logdet() - white.noise.logdet()) > 10.0


def test_noise_options_follow_the_configuration():
    from planck_bayes.bayes.posterior.density import noise_options

    assert noise_options(Config()) == {}
    c = Config().override(noise__star_tracker_corr_arcsec=0.5, noise__star_tracker_corr_rings=10.0,
                          priors__amplitude_floor_percent=0.2, priors__ring_gain_percent=1.0)
    kw = noise_options(c)
    assert kw["star_tracker_corr"] == (0.5, 10.0)  # [arcsec], [rings]
    assert kw["amplitude_floor"] == 0.002 and kw["ring_gain"] == 0.01


@pytest.mark.slow
def test_sample_posterior_with_hyperparameters_and_ar1(tmp_path):
    """sample_posterior with the white star tracker's width marginalised and
    the AR(1) star tracker, on data whose white star tracker is 2.0 arcsec
    where the mission's [noise] says 1.0 (the prior's median):

    * the width (marginalised by quadrature, not sampled: its posterior is
      the WidthMarginal's the sampler targets) lands within 4 of its
      posterior log-sd of the truth, 2.0, and more than 4 away from the
      prior's median, 1.0: the data, not the prior, put it there;
    * the chain's log-probabilities are the AR(1) target's (up to a
      constant, to rounding), and not those of the same target with a white
      star tracker, which differ from draw to draw by more than 1;
    * the sampled globals' sd are the target's Laplace sd within 4 of their
      sampling error ``1 / sqrt(2 ESS)``, and their means within 4 sd of the
      truth."""
    from dataclasses import replace

    from planck_bayes.bayes.sampling.inference import az
    from planck_bayes.bayes.job import sample_posterior
    from planck_bayes.bayes.sampling.driver import ConvergenceWarning

    nominal = Config().override(mission__start="2008-09-15", mission__n_rings=1500,
                                noise__star_tracker_corr_arcsec=0.7,
                                priors__hyper_widths=["star_tracker"], priors__width_log_sd=1.0)
    sim = simulate(nominal.override(noise__star_tracker_arcsec=2.0))
    sim = replace(sim, config=nominal)  # the data's star tracker worse than documented
    with warnings.catch_warnings():  # 250 steps, not converged: ESS about 600
        warnings.simplefilter("ignore", ConvergenceWarning)
        run = sample_posterior(sim, run="hyper", chains_dir=tmp_path, max_steps=250,
                               progress=False)
    post, pr = run.posterior, nominal.priors
    assert np.isclose(post.sigma_star_tracker, 1.0 * ARCSEC)
    target = WidthMarginal(post, pr.hyper_widths, log_sd=pr.width_log_sd, nodes=pr.width_nodes)
    median, log_sd = target.width_summary()["star_tracker"]
    assert abs(np.log(median / 2.0)) < 4 * log_sd, (median, log_sd)
    assert abs(np.log(median / 1.0)) > 4 * log_sd, (median, log_sd)

    res = run.result
    x = res.samples().reshape(-1, 6)
    lp = res.log_prob[res.burn::res.thin].ravel()
    assert np.ptp(lp - target(x)) < 1e-4
    white = Posterior(post._obs_input, post.options.replace(star_tracker_corr=None),
                      reference=post.reference)
    assert not white.noise.coupled_rings and post.noise.coupled_rings
    white_target = WidthMarginal(white, pr.hyper_widths, log_sd=pr.width_log_sd,
                                 nodes=pr.width_nodes)
    assert np.ptp(lp - white_target(x)) > 1.0

    _, cov = target.laplace()
    sd = x.std(axis=0, ddof=1)
    ess = az.ess(run.idata)
    ess = np.array([float(ess[name]) for name in post.names])
    assert np.all(np.abs(np.log(sd / np.sqrt(np.diag(cov)))) < 4 / np.sqrt(2 * ess)), (
        sd / np.sqrt(np.diag(cov)), ess)
    truth = np.array([run.truth[name] for name in post.names])
    assert np.all(np.abs(x.mean(axis=0) - truth) < 4 * sd)
    assert '"hyper_widths"' in run.idata.attrs["identity"]
    # the width's posterior reported: in the run, its summary rows and RUN.nc
    from planck_bayes.bayes.sampling.inference import WIDTH_GROUP, load_netcdf

    rec = run.widths["star_tracker"]
    assert rec["median"] == pytest.approx(median) and rec["method"] == "adjusted"
    assert rec["sd_log"] == pytest.approx(log_sd) and rec["sd_log"] > rec["sd_log_laplace"]
    assert abs(np.log(rec["median"] / 2.0)) < 4 * rec["sd_log"], rec
    row = run.summary()[-1]
    assert row["parameter"] == "sigma_star_tracker" and row["median"] == pytest.approx(rec["median"])
    assert [r["parameter"] for r in run.summary()[:-1]] == post.names
    stored = load_netcdf(run.nc_path)[WIDTH_GROUP]["sigma_star_tracker"]
    assert stored.attrs["units"] == "arcsec"
    assert float(stored.sel(statistic="low_68")) == pytest.approx(rec["low_68"])


def test_amplitude_floor_and_ring_gain(short_mission):
    """The floor enters once (not again on recentring), in quadrature; the
    ring gain is one more ring nuisance, loosening the amplitudes' fit: a
    column per ring, the model amplitude of each of its detections, of
    prior variance ``ring_gain**2``. Against the plain operator and the
    Woodbury identity written here (the gain columns U of all rings,
    jointly: the peak amplitudes tie the rings together),
    ``quad_gain(r) = quad(r) - b^T (I / g^2 + U^T Pi U)^-1 b``,
    ``b = U^T Pi r``, for random residuals and for the model's at 1 arcsec
    of boresight; and a gain of 1 % in every ring, put into the data, costs
    the gain model about one unit of chi-square per ring (its prior) and the
    plain model far more. The peaks are the white-noise fit
    (``amplitude_iterations=0``), the same in both posteriors."""
    _, obs, lsq = short_mission
    post = Posterior(obs, reference=lsq.calibration, amplitude_floor=0.01)
    order = np.argsort(obs.ring, kind="stable")
    expect = np.hypot(obs.amp_err[order], 0.01 * np.abs(obs.amp[order]))
    assert np.allclose(post.obs.amp_err, expect, rtol=1e-12)
    again = post.recentred(post.reference_params)
    assert np.allclose(again.obs.amp_err, expect, rtol=1e-12)
    g = 0.01
    plain = Posterior(obs, reference=lsq.calibration, amplitude_iterations=0)
    gain = Posterior(obs, reference=lsq.calibration, amplitude_iterations=0, ring_gain=g)
    assert gain.noise._factor.m == plain.noise._factor.m + 1
    assert np.array_equal(gain.peak_amplitudes, plain.peak_amplitudes)
    # U: (rings, N) amplitude columns, zero in phase
    n = len(plain.obs)
    rings, r_of = np.unique(plain.obs.ring, return_inverse=True)
    model_amp = plain.peak_amplitudes[plain.groups] * plain.expansion.s0
    u_amp = np.zeros((len(rings), n))
    u_amp[r_of, np.arange(n)] = model_amp
    pu_psi, pu_amp = plain.apply_pi(np.zeros_like(u_amp), u_amp)
    core = np.eye(len(rings)) / g**2 + u_amp @ pu_amp.T

    def woodbury(r_psi, r_amp):
        p_psi, p_amp = plain.apply_pi(r_psi, r_amp)
        b = r_amp @ pu_amp.T + r_psi @ pu_psi.T  # U^T Pi r
        quad = np.sum(r_psi * p_psi, 1) + np.sum(r_amp * p_amp, 1)
        return quad - np.einsum("wi,wi->w", b, np.linalg.solve(core, b.T).T)

    rng = np.random.default_rng(5)
    r_psi = rng.standard_normal((3, n)) * plain.obs.phase_err
    r_amp = rng.standard_normal((3, n)) * plain.obs.amp_err
    assert np.allclose(gain.noise.quad(r_psi, r_amp), woodbury(r_psi, r_amp), rtol=1e-8)
    p = plain.reference_params[None] + np.array([[0, 0, 1.0, 0, 0, 0]])  # 1 arcsec of boresight
    assert np.allclose(-2 * gain.log_likelihood(p), woodbury(*plain.residuals(p)), rtol=1e-8)
    # a 1 % gain in every ring, in the data: the gain model absorbs it
    gains = g * rng.choice([-1.0, 1.0], len(rings))
    shifted = plain.residuals(plain.reference_params[None])
    shifted = (shifted[0], shifted[1] + (gains[r_of] * model_amp)[None])
    base = plain.residuals(plain.reference_params[None])
    cost_gain = gain.noise.quad(*shifted)[0] - gain.noise.quad(*base)[0]
    cost_plain = plain.noise.quad(*shifted)[0] - plain.noise.quad(*base)[0]
    assert abs(cost_gain) < 2 * len(rings)
    assert cost_plain > 10 * len(rings)


def test_adjusted_posterior_is_the_laplace_one_for_a_gaussian_likelihood(wide):
    """The reported posterior against a known answer: with ``J`` equal to
    the likelihood's curvature ``H_l`` (a Gaussian likelihood) the
    adjusted likelihood times the prior is the Laplace ``N(h_marg,
    H^-1)``, ``h_marg`` the mode moved by the calibration's integral; with
    ``J = 2 H_l`` its sd is wider, and its centre pulled towards the
    prior's."""
    _, wm = wide
    h_lik = np.linalg.inv(wm.h_cov) - np.eye(1) / wm.log_sd**2
    h_marg = wm.h_hat + wm.h_cov @ wm.calibration_marginal_gradient()
    mean, cov = wm._adjusted_posterior(h_lik)
    assert np.allclose(cov, wm.h_cov, rtol=1e-10) and np.allclose(mean, h_marg, rtol=1e-10)
    mean2, cov2 = wm._adjusted_posterior(2 * h_lik)
    assert cov2[0, 0] > 1.5 * cov[0, 0] and abs(mean2[0]) < abs(mean[0])
