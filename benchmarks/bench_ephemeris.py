"""Time planck_bayes.mission.ephemeris.apparent_vectors for a whole mission.

10,000 hourly epochs x 5 planets in one vectorised call (best of 5),
compared with a per-epoch Python loop (one call per epoch, all planets)
over 200 epochs, scaled up to 10,000.

Run from the repository root::

    python benchmarks/bench_ephemeris.py
"""

from __future__ import annotations

import time

import numpy as np

try:
    from planck_bayes.mission import ephemeris as eph
except ImportError:  # run from a checkout without installing the package
    import os
    import sys

    sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    from planck_bayes.mission import ephemeris as eph
N_EPOCHS = 10_000
N_LOOP = 200
REPEATS = 5


def best_of(fn, repeats):
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main():
    jd = 2455000.5 + np.arange(N_EPOCHS) / 24.0  # hourly, from 2009-06-18
    eph.apparent_vectors(eph.PLANETS, jd[:10])  # open the kernel, build the matrix

    vectorised = best_of(lambda: eph.apparent_vectors(eph.PLANETS, jd), REPEATS)

    def loop():
        for t in jd[:N_LOOP]:
            eph.apparent_vectors(eph.PLANETS, t)

    looped = best_of(loop, 3) * (N_EPOCHS / N_LOOP)

    print(f"apparent_vectors, {N_EPOCHS} hourly epochs x {len(eph.PLANETS)} planets")
    rows = [
        (f"vectorised call, best of {REPEATS}", f"{vectorised:9.4f} s"),
        (f"per-epoch loop, {N_LOOP} epochs scaled to {N_EPOCHS}", f"{looped:9.4f} s"),
        ("ratio loop / vectorised", f"{looped / vectorised:9.0f} (dimensionless)"),
    ]
    for label, value in rows:
        print(f"  {label:<46s}{value}")


if __name__ == "__main__":
    main()
