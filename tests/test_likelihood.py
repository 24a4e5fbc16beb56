"""The posterior: each approximation against the exact computation it
stands for, vectorisation, the independence switch, bad input."""


import numpy as np
import pytest

from planck_bayes.mission.config import Config
from planck_bayes.errors import InputError
from planck_bayes.model.geometry import transit
from planck_bayes.bayes.posterior import Posterior
from planck_bayes.lsq.method import solve
from planck_bayes.detections.observations import Observations
from planck_bayes.model.photometry import disc_beam_response
from planck_bayes.simulation.simulator import prepare, simulate
from planck_bayes.units import ARCSEC

# a short mission: the autumn 2008 transit of Jupiter and Neptune's
SHORT = Config().override(mission__start="2008-09-15", mission__n_rings=1500)


@pytest.fixture(scope="module")
def setup():
    prep = prepare(SHORT)
    sim = simulate(SHORT, prepared=prep)
    obs = Observations.from_simulation(sim, focal_plane=prep.geometry.focal_plane)
    lsq = solve(obs, focal_plane=False)
    post = Posterior(obs, detectors=("217-1", "LFI-27M"), reference=lsq.calibration)
    return prep, obs, lsq, post


def _point(post, lsq, rng, scale=1.0):
    theta = lsq.calibration.as_vector() / ARCSEC
    offs = rng.normal(0, 2.0 * scale, 2 * len(post.detectors))
    return np.concatenate([theta + rng.normal(0, 3.0 * scale, 6), offs])


def test_expansions_match_the_exact_forward_model(setup):
    """Phases and ordinates of the posterior's model against the exact
    `transit` at parameters arcsec to arcmin from the reference."""
    prep, obs, lsq, post = setup
    rng = np.random.default_rng(0)
    o = post.obs  # ring-ordered
    fp = o.focal_plane
    for scale, zero_offsets in ((1.0, False), (20.0, False), (1.0, True), (20.0, True)):
        p = _point(post, lsq, rng, scale)
        if zero_offsets:  # the polynomial fast path in roll and boresight
            p[6:] = 0.0
        r_psi, _, eta = post.model(p)
        theta = p[:6] * ARCSEC
        dx = np.zeros(len(fp))
        dy = np.zeros(len(fp))
        for k, d in enumerate(post.detectors):
            i = list(fp.names).index(d)
            dx[i], dy[i] = p[6 + 2 * k] * ARCSEC, p[7 + 2 * k] * ARCSEC
        psi_ref = theta[0] + theta[1] * o.t
        d_alpha = theta[2] + theta[3] * o.t
        rho = theta[4] + theta[5] * o.t
        phase, eta_exact = transit(o.spin, o.planet_vec, o.x + dx[o.det], o.y + dy[o.det],
                                   boresight=o.boresight + d_alpha, psi_ref=psi_ref, roll=rho)
        r_exact = (o.phase - phase + np.pi) % (2 * np.pi) - np.pi
        assert np.max(np.abs(eta[0] - eta_exact)) < 1e-10
        assert np.max(np.abs(r_psi[0] - r_exact)) < 1e-10


def test_profile_expansion_within_5_arcsec(setup):
    """The third-order profile is within 1e-6 of the peak up to 5 arcsec
    from the reference ordinate; beyond, the model uses the exact one."""
    _, _, lsq, post = setup
    o = post.obs
    peak = disc_beam_response(np.zeros(len(o)), o.radius, o.sigma_beam, 1.0)
    for de in (-5 * ARCSEC, 1 * ARCSEC, 5 * ARCSEC):
        series = post._s0 + de * (post._s1 + de * (post._s2 / 2 + de * post._s3 / 6))
        exact = disc_beam_response(post._eta_ref + de, o.radius, o.sigma_beam, 1.0)
        assert np.max(np.abs(series - exact) / peak) < 1e-6
    # far from the reference (an arcmin of boresight) the model is exact
    p = np.concatenate([lsq.calibration.as_vector() / ARCSEC, np.zeros(4)])
    p[2] += 60.0
    _, profile, eta = post.model(p)
    exact = disc_beam_response(eta[0], o.radius, o.sigma_beam, 1.0) + post._blur
    assert np.allclose(profile[0], exact, rtol=1e-12, atol=0)


def test_vectorised_equals_one_by_one(setup):
    _, _, lsq, post = setup
    rng = np.random.default_rng(1)
    p = np.array([_point(post, lsq, rng, 0.05) for _ in range(7)])
    together = post(p)
    apart = np.array([post(q) for q in p])
    assert np.allclose(together, apart, rtol=0, atol=1e-6)


