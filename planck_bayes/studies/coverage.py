"""The coverage of the posterior over noise realisations of one fixed
truth (the configuration's): what benchmarks/posterior_bias_switch.py
uses to compare model switches. The validation proper, with the truth
drawn from a prior, is :mod:`planck_bayes.studies.validate`
(``planck-bayes validate``).

For each realisation (seeded by ``SeedSequence(config.seed).spawn(R)``,
the truth fixed): simulate, build the posterior as the Bayesian job does
(:func:`~planck_bayes.bayes.job.build_posterior`: least squares, then the
posterior rebuilt at its mode), sample it with emcee (in memory, fixed
length) -- or, with ``method="laplace"``, take the Gaussian about its mode
-- and record whether the central 68 % and 95 % credible intervals of each
parameter contain the truth. Over R
realisations the fractions should be within binomial errors of 0.68 and
0.95. ``ring_errors=False`` is the negative control: treating detections
as independent gives intervals far too narrow.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.stats import norm

from planck_bayes.bayes.job import build_posterior, truth_arcsec
from planck_bayes.config import Config
from planck_bayes.studies.montecarlo import _prepared, map_realisations
from planck_bayes.bayes.sampling.driver import run_steps
from planck_bayes.simulation.simulator import simulate

__all__ = ["CoverageResult", "coverage", "binomial_band"]

DEFAULT_DETECTORS = ("217-1", "LFI-27M")


def binomial_band(p, n, k=2.0):
    """Nominal fraction ``p`` plus or minus ``k`` binomial sigma for ``n`` trials."""
    s = np.sqrt(p * (1 - p) / n)
    return p - k * s, p + k * s


def _one(config: Config, seed, detectors, ring_errors, n_walkers, steps, burn, model_diameter=True,
         method="mcmc"):
    prep = _prepared(config)
    sim = simulate(config, prepared=prep, noise_seed=seed)
    setup = build_posterior(sim, detectors=detectors, ring_errors=ring_errors,
                            model_diameter=model_diameter, focal_plane=prep.geometry.focal_plane)
    post, center, cov = setup.posterior, setup.start, setup.start_cov
    t = truth_arcsec(sim, post.names, posterior=post)
    truth = np.array([t[n] for n in post.names])
    inside = {}
    if method == "laplace":
        mean, laplace_cov = post.mode(center)
        sd = np.sqrt(np.diag(laplace_cov))
        for level in (0.68, 0.95):
            inside[level] = np.abs(mean - truth) <= norm.ppf((1 + level) / 2) * sd
        return {"names": post.names, "in68": inside[0.68], "in95": inside[0.95], "sd": sd,
                "error": mean - truth}
    n = post.ndim
    rng = np.random.default_rng(seed)
    walkers = max(n_walkers, 2 * n + 2)
    chain = run_steps(post, center, cov, steps=steps, walkers=walkers, rng=rng, move="stretch")
    x = chain[burn:].reshape(-1, n)
    for level in (0.68, 0.95):
        lo, hi = np.quantile(x, [(1 - level) / 2, (1 + level) / 2], axis=0)
        inside[level] = (lo <= truth) & (truth <= hi)
    return {"names": post.names, "in68": inside[0.68], "in95": inside[0.95],
            "sd": x.std(0), "error": x.mean(0) - truth}


@dataclass(frozen=True)
class CoverageResult:
    """Coverage fractions per parameter.

    Attributes
    ----------
    names : list of str
    in68, in95 : ndarray of bool, shape (R, ndim)
    sd, error : ndarray, shape (R, ndim) [arcsec]
        Posterior sd, and posterior mean minus truth.
    ring_errors : bool
    """

    names: list
    in68: np.ndarray
    in95: np.ndarray
    sd: np.ndarray
    error: np.ndarray
    ring_errors: bool

    @property
    def realisations(self) -> int:
        return len(self.in68)

    def rows(self) -> list[dict]:
        n = self.realisations
        lo68, hi68 = binomial_band(0.68, n)
        lo95, hi95 = binomial_band(0.95, n)
        out = []
        for k, name in enumerate(self.names):
            f68, f95 = float(self.in68[:, k].mean()), float(self.in95[:, k].mean())
            out.append({"parameter": name, "coverage_68": f68, "coverage_95": f95,
                        "within_2sigma_68": bool(lo68 <= f68 <= hi68),
                        "within_2sigma_95": bool(lo95 <= f95 <= min(hi95, 1.0) + 1e-12),
                        "mean_posterior_sd": float(self.sd[:, k].mean()),
                        "rms_error": float(np.sqrt(np.mean(self.error[:, k] ** 2)))})
        return out


def coverage(config: Config, *, realisations=50, detectors=DEFAULT_DETECTORS, ring_errors=True,
             n_walkers=24, steps=600, burn=200, max_workers=None, progress=True,
             model_diameter=True, method="mcmc") -> CoverageResult:
    """Coverage of the posterior's 68 % and 95 % intervals over realisations.

    The parameters are the six globals and the offsets of ``detectors``
    (by default one 217 GHz and one 30 GHz detector). ``model_diameter=False``
    holds each planet's disc at its transit mean (the least squares' bias).

    ``method="mcmc"`` samples each posterior with emcee (``steps`` x
    ``n_walkers``, the first ``burn`` discarded) and takes the central
    intervals of the samples. ``method="laplace"`` takes the Gaussian
    intervals about the posterior's mode with its inverse Hessian
    (:meth:`Posterior.mode`): a hundred times faster, so that hundreds of
    realisations measure the coverage to a few per cent; the emcee runs
    check that the posterior is Gaussian enough for it.
    """
    if method not in ("mcmc", "laplace"):
        raise ValueError(f"method must be 'mcmc' or 'laplace', got {method!r}")
    options = dict(detectors=tuple(detectors), ring_errors=ring_errors, n_walkers=n_walkers,
                   steps=steps, burn=burn, model_diameter=model_diameter, method=method)
    results = map_realisations(_one, config, realisations, options, max_workers=max_workers,
                               progress=progress, description="coverage")
    stack = lambda k: np.array([r[k] for r in results])  # noqa: E731
    return CoverageResult(names=results[0]["names"], in68=stack("in68"), in95=stack("in95"),
                          sd=stack("sd"), error=stack("error"), ring_errors=ring_errors)


