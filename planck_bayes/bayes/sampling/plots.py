"""Corner and trace plots of posterior samples, with the truth, the
least-squares estimate and its 1 and 2 sigma ellipses overlaid; the
history of the autocorrelation times over a run's convergence checks.

Each function takes the samples -- an array, or the arviz InferenceData of
a run (:mod:`planck_bayes.bayes.sampling.inference`) -- and returns the
:class:`matplotlib.figure.Figure` it drew; saving it is the caller's
business (the command line, the examples).
"""

from __future__ import annotations

import json
from collections.abc import Mapping

import numpy as np
from matplotlib.figure import Figure
from matplotlib.patches import Ellipse

from planck_bayes._figure import axes_grid
from planck_bayes.bayes.sampling.inference import _draws, parameter_names_from

__all__ = ["corner_plot", "trace_plot", "tau_history_plot"]

TRUTH_COLOR = "tab:blue"
LSQ_COLOR = "tab:red"


def _is_inference_data(data) -> bool:
    return hasattr(data, "posterior")


def _select(idata, names):
    """The run's parameter names, those of ``names`` kept (in the run's order),
    and their indices in the run."""
    run_names = parameter_names_from(idata)
    if names is None:
        use = run_names
    else:
        unknown = [n for n in names if n not in run_names]
        if unknown:
            raise ValueError(f"not parameters of the run: {unknown}; it has {run_names}")
        use = [n for n in run_names if n in names]
    return use, [run_names.index(n) for n in use]


def _attr(idata, key):
    value = idata.posterior.attrs.get(key)
    return None if value is None else json.loads(value)


def _truth_values(truths, names, ndim):
    if truths is None:
        return None
    if isinstance(truths, Mapping):
        if names is None:
            raise ValueError("truths given by name need the parameter names")
        return [float(truths.get(n, np.nan)) for n in names]
    values = [float(v) for v in truths]
    if len(values) != ndim:
        raise ValueError(f"{len(values)} truths for {ndim} parameters")
    return values


def corner_plot(data, *, names=None, truths=None, lsq_estimate=None, lsq_cov=None, fig=None,
                **corner_kwargs) -> Figure:
    """Corner plot of posterior samples (corner.corner) with overlays.

    Blue lines: the truth; red: the least-squares estimate (a line on each
    histogram, a cross on each pair) with its 1 (solid) and 2 (dashed)
    sigma covariance ellipses.

    Parameters
    ----------
    data : arviz.InferenceData or array_like, shape (n_samples, ndim) [arcsec]
        A run (every chain and draw of each parameter is used) or samples.
    names : sequence of str, optional
        For an array: the name of each column (axis labels). For an
        InferenceData: the parameters to plot (default all, in the run's
        order).
    truths : sequence, shape (ndim,), or mapping name -> value, optional [arcsec]
        Default, for an InferenceData: the run's ``truth_arcsec`` attribute
        (parameters without a truth get none). NaN draws no line.
    lsq_estimate : array_like, shape (ndim,), optional [arcsec]
    lsq_cov : array_like, shape (ndim, ndim), optional [arcsec^2]
        The least-squares estimate and its covariance, for the plotted
        parameters. Default, for an InferenceData: the run's
        ``lsq_estimate_arcsec`` and ``lsq_covariance_arcsec2`` attributes.
    fig : matplotlib.figure.Figure, optional
        Draw on this figure: an empty one, or one with ndim x ndim axes (an
        earlier corner plot, to draw over). Default: a new figure.
    **corner_kwargs
        Passed to ``corner.corner``, over this function's defaults.

    Returns
    -------
    matplotlib.figure.Figure
        With ndim x ndim axes.

    Raises
    ------
    ValueError
        For names not in the run, or overlays of another length than the
        plotted parameters.
    """
    import corner

    if _is_inference_data(data):
        use, idx = _select(data, names)
        x = np.stack([_draws(data, n).ravel() for n in use], axis=1)
        if truths is None:
            truths = _attr(data, "truth_arcsec")
        if lsq_estimate is None and _attr(data, "lsq_estimate_arcsec") is not None:
            lsq_estimate = np.asarray(_attr(data, "lsq_estimate_arcsec"))[idx]
        if lsq_cov is None and _attr(data, "lsq_covariance_arcsec2") is not None:
            lsq_cov = np.asarray(_attr(data, "lsq_covariance_arcsec2"))[np.ix_(idx, idx)]
    else:
        x = np.asarray(data, dtype=float)
        if x.ndim != 2:
            raise ValueError(f"samples must have shape (n_samples, ndim), got {x.shape}")
        use = None if names is None else list(names)
        if use is not None and len(use) != x.shape[1]:
            raise ValueError(f"{len(use)} names for {x.shape[1]} columns")
    ndim = x.shape[1]
    truth_values = _truth_values(truths, use, ndim)
    if truth_values is not None and not np.isfinite(truth_values).any():
        truth_values = None
    lsq, cov = _lsq_overlay(lsq_estimate, lsq_cov, ndim)

    if fig is None:
        side = 2.0 * ndim + 0.1 * (ndim - 1) + 1.4  # corner's own size for ndim panels
        fig = Figure(figsize=(side, side))
    kwargs = dict(labels=None if use is None else [f"{n} [arcsec]" for n in use],
                  truths=None if truth_values is None else
                  [v if np.isfinite(v) else None for v in truth_values], truth_color=TRUTH_COLOR, quantiles=[0.16, 0.5, 0.84],
                  show_titles=True, title_fmt=".3f", label_kwargs={"fontsize": 8},
                  title_kwargs={"fontsize": 8})
    kwargs.update(corner_kwargs)
    fig = corner.corner(x, fig=fig, **kwargs)
    if lsq is not None:
        _draw_lsq(np.array(fig.axes).reshape(ndim, ndim), lsq, cov)
    drawn = ["posterior (black)"]
    if truth_values is not None:
        drawn.append("truth (blue)")
    if lsq is not None:
        drawn.append("least squares" + (" with 1 and 2 sigma" if cov is not None else "") + " (red)")
    fig.suptitle(", ".join(drawn), fontsize=10)
    return fig


