"""The forecast against the Monte Carlo: at three grid points of the
15-month mission, the forecast sd of the six globals beside the sample sd
of the posterior's means (Laplace mode of ``build_posterior``, the
posterior ``planck-bayes sample`` fits) over R noise realisations.

    PYTHONPATH=$PWD python benchmarks/forecast_validation.py [--realisations R] [--workers N]

Prints a Markdown table (docs/forecast.md quotes it): the ratio MC / forecast
and its sampling error, 1/sqrt(2 (R - 1)).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from planck_bayes.studies.forecast import forecast_point, monte_carlo_means
from planck_bayes.bayes.posterior.density import GLOBAL_NAMES
from planck_bayes.config import Config

POINTS = {
    "2008-07-01 sinusoidal": dict(mission__start="2008-07-01"),
    "2008-01-01 sinusoidal": dict(mission__start="2008-01-01"),
    "2008-07-01 precessional": dict(mission__start="2008-07-01", mission__strategy="precessional"),
}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--realisations", type=int, default=200)
    ap.add_argument("--workers", type=int, default=2)
    args = ap.parse_args()
    r = args.realisations
    print(f"R = {r} realisations per point; sampling error of a ratio {1 / np.sqrt(2 * (r - 1)):.3f}\n")
    print("| grid point | parameter | forecast sd | MC sd of posterior means | ratio |")
    print("|---|---|---:|---:|---:|")
    worst = 0.0
    for label, changes in POINTS.items():
        config = Config().override(**changes)
        t0 = time.perf_counter()
        fc = forecast_point(config, lsq=False)
        t_fc = time.perf_counter() - t0
        t0 = time.perf_counter()
        means = monte_carlo_means(config, r, max_workers=args.workers)
        t_mc = time.perf_counter() - t0
        sd = means.std(axis=0, ddof=1)
        for name, f, m in zip(GLOBAL_NAMES, fc.sd, sd):
            worst = max(worst, abs(m / f - 1))
            print(f"| {label} | {name} | {f:.4f} | {m:.4f} | {m / f:.3f} |")
        print(f"| {label} | (time) | {t_fc:.2f} s | {t_mc:.0f} s | |", flush=True)
    print(f"\nLargest |ratio - 1|: {worst:.3f}")


if __name__ == "__main__":
    main()
