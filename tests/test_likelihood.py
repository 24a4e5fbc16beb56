"""The posterior: each approximation against the exact computation it
stands for, vectorisation, the independence switch, bad input."""


import numpy as np
import pytest

from planck_bayes.config import Config
from planck_bayes.errors import InputError
from planck_bayes.geometry import transit
from planck_bayes.likelihood import Posterior
from planck_bayes.lsq import solve
from planck_bayes.observations import Observations
from planck_bayes.photometry import disc_beam_response
from planck_bayes.simulate import prepare, simulate
from planck_bayes.units import ARCSEC

# a short mission: the autumn 2008 transit of Jupiter and Neptune's
SHORT = Config().override(mission__start="2008-09-15", mission__n_rings=1500)


@pytest.fixture(scope="module")
def setup():
    prep = prepare(SHORT)
    sim = simulate(SHORT, prepared=prep)
    obs = Observations.from_simulation(sim, prep.geometry)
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
    prior = np.tile([st**2, st**2, nut**2 / 2, nut**2 / 2, 1.0][:m], n_r)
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
    # equal to the ~1e-2 rounding of the marginalised chi-square (terms of 1e7 cancel)
    assert np.allclose(-0.5 * chi2, post.log_likelihood(p), rtol=0, atol=0.05)
