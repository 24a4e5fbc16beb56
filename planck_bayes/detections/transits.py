"""Planetary transits of the focal plane in a detection list.

A transit is a run of rings with detections of one planet, grouped by
the gaps in time between them (not in ring number: an attitude table may
have months between two rings numbered one apart); the estimators number
detections by transit (one set of phase fits each), and the command line
lists them.
"""

from __future__ import annotations

import numpy as np
from astropy.table import Table
from astropy.time import Time

__all__ = ["MAX_GAP_DAYS", "transit_labels", "find_transits"]


#: The longest gap within one transit [days]: the focal plane is crossed
#: in about a week, successive transits of a planet are months apart.
MAX_GAP_DAYS = 30.0


def transit_labels(mjd_tdb, planets, *, max_gap_days: float = MAX_GAP_DAYS):
    """Label each detection with the planetary transit it belongs to.

    A transit is a run of detections of one planet with no gap in time
    longer than ``max_gap_days`` between consecutive epochs (the gap is
    measured in time, whatever the rings between: rings of unequal length,
    or months without rings, do not change it).

    Parameters
    ----------
    mjd_tdb : array_like of float, shape (N,)
        Each detection's epoch (its ring's mid-epoch) [days; any origin,
        e.g. MJD TDB or days from the mission's start].
    planets : array_like of str, shape (N,)
    max_gap_days : float
        [days].

    Returns
    -------
    labels : ndarray of int, shape (N,)
        Transit number of each detection, numbered by first epoch (then
        planet).
    """
    epochs = np.asarray(mjd_tdb, dtype=float)
    planets = np.asarray(planets).astype(str)
    labels = np.empty(len(epochs), dtype=np.int64)
    firsts = []
    for planet in np.unique(planets):
        idx = np.nonzero(planets == planet)[0]
        order = idx[np.argsort(epochs[idx], kind="stable")]
        e = epochs[order]
        chunk = np.concatenate([[0], np.cumsum(np.diff(e) > max_gap_days)])
        for c in np.unique(chunk):
            members = order[chunk == c]
            firsts.append((float(e[chunk == c][0]), str(planet), members))
    firsts.sort(key=lambda f: (f[0], f[1]))
    for k, (_, _, members) in enumerate(firsts):
        labels[members] = k
    return labels


def find_transits(detections: Table, *, max_gap_days: float = MAX_GAP_DAYS) -> list[dict]:
    """The planetary transits of the focal plane in a detection list.

    See :func:`transit_labels` for what makes a transit.

    Returns
    -------
    list of dict
        Sorted by first ring, with keys planet, start and end (ISO dates of
        the first and last ring), first_ring, last_ring, n_rings (rings
        with at least one detection) and n_detections.
    """
    rings = np.asarray(detections["ring"])
    planets = np.asarray(detections["planet"]).astype(str)
    mjd = np.asarray(detections["mjd_tdb"], dtype=float)
    labels = transit_labels(mjd, planets, max_gap_days=max_gap_days)
    out = []
    for k in range(labels.max() + 1 if len(labels) else 0):
        sel = labels == k
        r, m = rings[sel], mjd[sel]
        first, last = np.argmin(r), np.argmax(r)
        out.append({
            "planet": str(planets[sel][0]),
            "start": Time(m[first], format="mjd", scale="tdb").utc.iso[:10],
            "end": Time(m[last], format="mjd", scale="tdb").utc.iso[:10],
            "first_ring": int(r[first]),
            "last_ring": int(r[last]),
            "n_rings": int(len(np.unique(r))),
            "n_detections": int(sel.sum()),
        })
    return out