def test_woodbury_and_projection_match_dense_algebra(setup):
    """On a one-ring-group subset, the likelihood's Woodbury sums and the
    per-transit amplitude projection equal the dense computation."""
    prep, obs, lsq, _ = setup
    rings = np.unique(obs.ring)
    sub = obs.subset(np.isin(obs.ring, rings[40:46]))
    post = Posterior(sub, reference=lsq.calibration)
    p = lsq.calibration.as_vector() / ARCSEC + 0.01
    r_psi, profile, _ = post.model(p)
    r_amp = post._amp - post._c_ref[post._g] * profile[0]
    n = len(r_amp)
    m = post._m
    n_r = len(post._rings)
    r = np.concatenate([r_psi[0], r_amp])
    big_n = np.diag(np.concatenate([1 / post._w_psi, 1 / post._w_a]))
    j = np.zeros((2 * n, m * n_r))
    for i in range(n):
        cols = slice(m * post._r[i], m * (post._r[i] + 1))
        j[i, cols] = post._jw_psi[i] / post._w_psi[i]
        j[n + i, cols] = post._kw_amp[i] / post._w_a[i]
    st, nut = post.sigma_star_tracker, post.sigma_nutation
    prior = np.tile(np.r_[st**2, st**2, nut**2 / 2, nut**2 / 2, np.ones(m - 4)], n_r)
    c = big_n + j @ np.diag(prior) @ j.T
    s = np.zeros((2 * n, post.n_groups))
    s[n + np.arange(n), post._g] = post._s0
    ci_r = np.linalg.solve(c, r)
    ci_s = np.linalg.solve(c, s)
    quad = r @ ci_r - (s.T @ ci_r) @ np.linalg.solve(s.T @ ci_s, s.T @ ci_r)
    assert np.isclose(post.log_likelihood(p)[0], -0.5 * quad, rtol=1e-6, atol=1e-3)


def test_independent_switch_is_far_too_narrow(setup):
    """Treating detections as independent makes the boresight's curvature
    far larger: its posterior far too narrow."""
    prep, obs, lsq, post = setup
    indep = Posterior(obs, reference=lsq.calibration, ring_errors=False)
    full = Posterior(obs, reference=lsq.calibration)
    x = lsq.calibration.as_vector() / ARCSEC

    def curvature(f, k, h):
        e = np.zeros(6)
        e[k] = h
        return -(f(x + e) - 2 * f(x) + f(x - e)) / h**2

    for k, h in ((2, 0.01), (4, 0.01)):
        assert curvature(indep, k, h) > 20 * curvature(full, k, h)


def test_bad_input(setup):
    _, obs, lsq, _ = setup
    with pytest.raises(InputError, match="LFI-99"):
        Posterior(obs, detectors=("LFI-99",))
    with pytest.raises(InputError, match="repeated"):
        Posterior(obs, detectors=("217-1", "217-1"))
    with pytest.raises(InputError, match="gauge"):
        Posterior(obs, gauge="sometimes")
    post = Posterior(obs, reference=lsq.calibration)
    with pytest.raises(ValueError, match="expected 6 parameters"):
        post(np.zeros(5))
    assert post(np.full(6, np.nan)) == -np.inf


def test_apply_pi_is_the_likelihood_metric(setup):
    _, _, lsq, post = setup
    rng = np.random.default_rng(5)
    p = np.array([_point(post, lsq, rng, 0.05) for _ in range(3)])
    r_psi, r_amp = post.residuals(p)
    p_psi, p_amp = post.apply_pi(r_psi, r_amp)
    chi2 = np.sum(r_psi * p_psi, 1) + np.sum(r_amp * p_amp, 1)
    # terms of 1e7 cancel in r . Pi r: equal to 1e-3 (it was 5e-2 with the
    # explicit inverse of each ring's Woodbury matrix)
    assert np.allclose(-0.5 * chi2, post.log_likelihood(p), rtol=0, atol=1e-3)


