"""Transits (planck_bayes/detections/transits.py): grouped by gaps in
time, not in ring number."""

import numpy as np
from astropy.table import Table

from planck_bayes.detections.transits import MAX_GAP_DAYS, find_transits, transit_labels


def _two_transits():
    """Jupiter on rings 100-139 and 150-189 of an attitude table with 200
    days between rings 139 and 140 (a month-long gap in the pointing
    periods): ten rings apart in number, seven months in time; and Saturn
    on rings 120-129, during the first."""
    ring = np.r_[100:140, 150:190, 120:130]
    mjd = 54730.0 + (ring - 100) / 24.0 + 200.0 * (ring >= 140)
    planet = np.array(["jupiter"] * 80 + ["saturn"] * 10)
    return ring, mjd, planet


def _ring_number_labels(ring, planet, max_gap_rings=720):
    """The grouping of before, written out: a new transit after a gap of
    more than 720 rings (30 days of hourly rings)."""
    labels, k = np.empty(len(ring), dtype=int), 0
    for p in sorted(set(planet)):
        idx = np.nonzero(planet == p)[0]
        idx = idx[np.argsort(ring[idx], kind="stable")]
        for j, i in enumerate(idx):
            k += j > 0 and ring[i] - ring[idx[j - 1]] > max_gap_rings
            labels[i] = k
        k += 1
    return labels


def test_gap_in_time_splits_transits_few_rings_apart():
    ring, mjd, planet = _two_transits()
    labels = transit_labels(mjd, planet)
    jupiter = labels[planet == "jupiter"]
    assert len(set(jupiter)) == 2
    assert set(jupiter[ring[planet == "jupiter"] < 140]) == {0}  # numbered by first epoch
    assert set(jupiter[ring[planet == "jupiter"] >= 150]) == {2}
    assert set(labels[planet == "saturn"]) == {1}
    # grouped by ring number the two Jupiter transits were one
    assert len(set(_ring_number_labels(ring, planet)[planet == "jupiter"])) == 1


def test_rings_far_apart_in_number_close_in_time_are_one_transit():
    """Short rings: 1000 ring numbers in 20 days are one transit."""
    ring = np.arange(0, 2000, 2)
    mjd = 54730.0 + ring / 100.0  # 14.4-minute rings: 20 days, steps of 0.02 days
    labels = transit_labels(mjd, np.array(["mars"] * len(ring)))
    assert set(labels) == {0}
    # a gap of just over MAX_GAP_DAYS splits it, of just under does not
    for gap, n in ((MAX_GAP_DAYS + 0.01, 2), (MAX_GAP_DAYS - 0.03, 1)):
        later = mjd + gap * (ring >= 1000)
        assert len(set(transit_labels(later, np.array(["mars"] * len(ring))))) == n


def test_find_transits_lists_both():
    ring, mjd, planet = _two_transits()
    rows = find_transits(Table({"ring": ring, "mjd_tdb": mjd, "planet": planet}))
    assert [(r["planet"], r["first_ring"], r["last_ring"]) for r in rows] == [
        ("jupiter", 100, 139), ("saturn", 120, 129), ("jupiter", 150, 189)]
    assert rows[2]["start"] == "2009-04-11" and rows[0]["n_rings"] == 40
