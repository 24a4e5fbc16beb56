"""The paper's Figures 2 and 3, and the cross-scan bias against beam size,
from Monte Carlo runs of the least-squares method: ``*_data`` functions
run the Monte Carlo (:mod:`planck_bayes.studies.montecarlo`), ``plot_*``
functions draw their result and return the
:class:`matplotlib.figure.Figure`; saving it is the caller's business.
"""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from planck_bayes._figure import axes_grid
from planck_bayes.config import Config
from planck_bayes.mission.focalplane import default_focal_plane
from planck_bayes.studies.montecarlo import run_monte_carlo
from planck_bayes.units import ARCMIN, ARCSEC

__all__ = ["FIGURE2_DETECTORS", "figure2_data", "plot_figure2", "figure3_data", "plot_figure3",
           "bias_by_channel", "plot_bias", "PAPER_BIAS_ARCSEC"]

FIGURE2_DETECTORS = ("217-1", "LFI-27M")
"""One 217 GHz and one 30 GHz detector, as in the paper's Figure 2."""
PAPER_BIAS_ARCSEC = {217: 0.02, 30: 1.45}
"""The paper's cross-scan biases (Section 5, Figure 2): 217 GHz (FWHM
5 arcmin) and 30 GHz (FWHM 34.44 arcmin)."""


def figure2_data(config: Config, *, inputs_arcsec=(-10, -5, -2, 0, 2, 5, 10), realisations=50,
                 detectors=FIGURE2_DETECTORS, **mc_kwargs) -> dict:
    """For each detector and each input offset v, that detector alone
    displaced by (v, v) from nominal and the mission solved R times.

    Returns
    -------
    dict
        ``{detector: {"input": (V,), "dx_bias", "dy_bias", "dx_disp",
        "dy_disp", "dx_formal", "dy_formal": (V,)}}`` in arcsec.
    """
    out = {}
    for d in detectors:
        o = {k: [] for k in ("input", "dx_bias", "dy_bias", "dx_disp", "dy_disp",
                             "dx_formal", "dy_formal")}
        for v in inputs_arcsec:
            cfg = config.override(truth__offsets={d: [float(v), float(v)]})
            mc = run_monte_carlo(cfg, realisations=realisations, single_transit=False,
                                 description=f"Figure 2, {d} offset {v:+g} arcsec", **mc_kwargs)
            k = list(mc.detectors).index(d)
            o["input"].append(float(v))
            o["dx_bias"].append(np.nanmean(mc.dx[:, k] - mc.true_dx[k]) / ARCSEC)
            o["dy_bias"].append(np.nanmean(mc.dy[:, k] - mc.true_dy[k]) / ARCSEC)
            o["dx_disp"].append(np.nanstd(mc.dx[:, k], ddof=1) / ARCSEC)
            o["dy_disp"].append(np.nanstd(mc.dy[:, k], ddof=1) / ARCSEC)
            o["dx_formal"].append(np.nanmean(mc.dx_err[:, k]) / ARCSEC)
            o["dy_formal"].append(np.nanmean(mc.dy_err[:, k]) / ARCSEC)
        out[d] = {k: np.array(v) for k, v in o.items()}
    return out


def plot_figure2(data: dict, *, fig=None) -> Figure:
    """Figure 2: recovered minus input (top) and dispersion against mean
    formal error (bottom), scan (left) and cross-scan (right), one row
    pair per detector.

    Parameters
    ----------
    data : dict
        What :func:`figure2_data` returns, for D detectors.
    fig : matplotlib.figure.Figure, optional
        Draw on this figure (empty, or with the 2D x 2 axes of an earlier
        call). Default: a new figure.

    Returns
    -------
    matplotlib.figure.Figure
        With 2D x 2 axes.
    """
    dets = list(data)
    fig, axes = axes_grid(fig, 2 * len(dets), 2, figsize=(10, 3.2 * 2 * len(dets)), sharex=True)
    for i, d in enumerate(dets):
        o = data[d]
        for j, comp in enumerate(("dx", "dy")):
            label = "scan" if comp == "dx" else "cross-scan"
            ax = axes[2 * i, j]
            bias = o[f"{comp}_bias"]
            mean = bias.mean()
            ax.errorbar(o["input"], bias, yerr=o[f"{comp}_disp"], fmt="k+", capsize=2)
            slope = np.polyfit(o["input"], bias, 1)[0] if len(bias) > 1 else 0.0
            ax.axhline(mean, color="0.5",
                       label=f"mean {mean:+.3f} arcsec; slope {slope:+.4f} per arcsec")
            spread = bias.std(ddof=1) if len(bias) > 1 else 0.0
            ax.axhline(mean + spread, color="0.5", ls="--")
            ax.axhline(mean - spread, color="0.5", ls="--")
            ax.set_ylabel(f"{d}: recovered - input\n{label} [arcsec]")
            ax.legend(fontsize=8, loc="best")
            ax = axes[2 * i + 1, j]
            ax.plot(o["input"], o[f"{comp}_disp"], "k+", ms=8, label="MC dispersion")
            ax.plot(o["input"], o[f"{comp}_formal"], "x", color="0.5", ms=8, label="mean formal error")
            ax.axhline(o[f"{comp}_disp"].mean(), color="k", ls="--", lw=0.8)
            ax.axhline(o[f"{comp}_formal"].mean(), color="0.5", lw=0.8)
            ax.set_ylabel(f"{d}: {label} error [arcsec]")
            ax.legend(fontsize=8, loc="best")
    for ax in axes[-1]:
        ax.set_xlabel("input offset [arcsec]")
    fig.suptitle("Figure 2: recovery of detector line-of-sight offsets (least squares, Monte Carlo)")
    fig.tight_layout()
    return fig