def test_second_order_nuisances_absorb_the_beam_curvature(setup):
    """The ring errors' second-order effect on the amplitudes,
    ``S'' (j_d . u)^2 / 2`` per detection, lies in the span of each ring's
    second-order nuisances to a small fraction of the amplitude noise, for
    ring errors drawn as the simulator draws them (Gaussian star tracker,
    fixed-amplitude nutation); without them it is many sigma."""
    from planck_bayes.bayes.posterior import _second_order_nuisances

    _, _, _, post = setup
    j_eta, prior_var, nutation = post._responses[1], post._responses[2], post._responses[3]
    ring, n_rings = post._r, len(post._rings)
    err = post.obs.amp_err
    coef2 = 0.5 * post._c_ref[post._g] * post._s2
    cols = coef2[:, None] * _second_order_nuisances(j_eta, prior_var, nutation, coef2**2 / err**2,
                                                    ring, n_rings)
    var_eta = np.sum(j_eta**2 * prior_var, axis=1)
    rng = np.random.default_rng(3)
    worst, worst_without = 0.0, 0.0
    for _ in range(10):
        u = rng.standard_normal((n_rings, len(prior_var))) * np.sqrt(prior_var)
        phi = rng.uniform(0, 2 * np.pi, n_rings)
        amp = np.sqrt(2 * prior_var[nutation][0])
        u[:, nutation] = amp * np.stack([np.cos(phi), np.sin(phi)], axis=1)
        exact = coef2 * (np.sum(j_eta * u[ring], axis=1) ** 2 - var_eta)
        for k in range(n_rings):
            idx = np.flatnonzero(ring == k)
            fit = np.linalg.lstsq(cols[idx] / err[idx, None], exact[idx] / err[idx], rcond=None)[0]
            worst = max(worst, np.abs(exact[idx] - cols[idx] @ fit).max() / err[idx].min())
        worst_without = max(worst_without, np.abs(exact / err).max())
    assert worst_without > 10
    assert worst < 0.1


def test_second_order_nuisance_covariance_matches_draws():
    """The covariance of the features v^2 and v w for the mixed ring errors
    (two Gaussian, two fixed-amplitude nutation components) against draws."""
    from planck_bayes.bayes.posterior import _second_order_nuisances

    rng = np.random.default_rng(11)
    prior_var = np.array([1.0, 1.0, 0.5, 0.5])
    nutation = np.array([False, False, True, True])
    # one ring, two detections whose responses differ by 5 %, as in a ring
    j = rng.normal(size=4) + 0.05 * rng.normal(size=(2, 4))
    cols = _second_order_nuisances(j, prior_var, nutation, np.ones(2), np.zeros(2, int), 1)
    # the model's covariance of the two detections' deta^2
    model = cols @ cols.T
    n = 400_000
    u = rng.standard_normal((n, 4))
    phi = rng.uniform(0, 2 * np.pi, n)
    u[:, 2], u[:, 3] = np.cos(phi), np.sin(phi)  # amplitude 1: variance 1/2 each
    d2 = (u @ j.T) ** 2
    drawn = np.cov(d2.T)
    assert np.allclose(model, drawn, rtol=0.02, atol=0.02 * drawn.max())


def test_ring_error_responses_use_accurate_peak_amplitudes():
    """The ring errors' amplitude responses scale with each group's peak
    amplitude. Against the amplitudes fitted from the same detections with
    the exact, error-free pointing: with the white-noise fit, or built at the
    least-squares solution, the responses are wrong by several amplitude
    sigma; fitted with the ring errors marginalised and rebuilt at the
    mode, by a small fraction of one."""
    import planck_bayes.bayes.posterior as likelihood

    config = SHORT.override(noise__nutation_arcsec=0.0)
    quiet = config.override(noise__star_tracker_arcsec=0.0)
    prep = prepare(config)
    obs = Observations.from_simulation(simulate(config, prepared=prep),
                                          focal_plane=prep.geometry.focal_plane)
    prep_q = prepare(quiet)
    obs_q = Observations.from_simulation(simulate(quiet, prepared=prep_q),
                                            focal_plane=prep_q.geometry.focal_plane)
    assert np.array_equal(obs.amp, obs_q.amp)  # the star tracker errs in the report only
    truth = prep.truth.calibration
    exact = Posterior(obs_q, reference=truth, ring_errors=False)
    profile = exact.model(truth.as_vector() / ARCSEC)[1][0]
    w = 1.0 / exact.obs.amp_err**2
    c_true = (np.bincount(exact._g, weights=w * exact._amp * profile)
              / np.bincount(exact._g, weights=w * profile**2))

    def response_error(post):
        """Largest error of a 1-sigma ring error's amplitude response [amplitude sd]."""
        _, j_eta, prior_var, _ = post._responses
        resp = np.abs(post._s1[:, None] * j_eta * np.sqrt(prior_var)).max(1)
        rel = post._c_ref / c_true - 1
        return np.max(np.abs(rel[post._g] * post._c_ref[post._g] * resp) / post.obs.amp_err)

    lsq = solve(obs, focal_plane=False)
    at_lsq = Posterior(obs, reference=lsq.calibration)
    at_mode = at_lsq.recentred(at_lsq.mode()[0])
    assert response_error(at_mode) < 0.5
    assert response_error(at_lsq) > 2
    saved = likelihood._AMPLITUDE_ITERATIONS
    try:
        likelihood._AMPLITUDE_ITERATIONS = 0  # the white-noise fit
        white = Posterior(obs, reference=lsq.calibration)
        assert response_error(white.recentred(white.mode()[0])) > 2
    finally:
        likelihood._AMPLITUDE_ITERATIONS = saved


