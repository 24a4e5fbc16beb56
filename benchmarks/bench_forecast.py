"""Speed of the forecast: a year of weekly start dates for the 15-month
mission (52 missions of 10950 rings), the six globals and the least
squares' formal errors at each.

    PYTHONPATH=$PWD python benchmarks/bench_forecast.py [--points N] [--no-lsq]

Prints the total wall time and the cost per grid point (the issue asks
for under 60 s for the 52 points).
"""

from __future__ import annotations

import argparse
import time

import astropy.units as u
import numpy as np
from astropy.time import Time

from planck_bayes.studies.forecast import Grid, SharedPlanets, forecast
from planck_bayes.config import Config


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--points", type=int, default=52)
    ap.add_argument("--no-lsq", action="store_true")
    args = ap.parse_args()
    starts = [(Time("2008-01-01") + 7 * k * u.day).iso[:10] for k in range(args.points)]
    grid = Grid(Config(), {"mission__start": starts})
    t0 = time.perf_counter()
    SharedPlanets([c for _, c in grid.points()])
    t_planets = time.perf_counter() - t0
    t0 = time.perf_counter()
    res = forecast(grid, lsq=not args.no_lsq)
    total = time.perf_counter() - t0
    per = np.array([r.seconds for r in res])
    print(f"{len(res)} start dates x {Config().mission.n_rings} rings: {total:.1f} s "
          f"({total / len(res):.2f} s per point; points {per.min():.2f}-{per.max():.2f} s; "
          f"planets for the whole grid {t_planets:.2f} s)")


if __name__ == "__main__":
    main()
