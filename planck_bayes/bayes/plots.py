"""Corner and trace plots of a posterior run (arviz NetCDF), with the truth,
the least-squares estimate and its 1 and 2 sigma ellipses overlaid."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from planck_bayes._io import atomic_path
from planck_bayes.bayes.inference import _draws, load_netcdf, parameter_names_from

__all__ = ["corner_plot", "trace_plot"]


def _agg():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _samples(idata, names):
    return np.stack([_draws(idata, n).ravel() for n in names], axis=1)


def corner_plot(nc_path, out_path=None, *, parameters=None) -> Path:
    """Corner plot of RUN.nc -> RUN_corner.png (or ``out_path``).

    Blue lines: the truth (simulations); red: the least-squares estimate,
    with its 1 and 2 sigma covariance ellipses on each pair.
    """
    import corner
    from matplotlib.patches import Ellipse

    plt = _agg()
    idata = load_netcdf(nc_path)
    names = parameter_names_from(idata)
    use = names if parameters is None else [n for n in names if n in parameters]
    idx = [names.index(n) for n in use]
    attrs = idata.posterior.attrs
    truth = json.loads(attrs["truth_arcsec"]) if "truth_arcsec" in attrs else None
    lsq = np.array(json.loads(attrs["lsq_estimate_arcsec"]))[idx]
    cov = np.array(json.loads(attrs["lsq_covariance_arcsec2"]))[np.ix_(idx, idx)]
    x = _samples(idata, use)
    truths = None if truth is None else [truth.get(n, np.nan) for n in use]
    fig = corner.corner(x, labels=[f"{n} [arcsec]" for n in use], truths=truths,
                        truth_color="tab:blue", quantiles=[0.16, 0.5, 0.84], show_titles=True,
                        title_fmt=".3f", label_kwargs={"fontsize": 8}, title_kwargs={"fontsize": 8})
    axes = np.array(fig.axes).reshape(len(use), len(use))
    for i in range(len(use)):
        axes[i, i].axvline(lsq[i], color="tab:red", lw=1)
        for j in range(i):
            ax = axes[i, j]
            sub = cov[np.ix_([j, i], [j, i])]
            w, v = np.linalg.eigh(sub)
            angle = np.degrees(np.arctan2(v[1, 1], v[0, 1]))
            for k in (1, 2):
                ax.add_patch(Ellipse((lsq[j], lsq[i]), 2 * k * np.sqrt(max(w[1], 0)),
                                     2 * k * np.sqrt(max(w[0], 0)), angle=angle, fill=False,
                                     color="tab:red", lw=0.8, ls="-" if k == 1 else "--"))
            ax.plot(lsq[j], lsq[i], "x", color="tab:red", ms=5)
    fig.suptitle("posterior (black), truth (blue), least squares with 1 and 2 sigma (red)",
                 fontsize=10)
    out = Path(out_path) if out_path else Path(nc_path).with_name(Path(nc_path).stem + "_corner.png")
    _save(fig, out)
    plt.close(fig)
    return out


def trace_plot(nc_path, out_path=None) -> Path:
    """Trace of every walker for every parameter -> RUN_trace.png."""
    plt = _agg()
    idata = load_netcdf(nc_path)
    names = parameter_names_from(idata)
    fig, axes = plt.subplots(len(names), 1, figsize=(9, 1.6 * len(names)), sharex=True, squeeze=False)
    for ax, n in zip(axes[:, 0], names):
        d = _draws(idata, n)  # (chain, draw)
        ax.plot(d.T, color="k", alpha=0.15, lw=0.5)
        ax.set_ylabel(f"{n}\n[arcsec]", fontsize=8)
    axes[-1, 0].set_xlabel("draw (after burn-in and thinning)")
    fig.suptitle("traces of the walkers")
    fig.tight_layout()
    out = Path(out_path) if out_path else Path(nc_path).with_name(Path(nc_path).stem + "_trace.png")
    _save(fig, out)
    plt.close(fig)
    return out


def _save(fig, path: Path):
    with atomic_path(path, ".png") as tmp:
        fig.savefig(tmp, dpi=110, format="png")