def test_mode_and_laplace_covariance_match_emcee(setup):
    """Posterior.mode's Gauss-Newton mode and inverse Hessian against an
    emcee run of the same posterior: means within 4 Monte Carlo errors,
    sd within 10 %."""
    import emcee

    _, _, lsq, post = setup
    x0 = np.concatenate([lsq.calibration.as_vector() / ARCSEC, np.zeros(4)])
    mode, cov = post.mode(x0)
    sd = np.sqrt(np.diag(cov))
    rng = np.random.default_rng(8)
    p0 = mode + 0.5 * rng.standard_normal((32, post.ndim)) * sd
    sampler = emcee.EnsembleSampler(32, post.ndim, post, vectorize=True)
    sampler.random_state = np.random.RandomState(8).get_state()
    sampler.run_mcmc(p0, 2500, progress=False)
    x = sampler.get_chain(discard=500, flat=True)
    tau = np.max(sampler.get_autocorr_time(discard=500, quiet=True))
    mc_err = x.std(0) * np.sqrt(tau / len(x))
    assert np.all(np.abs(x.mean(0) - mode) < 4 * mc_err + 1e-3 * sd)
    assert np.allclose(x.std(0) / sd, 1, atol=0.1)
    with pytest.raises(ValueError, match="start must have"):
        post.mode(np.zeros(3))


def test_monomial_matrix_equals_the_roll_boresight_series(setup):
    """The detectors-at-nominal path (one matrix product over the globals'
    monomials) equals the roll and boresight series it expands."""
    _, _, lsq, _ = setup
    post = Posterior(setup[1], reference=lsq.calibration)
    rng = np.random.default_rng(2)
    x = lsq.calibration.as_vector() / ARCSEC + rng.normal(0, 2.0, (8, 6))
    r_psi, profile, eta = post.model(x)
    theta, _ = post.split(x)
    t = post._t
    psi_ref = theta[:, 0:1] + theta[:, 1:2] * t
    d_alpha = theta[:, 2:3] + theta[:, 3:4] * t
    rho = theta[:, 4:5] + theta[:, 5:6] * t
    r2, p2, e2 = post._finish(post._fast(post._alpha_fast, rho, d_alpha),
                              post._fast(post._lead_fast, rho, d_alpha), psi_ref)
    assert np.abs(r_psi - r2).max() < 1e-14 and np.abs(eta - e2).max() < 1e-14
    # the model amplitudes agree to a millionth of their noise
    c = post._c_ref[post._g]
    assert np.max(np.abs(c * (profile - p2)) / post.obs.amp_err) < 1e-6


def test_sampled_offsets_path_equals_the_general_series(setup):
    """With sampled offsets, the nominal detectors by the monomial matrix and
    the sampled detectors' detections by the series equal the series for
    every detection."""
    _, _, lsq, post = setup
    rng = np.random.default_rng(6)
    x = np.array([_point(post, lsq, rng) for _ in range(5)])
    r_psi, profile, eta = post.model(x)
    theta, offsets = post.split(x)
    alpha_d, lead = post._general(theta, offsets, slice(None))
    r2, p2, e2 = post._finish(alpha_d, lead, theta[:, 0:1] + theta[:, 1:2] * post._t)
    assert 0 < len(post._offset_rows) < len(post._t)
    # the monomial matrix drops the roll's third-order terms (below 1e-11 rad
    # for |rho| < 1e-3, see Posterior._roll_boresight_coefficients)
    assert np.abs(r_psi - r2).max() < 1e-11 and np.abs(eta - e2).max() < 1e-11
    # which moves the amplitudes by less than 1e-3 of their noise
    c = post._c_ref[post._g]
    assert np.max(np.abs(c * (profile - p2)) / post.obs.amp_err) < 1e-3