def figure3_data(config: Config, *, fraction=1e-4, realisations=50, **mc_kwargs) -> dict:
    """Detector offsets of ``fraction`` of each detector's distance from
    the FRP (the paper: 0.01 %), recovered with the bias -- estimated by a
    Monte Carlo of the same mission with no offsets -- removed.

    Returns
    -------
    dict of arrays (arcsec): detectors, true_dx, true_dy, dx, dy (mean
    recovered), dx_err, dy_err (1-sigma error of the mean recovered
    value), x_deg, y_deg (nominal positions, deg).
    """
    zero = run_monte_carlo(config.override(truth__detector_offsets="none", truth__offsets={}),
                           realisations=realisations, single_transit=False,
                           description="Figure 3 (bias, no offsets)", **mc_kwargs)
    bias = np.stack([np.nanmean(zero.dx, 0), np.nanmean(zero.dy, 0)], axis=1)
    cfg = config.override(truth__detector_offsets="focal-length", truth__focal_length_fraction=fraction,
                          seed=config.seed + 1)
    mc = run_monte_carlo(cfg, realisations=realisations, single_transit=False, bias=bias,
                         description="Figure 3 (offsets)", **mc_kwargs)
    fp = default_focal_plane()
    r = mc.realisations
    return {
        "detectors": mc.detectors,
        "true_dx": mc.true_dx / ARCSEC, "true_dy": mc.true_dy / ARCSEC,
        "dx": np.nanmean(mc.dx, 0) / ARCSEC, "dy": np.nanmean(mc.dy, 0) / ARCSEC,
        "dx_err": np.nanstd(mc.dx, 0, ddof=1) / np.sqrt(r) / ARCSEC,
        "dy_err": np.nanstd(mc.dy, 0, ddof=1) / np.sqrt(r) / ARCSEC,
        "x_deg": np.degrees(fp.x), "y_deg": np.degrees(fp.y),
    }


def plot_figure3(data: dict, *, fig=None) -> Figure:
    """Figure 3: input (grey circles) and mean recovered (black, 1 sigma)
    offsets, scan and cross-scan, against each detector's position.

    Parameters
    ----------
    data : dict
        What :func:`figure3_data` returns.
    fig : matplotlib.figure.Figure, optional
        Draw on this figure (empty, or with the 2 axes of an earlier call).
        Default: a new figure.

    Returns
    -------
    matplotlib.figure.Figure
        With 2 axes, scan (left) and cross-scan (right).
    """
    fig, axes = axes_grid(fig, 1, 2, figsize=(11, 4.5))
    axes = axes[0]
    for ax, comp, pos, label in ((axes[0], "dx", "x_deg", "scan"), (axes[1], "dy", "y_deg", "cross-scan")):
        ax.plot(data[pos], data[f"true_{comp}"], "o", color="0.6", ms=7, label="input offset")
        ax.errorbar(data[pos], data[comp], yerr=data[f"{comp}_err"], fmt="k+", capsize=2,
                    label="mean recovered (bias removed), 1 sigma")
        ax.set_xlabel(f"nominal {label} position of the detector [deg]")
        ax.set_ylabel(f"{label} offset [arcsec]")
        ax.legend(fontsize=8)
    fig.suptitle("Figure 3: detector offsets of 0.01 % of their distance from the FRP")
    fig.tight_layout()
    return fig


