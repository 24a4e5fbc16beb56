"""Log-likelihood of the full-mission detection list for 64 walkers at once.

    python benchmarks/bench_likelihood.py

Prints detection-evaluations per second per core (walkers x detections /
time of one vectorised call, best of 20, on one thread), and the ratio
against evaluating the same 64 walkers one by one in a loop. Target
(issue 4): 2e7 detection-evaluations per second per core.
"""

import os
import sys
import time

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, "1")
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

import numpy as np  # noqa: E402

from planck_bayes.mission.config import Config  # noqa: E402
from planck_bayes.bayes.posterior import Posterior  # noqa: E402
from planck_bayes.lsq.method import solve  # noqa: E402
from planck_bayes.detections.observations import Observations  # noqa: E402
from planck_bayes.simulation.simulator import prepare, simulate  # noqa: E402
from planck_bayes.units import ARCSEC  # noqa: E402


def best(f, n):
    times = []
    for _ in range(n):
        t0 = time.perf_counter()
        f()
        times.append(time.perf_counter() - t0)
    return min(times)


def main():
    config = Config()
    prep = prepare(config)
    obs = Observations.from_simulation(simulate(config, prepared=prep),
                                          focal_plane=prep.geometry.focal_plane)
    lsq = solve(obs, focal_plane=False)
    rng = np.random.default_rng(0)
    for detectors, label in (((), "6 globals"), (("217-1", "LFI-27M"), "6 globals + 2 detectors")):
        post = Posterior(obs, detectors=detectors, reference=lsq.calibration)
        x = np.concatenate([lsq.calibration.as_vector() / ARCSEC, np.zeros(2 * len(detectors))])
        p = x + 0.05 * rng.standard_normal((64, post.ndim))
        post(p)
        t_vec = best(lambda: post(p), 20)
        t_loop = best(lambda: [post(q) for q in p], 3)
        rate = 64 * len(obs) / t_vec
        print(f"{label}: {len(obs)} detections x 64 walkers: {t_vec * 1e3:.1f} ms per call, "
              f"{rate:.2e} detection-evaluations/s/core (target 2e7); "
              f"one by one: {t_loop * 1e3:.0f} ms, vectorised is {t_loop / t_vec:.1f}x faster")


if __name__ == "__main__":
    main()
