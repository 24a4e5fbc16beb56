"""planck_bayes/bayes/posterior/crossing_laplace.py: the block-sparse Laplace
posterior of all offsets, and the globals' posterior with them marginalised.

On the LiteBIRD-like case with all four detectors sampled (the gauge on),
with and without the passes' attitude errors: the sparse system's mode and
covariance are the dense posterior's (:meth:`Posterior.mode`), and its
marginal of the globals is :class:`MarginalOffsets`'.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import pytest

from _crossing_cases import focal_plane, random_truth, simulate
from planck_bayes.bayes.posterior.crossing_density import CrossingPosterior
from planck_bayes.bayes.posterior.crossing_laplace import (MarginalCrossings, SparseLaplace,
                                                           own_offset_slopes)
from planck_bayes.bayes.posterior.marginal import MarginalOffsets


@lru_cache(maxsize=2)
def _case(sigma_attitude_arcsec):
    """The posterior with every detector sampled, recentred at its dense
    mode; the dense mode and covariance; the sparse Laplace's."""
    truth = random_truth(np.random.default_rng(3))
    sim = simulate(7, truth, sigma_attitude_arcsec=sigma_attitude_arcsec)
    post = CrossingPosterior(sim.crossings, detectors=tuple(focal_plane().names))
    post = post.recentred(post.mode()[0])
    x, cov = post.mode()
    lap = SparseLaplace(post)
    xs, factors = lap.mode()
    return post, x, cov, lap, xs, factors


@pytest.mark.parametrize("sigma_attitude_arcsec", [0.0, 5.0])
def test_the_sparse_laplace_is_the_dense_one(sigma_attitude_arcsec):
    """Mode within 1e-6 sd of the dense mode, covariance within 1e-6 of
    the product of the sd, the globals' block and each detector's 2 x 2
    block alike (measured 2e-9 to 8e-9: the two solves' rounding)."""
    post, x, cov, lap, xs, factors = _case(sigma_attitude_arcsec)
    assert post.gauge is not None and post.ndim == 14
    assert (lap.n_ring > 0) == (sigma_attitude_arcsec > 0)
    sd = np.sqrt(np.diag(cov))
    scale = np.outer(sd, sd)
    assert np.max(np.abs(xs - x) / sd) < 1e-6
    full = factors.covariance(np.arange(post.ndim))
    assert np.max(np.abs(full - cov) / scale) < 1e-6
    assert np.max(np.abs(factors.globals_covariance() - cov[:6, :6]) / scale[:6, :6]) < 1e-6
    blocks = factors.offsets_covariance(chunk=1)  # chunks of one detector: the loop tested
    for d in range(len(blocks)):
        k = slice(6 + 2 * d, 8 + 2 * d)
        assert np.max(np.abs(blocks[d] - cov[k, k]) / scale[k, k]) < 1e-6


def test_a_wrong_gauge_coupling_is_seen():
    """Negative control: the gauge's auxiliary rows dropped from the
    right-hand side move the mode by more than 1e-3 sd."""
    post, x, cov, lap, xs, _ = _case(0.0)
    r, design, _, factor = lap.build(x)
    g = lap._rhs(x + 0.3, r, design)
    g_wrong = g.copy()
    g_wrong[lap.n_unknowns - 3:] = 0.0
    a = lap._params(factor.solve(g[None])[0])
    b = lap._params(factor.solve(g_wrong[None])[0])
    assert np.max(np.abs(a - b) / np.sqrt(np.diag(cov))) > 1e-3


@pytest.mark.parametrize("sigma_attitude_arcsec", [0.0, 5.0])
def test_the_marginal_is_marginal_offsets(sigma_attitude_arcsec):
    """At 8 draws of the globals 2 sd about the mode, log p less its value
    at the first draw: equal to MarginalOffsets' to 1e-8 nat (measured
    6e-11), differences between the draws above 1 nat (the test can
    fail)."""
    post, x, cov, lap, xs, _ = _case(sigma_attitude_arcsec)
    rng = np.random.default_rng(11)
    theta = xs[:6] + 2 * np.sqrt(np.diag(cov))[:6] * rng.standard_normal((8, 6))
    a = MarginalOffsets(post, refine=2)(theta)
    b = MarginalCrossings(lap, refine=2)(theta)
    assert np.max(np.abs((a - a[0]) - (b - b[0]))) < 1e-8
    assert np.ptp(b) > 1.0


