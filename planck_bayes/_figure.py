"""The axes a plotting function draws on: a new figure's, or the caller's.

Figures are plain :class:`matplotlib.figure.Figure` objects, outside
pyplot: no backend is chosen and nothing is registered globally, so the
caller decides where (and whether) a figure is saved.
"""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

__all__ = ["axes_grid"]


def axes_grid(fig, nrows, ncols, *, figsize, sharex=False):
    """A ``(nrows, ncols)`` array of axes and the figure holding them.

    Parameters
    ----------
    fig : matplotlib.figure.Figure or None
        None: a new figure of ``figsize``. A figure without axes: the grid
        is added to it. A figure with ``nrows * ncols`` axes (one that an
        earlier call drew): those axes, to draw over.
    nrows, ncols : int
    figsize : (float, float) [inch]
        Size of a new figure.
    sharex : bool
        Share the x axis between new axes.

    Returns
    -------
    fig : matplotlib.figure.Figure
    axes : ndarray of Axes, shape (nrows, ncols)

    Raises
    ------
    ValueError
        When ``fig`` holds another number of axes.
    """
    if fig is None:
        fig = Figure(figsize=figsize)
    if not fig.axes:
        return fig, fig.subplots(nrows, ncols, sharex=sharex, squeeze=False)
    if len(fig.axes) != nrows * ncols:
        raise ValueError(f"the figure has {len(fig.axes)} axes; this plot draws {nrows} x {ncols}")
    return fig, np.array(fig.axes).reshape(nrows, ncols)
