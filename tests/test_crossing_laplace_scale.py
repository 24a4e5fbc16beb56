"""planck_bayes/bayes/posterior/crossing_laplace.py at scale: the
polynomial stand-in of the offsets-marginalised globals' log p
(``PolynomialMarginal``) against its reference (``MarginalCrossings``), on
tests/test_crossing_laplace.py's LiteBIRD-like case (four detectors, every
offset sampled, the passes' attitude errors marginalised).

The whole focal plane's figures are benchmarks/bench_scale.py's
(docs/crossings.md, "Scale"), not asserted here.
"""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import pytest

from planck_bayes.bayes.model.crossing_surrogate import global_monomials
from planck_bayes.bayes.posterior.crossing_laplace import (MarginalCrossings, PolynomialMarginal,
                                                           _monomial_plan, _monomials)
from test_crossing_laplace import _case


@lru_cache(maxsize=4)
def _fit(degree):
    post, x, cov, lap, xs, factors = _case(5.0)
    marg = MarginalCrossings(lap)
    return marg, PolynomialMarginal(marg, xs[:6], factors.globals_covariance(), degree=degree)


def test_the_monomials():
    """Degree d in six variables: C(6 + d, d) monomials (28, 84, 210);
    degree 2 in the crossing stand-in's order (``global_monomials``), and
    each monomial of degree 4 the product it names."""
    assert [len(_monomial_plan(6, d)) for d in (2, 3, 4)] == [28, 84, 210]
    u = np.random.default_rng(0).standard_normal((5, 6))
    assert np.array_equal(_monomials(u, _monomial_plan(6, 2)), global_monomials(u))
    plan = _monomial_plan(6, 4)
    powers = [np.zeros(6, dtype=int)]
    for parent, v in plan[1:]:
        powers.append(powers[parent] + np.eye(6, dtype=int)[v])
    assert len({tuple(p) for p in powers}) == 210 and max(p.sum() for p in powers) == 4
    expected = np.stack([np.prod(u**p, axis=1) for p in powers], axis=1)
    assert np.allclose(_monomials(u, plan), expected, rtol=1e-13, atol=0)


def test_the_polynomial_is_the_reference():
    """At 32 directions at 1, 2 and 3 sd of the globals (not the design's
    points), log p less its value at the mode: the quartic within 1e-4
    nat of MarginalCrossings (measured 3.5e-6, 8.3e-6, 2.4e-5; the cubic's
    7e-5 to 3.4e-4); the quadratic (the control: a
    Gaussian about the mode, with the mode's small shift) misses by more
    than 1e-3 at 3 sd (measured 1.8e-2), the reference's departure from
    its Laplace approximation (9e-3 nat at 2 sd)."""
    assert np.all(_fit(4)[1].error((1.0, 2.0, 3.0)) < 1e-4)
    assert _fit(2)[1].error((3.0,))[0] > 1e-3


def test_beyond_the_reach_log_p_falls_as_the_laplace():
    """Beyond the fit's radius (5 sd): continuous at the sphere (1e-9 nat
    across it), then falling as ``(|u|^2 - 25) / 2`` below the sphere's
    value (1e-9 nat, 6 to 1e4 sd), finite to 1e6 sd."""
    _, fit = _fit(4)
    u = np.random.default_rng(3).standard_normal((4, 6))
    u /= np.linalg.norm(u, axis=1)[:, None]
    edge = fit(fit.theta(5.0 * u))
    assert np.max(np.abs(fit(fit.theta((5.0 + 1e-12) * u)) - edge)) < 1e-9
    for k in (6.0, 30.0, 1e4):
        drop = edge - fit(fit.theta(k * u))
        assert np.max(np.abs(drop - 0.5 * (k**2 - 25.0))) < 1e-9 * k**2
    assert np.all(np.isfinite(fit(fit.theta(1e6 * u))))


def test_the_polynomial_refuses_what_it_cannot_fit():
    marg, fit = _fit(4)
    with pytest.raises(ValueError, match="degree"):
        PolynomialMarginal(marg, fit.centre, np.eye(6), degree=1)
    with pytest.raises(ValueError, match="design points"):
        PolynomialMarginal(marg, fit.centre, np.eye(6), n_design=100)
    with pytest.raises(np.linalg.LinAlgError):
        PolynomialMarginal(marg, fit.centre, -np.eye(6))


@pytest.mark.slow
def test_emcee_on_the_polynomial_samples_the_laplace():
    """emcee (DEMove, the package driver's move; 32 walkers, 2000 steps) on
    the quartic: each global's mean within 4 Monte Carlo errors of the mode
    and sd within 4 of the Laplace sd (the reference departs from its
    Laplace approximation by 9e-3 nat at 2 sd, a 0.3 % change of the sd at
    most); the control, the reference's log p times 0.8 (sd 1.118 times
    wider), fails the sd's test."""
    import emcee

    marg, fit = _fit(4)
    sd = np.sqrt(np.diag(fit._l @ fit._l.T))

    def sample(logp):
        sampler = emcee.EnsembleSampler(32, 6, logp, vectorize=True, moves=emcee.moves.DEMove())
        start = fit.theta(0.1 * np.random.default_rng(7).standard_normal((32, 6)))
        state = emcee.State(start, random_state=np.random.RandomState(7).get_state())
        sampler.run_mcmc(state, 2000, progress=False)
        chain = sampler.get_chain()
        tau = np.max(emcee.autocorr.integrated_time(chain, quiet=True))
        draws = chain[int(5 * tau):].reshape(-1, 6)
        ess = len(draws) / tau
        return np.mean(draws, 0), np.std(draws, 0), ess

    mean, s, ess = sample(fit)
    assert ess > 1500
    assert np.all(np.abs(mean - fit.centre) < 4 * sd / np.sqrt(ess))
    assert np.all(np.abs(s / sd - 1) < 4 / np.sqrt(2 * ess))
    wide = PolynomialMarginal(lambda t: 0.8 * marg(t), fit.centre, fit._l @ fit._l.T)
    _, s, ess = sample(wide)
    assert not np.all(np.abs(s / sd - 1) < 4 / np.sqrt(2 * ess))
