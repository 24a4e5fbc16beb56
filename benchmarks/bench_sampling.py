"""Time for the six globals to reach ESS >= 1000 each with emcee.

    python benchmarks/bench_sampling.py [MAX_STEPS]

Simulates the default mission, solves it by least squares, and samples the
posterior of the six global parameters (32 walkers) in chunks of 250
steps until every parameter's bulk ESS (arviz, after a burn-in of 2 tau)
reaches 1000; prints the wall time and the ESS. Target (issue 4): under 2
minutes on this 2-core machine.
"""

import os
import sys
import tempfile
import time

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

import numpy as np  # noqa: E402

from planck_bayes.bayes.job import build_posterior  # noqa: E402
from planck_bayes.mission.config import Config  # noqa: E402
from planck_bayes.bayes.inference import az  # noqa: E402
from planck_bayes.bayes.sampling import SamplerSettings, run_sampler  # noqa: E402
from planck_bayes.simulation.simulator import simulate  # noqa: E402


def main():
    cap = int(sys.argv[1]) if len(sys.argv) > 1 else 20000
    sim = simulate(Config())
    t0 = time.perf_counter()
    _, _, post, center, cov = build_posterior(sim)
    path = os.path.join(tempfile.mkdtemp(), "bench.h5")
    steps = 0
    while steps < cap:
        steps += 250
        import warnings

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            r = run_sampler(post, center, cov, names=post.names, path=path,
                            settings=SamplerSettings(max_steps=steps, check_every=250),
                            identity={"bench": 1}, progress=False)
        x = r.chain[r.burn:]
        ess = np.array([float(az.ess(np.ascontiguousarray(x[:, :, k].T), method="bulk"))
                        for k in range(post.ndim)])
        if ess.min() >= 1000:
            break
    wall = time.perf_counter() - t0
    print(f"six globals: min bulk ESS {ess.min():.0f} after {steps} steps x {r.chain.shape[1]} "
          f"walkers in {wall:.1f} s (target: ESS >= 1000 in < 120 s)")
    print("ESS per parameter: " + ", ".join(f"{n} {e:.0f}" for n, e in zip(post.names, ess)))


if __name__ == "__main__":
    main()