def _lsq_overlay(estimate, cov, ndim):
    if estimate is None:
        if cov is not None:
            raise ValueError("lsq_cov given without lsq_estimate")
        return None, None
    estimate = np.asarray(estimate, dtype=float)
    if estimate.shape != (ndim,):
        raise ValueError(f"lsq_estimate has shape {estimate.shape}, expected ({ndim},)")
    if cov is not None:
        cov = np.asarray(cov, dtype=float)
        if cov.shape != (ndim, ndim):
            raise ValueError(f"lsq_cov has shape {cov.shape}, expected ({ndim}, {ndim})")
    return estimate, cov


def _draw_lsq(axes, lsq, cov):
    """A line on each diagonal panel; a cross and, with ``cov``, the 1 and
    2 sigma ellipses on each pair (column j, row i)."""
    n = len(lsq)
    for i in range(n):
        axes[i, i].axvline(lsq[i], color=LSQ_COLOR, lw=1)
        for j in range(i):
            ax = axes[i, j]
            if cov is not None:
                w, v = np.linalg.eigh(cov[np.ix_([j, i], [j, i])])
                angle = np.degrees(np.arctan2(v[1, 1], v[0, 1]))
                for k in (1, 2):
                    ax.add_patch(Ellipse((lsq[j], lsq[i]), 2 * k * np.sqrt(max(w[1], 0)),
                                         2 * k * np.sqrt(max(w[0], 0)), angle=angle, fill=False,
                                         color=LSQ_COLOR, lw=0.8, ls="-" if k == 1 else "--"))
            ax.plot(lsq[j], lsq[i], "x", color=LSQ_COLOR, ms=5)


