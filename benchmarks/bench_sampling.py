"""Time for the six globals to converge (ESS >= 1000 each) with emcee.

    python benchmarks/bench_sampling.py [MAX_STEPS]

Simulates the default mission, solves it by least squares, and samples the
posterior of the six global parameters in memory with the default
``[sampling]`` settings (32 walkers, checks every 250 steps) until the
convergence criterion of planck_bayes/bayes/sampling/driver.py holds (50 tau,
ESS >= 1000 per parameter, tau stable to 5 %); prints the wall time, the
steps, and the ESS (the criterion's and arviz's bulk ESS after burn-in).
Target: under 2 minutes on this 2-core machine.
"""

import dataclasses
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

import numpy as np  # noqa: E402

from planck_bayes.bayes.sampling.inference import az  # noqa: E402
from planck_bayes.bayes.job import build_posterior  # noqa: E402
from planck_bayes.bayes.sampling.driver import sample  # noqa: E402
from planck_bayes.config import Config  # noqa: E402
from planck_bayes.simulation.simulator import simulate  # noqa: E402


def main():
    config = Config()
    if len(sys.argv) > 1:
        config = dataclasses.replace(config, sampling=dataclasses.replace(
            config.sampling, max_steps=int(sys.argv[1])))
    sim = simulate(config)
    t0 = time.perf_counter()
    setup = build_posterior(sim)
    post, center, cov = setup.posterior, setup.start, setup.start_cov
    r = sample(post, center, cov, settings=config.sampling, seed=config.seed)
    wall = time.perf_counter() - t0
    x = r.chain[r.burn:]
    ess = np.array([float(az.ess(np.ascontiguousarray(x[:, :, k].T), method="bulk"))
                    for k in range(post.ndim)])
    print(f"six globals: converged {r.converged} after {r.steps} steps x {r.chain.shape[1]} "
          f"walkers in {wall:.1f} s; min ESS {r.ess.min():.0f} (walkers x steps / tau), "
          f"min arviz bulk ESS {ess.min():.0f} (target: converged, ESS >= 1000 in < 120 s)")
    print("ESS per parameter (criterion / arviz bulk): "
          + ", ".join(f"{n} {a:.0f}/{e:.0f}" for n, a, e in zip(post.names, r.ess, ess)))


if __name__ == "__main__":
    main()
