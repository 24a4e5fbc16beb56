"""Plots of a forecast (:mod:`planck_bayes.studies.forecast`): the expected
sd against the start date with the transit calendar beneath, and the
longest transit-free gap against the start date.

Each function takes the list of :class:`~planck_bayes.studies.forecast.PointForecast`
and returns the :class:`matplotlib.figure.Figure` it drew; saving it is the
caller's business.
"""

from __future__ import annotations

import datetime as _dt

import numpy as np

from planck_bayes._figure import axes_grid

__all__ = ["plot_sd_vs_start", "plot_gaps", "plot_drift_anchor", "series"]

PLANET_COLORS = {"mars": "tab:red", "jupiter": "tab:orange", "saturn": "tab:olive",
                 "uranus": "tab:cyan", "neptune": "tab:blue"}
_STYLES = ("-", "--", ":", "-.")


def _date(iso: str) -> _dt.datetime:
    return _dt.datetime.fromisoformat(str(iso)[:10])


def series(points) -> dict:
    """The points grouped by every grid value but the start date:
    ``{label: [points in start order]}``."""
    out: dict = {}
    for p in points:
        rest = {k.split("__")[-1]: v for k, v in p.overrides.items() if k != "mission__start"}
        label = ", ".join(f"{k}={','.join(map(str, v)) if isinstance(v, (tuple, list)) else v}"
                          for k, v in rest.items()) or "forecast"
        out.setdefault(label, []).append(p)
    for label in out:
        out[label].sort(key=lambda p: _date(p.config.mission.start))
    return out


def plot_sd_vs_start(points, *, parameters=None, fig=None):
    """Expected posterior sd of the globals against the mission's start
    date (top), and beneath it the planets' transits of the focal plane
    on the calendar (every transit of every mission of the grid).

    Parameters
    ----------
    points : list of PointForecast
    parameters : sequence of str, optional
        Default: the six globals.
    fig : matplotlib.figure.Figure, optional

    Returns
    -------
    matplotlib.figure.Figure
    """
    names = list(points[0].names)
    parameters = names[:6] if parameters is None else list(parameters)
    fig, axes = axes_grid(fig, 2, 1, figsize=(9.0, 7.0), sharex=True)
    ax, cal = axes[0, 0], axes[1, 0]
    colors = [f"C{k}" for k in range(len(parameters))]
    for s, (label, pts) in enumerate(series(points).items()):
        x = [_date(p.config.mission.start) for p in pts]
        for c, name in zip(colors, parameters):
            k = names.index(name)
            ax.plot(x, [p.sd[k] for p in pts], _STYLES[s % len(_STYLES)], color=c, marker=".",
                    label=name if s == 0 else None)
        if len(series(points)) > 1:
            ax.plot([], [], _STYLES[s % len(_STYLES)], color="k", label=label)
    ax.set_yscale("log")
    ax.set_ylabel("expected posterior sd (arcsec)")
    ax.set_title("Forecast against the start date (x: start of ring 0)")
    ax.legend(fontsize=6, ncol=2, loc="upper right", framealpha=0.8)
    ax.grid(alpha=0.3, which="both")
    seen, rows = set(), {}
    for p in points:
        for t in p.transits:
            key = (t["planet"], t["start"], t["end"])
            if key in seen:
                continue
            seen.add(key)
            row = rows.setdefault(t["planet"], len(rows))
            a, b = _date(t["start"]), _date(t["end"]) + _dt.timedelta(days=1)
            cal.barh(row, (b - a).days, left=a, height=0.6,
                     color=PLANET_COLORS.get(t["planet"], "grey"))
    cal.set_yticks(list(rows.values()), list(rows))
    cal.set_ylim(-0.7, max(len(rows), 1) - 0.3)
    cal.set_xlabel("date")
    cal.set_title("Transits of the focal plane (calendar)", fontsize=9)
    cal.grid(alpha=0.3, axis="x")
    fig.autofmt_xdate()
    return fig


def plot_gaps(points, *, fig=None):
    """The longest transit-free interval of each mission against its start
    date, marked by where it falls (at the start, in the middle, at the
    end of the mission).

    Returns
    -------
    matplotlib.figure.Figure
    """
    fig, axes = axes_grid(fig, 1, 1, figsize=(9.0, 4.0))
    ax = axes[0, 0]
    markers = {"start": "<", "middle": "o", "end": ">"}
    for s, (label, pts) in enumerate(series(points).items()):
        x = [_date(p.config.mission.start) for p in pts]
        y = [p.longest_gap_days for p in pts]
        ax.plot(x, y, _STYLES[s % len(_STYLES)], color=f"C{s}", label=label)
        for where, mk in markers.items():
            sel = [i for i, p in enumerate(pts) if p.longest_gap_at == where]
            ax.plot([x[i] for i in sel], [y[i] for i in sel], mk, color=f"C{s}", ms=4,
                    label=f"gap at the {where}" if s == 0 else None, linestyle="none")
    ax.axhline(152, color="grey", lw=0.8, ls=":")
    ax.text(ax.get_xlim()[0], 152, " 5 months", va="bottom", fontsize=7, color="grey")
    ax.set_ylabel("longest transit-free gap (days)")
    ax.set_xlabel("start date")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    fig.autofmt_xdate()
    return fig


def plot_drift_anchor(points, sigmas_arcsec, *, parameters=("psi_ref1", "alpha_frp1", "rho1"),
                      fig=None):
    """The drifts' expected sd with one more measurement of the angles at
    the mission's end (:func:`~planck_bayes.studies.forecast.end_anchor`),
    against that measurement's error, for a few missions.

    Parameters
    ----------
    points : list of PointForecast
        The missions (labelled by start date and longest gap).
    sigmas_arcsec : array_like, shape (K,)
        Errors of the end-of-mission measurement [arcsec].

    Returns
    -------
    matplotlib.figure.Figure
    """
    from planck_bayes.studies.forecast import end_anchor

    sigmas = np.asarray(sigmas_arcsec, dtype=float)
    fig, axes = axes_grid(fig, 1, len(parameters), figsize=(4.0 * len(parameters), 3.8))
    for ax, name in zip(axes[0], parameters):
        k = points[0].names.index(name)
        for s, p in enumerate(points):
            sd = [end_anchor(p, v)[k] for v in sigmas]
            label = (f"start {p.config.mission.start} (gap {p.longest_gap_days:.0f} d "
                     f"at the {p.longest_gap_at})")
            ax.plot(sigmas, sd, color=f"C{s}", label=label)
            ax.axhline(p.sd[k], color=f"C{s}", ls=":", lw=0.8)
        ax.set_xscale("log")
        ax.set_xlabel("error of an end-of-mission check (arcsec)")
        ax.set_title(name, fontsize=9)
        ax.grid(alpha=0.3, which="both")
    axes[0, 0].set_ylabel("expected posterior sd (arcsec)")
    axes[0, 0].legend(fontsize=6)
    fig.subplots_adjust(bottom=0.16, wspace=0.3)
    return fig