def trace_plot(data, *, names=None, fig=None) -> Figure:
    """Trace of every walker for every parameter, one panel each.

    Parameters
    ----------
    data : arviz.InferenceData or array_like, shape (n_steps, n_walkers, ndim) [arcsec]
        A run (its chains are the walkers) or a chain as emcee returns it.
    names : sequence of str, optional
        For an array: the name of each parameter (panel labels). For an
        InferenceData: the parameters to plot (default all).
    fig : matplotlib.figure.Figure, optional
        Draw on this figure: an empty one, or one with ndim axes (an
        earlier trace plot). Default: a new figure.

    Returns
    -------
    matplotlib.figure.Figure
        With ndim axes, one above the other.

    Raises
    ------
    ValueError
        For names not in the run, or an array of another shape.
    """
    if _is_inference_data(data):
        use, _ = _select(data, names)
        traces = [_draws(data, n).T for n in use]  # each (draw, chain)
        xlabel = "draw (after burn-in and thinning)"
    else:
        chain = np.asarray(data, dtype=float)
        if chain.ndim != 3:
            raise ValueError(f"chain must have shape (n_steps, n_walkers, ndim), got {chain.shape}")
        use = [f"theta[{k}]" for k in range(chain.shape[2])] if names is None else list(names)
        if len(use) != chain.shape[2]:
            raise ValueError(f"{len(use)} names for {chain.shape[2]} parameters")
        traces = [chain[:, :, k] for k in range(chain.shape[2])]
        xlabel = "step"
    fig, axes = axes_grid(fig, len(use), 1, figsize=(9, 1.6 * len(use)), sharex=True)
    for ax, n, d in zip(axes[:, 0], use, traces):
        ax.plot(d, color="k", alpha=0.15, lw=0.5)
        ax.set_ylabel(f"{n}\n[arcsec]", fontsize=8)
    axes[-1, 0].set_xlabel(xlabel)
    fig.suptitle("traces of the walkers")
    fig.tight_layout()
    return fig


def tau_history_plot(history, *, names=None, tau_factor=50.0, fig=None) -> Figure:
    """The integrated autocorrelation time of each parameter at every
    convergence check of a run, against the chain's length.

    The dashed line is ``steps / tau_factor``: a tau below it satisfies the
    first convergence rule, ``steps > tau_factor * tau``
    (:mod:`planck_bayes.bayes.sampling.driver`).

    Parameters
    ----------
    history : sequence of (int, array_like of shape (ndim,))
        The step count and the taus [steps] of each check, as
        :class:`~planck_bayes.bayes.sampling.driver.SamplerResult` ``.history``
        (read from the chain file, :class:`~planck_bayes.bayes.sampling.backend.ChainFile`).
    names : sequence of str, optional
        The parameters (default ``theta[k]``).
    tau_factor : float
        The run's ``sampling.tau_factor``.
    fig : matplotlib.figure.Figure, optional
        Draw on this figure (empty, or with the one axes of an earlier
        call). Default: a new figure.

    Returns
    -------
    matplotlib.figure.Figure
        With one axes.

    Raises
    ------
    ValueError
        For an empty history, taus of unequal lengths, or names of
        another length.
    """
    if len(history) == 0:
        raise ValueError("no convergence check in the history")
    steps = np.array([int(s) for s, _ in history])
    try:
        taus = np.array([np.asarray(t, dtype=float) for _, t in history])
    except ValueError:
        raise ValueError("the checks hold taus of unequal lengths") from None
    if taus.ndim != 2:
        raise ValueError(f"taus must have shape (checks, ndim), got {taus.shape}")
    use = [f"theta[{k}]" for k in range(taus.shape[1])] if names is None else list(names)
    if len(use) != taus.shape[1]:
        raise ValueError(f"{len(use)} names for {taus.shape[1]} parameters")
    fig, axes = axes_grid(fig, 1, 1, figsize=(7, 4.2))
    ax = axes[0, 0]
    for k, n in enumerate(use):
        ax.plot(steps, taus[:, k], "o-", ms=3, lw=1, label=n)
    grid = np.linspace(0, steps.max(), 50)
    ax.plot(grid, grid / tau_factor, "k--", lw=1, label=f"steps / {tau_factor:g}")
    ax.set_xlabel("chain length at the check [steps]")
    ax.set_ylabel("integrated autocorrelation time tau [steps]")
    ax.set_xlim(0, steps.max() * 1.02)
    ax.set_ylim(0, None)
    ax.set_title("autocorrelation time at each convergence check")
    ax.legend(fontsize=7, ncol=2 if len(use) > 6 else 1)
    fig.tight_layout()
    return fig
