"""Simulation-based calibration (Talts et al. 2018): ranks, their
uniformity, and the bands to draw them against.

For each realisation the truth is drawn from a prior, the data simulated
from it and the posterior computed; the rank of the truth among ``L``
(roughly independent) posterior draws is then uniform on ``0 .. L`` if and
only if the posterior is right (on average over the prior). Here:

* :func:`rank_of` -- the rank of the truth among draws;
* :func:`rank_histogram` -- ranks binned into ``B`` bins, with each bin's
  exact probability under uniformity (``L + 1`` need not be a multiple of
  ``B``);
* :func:`chi2_uniformity` -- the chi-square of a histogram and its p-value;
* :func:`binomial_band` -- the per-bin band of a histogram (e.g. 99 %);
* :func:`ecdf_difference`, :func:`ecdf_band` -- the ECDF of the
  fractional ranks minus the uniform CDF, and its simultaneous band
  (Saeilynoja, Buerkner and Vehtari 2022, by simulation);
* :func:`z_tests` -- mean and rms of ``z = (posterior mean - truth) / sd``
  with their p-values, and :func:`coverage_pvalue`.

Everything takes and returns arrays; nothing is drawn or written.
"""

from __future__ import annotations

import numpy as np
from scipy import stats

__all__ = ["rank_of", "rank_histogram", "chi2_uniformity", "binomial_band", "ecdf_difference",
           "ecdf_band", "z_tests", "coverage_pvalue", "chi2_total_pvalue", "default_bins",
           "ecdf_inside"]


def rank_of(truth, draws) -> np.ndarray:
    """The number of draws below the truth, per parameter.

    Parameters
    ----------
    truth : ndarray, shape (P,)
    draws : ndarray, shape (L, P)

    Returns
    -------
    ndarray of int, shape (P,), in ``0 .. L``.
    """
    return np.sum(np.asarray(draws) < np.asarray(truth)[None, :], axis=0).astype(int)