def bias_by_channel(config: Config, *, realisations=100, paper_method=None,
                    **mc_kwargs) -> list[dict]:
    """Mean recovered minus true cross-scan (and scan) offset per channel,
    by the paper's method and with the diameter correction, with the
    error of each mean (from the spread between realisations of the
    channel mean) [arcsec].

    Parameters
    ----------
    config : Config
    realisations : int
        Per Monte Carlo.
    paper_method : MonteCarloResult, optional
        A Monte Carlo of ``config`` by the paper's method (whole mission,
        no diameter correction) that was already run, e.g. the one behind
        Tables 3-5 (:func:`planck_bayes.studies.tables.run_tables`): used
        instead of running it again. Only the diameter-corrected Monte
        Carlo is then run.
    **mc_kwargs
        Passed to :func:`~planck_bayes.studies.montecarlo.run_monte_carlo`.

    Returns
    -------
    list of dict
        One row per channel: ``channel_ghz``, ``fwhm_arcmin``,
        ``paper_arcsec`` and, for ``tag`` in ``paper_method`` and
        ``diameter_corrected``, ``dy_bias_{tag}``, ``dx_bias_{tag}`` and
        their ``_err`` [arcsec].

    Raises
    ------
    ValueError
        When ``paper_method`` is of another configuration than ``config``.
    """
    if paper_method is not None and paper_method.config != config:
        raise ValueError("paper_method is a Monte Carlo of another configuration")
    fp = default_focal_plane()
    rows = {int(c): {"channel_ghz": int(c),
                     "fwhm_arcmin": float(np.mean(fp.fwhm[fp.channel_ghz == c]) / ARCMIN),
                     "paper_arcsec": PAPER_BIAS_ARCSEC.get(int(c))} for c in fp.channels}
    for corr, tag in ((False, "paper_method"), (True, "diameter_corrected")):
        if not corr and paper_method is not None:
            mc = paper_method
        else:
            mc = run_monte_carlo(config, realisations=realisations, single_transit=False,
                                 correct_diameter=corr, description=f"bias ({tag})", **mc_kwargs)
        names = list(mc.detectors)
        for c in fp.channels:
            idx = [names.index(n) for n in fp.names[fp.channel_ghz == c]]
            for comp, true in (("dy", mc.true_dy), ("dx", mc.true_dx)):
                per_real = np.nanmean(getattr(mc, comp)[:, idx] - true[idx], axis=1)
                rows[int(c)][f"{comp}_bias_{tag}"] = float(np.nanmean(per_real) / ARCSEC)
                rows[int(c)][f"{comp}_bias_{tag}_err"] = float(
                    np.nanstd(per_real, ddof=1) / np.sqrt(mc.realisations) / ARCSEC)
    return [rows[int(c)] for c in fp.channels]


def plot_bias(rows: list[dict], *, fig=None) -> Figure:
    """Cross-scan bias against beam FWHM, both methods, the paper's points.

    Parameters
    ----------
    rows : list of dict
        What :func:`bias_by_channel` returns, one row per channel.
    fig : matplotlib.figure.Figure, optional
        Draw on this figure (empty, or with the one axes of an earlier
        call). Default: a new figure.

    Returns
    -------
    matplotlib.figure.Figure
        With one axes.
    """
    fig, axes = axes_grid(fig, 1, 1, figsize=(7, 4.5))
    ax = axes[0, 0]
    fwhm = np.array([r["fwhm_arcmin"] for r in rows])
    for tag, fmt, label in (("paper_method", "o", "paper's method"),
                            ("diameter_corrected", "s", "diameter-corrected fits")):
        ax.errorbar(fwhm, [r[f"dy_bias_{tag}"] for r in rows],
                    yerr=[r[f"dy_bias_{tag}_err"] for r in rows], fmt=fmt, capsize=3, label=label,
                    color="k" if tag == "paper_method" else "0.5")
    for c, v in PAPER_BIAS_ARCSEC.items():
        f = {217: 5.0, 30: 34.44}[c]
        ax.plot([f], [-v], "r*", ms=12)
        # labels inside the axes: left of the wide beam, below the narrow one
        ax.annotate(f"paper {c} GHz: {v} arcsec (magnitude)", (f, -v), fontsize=8,
                    xytext=(-8, 0) if c == 30 else (5, -12), textcoords="offset points",
                    ha="right" if c == 30 else "left", va="center")
    ax.axhline(0, color="0.8", lw=0.8)
    ax.set_xlabel("beam FWHM [arcmin]")
    ax.set_ylabel("mean recovered - input cross-scan offset [arcsec]")
    ax.set_title("Cross-scan bias of the least-squares focal plane")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig
