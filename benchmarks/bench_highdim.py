"""The whole focal plane: all 154 parameters to ESS >= 200 each.

    python benchmarks/bench_highdim.py [MAX_STEPS]

Simulates the default mission with random detector offsets (1 arcsec rms),
samples the six globals with the 148 offsets marginalised analytically and
draws the offsets from their conditional (planck_bayes/highdim.py), in
chunks of 250 steps until every parameter's bulk ESS reaches 200; prints
the wall time, the smallest ESS of the globals and of the offsets, and the
rms of (posterior mean - truth) / sd over the offsets. Target (issue 4):
under 15 minutes on this 2-core machine.
"""

import os
import sys
import tempfile
import time
import warnings

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

import numpy as np  # noqa: E402

from planck_bayes.bayes import sample_posterior  # noqa: E402
from planck_bayes.config import Config  # noqa: E402
from planck_bayes.simulate import simulate  # noqa: E402


def main():
    cap = int(sys.argv[1]) if len(sys.argv) > 1 else 20000
    config = Config().override(truth__detector_offsets="random", truth__offset_sigma_arcsec=1.0)
    sim = simulate(config)
    out_dir = tempfile.mkdtemp()
    t0 = time.perf_counter()
    steps = 0
    while steps < cap:
        steps += 250
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            run = sample_posterior(sim, run="bench", chains_dir=out_dir, detectors="all",
                                   marginalise_offsets=True, max_steps=steps, progress=False)
        rows = run.summary()
        ess = np.array([r["ess_bulk"] for r in rows])
        if ess.min() >= 200:
            break
    wall = time.perf_counter() - t0
    pull = np.array([(r["mean"] - r["truth"]) / r["sd"] for r in rows[6:] if "truth" in r])
    print(f"{len(rows)} parameters: min bulk ESS {ess.min():.0f} (globals {ess[:6].min():.0f}, "
          f"offsets {ess[6:].min():.0f}) after {steps} steps x {run.result.chain.shape[1]} walkers "
          f"in {wall:.0f} s (target: ESS >= 200 in < 900 s)")
    print(f"offsets: rms of (posterior mean - truth) / sd = {np.sqrt(np.mean(pull**2)):.2f} "
          f"over {len(pull)} (1 for honest errors; the gauge fixes the mean and rotation of the "
          f"offsets, so the truth's own mean and rotation appear as a shift)")


if __name__ == "__main__":
    main()