def test_one_step_from_the_laplace_conditional_mean_is_near_the_maximum():
    """No refinement against MarginalOffsets with eight, at 16 draws 2 sd
    about the mode: within 1e-4 nat (measured 3e-6), and the start from
    the reference offsets instead (its first step only) misses by more
    than that (the control)."""
    post, x, cov, lap, xs, factors = _case(5.0)
    rng = np.random.default_rng(5)
    theta = xs[:6] + 2 * rng.standard_normal((16, 6)) @ np.linalg.cholesky(
        factors.globals_covariance()).T
    a = MarginalOffsets(post, refine=8)(theta)
    m = MarginalCrossings(lap, refine=0)
    b = m(theta)
    assert np.max(np.abs((a - a.mean()) - (b - b.mean()))) < 1e-4
    m._slope = 0.0 * m._slope
    c = m(theta)
    assert np.max(np.abs((a - a.mean()) - (c - c.mean()))) > 1e-4


def test_the_series_slopes_are_the_differences():
    """The offsets' Jacobian from the series differentiated against the
    central differences, 1 arcsec about the mode: within 1e-8 of the
    largest slope (measured 5e-11 to 1.3e-10); and the marginal with
    either, 8 draws 2 sd about the mode, within 1e-5 nat: 1e-12 measured,
    but 4e-7 at one draw where ordinates leave the profile series' range
    (5 arcsec from the reference ordinate: beyond it the residuals take
    the exact profile, and a difference straddling the switch sees the
    series' truncation error)."""
    post, x, cov, lap, xs, _ = _case(5.0)
    p = xs + np.random.default_rng(2).standard_normal((3, post.ndim))
    a_psi, a_amp = own_offset_slopes(post, p)
    for k in range(3):
        _, _, j_off = lap._jacobian(p[k])
        assert np.max(np.abs(a_psi[k] - j_off[0])) < 1e-8 * np.max(np.abs(j_off[0]))
        assert np.max(np.abs(a_amp[k] - j_off[1])) < 1e-8 * np.max(np.abs(j_off[1]))
    theta = xs[:6] + 2 * np.sqrt(np.diag(cov))[:6] * np.random.default_rng(4).standard_normal((8, 6))
    b = MarginalCrossings(lap, slopes="series")(theta)
    c = MarginalCrossings(lap, slopes="differences")(theta)
    assert np.max(np.abs(b - c)) < 1e-5
    with pytest.raises(ValueError, match="slopes"):
        MarginalCrossings(lap, slopes="exact")


def test_far_from_the_mode_log_p_falls():
    """At 30 to 1e4 sd of the globals from the mode, log p is below the
    mode's by more than 100 nat (the Laplace's quadratic: 2.4e3 to 5.4e8;
    measured 2.5e3 to 3.3e8); Gauss-Newton's prediction alone (the control)
    rises above the mode's somewhere there."""
    post, x, cov, lap, xs, factors = _case(5.0)
    m = MarginalCrossings(lap)
    chol = np.linalg.cholesky(factors.globals_covariance())
    u = np.random.default_rng(9).standard_normal((4, 6))
    top = m(xs[None, :6])[0]
    below = []
    for k in (30.0, 100.0, 1e3, 1e4):
        theta = xs[:6] + k * u @ chol.T
        drop = top - m(theta)
        assert np.all(drop > 100.0)
        with np.errstate(all="ignore"):
            _, b, step, chi2 = m.conditional(theta)
            prior = 0.5 * np.sum((theta / post.priors.global_sd_arcsec) ** 2, 1)
            predicted = -prior - 0.5 * (chi2 - np.sum(b * step, 1))
        below.append(top - predicted)
    below = np.concatenate(below)
    assert not np.all(below[np.isfinite(below)] > 0)


def test_the_marginal_needs_the_mode():
    post = _case(0.0)[0]
    with pytest.raises(ValueError, match="mode"):
        MarginalCrossings(SparseLaplace(post))


@pytest.mark.parametrize("sigma_attitude_arcsec", [0.0, 5.0])
def test_the_sparse_projection_is_the_noise_operators(sigma_attitude_arcsec):
    """``NuisanceProjection.apply`` (the groups, then the passes) against
    the noise operator's ``apply_pi`` (the passes, then the groups), at 5
    points 1 arcsec about the mode: within 1e-10 of the largest value
    (measured 2e-16 to 3e-15); and it kills the groups' flat-prior
    amplitudes' columns (``Pi S = 0``) to 1e-10 of the weights' ``W S``."""
    from planck_bayes.bayes.posterior.crossing_laplace import NuisanceProjection

    post, x, cov, lap, xs, _ = _case(sigma_attitude_arcsec)
    pi = NuisanceProjection(lap)
    p = xs + np.random.default_rng(1).standard_normal((5, post.ndim))
    r = post.residuals(p)
    for u, v in zip(post.apply_pi(*r), pi.apply(*r)):
        assert np.max(np.abs(u - v)) < 1e-10 * np.max(np.abs(u))
    k = lap.nuisance_columns().toarray().T[:pi.n_groups]  # (G, 2N): S
    u = np.concatenate(pi.apply(k[:, :lap.n], k[:, lap.n:]), axis=1)
    white = lap._w * k
    assert np.max(np.abs(u)) < 1e-10 * np.max(np.abs(white))
