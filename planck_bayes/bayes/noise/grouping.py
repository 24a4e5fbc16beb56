"""Sums of per-detection values over their rings."""

import numpy as np

__all__ = ["sum_by_ring"]


def sum_by_ring(values, ring, n_rings, *, initial=None):
    """``out[k] = initial[k] + sum of values[i] over ring[i] == k``, shape
    (n_rings, ...).

    The terms of each ring are added in the detections' order, one after
    the other, as ``np.add.at`` adds them (the same floating-point sums):
    first every ring's first term, then every ring's second, and so on, one
    vectorised addition per rank (as many as the most detections a ring
    has) instead of ``np.add.at``'s element-by-element scatter. Rings
    without a detection sum to zero.

    Parameters
    ----------
    values : ndarray, shape (N, ...)
    ring : ndarray of int, shape (N,)
        In ``0 .. n_rings - 1``.
    n_rings : int
    initial : ndarray, shape (n_rings, ...), optional
        What the sums start from (default zero; not overwritten): the sums
        of earlier terms, so that ``sum_by_ring(b, r, n, initial=sum_by_ring(a,
        r, n))`` adds the same numbers in the same order as
        ``sum_by_ring(concatenate([a, b]), concatenate([r, r]), n)``.
    """
    values = np.asarray(values)
    ring = np.asarray(ring, dtype=np.int64)
    out = (np.zeros((n_rings,) + values.shape[1:], dtype=values.dtype) if initial is None
           else np.array(initial, dtype=values.dtype))
    if len(ring) == 0:
        return out
    order = np.argsort(ring, kind="stable")
    sorted_ring = ring[order]
    first = np.searchsorted(sorted_ring, sorted_ring)  # where each one's ring starts
    rank = np.empty_like(ring)
    rank[order] = np.arange(len(ring)) - first  # the term's place within its ring
    by_rank = np.argsort(rank, kind="stable")
    bounds = np.searchsorted(rank[by_rank], np.arange(rank.max() + 2))
    for a, b in zip(bounds[:-1], bounds[1:]):
        idx = by_rank[a:b]  # at most one term of each ring
        out[ring[idx]] += values[idx]
    return out
