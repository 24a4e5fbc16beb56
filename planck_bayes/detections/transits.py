"""Planetary transits of the focal plane in a detection list.

A transit is a run of rings with detections of one planet; the
estimators number detections by transit (one set of phase fits each), and
the command line lists them.
"""

from __future__ import annotations

import numpy as np
from astropy.table import Table
from astropy.time import Time

__all__ = ["transit_labels", "find_transits"]


def transit_labels(rings, planets, *, max_gap_rings: int = 720):
    """Label each detection with the planetary transit it belongs to.

    A transit is a run of rings with detections of one planet, with no gap
    longer than ``max_gap_rings`` (default 30 days of hourly rings; the
    focal plane is crossed in about a week, successive transits of a
    planet are months apart).

    Parameters
    ----------
    rings : array_like of int, shape (N,)
    planets : array_like of str, shape (N,)

    Returns
    -------
    labels : ndarray of int, shape (N,)
        Transit number of each detection, numbered by first ring.
    """
    rings = np.asarray(rings)
    planets = np.asarray(planets).astype(str)
    labels = np.empty(len(rings), dtype=np.int64)
    firsts = []
    for planet in np.unique(planets):
        idx = np.nonzero(planets == planet)[0]
        order = idx[np.argsort(rings[idx], kind="stable")]
        r = rings[order]
        chunk = np.concatenate([[0], np.cumsum(np.diff(r) > max_gap_rings)])
        for c in np.unique(chunk):
            members = order[chunk == c]
            firsts.append((int(r[chunk == c][0]), str(planet), members))
    firsts.sort(key=lambda f: (f[0], f[1]))
    for k, (_, _, members) in enumerate(firsts):
        labels[members] = k
    return labels


def find_transits(detections: Table, *, max_gap_rings: int = 720) -> list[dict]:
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
    mjd = np.asarray(detections["mjd_tdb"])
    labels = transit_labels(rings, planets, max_gap_rings=max_gap_rings)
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
