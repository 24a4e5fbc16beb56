"""A crossing list's attitude from the time streams' own attitude.

A crossing table (``detect``'s on a continuous scan, or any table of
:data:`~planck_bayes.detections.crossings.CROSSING_COLUMNS`) read with
:meth:`~planck_bayes.detections.crossings.CrossingList.from_table` takes
each crossing's attitude from the scanning law. A mission's reconstructed
attitude is not the law: the spin rate wanders, the star tracker reports
its own axis. :func:`on_attitude_stream` gives each crossing the attitude
of the files it was detected in instead -- their quaternions against time,
slerped as litebird_sim's pointing is
(:class:`~planck_bayes.model.local_attitude.StreamAttitude`) -- so that
the posterior's forward model sees the attitude ``detect`` fitted on.

The streams of several files are put on the mission's clock (seconds
from its start), sorted, and joined; a time stamp that two files share
(one quaternion beyond each end of a read) is kept once, and must carry
the same rotation. Every crossing must lie inside the joined stream with
:data:`COVER_S` to spare on each side and no gap there (an interval
longer than :data:`~planck_bayes.tod.detect_crossings.GAP_FACTOR` times
the stream's median spacing), or the attitude at the crossing is unknown
and the crossing list is refused.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from astropy.time import Time

from planck_bayes.errors import InputError
from planck_bayes.model.local_attitude import StreamAttitude

__all__ = ["on_attitude_stream", "COVER_S"]

COVER_S = 1.0
"""Stream needed on each side of a crossing's epoch [s] (at LiteBIRD's
0.05 rpm, 50 deg from the spin axis, 1 s is 830 arcsec of scan; the
forward model solves for the closest approach within arcsec of it)."""

#: Two quaternions of one time stamp whose components differ by more than
#: this (either sign) are two attitudes (a rotation of about 2e-9 rad).
_SAME = 1e-9


def _joined(sources, start):
    """The sources' attitude on the mission's clock: (t [s], quat (M, 4))."""
    ts, qs = [], []
    for s in sources:
        a = s.attitude(s.t_start, s.t_stop)
        ts.append(np.asarray(a.t, dtype=float) + float((s.epoch.time(0.0) - start).sec))
        qs.append(np.asarray(a.quat, dtype=float))
    if not ts:
        raise InputError("--attitude", "", "no files given")
    t, q = np.concatenate(ts), np.concatenate(qs)
    order = np.argsort(t, kind="stable")
    t, q = t[order], q[order]
    same = np.flatnonzero(np.diff(t) == 0.0)
    if len(same):
        a, b = q[same], q[same + 1]
        apart = np.minimum(np.abs(a - b).max(axis=1), np.abs(a + b).max(axis=1))  # q, -q: one
        bad = np.flatnonzero(apart > _SAME)
        if len(bad):
            k = same[bad[0]]
            raise InputError("--attitude", f"t = {t[k]:.6f} s",
                             "two files give two attitudes at one time stamp")
        keep = np.ones(len(t), dtype=bool)
        keep[same + 1] = False
        t, q = t[keep], q[keep]
    return t, q


def on_attitude_stream(crossings, sources, *, start, scan):
    """``crossings`` with each crossing's attitude the files' stream.

    Parameters
    ----------
    crossings : CrossingList
        Of a continuous scan (epochs ``epoch_jd``, TDB, and ``time_s``
        from them).
    sources : sequence of TodSource
        The opened files (:func:`~planck_bayes.tod.sources.open_source`),
        whose ``attitude`` covers the crossings.
    start : astropy.time.Time
        The mission's start, the clock's zero.
    scan : SpinningScan
        Its spin period and nominal boresight angle, which the stream's
        quaternions assume (no roll).

    Returns
    -------
    CrossingList

    Raises
    ------
    InputError
        No files; two files with two attitudes at one time stamp; a
        crossing outside the stream or in a gap of it.
    """
    from planck_bayes.tod.detect_crossings import GAP_FACTOR

    t, q = _joined(sources, start)
    e1, e2 = crossings.epoch_jd
    epoch_s = ((Time(e1, e2, format="jd", scale="tdb") - start.tdb).sec
               + np.asarray(crossings.time_s, dtype=float))
    typical = float(np.median(np.diff(t))) if len(t) > 1 else np.inf
    lo = np.searchsorted(t, epoch_s - COVER_S, side="right") - 1
    hi = np.searchsorted(t, epoch_s + COVER_S, side="left")
    outside = (lo < 0) | (hi >= len(t))
    if outside.any():
        k = int(np.flatnonzero(outside)[0])
        raise InputError("--attitude", f"[{t[0]:.3f}, {t[-1]:.3f}] s from the start",
                         f"does not cover crossing {k} at {epoch_s[k]:.3f} s "
                         f"(+-{COVER_S:g} s needed)")
    big = np.flatnonzero(np.diff(t) > GAP_FACTOR * typical)  # interval i: t[i] .. t[i + 1]
    if len(big):
        # a crossing meets a gap when one of its intervals lo .. hi - 1 is big
        first_big = np.searchsorted(big, lo, side="left")
        meets = (first_big < len(big)) & (big[np.minimum(first_big, len(big) - 1)] < hi)
        if meets.any():
            k = int(np.flatnonzero(meets)[0])
            g = big[first_big[k]]
            raise InputError("--attitude", f"a gap [{t[g]:.3f}, {t[g + 1]:.3f}] s",
                             f"crossing {k} at {epoch_s[k]:.3f} s falls in it: its attitude "
                             "is unknown")
    attitude = StreamAttitude(t, q, epoch_s, 2 * np.pi / scan.spin_period_s, scan.boresight)
    return dataclasses.replace(crossings, attitude=attitude)