def default_bins(realisations: int, n_draws: int) -> int:
    """Bins of the rank histogram: about ten realisations a bin, between 4
    and 20, and no more than the ``L + 1`` rank values."""
    return int(min(20, n_draws + 1, max(4, realisations // 10)))


def rank_histogram(ranks, n_draws: int, bins: int):
    """Ranks in ``bins`` bins of the rank values ``0 .. n_draws``.

    Parameters
    ----------
    ranks : ndarray of int, shape (R, P)
    n_draws : int
        ``L``.
    bins : int

    Returns
    -------
    counts : ndarray of int, shape (bins, P)
    probs : ndarray, shape (bins,)
        Each bin's probability under uniform ranks (the fraction of the
        ``L + 1`` values it holds).
    """
    ranks = np.atleast_2d(np.asarray(ranks, dtype=int))
    which = (ranks * bins) // (n_draws + 1)
    counts = np.stack([np.sum(which == b, axis=0) for b in range(bins)])
    values = (np.arange(n_draws + 1) * bins) // (n_draws + 1)
    probs = np.bincount(values, minlength=bins) / (n_draws + 1)
    return counts, probs


def chi2_uniformity(counts, probs):
    """Pearson chi-square of a rank histogram against ``probs``.

    Parameters
    ----------
    counts : ndarray, shape (B, P)
    probs : ndarray, shape (B,)

    Returns
    -------
    chi2 : ndarray, shape (P,)
    pvalue : ndarray, shape (P,)
        Upper tail of chi-square with ``B - 1`` degrees of freedom.
    """
    counts = np.asarray(counts, dtype=float)
    n = counts.sum(axis=0)
    expected = probs[:, None] * n[None, :]
    chi2 = np.sum((counts - expected) ** 2 / expected, axis=0)
    return chi2, stats.chi2.sf(chi2, len(probs) - 1)


def binomial_band(n: int, probs, level: float = 0.99):
    """Per-bin central ``level`` interval of the counts of ``n`` uniform ranks.

    Returns
    -------
    low, high : ndarray, shape (B,)
    """
    probs = np.asarray(probs, dtype=float)
    a = (1 - level) / 2
    return stats.binom.ppf(a, n, probs), stats.binom.ppf(1 - a, n, probs)


def ecdf_difference(ranks, n_draws: int):
    """ECDF of the fractional ranks minus the uniform CDF.

    The rank ``r`` of ``L`` draws is ``<= k`` with probability
    ``(k + 1) / (L + 1)``; the ECDF is taken at ``k = 0 .. L - 1``.

    Parameters
    ----------
    ranks : ndarray of int, shape (R, P)

    Returns
    -------
    grid : ndarray, shape (L,)
        ``(k + 1) / (L + 1)``.
    diff : ndarray, shape (L, P)
        ``#{r <= k} / R - (k + 1) / (L + 1)``.
    """
    ranks = np.atleast_2d(np.asarray(ranks, dtype=int))
    k = np.arange(n_draws)
    grid = (k + 1) / (n_draws + 1)
    ecdf = np.mean(ranks[None, :, :] <= k[:, None, None], axis=1)
    return grid, ecdf - grid[:, None]


def ecdf_band(n: int, n_draws: int, *, level: float = 0.99, simulations: int = 2000,
              seed: int = 0):
    """Simultaneous ``level`` band of :func:`ecdf_difference` for ``n``
    uniform ranks.

    The pointwise binomial band at level ``gamma`` is widened until
    ``level`` of ``simulations`` sets of ``n`` uniform ranks stay inside it
    at every point (the adjustment of Saeilynoja et al. 2022). The
    simulated ranks come from a Generator of ``seed``, so the band is the
    same at every call.

    Returns
    -------
    low, high : ndarray, shape (L,)
        Bounds of the ECDF difference.
    """
    rng = np.random.default_rng(seed)
    grid = (np.arange(n_draws) + 1) / (n_draws + 1)
    sims = rng.integers(0, n_draws + 1, size=(simulations, n))
    counts = np.stack([np.sum(sims <= k, axis=1) for k in range(n_draws)], axis=1)  # (S, L)
    # pointwise tail probability of each simulated ECDF, the smaller tail
    cdf = stats.binom.cdf(counts, n, grid[None, :])
    sf = stats.binom.sf(counts - 1, n, grid[None, :])
    worst = np.min(np.minimum(cdf, sf), axis=1)  # (S,)
    gamma = float(np.quantile(worst, 1 - level))
    low = stats.binom.ppf(gamma, n, grid)
    high = stats.binom.isf(gamma, n, grid)
    return low / n - grid, high / n - grid


def ecdf_inside(diff, low, high) -> np.ndarray:
    """Whether each parameter's ECDF difference stays within the band,
    shape (P,)."""
    return np.all((diff >= low[:, None] - 1e-12) & (diff <= high[:, None] + 1e-12), axis=0)


def z_tests(z):
    """Mean and rms of ``z`` per parameter, with two-sided p-values
    (``mean z ~ N(0, 1/R)``; ``R rms^2 ~ chi2(R)``).

    Parameters
    ----------
    z : ndarray, shape (R, P)

    Returns
    -------
    dict of ndarray, shape (P,)
        ``mean``, ``rms``, ``p_mean``, ``p_rms``.
    """
    z = np.atleast_2d(np.asarray(z, dtype=float))
    r = len(z)
    mean = z.mean(axis=0)
    ss = np.sum(z**2, axis=0)
    p_mean = 2 * stats.norm.sf(np.abs(mean) * np.sqrt(r))
    return {"mean": mean, "rms": np.sqrt(ss / r), "p_mean": p_mean,
            "p_rms": chi2_total_pvalue(ss, r)}


def chi2_total_pvalue(total, dof):
    """Two-sided p-value of a chi-square ``total`` with ``dof`` degrees of
    freedom (twice the smaller tail, at most 1)."""
    lo = stats.chi2.cdf(total, dof)
    hi = stats.chi2.sf(total, dof)
    return np.minimum(1.0, 2 * np.minimum(lo, hi))


def coverage_pvalue(inside, level: float):
    """Two-sided binomial p-value of the fraction of intervals holding the
    truth, per parameter.

    Parameters
    ----------
    inside : ndarray of bool, shape (R, P)
    level : float
        The intervals' nominal probability (0.68, 0.95).
    """
    inside = np.atleast_2d(np.asarray(inside, dtype=bool))
    r = len(inside)
    k = inside.sum(axis=0)
    lo = stats.binom.cdf(k, r, level)
    hi = stats.binom.sf(k - 1, r, level)
    return np.minimum(1.0, 2 * np.minimum(lo, hi))
