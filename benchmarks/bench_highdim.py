"""The whole focal plane: all 154 parameters to ESS >= 200 each.

    python benchmarks/bench_highdim.py [MAX_STEPS]

Simulates the default mission with random detector offsets (1 arcsec rms),
samples the six globals with the 148 offsets marginalised analytically and
draws the offsets from their conditional (planck_bayes/highdim.py), in
chunks of 250 steps until every parameter's bulk ESS reaches 200; prints
the wall time, the smallest ESS of the globals and of the offsets, the
offsets' pulls against the truth in the posterior's gauge (the summary's
truth: its own mean and rotation moved into the globals,
planck_bayes/bayes/model/gauge.py) and against the truth as simulated, their
chi-square in the Laplace covariance of all 154 parameters, and the
largest distance of an emcee mean from the Laplace mode. Target: under 15 minutes on this 2-core machine.
"""

import os
import sys
import tempfile
import time
import warnings

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

import numpy as np  # noqa: E402

from planck_bayes.bayes.job import sample_posterior, truth_arcsec  # noqa: E402
from planck_bayes.config import Config  # noqa: E402
from planck_bayes.simulation.simulator import simulate  # noqa: E402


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
    mean = np.array([r["mean"] for r in rows[6:]])
    sd = np.array([r["sd"] for r in rows[6:]])
    # the gauge prior sets the offsets' mean and rotation to zero: the
    # summary's truth is already carried into that gauge (its mean and
    # rotation moved into the globals: planck_bayes/bayes/model/gauge.py); the
    # truth as simulated beside it
    gauged = np.array([r["truth"] for r in rows[6:]])
    raw = truth_arcsec(sim, run.posterior.names)
    truth = np.array([raw[n] for n in run.posterior.names[6:]])
    pull = (mean - gauged) / sd
    # the offsets are strongly correlated (each row of detectors shares its
    # rings' errors and no ring with the other rows), so the pulls are not
    # independent: the whitened residual is the honest summary. With the
    # Laplace approximation (Posterior.mode over all 154 parameters) rather
    # than the samples' covariance, whose 148 x 148 estimate is too noisy
    mode, cov = run.posterior.mode(np.array([r["mean"] for r in rows]))
    resid = mode[6:] - gauged
    chi2 = resid @ np.linalg.solve(cov[6:, 6:], resid)
    agree = np.max(np.abs(np.array([r["mean"] for r in rows]) - mode) / np.sqrt(np.diag(cov)))
    print(f"{len(rows)} parameters: min bulk ESS {ess.min():.0f} (globals {ess[:6].min():.0f}, "
          f"offsets {ess[6:].min():.0f}) after {steps} steps x {run.result.chain.shape[1]} walkers "
          f"in {wall:.0f} s (target: ESS >= 200 in < 900 s)")
    print(f"offsets: rms of (posterior mean - truth in the gauge) / sd = "
          f"{np.sqrt(np.mean(pull**2)):.2f} over {len(pull)}; against the raw truth "
          f"{np.sqrt(np.mean(((mean - truth) / sd) ** 2)):.2f}")
    print(f"offsets: (mode - truth in the gauge) whitened by the Laplace covariance: "
          f"chi2 {chi2:.0f} for {len(pull)} (expected {len(pull)} +- {np.sqrt(2 * len(pull)):.0f}); "
          f"emcee means within {agree:.2f} sd of the mode")


if __name__ == "__main__":
    main()
