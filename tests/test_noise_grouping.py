"""planck_bayes/bayes/noise/grouping.py: sums over rings."""

import numpy as np
import pytest

from planck_bayes.bayes.noise.grouping import sum_by_ring


@pytest.mark.parametrize("order", ["sorted", "shuffled"])
def test_the_same_sums_as_add_at(order):
    """Bit for bit np.add.at's sums, with rings in any order and rings that
    have no detection (zero there); values spread over 1e-8 .. 1e8 so that a
    different order of the additions shows in the last bits."""
    rng = np.random.default_rng(3)
    ring = np.sort(rng.integers(0, 40, 500))
    if order == "shuffled":
        ring = rng.permutation(ring)
    values = rng.standard_normal((500, 3, 3)) * 10.0 ** rng.uniform(-8, 8, (500, 1, 1))
    expected = np.zeros((45, 3, 3))
    np.add.at(expected, ring, values)
    got = sum_by_ring(values, ring, 45)
    assert got.shape == (45, 3, 3)
    assert np.array_equal(got, expected)
    assert not got[40:].any()
    pairwise = np.stack([values[ring == k].sum(axis=0) if np.any(ring == k) else np.zeros((3, 3))
                         for k in range(45)])
    # the control: numpy's own sum of a ring's terms can round otherwise
    assert np.allclose(pairwise, expected, rtol=1e-12, atol=0)


def test_no_detection():
    assert np.array_equal(sum_by_ring(np.zeros((0, 2)), np.zeros(0, dtype=int), 3), np.zeros((3, 2)))


def test_sums_continued_from_earlier_terms_are_the_sums_of_both():
    """``initial``: the sums of a first set of terms, continued with a
    second, bit for bit the sums of both sets concatenated (each ring's
    terms in the same order), the initial array left alone."""
    rng = np.random.default_rng(4)
    ring = rng.integers(0, 30, 300)
    a = rng.standard_normal((300, 2, 2)) * 10.0 ** rng.uniform(-8, 8, (300, 1, 1))
    b = rng.standard_normal((300, 2, 2)) * 10.0 ** rng.uniform(-8, 8, (300, 1, 1))
    first = sum_by_ring(a, ring, 32)
    kept = first.copy()
    both = sum_by_ring(np.concatenate([a, b]), np.concatenate([ring, ring]), 32)
    assert sum_by_ring(b, ring, 32, initial=first).tobytes() == both.tobytes()
    assert first.tobytes() == kept.tobytes()
    # the control: the two sets summed apart and then added round otherwise
    assert not np.array_equal(first + sum_by_ring(b, ring, 32), both)
