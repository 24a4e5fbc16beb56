"""Plots of a simulation-based calibration: rank histograms against the
binomial band, and ECDF differences against the simultaneous band.

Each function takes arrays (:mod:`planck_bayes.studies.sbc`) and returns the
:class:`matplotlib.figure.Figure` it drew; saving it is the caller's
business.
"""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from planck_bayes._figure import axes_grid

__all__ = ["rank_histogram_plot", "ecdf_plot"]


def _grid(n, fig, height=1.9):
    ncols = min(4, n)
    nrows = -(-n // ncols)
    fig, axes = axes_grid(fig, nrows, ncols, figsize=(3.0 * ncols, height * nrows))
    for ax in axes.ravel()[n:]:
        ax.set_visible(False)
    return fig, axes.ravel()


def rank_histogram_plot(counts, probs, names, *, band=None, title="", fig=None) -> Figure:
    """One rank histogram per parameter.

    Parameters
    ----------
    counts : ndarray, shape (B, P)
    probs : ndarray, shape (B,)
        Each bin's probability under uniform ranks.
    names : list of str, length P
    band : (ndarray, ndarray), each shape (B,), optional
        Low and high counts of the band (e.g. the binomial 99 % band of
        :func:`~planck_bayes.studies.sbc.binomial_band`), drawn in grey.
    """
    counts = np.asarray(counts)
    b, p = counts.shape
    fig, axes = _grid(p, fig)
    n = counts[:, 0].sum()
    edges = np.arange(b + 1) / b
    for k, ax in enumerate(axes[:p]):
        if band is not None:
            ax.fill_between(edges, np.r_[band[0], band[0][-1]], np.r_[band[1], band[1][-1]],
                            step="post", color="0.85", lw=0)
        ax.stairs(np.asarray(probs) * n, edges, color="0.4", lw=0.8)
        ax.stairs(counts[:, k], edges, color="tab:blue", lw=1.4)
        ax.set_title(names[k], fontsize=8)
        ax.tick_params(labelsize=7)
        ax.set_xlim(0, 1)
    axes[0].set_ylabel("realisations", fontsize=8)
    if title:
        fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    return fig


def ecdf_plot(grid, diff, names, *, band=None, title="", fig=None) -> Figure:
    """ECDF of the fractional ranks minus the uniform CDF, per parameter.

    Parameters
    ----------
    grid : ndarray, shape (L,)
    diff : ndarray, shape (L, P)
    names : list of str, length P
    band : (ndarray, ndarray), each shape (L,), optional
        Simultaneous band (:func:`~planck_bayes.studies.sbc.ecdf_band`).
    """
    diff = np.asarray(diff)
    p = diff.shape[1]
    fig, axes = _grid(p, fig)
    for k, ax in enumerate(axes[:p]):
        if band is not None:
            ax.fill_between(grid, band[0], band[1], color="0.85", lw=0)
        ax.axhline(0, color="0.4", lw=0.8)
        ax.step(grid, diff[:, k], where="post", color="tab:blue", lw=1.2)
        ax.set_title(names[k], fontsize=8)
        ax.tick_params(labelsize=7)
        ax.set_xlim(0, 1)
    axes[0].set_ylabel("ECDF - uniform", fontsize=8)
    if title:
        fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    return fig
