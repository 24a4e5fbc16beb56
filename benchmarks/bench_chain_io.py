"""What the chain file costs: N steps in memory against N steps through it.

    python benchmarks/bench_chain_io.py [N]

Simulates the default mission, builds the posterior of the six globals
(as planck_bayes/bayes/job.py does) and, in one process, runs N steps
(default 1000, checks every 250 as by default, the convergence rule
disabled so both runs do all N) with :func:`planck_bayes.bayes.sampling.driver.sample`
in memory, then the same N steps with a
:class:`~planck_bayes.bayes.sampling.backend.ChainFile`, twice, alternated. Prints
the best time of each, their
ratio (target: the file within 10 % of memory), whether the chains are
identical, the time spent inside the file's reads and appends (what the
file costs, whatever the load of the machine), and the file's size
against the data it holds (chain and log_prob, float64; target: at most
1.5).
"""

import dataclasses
import os
import sys
import tempfile
import time
import warnings

sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), ".."))

import numpy as np  # noqa: E402

from planck_bayes.bayes.sampling.backend import ChainFile  # noqa: E402
from planck_bayes.bayes.job import build_posterior  # noqa: E402
from planck_bayes.bayes.sampling.driver import ConvergenceWarning, sample  # noqa: E402
from planck_bayes.config import Config  # noqa: E402
from planck_bayes.simulation.simulator import simulate  # noqa: E402


class TimedChainFile(ChainFile):
    """A ChainFile that counts the time spent reading and writing it."""

    seconds = 0.0

    def read(self, run_identity):
        t0 = time.perf_counter()
        try:
            return super().read(run_identity)
        finally:
            self.seconds += time.perf_counter() - t0

    def append(self, chain, log_prob, checkpoint):
        t0 = time.perf_counter()
        super().append(chain, log_prob, checkpoint)
        self.seconds += time.perf_counter() - t0


def main():
    n = int(sys.argv[1]) if len(sys.argv) > 1 else 1000
    config = Config()
    sim = simulate(config)
    setup = build_posterior(sim)
    post, center, cov = setup.posterior, setup.start, setup.start_cov
    settings = dataclasses.replace(config.sampling, tau_factor=1e9, max_steps=n)
    post(np.tile(center, (settings.n_walkers, 1)))  # warm up
    times, results, io = {}, {}, 0.0
    tmp = tempfile.mkdtemp()
    for rep in range(2):  # alternated, best of two: the machine is shared
        for label in ("memory", "chain file"):
            backend = None
            if label == "chain file":
                path = os.path.join(tmp, f"bench{rep}.h5")
                backend = TimedChainFile(path, {"bench": 1})
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", ConvergenceWarning)
                t0 = time.perf_counter()
                results[label] = sample(post, center, cov, settings=settings, seed=config.seed,
                                        backend=backend)
                dt = time.perf_counter() - t0
            if dt < times.get(label, np.inf):
                times[label] = dt
                io = backend.seconds if backend is not None else io
    r = results["chain file"]
    same = np.array_equal(r.chain, results["memory"].chain)
    data = r.chain.nbytes + r.log_prob.nbytes
    size = os.path.getsize(path)
    print(f"{len(sim.detections)} detections, six globals, {n} steps x {r.chain.shape[1]} walkers")
    print(f"in memory {times['memory']:.2f} s, through the chain file {times['chain file']:.2f} s: "
          f"ratio {times['chain file'] / times['memory']:.3f} (target <= 1.10); "
          f"identical chains: {same}")
    print(f"time inside the chain file (read and appends): {io:.3f} s, "
          f"{100 * io / times['memory']:.2f} % of the in-memory run (the machine is shared: "
          "the ratio above varies with its load, this does not)")
    print(f"chain file {size / 1e6:.3f} MB for {data / 1e6:.3f} MB of chain and log_prob: "
          f"ratio {size / data:.3f} (target <= 1.5)")


if __name__ == "__main__":
    main()
